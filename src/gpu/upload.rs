//! The scene and grid as GPU storage buffers: built once per scene, checked against the
//! device's binding limit before anything is allocated.

use std::num::NonZeroU64;

use bytemuck::Pod;
use wgpu::util::DeviceExt;

use super::layout::{GpuLight, GpuMaterial, GpuTriangle, GridUniform};
use crate::error::{Error, Result};
use crate::grid::Grid;
use crate::scene::Scene;

/// Host-side copies of every scene array, in upload order (binding 1 to 7 of group 0).
pub(crate) struct SceneArrays {
    pub grid: GridUniform,
    pub cell_start: Vec<u32>,
    pub prim_ids: Vec<u32>,
    pub triangles: Vec<GpuTriangle>,
    pub normals: Vec<GpuTriangle>,
    pub triangle_materials: Vec<u32>,
    pub materials: Vec<GpuMaterial>,
    pub lights: Vec<GpuLight>,
    pub has_normals: bool,
    pub has_lights: bool,
}

/// `v`, or one zeroed element when empty: a binding can never be empty, and a dummy entry that
/// no shader path reads is cheaper than a second pipeline layout.
fn non_empty<T: Pod>(mut v: Vec<T>) -> Vec<T> {
    if v.is_empty() {
        v.push(T::zeroed());
    }
    v
}

impl SceneArrays {
    /// Gathers everything the kernel reads from `scene` and `grid` (which must index `scene`).
    pub fn new(scene: &Scene, grid: &Grid) -> Result<SceneArrays> {
        let count = scene.triangle_count();
        if grid.cell_start.len() as u64 != grid.cell_count() + 1 {
            return Err(Error::Gpu("grid cell_start does not match its dimensions".into()));
        }
        if count > u32::MAX as usize - 1 || scene.lights.len() > u32::MAX as usize {
            return Err(Error::Gpu(format!("{count} triangles is more than the GPU path can index")));
        }
        let triangles = (0..count as u32).map(|i| GpuTriangle::new(scene.triangle(i))).collect();
        let has_normals = !scene.normals.is_empty();
        let normals = if has_normals {
            let ns = &scene.normals;
            scene.triangles.iter().map(|t| GpuTriangle::new(t.map(|v| ns[v as usize]))).collect()
        } else {
            Vec::new()
        };
        Ok(SceneArrays {
            grid: GridUniform::new(grid, scene.lights.len() as u32),
            cell_start: grid.cell_start.clone(),
            prim_ids: non_empty(grid.prim_ids.clone()),
            triangles: non_empty(triangles),
            normals: non_empty(normals),
            triangle_materials: non_empty(scene.triangle_materials.clone()),
            materials: non_empty(scene.materials.iter().map(GpuMaterial::from).collect()),
            lights: non_empty(scene.lights.iter().map(GpuLight::from).collect()),
            has_normals,
            has_lights: !scene.lights.is_empty(),
        })
    }

    /// Name and byte size of every storage array, for the limit check and `--verbose`.
    pub fn sizes(&self) -> [(&'static str, u64); 7] {
        fn bytes<T>(v: &[T]) -> u64 {
            std::mem::size_of_val(v) as u64
        }
        [
            ("cell_start", bytes(&self.cell_start)),
            ("prim_ids", bytes(&self.prim_ids)),
            ("triangles", bytes(&self.triangles)),
            ("normals", bytes(&self.normals)),
            ("triangle_materials", bytes(&self.triangle_materials)),
            ("materials", bytes(&self.materials)),
            ("lights", bytes(&self.lights)),
        ]
    }

    /// Refuses, with one line naming the array, a scene whose array exceeds one binding.
    pub fn check_limits(&self, limits: &wgpu::Limits) -> Result<()> {
        let max = limits.max_storage_buffer_binding_size.min(limits.max_buffer_size);
        for (name, size) in self.sizes() {
            if size > max {
                return Err(Error::Gpu(format!(
                    "scene too large for this GPU: {name} needs {:.1} MiB but one storage binding holds at most \
                     {:.1} MiB (splitting over several bindings is not implemented yet)",
                    size as f64 / 1048576.0,
                    max as f64 / 1048576.0
                )));
            }
        }
        Ok(())
    }

    /// Uploads every array; returns the uniform and the seven storage buffers in binding order.
    pub fn upload(&self, device: &wgpu::Device) -> Vec<wgpu::Buffer> {
        fn storage<T: Pod>(device: &wgpu::Device, label: &str, data: &[T]) -> wgpu::Buffer {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: bytemuck::cast_slice(data),
                usage: wgpu::BufferUsages::STORAGE,
            })
        }
        let uniform = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("grid uniform"),
            contents: bytemuck::bytes_of(&self.grid),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        vec![
            uniform,
            storage(device, "cell_start", &self.cell_start),
            storage(device, "prim_ids", &self.prim_ids),
            storage(device, "triangles", &self.triangles),
            storage(device, "normals", &self.normals),
            storage(device, "triangle_materials", &self.triangle_materials),
            storage(device, "materials", &self.materials),
            storage(device, "lights", &self.lights),
        ]
    }
}

/// Smallest valid binding of each slot of group 0 (`min_binding_size`): one element, or for
/// `cell_start` two (a cell reads `cell_start[i + 1]`).
pub(crate) fn scene_min_sizes() -> [u64; 8] {
    use std::mem::size_of;
    [
        size_of::<GridUniform>() as u64,
        8,
        4,
        size_of::<GpuTriangle>() as u64,
        size_of::<GpuTriangle>() as u64,
        4,
        size_of::<GpuMaterial>() as u64,
        size_of::<GpuLight>() as u64,
    ]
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
