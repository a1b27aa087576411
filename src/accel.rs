//! The choice of acceleration structure for closest-hit and any-hit queries: the uniform grid
//! ([`Grid`]) or the two-level grid ([`TwoLevelGrid`]). Tracers and tests hold an [`Accel`] (a
//! reference to either) or are generic over [`Traversal`], so neither forks its own code.

use glam::Vec3;

use crate::error::{Error, Result};
use crate::geometry::{Aabb, Ray};
use crate::grid::{Grid, GridOptions, Hit, NoMailbox, TestFilter, TraversalCounters};
use crate::scene::Scene;
use crate::two_level::{TwoLevelGrid, TwoLevelOptions};

/// Which structure to build (`--accel`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum AccelKind {
    /// The uniform grid: the lecture's structure.
    #[default]
    Grid,
    /// A coarse top grid whose non-empty cells hold their own uniform grids (CPU and GPU).
    TwoLevel,
}

impl AccelKind {
    /// The name `--accel` takes.
    pub fn name(self) -> &'static str {
        match self {
            AccelKind::Grid => "grid",
            AccelKind::TwoLevel => "two-level",
        }
    }
}

/// Everything needed to build either structure.
#[derive(Clone, Copy, Debug, Default)]
pub struct AccelOptions {
    /// Which structure.
    pub kind: AccelKind,
    /// Settings of the uniform grid.
    pub grid: GridOptions,
    /// Settings of the two-level grid.
    pub two_level: TwoLevelOptions,
}

/// The two queries every structure answers, with the same results: the exact closest hit
/// (lowest id on ties) and any hit, each optionally through a per-ray test filter.
pub trait Traversal: Sync {
    /// Nearest hit in `(t_min, t_max]`, testing only triangles `filter` lets through.
    fn closest_hit_filtered<F: TestFilter>(
        &self,
        triangles: &[[Vec3; 3]],
        ray: &Ray,
        t_min: f32,
        t_max: f32,
        counters: &mut TraversalCounters,
        filter: &mut F,
    ) -> Option<Hit>;

    /// True when a triangle `filter` lets through is hit in `(t_min, t_max]`.
    fn any_hit_filtered<F: TestFilter>(
        &self,
        triangles: &[[Vec3; 3]],
        ray: &Ray,
        t_min: f32,
        t_max: f32,
        counters: &mut TraversalCounters,
        filter: &mut F,
    ) -> bool;

    /// The box rays are clipped to.
    fn bounds(&self) -> Aabb;

    /// Nearest hit, every triangle tested in every cell it is met in.
    fn closest_hit(
        &self,
        triangles: &[[Vec3; 3]],
        ray: &Ray,
        t_min: f32,
        t_max: f32,
        counters: &mut TraversalCounters,
    ) -> Option<Hit> {
        self.closest_hit_filtered(triangles, ray, t_min, t_max, counters, &mut NoMailbox)
    }

    /// Any hit, without a filter.
    fn any_hit(
        &self,
        triangles: &[[Vec3; 3]],
        ray: &Ray,
        t_min: f32,
        t_max: f32,
        counters: &mut TraversalCounters,
    ) -> bool {
        self.any_hit_filtered(triangles, ray, t_min, t_max, counters, &mut NoMailbox)
    }
}

impl Traversal for Grid {
    #[inline]
    fn closest_hit_filtered<F: TestFilter>(
        &self,
        triangles: &[[Vec3; 3]],
        ray: &Ray,
        t_min: f32,
        t_max: f32,
        counters: &mut TraversalCounters,
        filter: &mut F,
    ) -> Option<Hit> {
        Grid::closest_hit_filtered(self, triangles, ray, t_min, t_max, counters, filter)
    }

    #[inline]
    fn any_hit_filtered<F: TestFilter>(
        &self,
        triangles: &[[Vec3; 3]],
        ray: &Ray,
        t_min: f32,
        t_max: f32,
        counters: &mut TraversalCounters,
        filter: &mut F,
    ) -> bool {
        Grid::any_hit_filtered(self, triangles, ray, t_min, t_max, counters, filter)
    }

    fn bounds(&self) -> Aabb {
        self.bounds
    }
}

impl Traversal for TwoLevelGrid {
    #[inline]
    fn closest_hit_filtered<F: TestFilter>(
        &self,
        triangles: &[[Vec3; 3]],
        ray: &Ray,
        t_min: f32,
        t_max: f32,
        counters: &mut TraversalCounters,
        filter: &mut F,
    ) -> Option<Hit> {
        TwoLevelGrid::closest_hit_filtered(self, triangles, ray, t_min, t_max, counters, filter)
    }

    #[inline]
    fn any_hit_filtered<F: TestFilter>(
        &self,
        triangles: &[[Vec3; 3]],
        ray: &Ray,
        t_min: f32,
        t_max: f32,
        counters: &mut TraversalCounters,
        filter: &mut F,
    ) -> bool {
        TwoLevelGrid::any_hit_filtered(self, triangles, ray, t_min, t_max, counters, filter)
    }

    fn bounds(&self) -> Aabb {
        self.top.bounds
    }
}

/// A built structure of either kind, borrowed: what the CPU tracer holds.
#[derive(Clone, Copy, Debug)]
pub enum Accel<'a> {
    /// The uniform grid.
    Grid(&'a Grid),
    /// The two-level grid.
    TwoLevel(&'a TwoLevelGrid),
}

impl<'a> From<&'a Grid> for Accel<'a> {
    fn from(g: &'a Grid) -> Self {
        Accel::Grid(g)
    }
}

impl<'a> From<&'a TwoLevelGrid> for Accel<'a> {
    fn from(g: &'a TwoLevelGrid) -> Self {
        Accel::TwoLevel(g)
    }
}

impl Accel<'_> {
    /// Which kind it is.
    pub fn kind(&self) -> AccelKind {
        match self {
            Accel::Grid(_) => AccelKind::Grid,
            Accel::TwoLevel(_) => AccelKind::TwoLevel,
        }
    }

    /// Bytes of its arrays.
    pub fn memory_bytes(&self) -> u64 {
        match self {
            Accel::Grid(g) => g.memory_bytes(),
            Accel::TwoLevel(g) => g.memory_bytes(),
        }
    }

    /// Wall time of its build.
    pub fn build_ms(&self) -> f64 {
        match self {
            Accel::Grid(g) => g.info.build_ms,
            Accel::TwoLevel(g) => g.info.build_ms,
        }
    }
}

impl Traversal for Accel<'_> {
    #[inline]
    fn closest_hit_filtered<F: TestFilter>(
        &self,
        triangles: &[[Vec3; 3]],
        ray: &Ray,
        t_min: f32,
        t_max: f32,
        counters: &mut TraversalCounters,
        filter: &mut F,
    ) -> Option<Hit> {
        match self {
            Accel::Grid(g) => g.closest_hit_filtered(triangles, ray, t_min, t_max, counters, filter),
            Accel::TwoLevel(g) => g.closest_hit_filtered(triangles, ray, t_min, t_max, counters, filter),
        }
    }

    #[inline]
    fn any_hit_filtered<F: TestFilter>(
        &self,
        triangles: &[[Vec3; 3]],
        ray: &Ray,
        t_min: f32,
        t_max: f32,
        counters: &mut TraversalCounters,
        filter: &mut F,
    ) -> bool {
        match self {
            Accel::Grid(g) => g.any_hit_filtered(triangles, ray, t_min, t_max, counters, filter),
            Accel::TwoLevel(g) => g.any_hit_filtered(triangles, ray, t_min, t_max, counters, filter),
        }
    }

    fn bounds(&self) -> Aabb {
        match self {
            Accel::Grid(g) => g.bounds,
            Accel::TwoLevel(g) => g.top.bounds,
        }
    }
}

/// A built structure of either kind, owned.
#[derive(Clone, Debug)]
pub enum Structure {
    /// The uniform grid.
    Grid(Grid),
    /// The two-level grid.
    TwoLevel(TwoLevelGrid),
}

impl Structure {
    /// Builds the structure `options.kind` names.
    pub fn build(scene: &Scene, options: &AccelOptions) -> Result<Structure> {
        Ok(match options.kind {
            AccelKind::Grid => Structure::Grid(Grid::build(scene, &options.grid)?),
            AccelKind::TwoLevel => Structure::TwoLevel(TwoLevelGrid::build(scene, &options.two_level)?),
        })
    }

    /// Borrowed, for a tracer.
    pub fn as_accel(&self) -> Accel<'_> {
        match self {
            Structure::Grid(g) => Accel::Grid(g),
            Structure::TwoLevel(g) => Accel::TwoLevel(g),
        }
    }

    /// The uniform grid, or the one-line error of a backend (`what`) that walks only that.
    pub fn uniform_grid(&self, what: &str) -> Result<&Grid> {
        match self {
            Structure::Grid(g) => Ok(g),
            Structure::TwoLevel(_) => {
                Err(Error::InvalidSetting(format!("{what} walks only the uniform grid for now: use --accel grid")))
            }
        }
    }
}
