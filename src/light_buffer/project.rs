//! Projection of directions and triangles onto the faces of a light's direction cube, and of
//! triangles onto a directional light's parallel grid. Triangle footprints are conservative scan
//! conversions: clipped to each face's frustum, so triangles that straddle the light's planes or
//! surround the light are handled, and padded by a small margin against rounding.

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

/// Calls `row(j, i0, i1)` (inclusive) for every row `j` of an `r` x `r` grid that the convex
/// polygon `poly` may overlap, with the span of cells it may overlap in that row: a conservative
/// scan conversion. Coordinates are in cell units (cell `(i, j)` spans `[i, i + 1] x [j, j + 1]`),
/// and every cell within `margin` of the polygon is included.
pub fn scan_convex(poly: &[(f32, f32)], r: u32, margin: f32, mut row: impl FnMut(u32, u32, u32)) {
    let Some(&first) = poly.first() else { return };
    let (mut v_lo, mut v_hi) = (first.1, first.1);
    for p in poly {
        v_lo = v_lo.min(p.1);
        v_hi = v_hi.max(p.1);
    }
    let top = r as f32;
    if !(v_hi + margin >= 0.0 && v_lo - margin <= top) {
        return;
    }
    let cell = |x: f32| x.floor().clamp(0.0, top - 1.0) as u32;
    for j in cell(v_lo - margin)..=cell(v_hi + margin) {
        // The polygon's u-extent within the slab of row j (padded): vertices inside the slab and
        // the points where edges cross its two boundaries. A convex polygon that spans the slab's
        // v-range has no other extreme points there.
        let (lo, hi) = (j as f32 - margin, j as f32 + 1.0 + margin);
        let (mut u_lo, mut u_hi) = (f32::MAX, f32::MIN);
        let mut take = |u: f32| {
            u_lo = u_lo.min(u);
            u_hi = u_hi.max(u);
        };
        for (k, &p) in poly.iter().enumerate() {
            if p.1 >= lo && p.1 <= hi {
                take(p.0);
            }
            let q = poly[(k + 1) % poly.len()];
            for y in [lo, hi] {
                if (p.1 < y) != (q.1 < y) {
                    take(p.0 + (q.0 - p.0) * ((y - p.1) / (q.1 - p.1)));
                }
            }
        }
        if u_lo > u_hi || !(u_hi + margin >= 0.0 && u_lo - margin <= top) {
            continue;
        }
        row(j, cell(u_lo - margin), cell(u_hi + margin));
    }
}

/// How far past a face's edge its frustum is clipped (a slightly wider cone, so that nothing at
/// the edge is lost to rounding; cells beyond the edge clamp to the edge cells).
const FRUSTUM_SLACK: f32 = 1.01;

/// Calls `row(j, i0, i1)` for every row of `face` (`r` x `r` cells) that triangle `tri`
/// (relative to the light) may cover, with the span of cells it may cover there. The triangle is
/// clipped in 3D to the face's frustum (so parts behind the light, or straddling its planes,
/// are handled), projected, and scan-converted conservatively.
pub fn face_rows(tri: &[Vec3; 3], face: CubeFace, r: u32, mut row: impl FnMut(u32, u32, u32)) {
    let (ua, va) = face.uv_axes();
    let all = |row: &mut dyn FnMut(u32, u32, u32)| (0..r).for_each(|j| row(j, 0, r - 1));
    if tri.contains(&Vec3::ZERO) {
        // The triangle touches the light: every direction may see it.
        return all(&mut row);
    }
    let depth = |p: Vec3| if face.positive { p[face.axis] } else { -p[face.axis] };
    // Sutherland-Hodgman against depth >= 0 and the four side planes |u|, |v| <= k * depth.
    let k = FRUSTUM_SLACK;
    let planes: [&dyn Fn(Vec3) -> f32; 5] =
        [&|p| depth(p), &|p| k * depth(p) - p[ua], &|p| k * depth(p) + p[ua], &|p| k * depth(p) - p[va], &|p| {
            k * depth(p) + p[va]
        }];
    let mut poly = [Vec3::ZERO; 8];
    poly[..3].copy_from_slice(tri);
    let mut n = 3;
    for plane in planes {
        let mut out = [Vec3::ZERO; 8];
        let mut m = 0;
        for i in 0..n {
            let (p, q) = (poly[i], poly[(i + 1) % n]);
            let (fp, fq) = (plane(p), plane(q));
            if fp >= 0.0 {
                out[m] = p;
                m += 1;
            }
            if (fp >= 0.0) != (fq >= 0.0) {
                out[m] = p + (q - p) * (fp / (fp - fq));
                m += 1;
            }
        }
        (poly, n) = (out, m);
        if n == 0 {
            return;
        }
    }
    let half = 0.5 * r as f32;
    let mut projected = [(0.0f32, 0.0f32); 8];
    for (out, p) in projected.iter_mut().zip(&poly[..n]) {
        let d = depth(*p);
        if d <= 0.0 || d.is_nan() {
            // A point of the triangle at the light itself: every direction may see it.
            return all(&mut row);
        }
        *out = ((p[ua] / d + 1.0) * half, (p[va] / d + 1.0) * half);
    }
    scan_convex(&projected[..n], r, MARGIN * half, row);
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

    /// The cells `(i, j)` that `face_rows` lists.
    fn cells(tri: &[Vec3; 3], face: usize, r: u32) -> Vec<(u32, u32)> {
        let mut out = Vec::new();
        face_rows(tri, CubeFace::ALL[face], r, |j, i0, i1| out.extend((i0..=i1).map(|i| (i, j))));
        out
    }

    #[test]
    fn straddling_triangle_is_clipped_not_lost() {
        // A triangle crossing the light's x = 0 plane, in front of the +z face.
        let tri = [Vec3::new(-1.0, 0.0, 1.0), Vec3::new(1.0, 0.0, 1.0), Vec3::new(0.0, 1.0, -1.0)];
        let z = cells(&tri, 4, 8);
        assert!(z.contains(&(0, 4)) && z.contains(&(7, 4)), "{z:?}");
        // The part behind the light (z < 0) reaches the -z face too.
        assert!(!cells(&tri, 5, 8).is_empty());
        // Nothing of it is in front of the -y face.
        assert!(cells(&tri, 3, 8).is_empty());
    }

    #[test]
    fn a_diagonal_sliver_covers_a_band_not_its_bounding_rectangle() {
        // A thin triangle along the +z face's diagonal, 1 unit in front of the light.
        let tri = [Vec3::new(-0.9, -0.9, 1.0), Vec3::new(0.9, 0.9, 1.0), Vec3::new(0.9, 0.88, 1.0)];
        let covered = cells(&tri, 4, 64);
        // The bounding rectangle has 58 x 58 cells; the diagonal band about 3 per row.
        assert!(covered.len() < 4 * 58, "{} cells", covered.len());
        assert!(covered.contains(&(32, 32)) && covered.contains(&(3, 3)) && covered.contains(&(60, 60)));
        assert!(!covered.contains(&(3, 60)) && !covered.contains(&(60, 3)));
    }

    #[test]
    fn scan_of_a_point_and_of_a_polygon_outside_the_grid() {
        let mut rows = Vec::new();
        scan_convex(&[(2.5, 3.5)], 8, 0.01, |j, i0, i1| rows.push((j, i0, i1)));
        assert_eq!(rows, vec![(3, 2, 2)]);
        rows.clear();
        scan_convex(&[(9.0, 1.0), (12.0, 1.0), (10.0, 4.0)], 8, 0.01, |j, i0, i1| rows.push((j, i0, i1)));
        assert!(rows.is_empty(), "{rows:?}");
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
                let covered = cells(&tri, face as usize, r);
                assert!(covered.contains(&(i, j)), "{tri:?} {p:?}: face {face} cell ({i},{j}) not covered");
            }
        }
    }
}
