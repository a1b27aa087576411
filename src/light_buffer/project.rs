//! Projection of directions and triangles onto the faces of a light's direction cube, and of
//! triangles onto a directional light's parallel grid. Triangle footprints are conservative:
//! clipped to the half-space in front of each face, so triangles that straddle the light's
//! planes or surround the light are handled, and padded by a small margin against rounding.

use glam::Vec3;

/// One face of the direction cube: the major axis and its sign.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CubeFace {
    /// 0, 1, 2 for x, y, z.
    pub axis: usize,
    /// True for the positive direction.
    pub positive: bool,
}

impl CubeFace {
    /// The six faces in index order +x, -x, +y, -y, +z, -z.
    pub const ALL: [CubeFace; 6] = [
        CubeFace { axis: 0, positive: true },
        CubeFace { axis: 0, positive: false },
        CubeFace { axis: 1, positive: true },
        CubeFace { axis: 1, positive: false },
        CubeFace { axis: 2, positive: true },
        CubeFace { axis: 2, positive: false },
    ];

    /// Index of this face in [`CubeFace::ALL`].
    pub fn index(self) -> u32 {
        self.axis as u32 * 2 + u32::from(!self.positive)
    }

    /// The two in-face axes (u, v).
    fn uv_axes(self) -> (usize, usize) {
        ((self.axis + 1) % 3, (self.axis + 2) % 3)
    }
}

/// Face coordinates beyond the face's edge stand for "off this face" (finite, no inf).
const OFF_FACE: f32 = 2.0;
/// Margin added around every footprint, in face coordinates (a face spans [-1, 1]).
const MARGIN: f32 = 1e-4;

/// Cell of face coordinate `x` in [-1, 1] on a face of `r` cells.
#[inline]
fn face_cell(x: f32, r: u32) -> u32 {
    let c = ((x + 1.0) * 0.5 * r as f32).floor();
    if c.is_nan() || c < 0.0 {
        0
    } else {
        (c as u32).min(r - 1)
    }
}

/// The face and cell `(face, i, j)` of direction `d` (from the light); ties between axes go to
/// x, then y. `d = 0` maps to face 0's corner cell.
#[inline]
pub fn cube_cell(d: Vec3, r: u32) -> (u32, u32, u32) {
    let a = d.abs();
    let axis = if a.x >= a.y && a.x >= a.z {
        0
    } else if a.y >= a.z {
        1
    } else {
        2
    };
    let face = CubeFace { axis, positive: d[axis] >= 0.0 };
    let (ua, va) = face.uv_axes();
    let m = a[axis];
    if m == 0.0 {
        return (0, 0, 0);
    }
    (face.index(), face_cell(d[ua] / m, r), face_cell(d[va] / m, r))
}

/// Face coordinates of a clipped polygon vertex `p` (relative to the light) on `face`.
fn project(p: Vec3, face: CubeFace) -> (f32, f32) {
    let (ua, va) = face.uv_axes();
    let depth = if face.positive { p[face.axis] } else { -p[face.axis] };
    let coord = |x: f32| {
        if depth > 0.0 {
            (x / depth).clamp(-OFF_FACE, OFF_FACE)
        } else if x == 0.0 {
            // On the face plane, straight along it: stays where its neighbours put it.
            0.0
        } else {
            // On the face plane: the projection runs off to infinity along this sign.
            x.signum() * OFF_FACE
        }
    };
    (coord(p[ua]), coord(p[va]))
}

/// Cells `(i0, i1, j0, j1)` (inclusive) on `face` that triangle `tri` (relative to the light)
/// may cover, or `None` when no part of it lies in front of the face within its frustum.
pub fn face_footprint(tri: &[Vec3; 3], face: CubeFace, r: u32) -> Option<(u32, u32, u32, u32)> {
    if tri.contains(&Vec3::ZERO) {
        // The triangle touches the light: every direction may see it.
        return Some((0, r - 1, 0, r - 1));
    }
    let side = |p: Vec3| if face.positive { p[face.axis] } else { -p[face.axis] };
    // Sutherland-Hodgman against the plane through the light: keep depth >= 0.
    let mut poly: [Vec3; 4] = [Vec3::ZERO; 4];
    let mut n = 0;
    for k in 0..3 {
        let (p, q) = (tri[k], tri[(k + 1) % 3]);
        let (fp, fq) = (side(p), side(q));
        if fp >= 0.0 {
            poly[n] = p;
            n += 1;
        }
        if (fp >= 0.0) != (fq >= 0.0) {
            poly[n] = p + (q - p) * (fp / (fp - fq));
            n += 1;
        }
    }
    if n == 0 {
        return None;
    }
    let (mut lo, mut hi) = ((f32::MAX, f32::MAX), (f32::MIN, f32::MIN));
    for p in &poly[..n] {
        let (u, v) = project(*p, face);
        lo = (lo.0.min(u), lo.1.min(v));
        hi = (hi.0.max(u), hi.1.max(v));
    }
    if lo.0 > 1.0 + MARGIN || lo.1 > 1.0 + MARGIN || hi.0 < -1.0 - MARGIN || hi.1 < -1.0 - MARGIN {
        return None;
    }
    Some((
        face_cell(lo.0 - MARGIN, r),
        face_cell(hi.0 + MARGIN, r),
        face_cell(lo.1 - MARGIN, r),
        face_cell(hi.1 + MARGIN, r),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn direction_cells_cover_all_faces() {
        let r = 4;
        assert_eq!(cube_cell(Vec3::X, r), (0, 2, 2));
        assert_eq!(cube_cell(-Vec3::Y, r).0, 3);
        assert_eq!(cube_cell(Vec3::new(0.1, 0.2, -5.0), r).0, 5);
        assert_eq!(cube_cell(Vec3::new(1.0, 1.0, 1.0), r), (0, 3, 3));
    }

    #[test]
    fn straddling_triangle_is_clipped_not_lost() {
        // A triangle crossing the light's x = 0 plane, in front of the +z face.
        let tri = [Vec3::new(-1.0, 0.0, 1.0), Vec3::new(1.0, 0.0, 1.0), Vec3::new(0.0, 1.0, -1.0)];
        let z = face_footprint(&tri, CubeFace::ALL[4], 8).unwrap();
        assert_eq!((z.0, z.1), (0, 7));
        // The part behind the light (z < 0) reaches the -z face too.
        assert!(face_footprint(&tri, CubeFace::ALL[5], 8).is_some());
        // Nothing of it is in front of the -y face.
        assert!(face_footprint(&tri, CubeFace::ALL[3], 8).is_none());
    }

    #[test]
    fn footprints_contain_the_cells_of_their_points() {
        let mut seed = 12345u64;
        let mut rnd = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
        };
        let r = 16;
        for _ in 0..2000 {
            let tri = [
                Vec3::new(rnd(), rnd(), rnd()) * 3.0,
                Vec3::new(rnd(), rnd(), rnd()) * 3.0,
                Vec3::new(rnd(), rnd(), rnd()),
            ];
            for _ in 0..20 {
                let (a, b) = (rnd().abs(), rnd().abs());
                let (a, b) = if a + b > 1.0 { (1.0 - a, 1.0 - b) } else { (a, b) };
                let p = tri[0] + (tri[1] - tri[0]) * a + (tri[2] - tri[0]) * b;
                let (face, i, j) = cube_cell(p, r);
                let fp = face_footprint(&tri, CubeFace::ALL[face as usize], r);
                let (i0, i1, j0, j1) = fp.unwrap_or_else(|| panic!("{tri:?} point {p:?} face {face} missing"));
                assert!(i0 <= i && i <= i1 && j0 <= j && j <= j1, "{tri:?} {p:?}: ({i},{j}) not in {fp:?}");
            }
        }
    }
}
