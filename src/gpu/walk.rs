//! The DDA walk alone on the GPU, for tests: the cells each ray visits, in order, recorded by
//! `shaders/walk_debug.wgsl` from the same walk functions the render kernels use. It reads only
//! the grid's box and resolution, so it runs on grids of any size (512^3 and beyond) without
//! uploading a cell array.

use std::sync::mpsc;

use wgpu::util::DeviceExt;

use super::layout::{GridUniform, HeapBases};
use super::shaders::{self, ShaderFile};
use crate::error::{Error, Result};
use crate::geometry::Ray;
use crate::grid::Grid;

/// The files of the walk kernel: the shared declarations and the walk, nothing of the scene.
fn walk_files() -> Vec<ShaderFile> {
    let wanted = ["shared/types.wgsl", "shared/intersect.wgsl", "shared/walk.wgsl"];
    let mut files: Vec<ShaderFile> =
        shaders::SHARED_FILES.iter().filter(|f| wanted.contains(&f.path)).copied().collect();
    files.extend_from_slice(shaders::WALK_KERNEL);
    files
}

/// The joined source of the walk kernel (for validation tests).
pub fn walk_source() -> String {
    shaders::join(&walk_files())
}

/// The cells (x, y, z) the GPU's walk visits for each ray from t = 0, in order, as
/// [`Grid::visited_cells`] gives them on the CPU.
pub fn gpu_visited_cells(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    grid: &Grid,
    rays: &[Ray],
) -> Result<Vec<Vec<[u32; 3]>>> {
    if rays.is_empty() {
        return Ok(Vec::new());
    }
    let uniform = GridUniform::new(&grid.lattice(), grid.hashed.as_ref(), 0, HeapBases::default(), 0, (0, 0));
    let stride = 4 * uniform.max_steps as u64 + 8 + 1;
    let words = stride * rays.len() as u64;
    if words * 4 > 64 << 20 {
        return Err(Error::Gpu(format!(
            "{} rays on this grid need more than 64 MiB of visits: walk fewer",
            rays.len()
        )));
    }
    let ray_words: Vec<[f32; 8]> =
        rays.iter().map(|r| [r.origin.x, r.origin.y, r.origin.z, 0.0, r.dir.x, r.dir.y, r.dir.z, 0.0]).collect();
    let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("walk_debug"),
        source: wgpu::ShaderSource::Wgsl(walk_source().into()),
    });
    let constants = [("WALK_STRIDE", stride as f64)];
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("walk_debug"),
        layout: None,
        module: &module,
        entry_point: Some(shaders::WALK_ENTRY),
        compilation_options: wgpu::PipelineCompilationOptions { constants: &constants, ..Default::default() },
        cache: None,
    });
    let uniform_buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("walk grid"),
        contents: bytemuck::bytes_of(&uniform),
        usage: wgpu::BufferUsages::UNIFORM,
    });
    let rays_buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("walk rays"),
        contents: bytemuck::cast_slice(&ray_words),
        usage: wgpu::BufferUsages::STORAGE,
    });
    let visits = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("walk visits"),
        size: words * 4,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let staging = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("walk staging"),
        size: words * 4,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("walk"),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[
            wgpu::BindGroupEntry { binding: 0, resource: uniform_buffer.as_entire_binding() },
            wgpu::BindGroupEntry { binding: 6, resource: rays_buffer.as_entire_binding() },
            wgpu::BindGroupEntry { binding: 7, resource: visits.as_entire_binding() },
        ],
    });
    let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("walk") });
    {
        let mut pass =
            encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("walk"), timestamp_writes: None });
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bind_group, &[]);
        pass.dispatch_workgroups((rays.len() as u32).div_ceil(64), 1, 1);
    }
    encoder.copy_buffer_to_buffer(&visits, 0, &staging, 0, words * 4);
    let index = queue.submit([encoder.finish()]);
    if let Some(e) = pollster::block_on(scope.pop()) {
        return Err(Error::Gpu(format!("cannot run the walk kernel: {e}")));
    }
    let slice = staging.slice(..);
    let (sender, receiver) = mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = sender.send(r);
    });
    device
        .poll(wgpu::PollType::Wait { submission_index: Some(index), timeout: None })
        .map_err(|e| Error::Gpu(format!("waiting for the GPU failed: {e}")))?;
    match receiver.recv() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => return Err(Error::Gpu(format!("cannot map the walk's visits: {e}"))),
        Err(_) => return Err(Error::Gpu("the walk's visits were never mapped".into())),
    }
    let view = slice.get_mapped_range().map_err(|e| Error::Gpu(format!("cannot read the walk's visits: {e}")))?;
    let words: Vec<u32> = bytemuck::pod_collect_to_vec(&view);
    drop(view);
    let [nx, ny, _] = grid.dims;
    let mut out = Vec::with_capacity(rays.len());
    for run in words.chunks(stride as usize) {
        if run[0] >> 31 != 0 {
            return Err(Error::Gpu("a walk visited more cells than its cap allows".into()));
        }
        let n = run[0] as usize;
        out.push(run[1..1 + n].iter().map(|&i| [i % nx, (i / nx) % ny, i / (nx * ny)]).collect());
    }
    Ok(out)
}
