//! Beam tracing revived: coherent rays (a block of primary rays, the shadow rays of a block
//! towards one light) traced together as a packet through the grid, slice by slice, in the
//! manner of coherent grid traversal (Wald, Ize, Kensler, Knoll and Parker, SIGGRAPH 2006).
//!
//! All rays of a packet share the watertight test's axis frame (so the same dominant axis `K`,
//! with the same sign). The packet walks the lattice one slice of cells along `K` at a time;
//! in each slice it visits every cell of the rectangle its rays' segments in that slice cover
//! (widened against rounding), so each ray meets a superset of the cells its exact line crosses.
//! Each triangle met is tested against eight rays at once ([`lanes`]), with the very arithmetic
//! of [`intersect_triangle_in`](crate::geometry::intersect_triangle_in) in every lane. A ray's
//! closest hit is confirmed at the end of a slice when it lies before the slice's far plane
//! (less [`CONFIRM_SLACK`]), exactly as the single-ray walk confirms at a cell's exit, so the
//! packet finds, ray for ray, the same exact closest hit (lowest id on ties) as single rays,
//! bit for bit; `tests/packets.rs` checks that on every structure.
//!
//! Cells are culled per ray: a top cell's sub-grid is walked only by the rays that pass through
//! its (shrunk) box before their best hit, and inside a sub-grid a ray stops once its best hit
//! lies before the current leaf slice's far plane.

mod lanes;
mod rays;
mod shadow;
mod simd;
mod walk;

use glam::Vec3;

use crate::geometry::Ray;
use crate::grid::{Grid, Hit, TraversalCounters};
use crate::two_level::TwoLevelGrid;

pub use lanes::{simd_level, SimdLevel};
pub use rays::{camera_packet, camera_rays};
pub use shadow::{
    frame_of, surface_group, surfaces, surfaces_of_lanes, PointLight, ShadowBlock, SurfaceGroup, SurfaceInput,
    SurfaceLanes, SurfacePoint, FRAMES,
};
pub use walk::Occlusion;

/// Rays tested against one triangle at once: one AVX2 register of f32.
pub const LANES: usize = 8;

/// Most rays in one packet (eight groups of [`LANES`]): an 8 x 8 block of pixels.
pub const MAX_RAYS: usize = 64;

/// Groups of [`LANES`] rays in a full packet.
const GROUPS: usize = MAX_RAYS / LANES;

/// Fewest rays worth a packet; smaller groups are traced one ray at a time.
pub const MIN_PACKET: usize = 4;

/// Up to [`MAX_RAYS`] finite rays with one axis frame, stored by component (structure of
/// arrays), each with its own `t` range, in the lanes of `lanes`; the other lanes repeat the
/// first ray and are never active.
#[derive(Clone)]
pub struct RayPacket {
    len: usize,
    lanes: u64,
    axes: [usize; 3],
    origin: [[f32; MAX_RAYS]; 3],
    dir: [[f32; MAX_RAYS]; 3],
    inv_dir: [[f32; MAX_RAYS]; 3],
    shear: [[f32; MAX_RAYS]; 3],
    t_min: [f32; MAX_RAYS],
    t_max: [f32; MAX_RAYS],
}

impl RayPacket {
    /// A packet of `rays` (each with its `(t_min, t_max)`), or `None` when they do not share
    /// one axis frame, are not finite, number more than [`MAX_RAYS`], or none at all.
    pub fn new(rays: &[(Ray, f32, f32)]) -> Option<RayPacket> {
        RayPacket::gather(rays.len(), |k| rays[k])
    }

    /// [`RayPacket::new`] of the `len` rays `ray(0)`, ..., `ray(len - 1)`, gathered without
    /// an intermediate list.
    pub fn gather(len: usize, ray: impl Fn(usize) -> (Ray, f32, f32)) -> Option<RayPacket> {
        if len == 0 || len > MAX_RAYS {
            return None;
        }
        let lanes = if len == MAX_RAYS { u64::MAX } else { (1u64 << len) - 1 };
        RayPacket::gather_lanes(lanes, ray)
    }

    /// A packet whose lane `l` holds the ray `ray(l)` for each bit `l` set in `lanes` (the other
    /// lanes stay inactive), so rays keep the places their caller gives them (a block's pixels);
    /// `None` as for [`RayPacket::new`], or when `lanes` is 0.
    pub fn gather_lanes(lanes: u64, ray: impl Fn(usize) -> (Ray, f32, f32)) -> Option<RayPacket> {
        if lanes == 0 {
            return None;
        }
        let first = ray(lanes.trailing_zeros() as usize);
        let mut p = RayPacket::zeroed(lanes, first.0.axes);
        for l in 0..MAX_RAYS {
            let active = lanes >> l & 1 == 1;
            let (r, t_min, t_max) = if active { ray(l) } else { first };
            if active && (r.axes != first.0.axes || !r.is_finite()) {
                return None;
            }
            p.put(l, &r, t_min, t_max);
        }
        Some(p)
    }

    /// A packet of the lanes `lanes` in frame `axes`, every lane's values zero (for the caller
    /// to fill).
    fn zeroed(lanes: u64, axes: [usize; 3]) -> RayPacket {
        RayPacket {
            len: lanes.count_ones() as usize,
            lanes,
            axes,
            origin: [[0.0; MAX_RAYS]; 3],
            dir: [[0.0; MAX_RAYS]; 3],
            inv_dir: [[0.0; MAX_RAYS]; 3],
            shear: [[0.0; MAX_RAYS]; 3],
            t_min: [0.0; MAX_RAYS],
            t_max: [0.0; MAX_RAYS],
        }
    }

    /// Writes `ray` with its `t` range into lane `l` (the lane mask is the caller's).
    fn put(&mut self, l: usize, ray: &Ray, t_min: f32, t_max: f32) {
        for a in 0..3 {
            self.origin[a][l] = ray.origin[a];
            self.dir[a][l] = ray.dir[a];
            self.inv_dir[a][l] = ray.inv_dir[a];
            self.shear[a][l] = ray.shear[a];
        }
        self.t_min[l] = t_min;
        self.t_max[l] = t_max;
    }

    /// Copies lane `from` into lane `to` (so an inactive lane repeats an active ray).
    fn copy_lane(&mut self, from: usize, to: usize) {
        for a in 0..3 {
            self.origin[a][to] = self.origin[a][from];
            self.dir[a][to] = self.dir[a][from];
            self.inv_dir[a][to] = self.inv_dir[a][from];
            self.shear[a][to] = self.shear[a][from];
        }
        self.t_min[to] = self.t_min[from];
        self.t_max[to] = self.t_max[from];
    }

    /// Rays in the packet.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when the packet holds no ray (never, for a packet [`RayPacket::new`] made).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Bit `l` set for every ray `l` of the packet.
    fn all_lanes(&self) -> u64 {
        self.lanes
    }

    /// Ray `l` as a single ray.
    pub fn ray(&self, l: usize) -> Ray {
        let v = |c: &[[f32; MAX_RAYS]; 3]| Vec3::new(c[0][l], c[1][l], c[2][l]);
        Ray {
            origin: v(&self.origin),
            dir: v(&self.dir),
            inv_dir: v(&self.inv_dir),
            axes: self.axes,
            shear: v(&self.shear),
        }
    }
}

/// The two structures a packet can walk.
pub enum PacketAccel<'a> {
    /// The uniform grid.
    Grid(&'a Grid),
    /// The two-level grid.
    TwoLevel(&'a TwoLevelGrid),
}

impl PacketAccel<'_> {
    /// The closest hit of every ray of the packet (in `(t_min, t_max]`, lowest id on ties): the
    /// same hits [`Traversal::closest_hit`](crate::accel::Traversal::closest_hit) finds. `counters` count per ray:
    /// rays, the cells each ray was walked through (a cell of a slice's rectangle counts for
    /// every ray in that slice), and the triangle tests done for it.
    pub fn closest_hits(
        &self,
        triangles: &[[Vec3; 3]],
        packet: &RayPacket,
        counters: &mut TraversalCounters,
    ) -> [Option<Hit>; MAX_RAYS] {
        walk::closest_hits(simd_level(), self, triangles, packet, counters)
    }

    /// [`PacketAccel::closest_hits`] on a chosen instruction set (AVX2 falls back to the
    /// portable build where the CPU lacks it): for tests that both give the same hits.
    pub fn closest_hits_on(
        &self,
        level: SimdLevel,
        triangles: &[[Vec3; 3]],
        packet: &RayPacket,
        counters: &mut TraversalCounters,
    ) -> [Option<Hit>; MAX_RAYS] {
        walk::closest_hits(level, self, triangles, packet, counters)
    }

    /// For every ray of the packet, whether any triangle lies on it in `(t_min, t_max]` (bit `l`
    /// for ray `l`): the answers of [`Traversal::any_hit`](crate::accel::Traversal::any_hit).
    pub fn occluded(&self, triangles: &[[Vec3; 3]], packet: &RayPacket, counters: &mut TraversalCounters) -> u64 {
        walk::occluded(simd_level(), self, triangles, packet, &[], counters).blocked
    }

    /// [`PacketAccel::occluded`] trying the triangles `guesses` first (shadow rays next to
    /// each other tend to be blocked by the same triangle: the previous block's occluders
    /// are good guesses), with the triangle that blocks each blocked ray. The same answers
    /// whatever the guesses: any triangle on a ray in its range blocks it.
    pub fn occluded_guessing(
        &self,
        triangles: &[[Vec3; 3]],
        packet: &RayPacket,
        guesses: &[u32],
        counters: &mut TraversalCounters,
    ) -> Occlusion {
        walk::occluded(simd_level(), self, triangles, packet, guesses, counters)
    }
}
