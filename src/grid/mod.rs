//! The uniform grid: a regular 3D subdivision of the scene box whose cells list the triangles
//! that overlap them, stored flat (Lagae and Dutre's compact grid) as `cell_start` + `prim_ids`,
//! exactly the two arrays the GPU path uploads.

pub(crate) mod build;
mod hashed;
mod lattice;
mod overlap;
mod traverse;

pub use build::{resolution, GridOptions, Insertion, Storage};
pub use hashed::{hash_cell, HashSlot, HashedCells, EMPTY_KEY};
pub use lattice::Lattice;
pub use overlap::triangle_overlaps_box;
pub use traverse::{
    Hit, Mailbox, NoMailbox, TestFilter, TraversalCounters, CONFIRM_REACH, CONFIRM_SLACK, CROSSING_SLACK, MAILBOX_SLOTS,
};

use glam::Vec3;

use crate::geometry::Aabb;

/// Default `lambda` (cells per triangle) for `n_a = ceil(d_a * cbrt(lambda * N / V))`;
/// chosen by measuring render time across lambdas on the shared models (docs/design.md,
/// "Choosing lambda").
pub const DEFAULT_DENSITY: f32 = 4.0;

/// Default cap on the number of cells (64 MiB of `cell_start`).
pub const DEFAULT_MAX_CELLS: u64 = 1 << 24;

/// A built grid. Cell `(x, y, z)` has linear index `x + nx * (y + ny * z)`; its triangles are
/// `prim_ids[cell_start[i] .. cell_start[i + 1]]`, ascending.
#[derive(Clone, Debug)]
pub struct Grid {
    /// The padded scene box the cells subdivide.
    pub bounds: Aabb,
    /// Cells per axis.
    pub dims: [u32; 3],
    /// Edge lengths of one cell.
    pub cell_size: Vec3,
    /// Reciprocal of `cell_size`.
    pub inv_cell_size: Vec3,
    /// Prefix sums of per-cell reference counts; length `cells + 1`, last entry = references.
    /// Empty when the cells are hashed.
    pub cell_start: Vec<u32>,
    /// The non-empty cells in a hash table, replacing `cell_start` for sparse scenes.
    pub hashed: Option<HashedCells>,
    /// Triangle ids (global primitive ids) of all cells, cell after cell.
    pub prim_ids: Vec<u32>,
    /// Facts about the build, for `--stats`.
    pub info: GridInfo,
}

/// What the build did, for `--stats` and the tests.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct GridInfo {
    /// Triangles in the scene, degenerate included.
    pub triangles: usize,
    /// Zero-area triangles left out of the grid.
    pub degenerate_triangles: usize,
    /// Cells without any triangle.
    pub empty_cells: u64,
    /// Triangle references stored (`prim_ids.len()`).
    pub references: u64,
    /// References that bounding-box insertion makes.
    pub references_bbox: u64,
    /// References that exact triangle/box insertion makes (computed when exact insertion is used,
    /// and by `--stats` for comparison).
    pub references_exact: Option<u64>,
    /// Which insertion method filled the cells.
    pub insertion: Insertion,
    /// Dense or hashed cell storage.
    pub storage: Storage,
    /// The density `lambda` used (none when dims were given explicitly).
    pub density: Option<f32>,
    /// Wall time of the build in milliseconds.
    pub build_ms: f64,
}

impl Grid {
    /// The geometry of a grid (box, dims, cell size) with no cell filled yet: what the build
    /// starts from, and all a walk needs (tests of the DDA alone use it).
    pub fn without_cells(bounds: Aabb, dims: [u32; 3]) -> Grid {
        let lattice = Lattice::new(bounds, dims);
        Grid {
            bounds,
            dims,
            cell_size: lattice.cell_size,
            inv_cell_size: lattice.inv_cell_size,
            cell_start: Vec::new(),
            hashed: None,
            prim_ids: Vec::new(),
            info: GridInfo::default(),
        }
    }

    /// The lattice of cells this grid subdivides its box into: what a walk needs.
    #[inline(always)]
    pub fn lattice(&self) -> Lattice {
        Lattice { bounds: self.bounds, dims: self.dims, cell_size: self.cell_size, inv_cell_size: self.inv_cell_size }
    }

    /// Total number of cells.
    pub fn cell_count(&self) -> u64 {
        self.lattice().cell_count()
    }

    /// Linear index of cell `(x, y, z)`.
    #[inline]
    pub fn cell_index(&self, c: [u32; 3]) -> usize {
        self.lattice().cell_index(c)
    }

    /// Coordinate of the `k`-th cell plane on `axis` (k = 0 is `bounds.min`): [`Lattice::plane`].
    #[inline]
    pub fn plane(&self, axis: usize, k: u32) -> f32 {
        self.lattice().plane(axis, k)
    }

    /// The triangles listed in cell `index`.
    #[inline]
    pub fn cell(&self, index: usize) -> &[u32] {
        match &self.hashed {
            None => &self.prim_ids[self.cell_start[index] as usize..self.cell_start[index + 1] as usize],
            Some(h) => {
                let (start, count) = h.lookup(index as u32);
                &self.prim_ids[start as usize..(start + count) as usize]
            }
        }
    }

    /// The box of cell `c` as insertion and traversal see it.
    pub fn cell_box(&self, c: [u32; 3]) -> Aabb {
        self.lattice().cell_box(c)
    }

    /// Cells overlapped by the closed box `[lo, hi]` on `axis`: [`Lattice::cell_range`].
    pub fn cell_range(&self, axis: usize, lo: f32, hi: f32) -> (u32, u32) {
        self.lattice().cell_range(axis, lo, hi)
    }

    /// Bytes of the cell storage in use plus `prim_ids`.
    pub fn memory_bytes(&self) -> u64 {
        match &self.hashed {
            None => self.dense_bytes(),
            Some(h) => h.memory_bytes() + 4 * self.prim_ids.len() as u64,
        }
    }

    /// Bytes the dense layout (`cell_start` + `prim_ids`) takes or would take.
    pub fn dense_bytes(&self) -> u64 {
        4 * (self.cell_count() + 1 + self.prim_ids.len() as u64)
    }

    /// Bytes the hashed layout (table at load factor 1/2 + `prim_ids`) takes or would take.
    pub fn hashed_bytes(&self) -> u64 {
        let non_empty = self.cell_count() - self.info.empty_cells;
        let slots = (non_empty * 2).max(2).next_power_of_two();
        slots * std::mem::size_of::<HashSlot>() as u64 + 4 * self.prim_ids.len() as u64
    }
}
