//! Compiling a kernel: naga's runtime checks and the pipeline-overridable constants that
//! specialise it to one scene (no lights, no normals, one heap chunk: each costs nothing).

use super::shaders;

/// What a kernel is specialised on: the scene's features and heap split, and loop checks.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Specialisation {
    pub has_lights: bool,
    pub has_normals: bool,
    pub hashed: bool,
    /// The two-level grid's walk (`TWO_LEVEL`); off, the uniform grid's.
    pub two_level: bool,
    pub mailbox: bool,
    pub light_buffer: bool,
    pub light_buffer_cache: bool,
    pub indexed_triangles: bool,
    pub has_area_lights: bool,
    /// Texture lookups at every hit (`HAS_TEXTURES`); off, none of texture.wgsl is compiled.
    pub has_textures: bool,
    /// The recursive ray tree (`HAS_RAY_TREE`): a scene with mirrors or glass and a depth
    /// above 0; off, none of ray_tree.wgsl is compiled and the tree state is a dummy binding.
    pub has_ray_tree: bool,
    /// Glossy materials (`HAS_GLOSSY`): the GGX BRDF at their hits, and with the ray tree
    /// their glossy rays; off, none of the glossy code is compiled.
    pub has_glossy: bool,
    pub shift: u32,
    pub chunks: u32,
    pub loop_bounding: bool,
    /// The work counters (`COUNTERS`, `GpuOptions::counters`).
    pub counters: bool,
    /// The device has subgroup operations: the source carries the packet walk (packet.wgsl),
    /// else its stand-in (packet_off.wgsl).
    pub subgroups: bool,
    /// Camera and point-light shadow rays walked as packets (`PACKETS`; needs `subgroups`).
    pub packets: bool,
    /// What the advance kernel runs (pixel.wgsl `STAGE`): 0 everything, 1 the camera rays of
    /// one sample (timed trace), 2 their shading (timed shade).
    pub stage: u32,
}

/// Compiles entry point `entry` of `source` against `layouts` with the scene's constants.
pub(crate) fn make_pipeline(
    device: &wgpu::Device,
    layouts: &[&wgpu::BindGroupLayout],
    spec: &Specialisation,
    source: String,
    entry: &str,
) -> wgpu::ComputePipeline {
    let [pipeline] = make_pipelines(device, layouts, spec, source, [entry]);
    pipeline
}

/// Compiles several entry points of one `source` (parsed once) against `layouts` with the
/// scene's constants.
pub(crate) fn make_pipelines<const N: usize>(
    device: &wgpu::Device,
    layouts: &[&wgpu::BindGroupLayout],
    spec: &Specialisation,
    source: String,
    entries: [&str; N],
) -> [wgpu::ComputePipeline; N] {
    let label = entries.join("+");
    let desc = wgpu::ShaderModuleDescriptor { label: Some(&label), source: wgpu::ShaderSource::Wgsl(source.into()) };
    let checks =
        wgpu::ShaderRuntimeChecks { force_loop_bounding: spec.loop_bounding, ..wgpu::ShaderRuntimeChecks::checked() };
    // SAFETY: only loop bounding may be turned off, and every loop in the kernels terminates on
    // its own: each iteration of the advance kernel's loops spends one of the invocation's
    // budget (BandUniform::budget), the hash probe and the area light's search are bounded by
    // uniform counts, and the rest run a constant number of times. Bounds checks stay on.
    let module = unsafe { device.create_shader_module_trusted(desc, checks) };
    let layout_refs: Vec<Option<&wgpu::BindGroupLayout>> = layouts.iter().map(|l| Some(*l)).collect();
    let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(&label),
        bind_group_layouts: &layout_refs,
        immediate_size: 0,
    });
    let flag = |b: bool| if b { 1.0 } else { 0.0 };
    let constants = [
        ("HAS_LIGHTS", flag(spec.has_lights)),
        ("HAS_NORMALS", flag(spec.has_normals)),
        ("HASHED", flag(spec.hashed)),
        ("TWO_LEVEL", flag(spec.two_level)),
        ("MAILBOX", flag(spec.mailbox)),
        ("LIGHT_BUFFER", flag(spec.light_buffer)),
        ("LIGHT_BUFFER_CACHE", flag(spec.light_buffer_cache)),
        ("INDEXED_TRIANGLES", flag(spec.indexed_triangles)),
        ("HAS_AREA_LIGHTS", flag(spec.has_area_lights)),
        ("HAS_TEXTURES", flag(spec.has_textures)),
        ("HAS_RAY_TREE", flag(spec.has_ray_tree)),
        ("HAS_GLOSSY", flag(spec.has_glossy)),
        ("COUNTERS", flag(spec.counters)),
        ("PACKETS", flag(spec.packets)),
        ("HEAP_SHIFT", spec.shift as f64),
        ("HEAP_CHUNKS", spec.chunks as f64),
        ("STAGE", spec.stage as f64),
    ];
    entries.map(|entry| {
        device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(entry),
            layout: Some(&layout),
            module: &module,
            entry_point: Some(entry),
            compilation_options: wgpu::PipelineCompilationOptions {
                constants: &constants,
                zero_initialize_workgroup_memory: false,
            },
            cache: None,
        })
    })
}

/// Workgroups covering a `width` x `height` tile.
pub(crate) fn workgroups(width: u32, height: u32) -> (u32, u32) {
    let (gx, gy) = shaders::WORKGROUP;
    (width.div_ceil(gx), height.div_ceil(gy))
}
