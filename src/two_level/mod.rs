//! The two-level grid (Kalojanov, Billeter and Slusallek, EG 2011): a coarse uniform top grid
//! over the scene box whose non-empty cells each hold their own finer uniform grid, sized by
//! that cell's triangle count and extent. A ray pays for the empty space it crosses at the top
//! level's coarse rate, and for crowded regions at their own fine one.
//!
//! Stored flat, like the uniform grid, as arrays a GPU can upload: one [`SubGrid`] record per top
//! cell (its box, dims and the offset of its first leaf cell; dims 0 marks an empty top cell),
//! one `cell_start` over the leaf cells of all sub-grids back to back, and one `prim_ids`.
//! `build.rs` fills them in parallel; `traverse.rs` walks both levels with the uniform grid's
//! conservative walk ([`Lattice::walk_settled`]).

mod build;
mod traverse;

use glam::Vec3;

use crate::geometry::Aabb;
use crate::grid::{Insertion, Lattice, DEFAULT_MAX_CELLS};

/// Default top-level `lambda` (top cells per triangle); chosen by measuring render time on the
/// shared models (docs/design.md, "Two-level grid").
pub const DEFAULT_TOP_DENSITY: f32 = 1.0 / 32.0;

/// Default leaf-level `lambda` (leaf cells per triangle reference of a top cell); measured with
/// [`DEFAULT_TOP_DENSITY`].
pub const DEFAULT_LEAF_DENSITY: f32 = 1.0;

/// One top cell's sub-grid: `dims` cells over `[min, max]`, its leaf cell `(x, y, z)` at
/// `cell_start[first_cell + x + nx * (y + ny * z)]`; and the few triangles that span most of the
/// top cell (a floor under a teapot), listed in the top cell itself at
/// `prim_ids[big_start .. big_start + big_count]` (after all leaf cells' ids) and tested once
/// per visit, so they do not
/// stretch the sub-grid over the whole cell. The box is the top cell's box shrunk to the other
/// triangles in it (then padded), so a ray that misses the geometry of a top cell tests no leaf
/// at all. `nx == 0`: no sub-grid; with `big_count == 0` too, an empty top cell. `max` is the
/// lattice's last plane (`min + n * cell_size`), so the walk and insertion agree on it.
/// `#[repr(C)]`, u32/f32 only, 64 bytes (four vec4s) for upload.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct SubGrid {
    /// Lowest corner of the sub-grid's box.
    pub min: [f32; 3],
    /// Index in `cell_start` of the sub-grid's first leaf cell.
    pub first_cell: u32,
    /// Edge lengths of one leaf cell (the walk uses their reciprocals, `1.0 / cell_size`).
    pub cell_size: [f32; 3],
    /// Leaf cells on x (0: no sub-grid).
    pub nx: u32,
    /// Highest corner of the box: the last cell plane on each axis.
    pub max: [f32; 3],
    /// Leaf cells on y.
    pub ny: u32,
    /// Leaf cells on z.
    pub nz: u32,
    /// First entry in `prim_ids` of the triangles listed in the top cell itself.
    pub big_start: u32,
    /// Number of those triangles.
    pub big_count: u32,
    /// Padding to 64 bytes.
    pub reserved: u32,
}

impl SubGrid {
    /// The record of an empty top cell.
    pub const EMPTY: SubGrid = SubGrid {
        min: [0.0; 3],
        first_cell: 0,
        cell_size: [0.0; 3],
        nx: 0,
        max: [0.0; 3],
        ny: 0,
        nz: 0,
        big_start: 0,
        big_count: 0,
        reserved: 0,
    };

    /// True for an empty top cell (no triangle at all).
    #[inline(always)]
    pub fn is_empty(&self) -> bool {
        self.nx == 0 && self.big_count == 0
    }

    /// True when the top cell has a sub-grid.
    #[inline(always)]
    pub fn has_leaves(&self) -> bool {
        self.nx != 0
    }

    /// Leaf cells per axis.
    #[inline(always)]
    pub fn dims(&self) -> [u32; 3] {
        [self.nx, self.ny, self.nz]
    }

    /// Number of leaf cells.
    pub fn cell_count(&self) -> u64 {
        self.dims().iter().map(|&d| d as u64).product()
    }

    /// The lattice its walk and its insertion use.
    #[inline(always)]
    pub fn lattice(&self) -> Lattice {
        let cell_size = Vec3::from(self.cell_size);
        Lattice {
            bounds: Aabb { min: Vec3::from(self.min), max: Vec3::from(self.max) },
            dims: self.dims(),
            cell_size,
            inv_cell_size: cell_size.recip(),
        }
    }
}

/// Settings for building a two-level grid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TwoLevelOptions {
    /// `lambda` of the top grid: top cells per triangle.
    pub top_density: f32,
    /// Explicit top cells per axis, overriding `top_density` (the uniform grid's `dims`).
    pub top_dims: Option<[u32; 3]>,
    /// `lambda` of each sub-grid: leaf cells per triangle listed in its top cell.
    pub leaf_density: f32,
    /// Insertion method at both levels.
    pub insertion: Insertion,
    /// Most cells of the top grid, and of any one sub-grid.
    pub max_cells: u64,
}

impl Default for TwoLevelOptions {
    fn default() -> Self {
        TwoLevelOptions {
            top_density: DEFAULT_TOP_DENSITY,
            top_dims: None,
            leaf_density: DEFAULT_LEAF_DENSITY,
            insertion: Insertion::Bbox,
            max_cells: DEFAULT_MAX_CELLS,
        }
    }
}

/// What the build did, for `--stats` and the tests.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct TwoLevelInfo {
    /// Triangles in the scene, degenerate included.
    pub triangles: usize,
    /// Zero-area triangles left out.
    pub degenerate_triangles: usize,
    /// Top cells per axis.
    pub top_dims: [u32; 3],
    /// Top cells.
    pub top_cells: u64,
    /// Top cells without any triangle (no sub-grid).
    pub empty_top_cells: u64,
    /// Triangle references of the top level (triangle-in-top-cell pairs).
    pub top_references: u64,
    /// Leaf cells over all sub-grids.
    pub leaf_cells: u64,
    /// Leaf cells without any triangle.
    pub empty_leaf_cells: u64,
    /// Triangle references stored in the leaves.
    pub references: u64,
    /// Triangles listed in top cells themselves (spanning most of their top cell).
    pub big_references: u64,
    /// Leaf references bounding-box insertion makes (equal to `references` with it).
    pub references_bbox: u64,
    /// Insertion method at both levels.
    pub insertion: Insertion,
    /// The top level's lambda.
    pub top_density: f32,
    /// The leaf level's lambda.
    pub leaf_density: f32,
    /// Wall time of the build in milliseconds.
    pub build_ms: f64,
}

/// A built two-level grid.
#[derive(Clone, Debug)]
pub struct TwoLevelGrid {
    /// The top grid's cells (the padded scene box).
    pub top: Lattice,
    /// One record per top cell, in the top lattice's linear order.
    pub sub_grids: Vec<SubGrid>,
    /// Prefix sums over the leaf cells of all sub-grids, back to back; length leaf cells + 1.
    pub cell_start: Vec<u32>,
    /// Triangle ids of all leaf cells, cell after cell, ascending within a cell; then the top
    /// cells' own lists, top cell after top cell.
    pub prim_ids: Vec<u32>,
    /// Facts about the build.
    pub info: TwoLevelInfo,
}

impl TwoLevelGrid {
    /// The triangles top cell record `sub` lists itself.
    #[inline(always)]
    pub fn big(&self, sub: &SubGrid) -> &[u32] {
        &self.prim_ids[sub.big_start as usize..(sub.big_start + sub.big_count) as usize]
    }

    /// The triangles listed in leaf cell `index` (an index into `cell_start`).
    #[inline(always)]
    pub fn leaf(&self, index: usize) -> &[u32] {
        &self.prim_ids[self.cell_start[index] as usize..self.cell_start[index + 1] as usize]
    }

    /// The padded scene box.
    pub fn bounds(&self) -> Aabb {
        self.top.bounds
    }

    /// Bytes of the three arrays.
    pub fn memory_bytes(&self) -> u64 {
        (self.sub_grids.len() * std::mem::size_of::<SubGrid>() + 4 * (self.cell_start.len() + self.prim_ids.len()))
            as u64
    }
}
