//! Exact triangle/box overlap by the separating axis theorem (Akenine-Moller 2001): 3 box
//! normals, the triangle normal, and the 9 edge cross products. The box is enlarged by a tiny
//! relative margin so rounding can only add a cell, never drop one the triangle touches.

use glam::Vec3;

use crate::geometry::Aabb;

/// True when `tri` overlaps the closed box `b` (conservatively).
pub fn triangle_overlaps_box(tri: &[Vec3; 3], b: &Aabb) -> bool {
    let center = b.center();
    let half = b.extent() * 0.5;
    let half = half + Vec3::splat(half.max_element() * 1e-4 + center.abs().max_element() * 1e-6);
    let v = [tri[0] - center, tri[1] - center, tri[2] - center];

    // Box normals: the triangle's bounding box against the box.
    for a in 0..3 {
        let lo = v[0][a].min(v[1][a]).min(v[2][a]);
        let hi = v[0][a].max(v[1][a]).max(v[2][a]);
        if lo > half[a] || hi < -half[a] {
            return false;
        }
    }

    let edges = [v[1] - v[0], v[2] - v[1], v[0] - v[2]];
    // Triangle normal: plane against box.
    let normal = edges[0].cross(edges[1]);
    let r = half.dot(normal.abs());
    let s = normal.dot(v[0]);
    if s > r || s < -r {
        return false;
    }

    // The nine axes edge x box-axis.
    for e in edges {
        for axis in [Vec3::X, Vec3::Y, Vec3::Z] {
            let l = axis.cross(e);
            if l == Vec3::ZERO {
                continue;
            }
            let p = [l.dot(v[0]), l.dot(v[1]), l.dot(v[2])];
            let lo = p[0].min(p[1]).min(p[2]);
            let hi = p[0].max(p[1]).max(p[2]);
            let r = half.dot(l.abs());
            if lo > r || hi < -r {
                return false;
            }
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_box() -> Aabb {
        Aabb { min: Vec3::ZERO, max: Vec3::ONE }
    }

    #[test]
    fn separates_a_diagonal_triangle_from_a_corner_cell() {
        // A big triangle on the plane x + y + z = 3.1 misses the unit box, though its bounding
        // box covers it.
        let tri = [Vec3::new(3.1, 0.0, 0.0), Vec3::new(0.0, 3.1, 0.0), Vec3::new(0.0, 0.0, 3.1)];
        assert!(!triangle_overlaps_box(&tri, &unit_box()));
        let tri = [Vec3::new(2.5, 0.0, 0.0), Vec3::new(0.0, 2.5, 0.0), Vec3::new(0.0, 0.0, 2.5)];
        assert!(triangle_overlaps_box(&tri, &unit_box()));
    }

    #[test]
    fn touching_counts_and_edge_axes_separate() {
        let touching = [Vec3::new(1.0, 0.2, 0.2), Vec3::new(2.0, 0.2, 0.2), Vec3::new(1.0, 0.8, 0.8)];
        assert!(triangle_overlaps_box(&touching, &unit_box()));
        // A sliver passing just outside a box edge: its bounding box overlaps, its plane does not.
        let sliver = [Vec3::new(2.6, -0.5, 0.5), Vec3::new(-0.5, 2.6, 0.5), Vec3::new(-0.5, 2.6, 0.51)];
        assert!(!triangle_overlaps_box(&sliver, &unit_box()));
    }
}
