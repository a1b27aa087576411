//! The scene and grid as one GPU "heap": every array back to back in u32 words, split into at
//! most [`HEAP_BINDINGS`] chunks that each fit one storage binding. A scene therefore only has
//! to fit four bindings (lavapipe: 4 x 128 MiB), not one, and the kernel needs five storage
//! buffers in all, within WebGPU's default of eight.

use std::num::NonZeroU64;

use bytemuck::Pod;
use wgpu::util::DeviceExt;

use super::layout::{
    GpuLight, GpuLightFrame, GpuMaterial, GpuSubGrid, GpuTexture, GpuTriangle, GridUniform, HeapBases,
};
use crate::accel::Accel;
use crate::error::{Error, Result};
use crate::light_buffer::LightBuffer;
use crate::render::area_lights::AreaLights;
use crate::scene::Scene;

/// Chunk bindings of the heap (`heap0` .. `heap3` in types.wgsl).
pub const HEAP_BINDINGS: usize = 4;

/// The packed scene: the uniform that locates every array, and the heap words.
pub(crate) struct SceneHeap {
    pub grid: GridUniform,
    pub words: Vec<u32>,
    pub has_normals: bool,
    pub has_lights: bool,
    pub hashed: bool,
    /// The structure is the two-level grid (`TWO_LEVEL`).
    pub two_level: bool,
    pub indexed_triangles: bool,
    pub has_area_lights: bool,
    /// Some material samples a texture (`HAS_TEXTURES`): texture coordinates, textures, the
    /// decode table and the texels are in the heap.
    pub has_textures: bool,
    /// Some material is a mirror or glass (`HAS_RAY_TREE` where the depth allows it).
    pub has_ray_tree: bool,
    /// Some material is glossy (`HAS_GLOSSY`; `HAS_RAY_TREE` too where the depth and the
    /// glossy samples allow glossy rays).
    pub has_glossy: bool,
    /// Cells of the light buffer, when one was packed (its on-demand cache has one word each).
    pub light_buffer_cells: Option<usize>,
}

/// Appends `data` to the heap at a 4-word boundary (a vec4 never straddles two chunks) and
/// returns its base word.
fn push<T: Pod>(words: &mut Vec<u32>, data: &[T]) -> Result<u32> {
    words.resize(words.len().next_multiple_of(4), 0);
    let base = u32::try_from(words.len()).map_err(|_| too_large(words.len() as u64 * 4))?;
    words.extend_from_slice(bytemuck::cast_slice(data));
    Ok(base)
}

fn too_large(bytes: u64) -> Error {
    Error::Gpu(format!("scene too large for the GPU path: {:.0} MiB of scene data", bytes as f64 / 1048576.0))
}

impl SceneHeap {
    /// Packs everything the kernel reads from `scene` and `accel` (built from `scene`: the
    /// uniform grid or the two-level grid), and the light buffer's arrays when one is given
    /// (built for `scene`'s lights).
    pub fn new(
        scene: &Scene,
        accel: Accel<'_>,
        light_buffer: Option<&LightBuffer>,
        indexed_triangles: bool,
        area_lights: Option<(&AreaLights, u32)>,
    ) -> Result<SceneHeap> {
        let count = scene.triangle_count();
        let has_normals = !scene.normals.is_empty();
        let mut words = Vec::new();
        let mut bases = HeapBases::default();
        let (lattice, hashed) = match accel {
            Accel::Grid(grid) => {
                if grid.hashed.is_none() && grid.cell_start.len() as u64 != grid.cell_count() + 1 {
                    return Err(Error::Gpu("grid cell_start does not match its dimensions".into()));
                }
                bases.cell_start = push(&mut words, &grid.cell_start)?;
                bases.prim_ids = push(&mut words, &grid.prim_ids)?;
                if let Some(hashed) = &grid.hashed {
                    bases.hash_slots = push(&mut words, &hashed.slots)?;
                }
                (grid.lattice(), grid.hashed.as_ref())
            }
            Accel::TwoLevel(tl) => {
                let leaves: u64 = tl.sub_grids.iter().map(|s| s.cell_count()).sum();
                if tl.sub_grids.len() as u64 != tl.top.cell_count() || tl.cell_start.len() as u64 != leaves + 1 {
                    return Err(Error::Gpu("two-level grid arrays do not match its dimensions".into()));
                }
                bases.cell_start = push(&mut words, &tl.cell_start)?;
                bases.prim_ids = push(&mut words, &tl.prim_ids)?;
                let records: Vec<GpuSubGrid> = tl.sub_grids.iter().map(GpuSubGrid::from).collect();
                bases.sub_grids = push(&mut words, &records)?;
                (tl.top, None)
            }
        };
        if indexed_triangles {
            let indices: Vec<[u32; 4]> = scene.triangles.iter().map(|&[a, b, c]| [a, b, c, 0]).collect();
            bases.triangles = push(&mut words, &indices)?;
            let positions: Vec<[f32; 4]> = scene.positions.iter().map(|p| [p.x, p.y, p.z, 0.0]).collect();
            bases.positions = push(&mut words, &positions)?;
        } else {
            let triangles: Vec<GpuTriangle> = (0..count as u32).map(|i| GpuTriangle::new(scene.triangle(i))).collect();
            bases.triangles = push(&mut words, &triangles)?;
        }
        if has_normals {
            let ns = &scene.normals;
            let normals: Vec<GpuTriangle> =
                scene.triangles.iter().map(|t| GpuTriangle::new(t.map(|v| ns[v as usize]))).collect();
            bases.normals = push(&mut words, &normals)?;
        }
        bases.triangle_materials = push(&mut words, &scene.triangle_materials)?;
        let materials: Vec<GpuMaterial> = (scene.materials.iter().enumerate())
            .map(|(i, m)| {
                GpuMaterial::new(
                    m,
                    scene.material_textures.get(i),
                    scene.specular_of(i as u32),
                    scene.glossy_of(i as u32),
                )
            })
            .collect();
        bases.materials = push(&mut words, &materials)?;
        let has_textures = scene.has_textures();
        if has_textures {
            // Per triangle its corners' texture coordinates (u0 v0 u1 v1, u2 v2 0 0).
            let uv = &scene.texcoords;
            let texcoords: Vec<[f32; 8]> = (scene.triangles.iter())
                .map(|t| {
                    let [a, b, c] = t.map(|v| uv[v as usize]);
                    [a.x, a.y, b.x, b.y, c.x, c.y, 0.0, 0.0]
                })
                .collect();
            bases.texcoords = push(&mut words, &texcoords)?;
            bases.texel_table = push(&mut words, &scene.texel_table)?;
            let mut image_bases = Vec::with_capacity(scene.images.len());
            for image in &scene.images {
                image_bases.push(push(&mut words, &image.texels)?);
            }
            let textures: Vec<GpuTexture> = (scene.textures.iter())
                .map(|t| {
                    let image = &scene.images[t.image as usize];
                    GpuTexture::new(t, image_bases[t.image as usize], image.width, image.height)
                })
                .collect();
            bases.textures = push(&mut words, &textures)?;
        }
        let lights: Vec<GpuLight> = scene.lights.iter().map(GpuLight::from).collect();
        bases.lights = push(&mut words, &lights)?;
        if let Some(lb) = light_buffer {
            if lb.frames.len() != scene.lights.len() {
                return Err(Error::Gpu("the light buffer was built for another set of lights".into()));
            }
            bases.lb_cell_start = push(&mut words, &lb.cell_start)?;
            bases.lb_prim_ids = push(&mut words, &lb.prim_ids)?;
            bases.lb_keys = push(&mut words, &lb.keys)?;
            let frames: Vec<GpuLightFrame> = lb.frames.iter().map(|(f, base)| GpuLightFrame::new(f, *base)).collect();
            bases.lb_frames = push(&mut words, &frames)?;
        }
        if let Some((area, _)) = area_lights {
            bases.area_ids = push(&mut words, &area.triangles)?;
            bases.area_power = push(&mut words, &area.cumulative_power)?;
            bases.area_areas = push(&mut words, &area.areas)?;
        }
        // Never empty, and whole vec4s.
        words.resize((words.len() + 1).next_multiple_of(4), 0);
        if words.len() as u64 >= 1 << 32 {
            return Err(too_large(words.len() as u64 * 4));
        }
        Ok(SceneHeap {
            grid: GridUniform::new(
                &lattice,
                hashed,
                scene.lights.len() as u32,
                bases,
                light_buffer.map_or(0, |b| b.resolution),
                area_lights.map_or((0, 0), |(a, samples)| (a.triangles.len() as u32, samples)),
            ),
            words,
            has_normals,
            has_lights: !scene.lights.is_empty(),
            hashed: hashed.is_some(),
            two_level: matches!(accel, Accel::TwoLevel(_)),
            indexed_triangles,
            has_area_lights: area_lights.is_some(),
            has_textures,
            has_ray_tree: scene.has_ray_tree(),
            has_glossy: scene.has_glossy(),
            light_buffer_cells: light_buffer.map(|b| b.cell_count()),
        })
    }

    /// log2 of the words per chunk: the largest power of two whose bytes fit one binding (and
    /// `cap_bytes`, when given), at most 2^29 words so four chunks stay addressable in u32.
    pub fn chunk_shift(limits: &wgpu::Limits, cap_bytes: Option<u64>) -> u32 {
        let max = limits.max_storage_buffer_binding_size.min(limits.max_buffer_size).min(cap_bytes.unwrap_or(u64::MAX));
        let words = (max / 4).max(16);
        (63 - words.leading_zeros()).min(29)
    }

    /// Uploads the uniform, the heap chunks (unused chunk slots get a 16-byte dummy) and the
    /// light-buffer cache (one word when there is no light buffer). Returns
    /// the buffers in binding order and the number of chunks used.
    pub fn upload(&self, device: &wgpu::Device, shift: u32) -> Result<(Vec<wgpu::Buffer>, u32)> {
        let chunk = 1usize << shift;
        let chunks = self.words.len().div_ceil(chunk);
        if chunks > HEAP_BINDINGS {
            return Err(Error::Gpu(format!(
                "scene too large for this GPU: {:.0} MiB of scene data needs {chunks} storage bindings of \
                 {:.0} MiB, at most {HEAP_BINDINGS} are used",
                self.words.len() as f64 * 4.0 / 1048576.0,
                chunk as f64 * 4.0 / 1048576.0
            )));
        }
        let init = |label: &str, contents: &[u8], usage| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents, usage })
        };
        let mut buffers = vec![init("grid uniform", bytemuck::bytes_of(&self.grid), wgpu::BufferUsages::UNIFORM)];
        for i in 0..HEAP_BINDINGS {
            let words = self.words.chunks(chunk).nth(i).unwrap_or(&[0; 4]);
            buffers.push(init(&format!("scene heap {i}"), bytemuck::cast_slice(words), wgpu::BufferUsages::STORAGE));
        }
        // The light buffer's on-demand cache: per cell, the last occluder found (none yet).
        let cache = vec![u32::MAX; self.light_buffer_cells.unwrap_or(1).max(1)];
        buffers.push(init("light-buffer cache", bytemuck::cast_slice(&cache), wgpu::BufferUsages::STORAGE));
        Ok((buffers, chunks as u32))
    }
}

/// Smallest valid binding of each slot of group 0 (`min_binding_size`).
pub(crate) fn scene_min_sizes() -> [u64; 2 + HEAP_BINDINGS] {
    [size_of::<GridUniform>() as u64, 16, 16, 16, 16, 4]
}

/// A bind-group-layout entry for a compute-visible buffer.
pub(crate) fn buffer_entry(binding: u32, ty: wgpu::BufferBindingType, min: u64) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer { ty, has_dynamic_offset: false, min_binding_size: NonZeroU64::new(min) },
        count: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{Grid, GridOptions};
    use glam::Vec3;

    #[test]
    fn heap_places_every_array_on_a_vec4_boundary_with_its_contents() {
        let scene = Scene::from_triangles(&[
            [Vec3::ZERO, Vec3::X, Vec3::Y],
            [Vec3::Z, Vec3::new(1.0, 0.0, 1.0), Vec3::new(0.0, 1.0, 1.0)],
        ]);
        let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
        let heap = SceneHeap::new(&scene, Accel::Grid(&grid), None, false, None).unwrap();
        let g = heap.grid;
        let bases = [g.cell_start_base, g.prim_ids_base, g.triangles_base, g.triangle_materials_base, g.materials_base];
        assert!(bases.iter().all(|b| b % 4 == 0) && heap.words.len() % 4 == 0);
        let at = |base: u32, n: usize| &heap.words[base as usize..base as usize + n];
        assert_eq!(at(g.cell_start_base, grid.cell_start.len()), &grid.cell_start[..]);
        assert_eq!(at(g.prim_ids_base, grid.prim_ids.len()), &grid.prim_ids[..]);
        assert_eq!(f32::from_bits(at(g.triangles_base, 12)[4]), 1.0); // corner 1 is +X
        assert!(!heap.has_normals && !heap.has_lights);
    }

    #[test]
    fn chunk_shift_fits_the_binding_limit_and_the_cap() {
        let limits = wgpu::Limits { max_storage_buffer_binding_size: 128 << 20, ..wgpu::Limits::defaults() };
        assert_eq!(SceneHeap::chunk_shift(&limits, None), 25);
        assert_eq!(SceneHeap::chunk_shift(&limits, Some(100_000)), 14);
        let huge = wgpu::Limits { max_storage_buffer_binding_size: 1 << 40, max_buffer_size: 1 << 40, ..limits };
        assert_eq!(SceneHeap::chunk_shift(&huge, None), 29);
    }
}
