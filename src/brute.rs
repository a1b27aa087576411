//! Brute force over every triangle: the oracle every acceleration structure is tested against.
//! Same ray/triangle test and the same tie rule (lowest primitive id) as the grid.

use glam::Vec3;

use crate::geometry::{intersect_triangle, Ray};
use crate::grid::Hit;

/// The nearest hit over all triangles not skipped, in `(t_min, t_max]`.
pub fn brute_force_closest_hit(
    triangles: &[[Vec3; 3]],
    skip: impl Fn(u32) -> bool,
    ray: &Ray,
    t_min: f32,
    t_max: f32,
) -> Option<Hit> {
    let mut best: Option<Hit> = None;
    let mut best_t = t_max;
    for (id, tri) in triangles.iter().enumerate() {
        let id = id as u32;
        if skip(id) {
            continue;
        }
        if let Some(h) = intersect_triangle(ray, tri, t_min, best_t) {
            if h.t < best_t || best.is_none_or(|b| id < b.prim) {
                best_t = h.t;
                best = Some(Hit { t: h.t, prim: id, u: h.u, v: h.v });
            }
        }
    }
    best
}

/// Brute-force any-hit, the shadow-ray oracle.
pub fn brute_force_any_hit(
    triangles: &[[Vec3; 3]],
    skip: impl Fn(u32) -> bool,
    ray: &Ray,
    t_min: f32,
    t_max: f32,
) -> bool {
    triangles
        .iter()
        .enumerate()
        .any(|(id, tri)| !skip(id as u32) && intersect_triangle(ray, tri, t_min, t_max).is_some())
}
