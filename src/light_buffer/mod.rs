//! The light buffer (Haines and Greenberg 1986): for each light, a table of directions, each
//! listing the triangles that lie in that direction as seen from the light, sorted by distance.
//! A shadow ray then tests only the list of its direction's cell, nearest first, and stops at
//! the first occluder or as soon as the list's triangles lie beyond the shaded point.
//!
//! Point and spot lights use a direction cube (6 faces of R x R cells); directional lights a
//! parallel projection (an R x R grid over the scene's extent seen along the light). All cells of
//! all lights are flattened like the grid: `cell_start` (prefix sums) and `prim_ids`, plus each
//! entry's sort key in `keys`.

mod build;
mod project;

pub use build::{LightBufferOptions, AUTO_REFERENCES_PER_TRIANGLE};
pub use project::{cube_cell, CubeFace};

use std::sync::atomic::{AtomicU32, Ordering};

use glam::Vec3;

use crate::geometry::{intersect_triangle, Ray};
use crate::grid::TraversalCounters;

/// Default resolution R of each face, chosen by measurement (docs/design.md, "Light buffer"):
/// at 256 the light buffer at least halves shadow-ray time on the shared models; the automatic choice
/// ([`LightBufferOptions::auto`]) lowers it for scenes of large triangles.
pub const DEFAULT_RESOLUTION: u32 = 256;

/// How one light maps a point to a cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LightFrame {
    /// Direction cube around a point or spot light.
    Cube {
        /// Light position.
        position: Vec3,
    },
    /// Parallel projection for a directional light: cell from the point's coordinates in the
    /// plane across the light, key from its height towards the light.
    Parallel {
        /// Unit vector towards the light (`-direction`).
        to_light: Vec3,
        /// First axis of the projection plane.
        e1: Vec3,
        /// Second axis of the projection plane.
        e2: Vec3,
        /// Smallest (e1, e2) coordinates of the scene.
        min: [f32; 2],
        /// Cells per unit of (e1, e2) coordinate.
        scale: [f32; 2],
    },
}

/// The light buffers of all lights of a scene.
#[derive(Debug)]
pub struct LightBuffer {
    /// Cells per face edge (cube) or per axis (parallel).
    pub resolution: u32,
    /// Per light: how points map to cells, and the index of its first cell.
    pub frames: Vec<(LightFrame, u32)>,
    /// Prefix sums of per-cell counts, over all lights' cells.
    pub cell_start: Vec<u32>,
    /// Triangle ids, cell after cell, each cell sorted by `keys`.
    pub prim_ids: Vec<u32>,
    /// Sort key of each entry: a lower bound of the triangle's distance from the light (cube),
    /// or minus its greatest height towards the light (parallel).
    pub keys: Vec<f32>,
    /// On-demand cache: per cell, the last occluder found there (`u32::MAX`: none).
    pub last_occluder: Vec<AtomicU32>,
    /// Milliseconds the build took.
    pub build_ms: f64,
    /// Notes from the build (resolution reduced to fit in memory).
    pub warnings: Vec<String>,
}

/// Relative slack on the early-exit bound: covers rounding in keys and distances.
const KEY_SLACK: f32 = 1e-5;

impl LightBuffer {
    /// The cell a shadow ray starting at `origin` looks up for light `light`, and the key
    /// beyond which no triangle of that cell can lie between `origin` and the light.
    #[inline]
    pub fn lookup(&self, light: usize, origin: Vec3) -> (usize, f32) {
        let (frame, base) = self.frames[light];
        let r = self.resolution;
        match frame {
            LightFrame::Cube { position } => {
                let d = origin - position;
                let (face, i, j) = cube_cell(d, r);
                let cell = base as usize + (face as usize * r as usize + j as usize) * r as usize + i as usize;
                let dist = d.length();
                (cell, dist + dist * KEY_SLACK)
            }
            LightFrame::Parallel { to_light, e1, e2, min, scale } => {
                let cell_of = |x: f32, m: f32, s: f32| (((x - m) * s).floor().max(0.0) as u32).min(r - 1);
                let i = cell_of(origin.dot(e1), min[0], scale[0]);
                let j = cell_of(origin.dot(e2), min[1], scale[1]);
                let h = origin.dot(to_light);
                (base as usize + (j * r + i) as usize, -h + h.abs() * KEY_SLACK + KEY_SLACK)
            }
        }
    }

    /// True when a triangle blocks `ray` within `(0, t_max]`: the any-hit shadow test through
    /// the light buffer. `ray` starts at the (offset) surface point and points at light `light`.
    /// With `cache`, the cell's last occluder is tried first (the lecture's on-demand variant).
    pub fn occluded(
        &self,
        light: usize,
        triangles: &[[Vec3; 3]],
        ray: &Ray,
        t_max: f32,
        cache: bool,
        counters: &mut TraversalCounters,
    ) -> bool {
        counters.rays += 1;
        counters.cells += 1;
        let (cell, bound) = self.lookup(light, ray.origin);
        let (start, end) = (self.cell_start[cell] as usize, self.cell_start[cell + 1] as usize);
        if start == end {
            counters.light_buffer_empty += 1;
            return false;
        }
        let cached = if cache { self.last_occluder[cell].load(Ordering::Relaxed) } else { u32::MAX };
        if cached != u32::MAX {
            counters.tests += 1;
            if intersect_triangle(ray, &triangles[cached as usize], 0.0, t_max).is_some() {
                counters.light_buffer_cache_hits += 1;
                return true;
            }
        }
        for k in start..end {
            if self.keys[k] > bound {
                return false;
            }
            let id = self.prim_ids[k];
            if id == cached {
                continue;
            }
            counters.tests += 1;
            if intersect_triangle(ray, &triangles[id as usize], 0.0, t_max).is_some() {
                if cache {
                    self.last_occluder[cell].store(id, Ordering::Relaxed);
                }
                return true;
            }
        }
        false
    }

    /// Bytes of the flattened arrays.
    pub fn memory_bytes(&self) -> u64 {
        (4 * self.cell_start.len() + 8 * self.prim_ids.len() + 4 * self.last_occluder.len()) as u64
    }

    /// Total cells over all lights.
    pub fn cell_count(&self) -> usize {
        self.cell_start.len() - 1
    }
}
