//! Building the light buffers of all lights: per triangle and light the cells of its footprint,
//! then count, prefix sum, scatter and a sort of each cell by distance from the light.

use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Instant;

use glam::Vec3;
use rayon::prelude::*;

use super::project::{face_rows, scan_convex, CubeFace};
use super::{LightBuffer, LightFrame};
use crate::geometry::Aabb;
use crate::scene::{LightKind, Scene};

/// Settings for [`LightBuffer::build`].
#[derive(Clone, Copy, Debug)]
pub struct LightBufferOptions {
    /// Cells per face edge (cube) or per axis (parallel grid).
    pub resolution: u32,
    /// Most cells over all lights; the resolution is halved (with a warning) until it fits.
    pub max_cells: u64,
    /// Most references over all lights; likewise.
    pub max_references: u64,
    /// The automatic choice (`--light-buffer` alone): halve the resolution, silently, while the
    /// references exceed this many per triangle and light. Large triangles (a box of walls
    /// around a light) cover a number of cells that grows with R squared, small ones (dense
    /// meshes) a number that barely grows, so the budget keeps R high exactly where it pays.
    pub references_per_triangle: Option<f64>,
}

/// References per triangle and light that the automatic resolution allows (docs/design.md,
/// "Light buffer").
pub const AUTO_REFERENCES_PER_TRIANGLE: f64 = 16.0;

impl Default for LightBufferOptions {
    fn default() -> Self {
        LightBufferOptions {
            resolution: super::DEFAULT_RESOLUTION,
            max_cells: 1 << 24,
            max_references: 1 << 27,
            references_per_triangle: None,
        }
    }
}

impl LightBufferOptions {
    /// The automatic choice: the default (highest) resolution, reduced while the references
    /// exceed [`AUTO_REFERENCES_PER_TRIANGLE`] per triangle and light.
    pub fn auto() -> LightBufferOptions {
        LightBufferOptions { references_per_triangle: Some(AUTO_REFERENCES_PER_TRIANGLE), ..Default::default() }
    }
}

/// The automatic resolution goes no lower than this.
const MIN_AUTO_RESOLUTION: u32 = 16;

/// Distance from `p` to the box `b` (0 inside): a lower bound of the distance to anything in it.
fn box_distance(p: Vec3, b: &Aabb) -> f32 {
    (b.min - p).max(p - b.max).max(Vec3::ZERO).length()
}

fn frame_for(kind: LightKind, position: Vec3, direction: Vec3, scene_box: &Aabb, r: u32) -> LightFrame {
    if kind != LightKind::Directional {
        return LightFrame::Cube { position };
    }
    let to_light = -direction.normalize_or(Vec3::NEG_Y);
    let helper = if to_light.x.abs() < 0.9 { Vec3::X } else { Vec3::Y };
    let e1 = to_light.cross(helper).normalize();
    let e2 = to_light.cross(e1);
    let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
    for i in 0..8 {
        let c = Vec3::new(
            if i & 1 == 0 { scene_box.min.x } else { scene_box.max.x },
            if i & 2 == 0 { scene_box.min.y } else { scene_box.max.y },
            if i & 4 == 0 { scene_box.min.z } else { scene_box.max.z },
        );
        for (k, e) in [e1, e2].into_iter().enumerate() {
            lo[k] = lo[k].min(c.dot(e));
            hi[k] = hi[k].max(c.dot(e));
        }
    }
    let scale = std::array::from_fn(|k| {
        let extent = (hi[k] - lo[k]).max(1e-30);
        r as f32 / (extent * (1.0 + 1e-4))
    });
    LightFrame::Parallel { to_light, e1, e2, min: lo, scale }
}

impl LightBuffer {
    fn lights_cells(frames: &[LightFrame], r: u32) -> Vec<u32> {
        let mut base = 0u32;
        frames
            .iter()
            .map(|f| {
                let b = base;
                base += match f {
                    LightFrame::Cube { .. } => 6 * r * r,
                    LightFrame::Parallel { .. } => r * r,
                };
                b
            })
            .collect()
    }

    /// Calls `f(cell, key)` for every cell of light `frame` (first cell `base`) that `tri` may cover.
    fn for_each_cell(frame: &LightFrame, base: u32, r: u32, tri: &[Vec3; 3], mut f: impl FnMut(u32, f32)) {
        match *frame {
            LightFrame::Cube { position } => {
                let rel = [tri[0] - position, tri[1] - position, tri[2] - position];
                let key = box_distance(Vec3::ZERO, &Aabb::of_triangle(&rel));
                for face in CubeFace::ALL {
                    let face_base = base + face.index() * r * r;
                    face_rows(&rel, face, r, |j, i0, i1| {
                        for i in i0..=i1 {
                            f(face_base + j * r + i, key);
                        }
                    });
                }
            }
            LightFrame::Parallel { to_light, e1, e2, min, scale } => {
                // The triangle's projection across the light, in cell units, scan-converted.
                let at = |p: Vec3| ((p.dot(e1) - min[0]) * scale[0], (p.dot(e2) - min[1]) * scale[1]);
                let projected = tri.map(at);
                // Margin against rounding: a ten-thousandth of a cell, and relative to the
                // coordinates (as cells) so that large scenes far from the origin are covered too.
                let extent = tri
                    .iter()
                    .map(|p| p.dot(e1).abs() * scale[0])
                    .fold(0.0, f32::max)
                    .max(tri.iter().map(|p| p.dot(e2).abs() * scale[1]).fold(0.0, f32::max));
                let margin = 1e-4 + 1e-6 * extent;
                let key = -tri.iter().map(|p| p.dot(to_light)).fold(f32::MIN, f32::max);
                scan_convex(&projected, r, margin, |j, i0, i1| {
                    for i in i0..=i1 {
                        f(base + j * r + i, key);
                    }
                });
            }
        }
    }

    /// Builds the buffers of every light of `scene` over its non-degenerate triangles
    /// (`triangles[id]` gives the corners of triangle `id`).
    pub fn build(scene: &Scene, triangles: &[[Vec3; 3]], options: &LightBufferOptions) -> LightBuffer {
        let start = Instant::now();
        let valid: Vec<u32> = (0..triangles.len() as u32).filter(|&i| !scene.is_degenerate(i)).collect();
        let mut scene_box = Aabb::EMPTY;
        for &i in &valid {
            for p in triangles[i as usize] {
                scene_box.grow(p);
            }
        }
        let mut warnings = Vec::new();
        let mut r = options.resolution.max(1);
        loop {
            let frames: Vec<LightFrame> =
                scene.lights.iter().map(|l| frame_for(l.kind, l.position, l.direction, &scene_box, r)).collect();
            let bases = Self::lights_cells(&frames, r);
            let cells: u64 =
                frames.iter().map(|f| if matches!(f, LightFrame::Cube { .. }) { 6 } else { 1 }).sum::<u64>()
                    * (r as u64 * r as u64);
            if cells > options.max_cells && r > 1 {
                warnings.push(format!("light buffer resolution {r} needs {cells} cells: reduced to {}", r / 2));
                r /= 2;
                continue;
            }
            let counts: Vec<AtomicU32> = (0..cells).map(|_| AtomicU32::new(0)).collect();
            valid.par_iter().for_each(|&i| {
                for (frame, &base) in frames.iter().zip(&bases) {
                    Self::for_each_cell(frame, base, r, &triangles[i as usize], |c, _| {
                        counts[c as usize].fetch_add(1, Ordering::Relaxed);
                    });
                }
            });
            let total: u64 = counts.iter().map(|c| c.load(Ordering::Relaxed) as u64).sum();
            let budget = options.references_per_triangle.map(|k| k * valid.len() as f64 * frames.len() as f64);
            if budget.is_some_and(|b| total as f64 > b) && r > MIN_AUTO_RESOLUTION {
                r /= 2;
                continue;
            }
            if total > options.max_references && r > 1 {
                warnings.push(format!("light buffer resolution {r} needs {total} references: reduced to {}", r / 2));
                r /= 2;
                continue;
            }
            let mut cell_start = Vec::with_capacity(cells as usize + 1);
            cell_start.push(0u32);
            let mut sum = 0u32;
            for c in &counts {
                sum += c.load(Ordering::Relaxed);
                cell_start.push(sum);
            }
            let cursor: Vec<AtomicU32> = cell_start[..cells as usize].iter().map(|&s| AtomicU32::new(s)).collect();
            let slots: Vec<(AtomicU32, AtomicU32)> =
                (0..total).map(|_| (AtomicU32::new(0), AtomicU32::new(0))).collect();
            valid.par_iter().for_each(|&i| {
                for (frame, &base) in frames.iter().zip(&bases) {
                    Self::for_each_cell(frame, base, r, &triangles[i as usize], |c, key| {
                        let at = cursor[c as usize].fetch_add(1, Ordering::Relaxed) as usize;
                        slots[at].0.store(i, Ordering::Relaxed);
                        slots[at].1.store(key.to_bits(), Ordering::Relaxed);
                    });
                }
            });
            let mut entries: Vec<(f32, u32)> =
                slots.into_iter().map(|(id, key)| (f32::from_bits(key.into_inner()), id.into_inner())).collect();
            // Nearest first; equal keys by id, so the layout is deterministic. Sorted in
            // parallel over blocks of cells.
            let mut blocks = Vec::new();
            let mut rest = entries.as_mut_slice();
            for first in (0..cells as usize).step_by(4096) {
                let last = (first + 4096).min(cells as usize);
                let (block, tail) = rest.split_at_mut((cell_start[last] - cell_start[first]) as usize);
                blocks.push((first, last, block));
                rest = tail;
            }
            blocks.into_par_iter().for_each(|(first, last, block)| {
                let base = cell_start[first];
                for c in first..last {
                    let list = &mut block[(cell_start[c] - base) as usize..(cell_start[c + 1] - base) as usize];
                    list.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                }
            });
            return LightBuffer {
                resolution: r,
                frames: frames.into_iter().zip(bases).collect(),
                cell_start,
                prim_ids: entries.iter().map(|e| e.1).collect(),
                keys: entries.iter().map(|e| e.0).collect(),
                last_occluder: (0..cells).map(|_| AtomicU32::new(u32::MAX)).collect(),
                build_ms: start.elapsed().as_secs_f64() * 1e3,
                warnings,
            };
        }
    }
}
