//! The GPU tracer: the scene and grid uploaded once to a caller's device, images rendered whole
//! (in bands of rows only where the pixels' state would not fit one storage binding) and read
//! back once into the CPU path's [`RenderOutput`]. Each pixel's work is resumable
//! (`shaders/shared/pixel.wgsl`): an init dispatch starts every pixel of the band, then advance
//! dispatches each run every live pixel for a bounded number of loop iterations
//! ([`GpuOptions::budget`]), until none is live. Advance dispatches go in batches of
//! [`GpuOptions::rounds_per_submit`], two batches in flight, each ending with a 16-byte copy of
//! the live count; a tiny kernel between two advance dispatches sizes the next from the count
//! (none once the band is done), so a batch queued past the end costs only its launches. With
//! [`GpuOptions::phase_timing`] each sample's camera rays and their shading run as two kernels
//! one after the other, timed with timestamp queries when the device has `TIMESTAMP_QUERY`.

use std::collections::VecDeque;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use super::band::{bind_all, merge_band};
use super::layout::{BandUniform, CameraUniform, GpuPixel, GpuRayState, SKIP_PIXEL};
use super::pipeline::{make_pipeline, workgroups, Specialisation};
use super::shaders;
use super::upload::{buffer_entry, scene_min_sizes, SceneHeap, HEAP_BINDINGS};
use crate::accel::Accel;
use crate::camera::CameraFrame;
use crate::error::{Error, Result};
use crate::light_buffer::LightBuffer;
use crate::render::area_lights::AreaLights;
use crate::render::{RenderOutput, RenderSettings, TraceShadeSplit};
use crate::scene::Scene;

/// llvmpipe's cap on the loop iterations of one invocation, all loops together
/// (`LP_MAX_TGSI_LOOP_ITERATIONS`); the budget stays below it with room for the steps that
/// may run past the budget once it is reached.
const DRIVER_LOOP_CAP: u32 = 65535;

/// Loop iterations one step may run past the budget: the area light's search (32), a few
/// fixed steps.
const BUDGET_HEADROOM: u32 = 64;

/// How the GPU tracer compiles and schedules its work.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GpuOptions {
    /// Loop iterations (triangle tests, cell steps, lights) one invocation runs per advance
    /// dispatch before it stores its pixel's state for the next: far below llvmpipe's 65535
    /// per invocation, so no scene is cut short; a smaller budget balances the two cores
    /// better at the end of a dispatch, a larger one needs fewer dispatches (docs/gpu.md).
    pub budget: u32,
    /// Advance dispatches per submit; the live count is read back after each submit, with the
    /// next submit already queued.
    pub rounds_per_submit: u32,
    /// Largest band in pixels (`None`: as many as one storage binding holds the state of);
    /// tests use it to render small images in several bands.
    pub max_band_pixels: Option<u32>,
    /// Longest wait for one submit before giving up with an error.
    pub timeout: Duration,
    /// Keep naga's injected loop-bounding counters (off by default). Every loop in the kernels
    /// is bounded by the budget or by a uniform count, so they are redundant.
    pub loop_bounding: bool,
    /// Compile the lighting code even for a scene without lights (off by default): only to
    /// measure what the `HAS_LIGHTS` specialisation saves (`examples/gpu_timing`). The light
    /// loop then runs over a count of zero, so the image is the same.
    pub generic_lighting: bool,
    /// Largest heap chunk in bytes, below the device's binding limit (tests use it to split
    /// small scenes over several bindings); `None`: the device limit.
    pub max_chunk_bytes: Option<u64>,
    /// The per-ray mailbox (`MAILBOX` override), as `CpuTracer::with_mailbox`: the image is the
    /// same either way; the counters say how many tests it skipped. Off by default: on lavapipe
    /// its private-memory table (a gather and scatter per test across the SIMD lanes) made
    /// Sponza and the bunny about 20% slower, for 7-9% fewer tests (`examples/gpu_timing`).
    pub mailbox: bool,
    /// With a light buffer (`GpuTracer::with_light_buffer`): try each cell's last occluder
    /// first, the lecture's on-demand variant (`--light-buffer-cache`).
    pub light_buffer_cache: bool,
    /// Triangles as index triples into one vertex array (about half the memory of the
    /// pre-gathered corners, 16 bytes per triangle plus 16 per vertex instead of 48 per
    /// triangle) at the cost of a dependent read per test. Off by default (docs/design.md,
    /// "The GPU path", says what each costs on lavapipe).
    pub indexed_triangles: bool,
    /// Emissive triangles as an area light with this many shadow rays per shaded point, as
    /// `CpuTracer::with_area_lights` (0: they only glow, the default; `HAS_AREA_LIGHTS`
    /// compiles the sampling away then, and for scenes without emissive triangles).
    pub light_samples: u32,
    /// Trace and shade as two kernels, one after the other for each sample, each timed with
    /// timestamp queries where the device has them (`RenderOutput::split`: what `--stats` and
    /// the bench report). Off by default: one kernel runs every sample of a pixel through, the
    /// same pixels and counters without waiting between the two halves.
    pub phase_timing: bool,
    /// Count the work (rays, cells, triangle tests, ...: `RenderOutput::primary` and `shadow`),
    /// as `--stats` and the bench report it. Off, the kernels are compiled without the counters
    /// (`COUNTERS`) and those counts are zero; the image is the same either way. On by default;
    /// the command line turns it off unless `--stats` asks.
    pub counters: bool,
    /// Most secondary rays per camera sample below mirrors and glass, as
    /// `CpuTracer::with_max_depth` (`HAS_RAY_TREE`: 0, or a scene without them, compiles the
    /// ray tree away).
    pub max_depth: u32,
    /// Most diffuse bounces per camera sample (indirect light), as `CpuTracer::with_bounces`;
    /// above 0 the kernel is compiled with the ray tree for every scene.
    pub bounces: u32,
    /// Glossy continuations at a path's first glossy hit, as
    /// `CpuTracer::with_glossy_samples` (a scene with glossy materials compiles `HAS_GLOSSY`,
    /// and with this and `max_depth` above 0 the ray tree too).
    pub glossy_samples: u32,
    /// Walk camera rays and point-light shadow rays as packets, the rays of one subgroup
    /// together (`shaders/shared/packet.wgsl`, the CPU's `--packets`): the same image and hits;
    /// the counters count per lane, as the CPU's packets do. Only where the device has
    /// `wgpu::Features::SUBGROUP` (otherwise every ray walks alone). Off by default: on
    /// lavapipe they took about twice the time of single rays (docs/gpu.md).
    pub packets: bool,
}

impl Default for GpuOptions {
    fn default() -> Self {
        GpuOptions {
            budget: 8192,
            rounds_per_submit: 4,
            max_band_pixels: None,
            timeout: Duration::from_secs(120),
            loop_bounding: false,
            generic_lighting: false,
            max_chunk_bytes: None,
            mailbox: false,
            light_buffer_cache: false,
            indexed_triangles: false,
            light_samples: 0,
            phase_timing: false,
            counters: true,
            max_depth: crate::render::ray_tree::DEFAULT_MAX_DEPTH,
            bounces: crate::render::ray_tree::DEFAULT_BOUNCES,
            glossy_samples: crate::render::ray_tree::DEFAULT_GLOSSY_SAMPLES,
            packets: false,
        }
    }
}

/// Costs of the GPU path that the CPU path does not have.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct GpuTimings {
    /// Building and uploading the scene buffers and compiling the pipeline, in ms.
    pub upload_ms: f64,
    /// The part of `upload_ms` spent creating the pipelines and running the warm-up dispatch
    /// (where lavapipe compiles them), in ms.
    pub compile_ms: f64,
    /// Time spent copying mapped results back to the host in the last render, in ms (after
    /// the GPU finished; waiting for the GPU counts as render time).
    pub readback_ms: f64,
    /// Advance dispatches of the last render that had a live pixel to run.
    pub advance_dispatches: u32,
    /// Submits of the last render.
    pub submits: u32,
    /// Whether renders time their trace and shade kernels (`RenderOutput::split`): asked for
    /// with `GpuOptions::phase_timing` and the device has `TIMESTAMP_QUERY`; else the split is
    /// `None`.
    pub timestamps: bool,
}

/// The pipelines of one specialisation.
struct Kernels {
    init: wgpu::ComputePipeline,
    /// Every sample through (STAGE 0), without `phase_timing`.
    advance: Option<wgpu::ComputePipeline>,
    /// The timed pair (STAGE 1 and 2), with `phase_timing`.
    trace: Option<wgpu::ComputePipeline>,
    shade: Option<wgpu::ComputePipeline>,
    args: wgpu::ComputePipeline,
}

/// Submits whose readbacks (live count, timestamps) may be pending at once.
const IN_FLIGHT: usize = 2;

/// Bytes of one readback slot: the control words (16), then the batch's two timestamps.
const SLOT_BYTES: u64 = 32;

/// Timestamp queries at the beginning and end of each batch, two per readback slot.
struct Timer {
    queries: wgpu::QuerySet,
    /// Resolved queries, slot s at 256 s (the resolve alignment).
    resolve: wgpu::Buffer,
    /// Nanoseconds per timestamp tick (`Queue::get_timestamp_period`).
    period_ns: f64,
}

/// The per-pixel buffers of the largest band rendered so far, and the frame bind group over
/// them.
struct BandBuffers {
    pixels_capacity: u64,
    pixels: wgpu::Buffer,
    staging: wgpu::Buffer,
    frame_group: wgpu::BindGroup,
}

/// What one render's batches cost, summed.
#[derive(Default)]
pub(super) struct Costs {
    readback: Duration,
    trace_ns: f64,
    shade_ns: f64,
    advance_dispatches: u32,
    submits: u32,
}

/// Which kernel a drive runs, and where its GPU time goes.
#[derive(Clone, Copy, PartialEq)]
pub(super) enum Stage {
    Whole,
    Trace,
    Shade,
}

/// A scene ready to trace on a GPU.
pub struct GpuTracer {
    pub(super) device: wgpu::Device,
    pub(super) queue: wgpu::Queue,
    kernels: Kernels,
    /// Timestamp queries, when asked for and the device has `TIMESTAMP_QUERY`.
    timer: Option<Timer>,
    pub(super) scene_group: wgpu::BindGroup,
    pub(super) camera: wgpu::Buffer,
    pub(super) band_uniform: wgpu::Buffer,
    /// [live pixels, band workgroups x, y, advance dispatches that ran].
    control: wgpu::Buffer,
    /// The next advance dispatch's size, written by `band_args`.
    args: wgpu::Buffer,
    args_group: wgpu::BindGroup,
    /// One per readback slot.
    readback: Vec<wgpu::Buffer>,
    band: Option<BandBuffers>,
    pub(super) options: GpuOptions,
    timings: GpuTimings,
    heap: (u64, u32),
    pub(super) spec: Specialisation,
    pub(super) scene_layout: wgpu::BindGroupLayout,
    pub(super) frame_layout: wgpu::BindGroupLayout,
    /// Emissive triangles sampled as the area light (0 without `light_samples` or emitters).
    area_light_triangles: usize,
    /// The embedding kernels (per output format) and their texture layouts, made on first use.
    pub(super) texture_kernels: Vec<(wgpu::TextureFormat, wgpu::BindGroupLayout, wgpu::ComputePipeline)>,
    /// Test hook ([`GpuTracer::inject_fault_for_test`]): the next batch carries an invalid
    /// dispatch.
    fault: std::cell::Cell<bool>,
}

fn storage_usage() -> wgpu::BufferUsages {
    wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST
}

/// Validation and out-of-memory errors of the calls made while it lives, caught on this thread
/// (wgpu error scopes) instead of reaching the device's uncaptured-error handler, which panics
/// by default and belongs to the embedding application anyway.
struct ErrorCatch {
    out_of_memory: wgpu::ErrorScopeGuard,
    validation: wgpu::ErrorScopeGuard,
}

impl ErrorCatch {
    fn new(device: &wgpu::Device) -> ErrorCatch {
        let out_of_memory = device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        ErrorCatch { out_of_memory, validation: device.push_error_scope(wgpu::ErrorFilter::Validation) }
    }

    /// The first error caught, as one line naming `what` failed.
    fn check(self, what: &str) -> Result<()> {
        let validation = pollster::block_on(self.validation.pop());
        let out_of_memory = pollster::block_on(self.out_of_memory.pop());
        match validation.or(out_of_memory) {
            None => Ok(()),
            Some(e) => Err(Error::Gpu(format!("{what}: {}", one_line(&e.to_string())))),
        }
    }
}

/// wgpu's multi-line error reports (the error, then each cause indented) as one line.
pub(super) fn one_line(text: &str) -> String {
    text.lines().map(str::trim).filter(|l| !l.is_empty()).collect::<Vec<_>>().join(" ")
}

impl GpuTracer {
    /// Uploads `scene` and its acceleration structure (built from `scene`: a `&Grid`, a
    /// `&TwoLevelGrid` or an [`Accel`]) to `device` and compiles the kernel. The device and
    /// queue are the caller's; the tracer keeps handles to them, nothing more.
    pub fn new<'a>(
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        scene: &Scene,
        accel: impl Into<Accel<'a>>,
        options: GpuOptions,
    ) -> Result<GpuTracer> {
        GpuTracer::with_light_buffer(device, queue, scene, accel, None, options)
    }

    /// [`GpuTracer::new`] with a light buffer (built for `scene`'s lights): shadow rays then
    /// test only their direction's list, as `CpuTracer::with_light_buffer` does, and
    /// `options.light_buffer_cache` turns on the per-cell last-occluder cache.
    pub fn with_light_buffer<'a>(
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        scene: &Scene,
        accel: impl Into<Accel<'a>>,
        light_buffer: Option<&LightBuffer>,
        options: GpuOptions,
    ) -> Result<GpuTracer> {
        let start = Instant::now();
        let accel = accel.into();
        let probe = match accel {
            Accel::Grid(grid) => grid.hashed.as_ref().map_or(0, |h| h.max_probe),
            Accel::TwoLevel(_) => 0,
        };
        if options.budget == 0 || options.budget + BUDGET_HEADROOM + probe >= DRIVER_LOOP_CAP {
            return Err(Error::InvalidSetting(format!(
                "GPU budget {} (plus the hash table's longest probe, {probe}) must be between 1 and {}",
                options.budget,
                DRIVER_LOOP_CAP - BUDGET_HEADROOM - 1
            )));
        }
        if options.rounds_per_submit == 0 || options.max_band_pixels == Some(0) {
            return Err(Error::InvalidSetting("GPU rounds per submit and band size must be positive".into()));
        }
        let area_lights = (options.light_samples > 0).then(|| AreaLights::from_scene(scene)).flatten();
        let area = area_lights.as_ref().map(|a| (a, options.light_samples));
        let mut heap = SceneHeap::new(scene, accel, light_buffer, options.indexed_triangles, area)?;
        heap.grid.max_depth = options.max_depth;
        heap.grid.max_bounces = options.bounces;
        heap.grid.glossy_samples = options.glossy_samples;
        let shift = SceneHeap::chunk_shift(&device.limits(), options.max_chunk_bytes);
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let (buffers, chunks) = heap.upload(device, shift)?;
        let storage = wgpu::BufferBindingType::Storage { read_only: true };
        let mut scene_entries = vec![buffer_entry(0, wgpu::BufferBindingType::Uniform, scene_min_sizes()[0])];
        let heap_slots = 1..=HEAP_BINDINGS as u32;
        scene_entries.extend(heap_slots.map(|b| buffer_entry(b, storage, scene_min_sizes()[b as usize])));
        let cache_slot = HEAP_BINDINGS as u32 + 1;
        let read_write = wgpu::BufferBindingType::Storage { read_only: false };
        scene_entries.push(buffer_entry(cache_slot, read_write, scene_min_sizes()[cache_slot as usize]));
        let scene_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("scene"),
            entries: &scene_entries,
        });
        let frame_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("frame"),
            entries: &[
                buffer_entry(0, wgpu::BufferBindingType::Uniform, size_of::<CameraUniform>() as u64),
                buffer_entry(1, wgpu::BufferBindingType::Uniform, size_of::<BandUniform>() as u64),
                buffer_entry(2, read_write, size_of::<GpuPixel>() as u64),
                buffer_entry(3, read_write, size_of::<GpuRayState>() as u64),
                buffer_entry(4, read_write, 16),
            ],
        });
        let args_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("band args"),
            entries: &[buffer_entry(0, read_write, 16), buffer_entry(1, read_write, 12)],
        });
        let scene_group = bind_all(device, "scene", &scene_layout, &buffers);
        let uniform = |label, size: usize| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: size as u64,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        };
        let camera = uniform("camera", size_of::<CameraUniform>());
        let band_uniform = uniform("band", size_of::<BandUniform>());
        let buffer = |label, size, usage| {
            device.create_buffer(&wgpu::BufferDescriptor { label: Some(label), size, usage, mapped_at_creation: false })
        };
        let control = buffer("band control", 16, storage_usage());
        let args = buffer("advance size", 16, wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::INDIRECT);
        let args_group = bind_all(device, "band args", &args_layout, &[control.clone(), args.clone()]);
        let readback_usage = wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST;
        let readback = (0..IN_FLIGHT).map(|_| buffer("live count readback", SLOT_BYTES, readback_usage)).collect();
        // An embedding application's device may lack timestamp queries: then nothing is timed.
        let timed = options.phase_timing && device.features().contains(wgpu::Features::TIMESTAMP_QUERY);
        let timer = timed.then(|| Timer {
            queries: device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("batch timestamps"),
                ty: wgpu::QueryType::Timestamp,
                count: 2 * IN_FLIGHT as u32,
            }),
            resolve: buffer(
                "timestamp resolve",
                256 * IN_FLIGHT as u64,
                wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            ),
            period_ns: queue.get_timestamp_period() as f64,
        });
        let spec = Specialisation {
            has_lights: heap.has_lights || options.generic_lighting,
            has_normals: heap.has_normals,
            hashed: heap.hashed,
            two_level: heap.two_level,
            mailbox: options.mailbox,
            light_buffer: heap.light_buffer_cells.is_some(),
            light_buffer_cache: options.light_buffer_cache,
            indexed_triangles: heap.indexed_triangles,
            has_area_lights: heap.has_area_lights,
            has_textures: heap.has_textures,
            has_ray_tree: (options.max_depth > 0
                && (heap.has_ray_tree || (heap.has_glossy && options.glossy_samples > 0)))
                || options.bounces > 0,
            has_glossy: heap.has_glossy,
            shift,
            chunks,
            loop_bounding: options.loop_bounding,
            counters: options.counters,
            subgroups: device.features().contains(wgpu::Features::SUBGROUP),
            packets: options.packets && device.features().contains(wgpu::Features::SUBGROUP),
            stage: 0,
        };
        let compile_start = Instant::now();
        let layouts = [&scene_layout, &frame_layout];
        let compile = |entry, stage| {
            make_pipeline(
                device,
                &layouts,
                &Specialisation { stage, ..spec },
                shaders::render_source(spec.subgroups),
                entry,
            )
        };
        let args_pipeline = {
            let source = shaders::join(shaders::BAND_ARGS_KERNEL);
            let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some("band_args"),
                source: wgpu::ShaderSource::Wgsl(source.into()),
            });
            let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("band_args"),
                bind_group_layouts: &[Some(&args_layout)],
                immediate_size: 0,
            });
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some("band_args"),
                layout: Some(&layout),
                module: &module,
                entry_point: Some(shaders::BAND_ARGS_ENTRY),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        let kernels = Kernels {
            init: compile(shaders::INIT_ENTRY, 0),
            advance: (!options.phase_timing).then(|| compile(shaders::ADVANCE_ENTRY, 0)),
            trace: options.phase_timing.then(|| compile(shaders::ADVANCE_ENTRY, 1)),
            shade: options.phase_timing.then(|| compile(shaders::ADVANCE_ENTRY, 2)),
            args: args_pipeline,
        };
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::Gpu(format!("cannot set up the GPU tracer: {e}")));
        }
        let mut tracer = GpuTracer {
            device: device.clone(),
            queue: queue.clone(),
            kernels,
            timings: GpuTimings { timestamps: timer.is_some(), ..GpuTimings::default() },
            timer,
            scene_group,
            camera,
            band_uniform,
            control,
            args,
            args_group,
            readback,
            band: None,
            options,
            heap: (heap.words.len() as u64 * 4, chunks),
            spec,
            scene_layout,
            frame_layout,
            texture_kernels: Vec::new(),
            area_light_triangles: area_lights.as_ref().map_or(0, |a| a.triangles.len()),
            fault: std::cell::Cell::new(false),
        };
        // Drivers compile lazily, lavapipe at the first dispatch: one 1-pixel band here puts
        // that cost in upload_ms instead of the first render. The zeroed camera gives a
        // non-finite ray, which ends at once.
        let mut warm_up = Costs::default();
        tracer.ensure_band(1)?;
        let band = BandUniform { x0: 0, y0: 0, width: 1, height: 1, budget: 64, samples: 1, first: 1, _pad0: 0 };
        tracer.queue.write_buffer(&tracer.band_uniform, 0, bytemuck::bytes_of(&band));
        let stages: &[Stage] =
            if tracer.kernels.trace.is_some() { &[Stage::Trace, Stage::Shade] } else { &[Stage::Whole] };
        for (i, &stage) in stages.iter().enumerate() {
            tracer.drive(stage, band, i == 0, None, &mut warm_up)?;
        }
        tracer.timings.upload_ms = start.elapsed().as_secs_f64() * 1e3;
        tracer.timings.compile_ms = compile_start.elapsed().as_secs_f64() * 1e3;
        Ok(tracer)
    }

    /// Emissive triangles sampled as the area light (`GpuOptions::light_samples`).
    pub fn area_light_triangles(&self) -> usize {
        self.area_light_triangles
    }

    /// Whether the kernel was compiled with texture lookups (`HAS_TEXTURES`): only for a scene
    /// with textures.
    pub fn textured(&self) -> bool {
        self.spec.has_textures
    }

    /// Whether the kernel was compiled with the ray tree (`HAS_RAY_TREE`): a scene with
    /// mirrors or glass (or glossy materials, with glossy samples) and `GpuOptions::max_depth`
    /// above 0, or `GpuOptions::bounces` above 0.
    pub fn follows_ray_tree(&self) -> bool {
        self.spec.has_ray_tree
    }

    /// Whether the kernel was compiled with glossy shading (`HAS_GLOSSY`): a scene with glossy
    /// materials.
    pub fn glossy(&self) -> bool {
        self.spec.has_glossy
    }

    /// Bytes of scene data uploaded and how many storage bindings they were split over.
    pub fn heap_layout(&self) -> (u64, u32) {
        self.heap
    }

    /// Whether the kernels walk rays as packets: `GpuOptions::packets` asked for it and the
    /// device has subgroup operations.
    pub fn packets(&self) -> bool {
        self.spec.packets
    }

    /// Upload and readback costs so far.
    pub fn timings(&self) -> GpuTimings {
        self.timings
    }

    /// Makes the next render's first batch carry a dispatch larger than any device allows, so
    /// that tests can check a command the device rejects ends the render with an error (one
    /// line) rather than a panic, and that the tracer renders normally afterwards.
    #[doc(hidden)]
    pub fn inject_fault_for_test(&self) {
        self.fault.set(true);
    }

    /// Sets the camera (and sampling parameters) for the next dispatches; the scene stays as
    /// uploaded. [`render`](Self::render) calls this itself.
    pub fn set_camera(&self, frame: &CameraFrame, settings: &RenderSettings) {
        self.queue.write_buffer(&self.camera, 0, bytemuck::bytes_of(&CameraUniform::new(frame, settings)));
    }

    /// Bytes of state per pixel in the `states` binding: one `GpuRayState`, and with
    /// `HAS_RAY_TREE` a second one after the band's states that holds the pixel's path
    /// (ray_tree.wgsl `tree_slot`), so the ray tree needs no binding of its own.
    fn state_bytes(&self) -> u64 {
        size_of::<GpuRayState>() as u64 * if self.spec.has_ray_tree { 2 } else { 1 }
    }

    /// Pixels in the largest band: what one storage binding holds the state of (or the
    /// option's cap).
    pub(super) fn band_capacity(&self) -> u64 {
        let limits = self.device.limits();
        let binding = limits.max_storage_buffer_binding_size.min(limits.max_buffer_size);
        let fits = binding / self.state_bytes();
        self.options.max_band_pixels.map_or(fits, |cap| fits.min(cap as u64)).max(1)
    }

    /// The rows of each band of a `width` x `height` image: as few bands as the capacity
    /// allows, of equal height (the last one possibly shorter).
    pub(super) fn band_rows(&self, width: u32, height: u32) -> u32 {
        let rows = (self.band_capacity() / width as u64).clamp(1, height as u64) as u32;
        height.div_ceil(height.div_ceil(rows))
    }

    /// Makes the per-pixel buffers hold at least `pixels` pixels (they only grow).
    pub(super) fn ensure_band(&mut self, pixels: u64) -> Result<()> {
        if self.band.as_ref().is_some_and(|b| b.pixels_capacity >= pixels) {
            return Ok(());
        }
        let limit = self.device.limits().max_storage_buffer_binding_size;
        if pixels * self.state_bytes() > limit {
            return Err(Error::InvalidSetting("GPU band is larger than one storage binding".into()));
        }
        let buffer = |label, size: u64, usage| {
            self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: size.max(16),
                usage,
                mapped_at_creation: false,
            })
        };
        let catch = ErrorCatch::new(&self.device);
        let pixels_buffer = buffer("band pixels", pixels * size_of::<GpuPixel>() as u64, storage_usage());
        let staging = buffer(
            "band readback",
            pixels * size_of::<GpuPixel>() as u64,
            wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        );
        let states = buffer("ray states", pixels * self.state_bytes(), wgpu::BufferUsages::STORAGE);
        let frame_buffers =
            [self.camera.clone(), self.band_uniform.clone(), pixels_buffer.clone(), states, self.control.clone()];
        let frame_group = bind_all(&self.device, "frame", &self.frame_layout, &frame_buffers);
        catch.check("cannot make the per-pixel buffers")?;
        self.band = Some(BandBuffers { pixels_capacity: pixels, pixels: pixels_buffer, staging, frame_group });
        Ok(())
    }

    /// Renders an image exactly as [`CpuTracer::render`](crate::render::CpuTracer::render) does:
    /// same rays, same AOVs, same counters. `on_tile(pixels)` is called as pixels finish.
    pub fn render(
        &mut self,
        frame: &CameraFrame,
        settings: &RenderSettings,
        on_tile: &dyn Fn(u64),
    ) -> Result<RenderOutput> {
        settings.validate()?;
        self.render_bands(frame, settings, None, on_tile)
    }

    /// Renders only the pixels where `mask` is true (row-major), `settings.spp` samples each,
    /// color only; the others stay black: [`CpuTracer::render_masked`] on the GPU, the
    /// refinement pass of adaptive supersampling. Bands without a masked pixel are not
    /// dispatched; within a band, unmasked pixels are marked `SKIP_PIXEL` and left alone.
    ///
    /// [`CpuTracer::render_masked`]: crate::render::CpuTracer::render_masked
    pub fn render_masked(
        &mut self,
        frame: &CameraFrame,
        settings: &RenderSettings,
        mask: &[bool],
        on_tile: &dyn Fn(u64),
    ) -> Result<RenderOutput> {
        let settings = RenderSettings { aovs: crate::render::AovSet::default(), ..*settings };
        settings.validate()?;
        if mask.len() as u64 != settings.area().pixels() || settings.spp < 2 {
            return Err(Error::InvalidSetting("a refinement mask needs one entry per pixel and spp >= 2".into()));
        }
        self.render_bands(frame, &settings, Some(mask), on_tile)
    }

    /// Camera samples per pixel of a render: the centre ray first (AOVs, or the color at spp
    /// 1), then the jittered samples in order, as `CameraUniform::want_centre` says.
    fn samples(settings: &RenderSettings) -> u32 {
        let centre = settings.spp == 1 || settings.aovs.any();
        centre as u32 + if settings.spp > 1 { settings.spp } else { 0 }
    }

    /// The band loop of both renders: every pixel or (with `mask`) the masked ones only.
    fn render_bands(
        &mut self,
        frame: &CameraFrame,
        settings: &RenderSettings,
        mask: Option<&[bool]>,
        on_tile: &dyn Fn(u64),
    ) -> Result<RenderOutput> {
        let start = Instant::now();
        self.set_camera(frame, settings);
        // Bands of the area's rows; a band's pixel (x, y) is the image's (area.x0 + x, y0 + y).
        let area = settings.area();
        let (w, h) = (area.width, area.height);
        let mut out = RenderOutput::blank(settings);
        let mut costs = Costs::default();
        let rows = self.band_rows(w, h);
        self.ensure_band(w as u64 * rows as u64)?;
        let samples = Self::samples(settings);
        let mut truncated = 0u64;
        for y0 in (0..h).step_by(rows as usize) {
            let height = rows.min(h - y0);
            let count = (w * height) as usize;
            // With a mask: the band's starting pixels, SKIP_PIXEL on those to leave alone.
            let initial: Option<Vec<GpuPixel>> = mask.map(|m| {
                let start = (y0 * w) as usize;
                m[start..start + count]
                    .iter()
                    .map(|&marked| GpuPixel {
                        truncated: if marked { 0 } else { SKIP_PIXEL },
                        ..bytemuck::Zeroable::zeroed()
                    })
                    .collect()
            });
            let traced = match &initial {
                Some(pixels) => pixels.iter().filter(|p| p.truncated == 0).count() as u64,
                None => count as u64,
            };
            if traced == 0 {
                continue;
            }
            let band = BandUniform {
                x0: area.x0,
                y0: area.y0 + y0,
                width: w,
                height,
                budget: self.options.budget,
                samples,
                first: initial.is_none() as u32,
                _pad0: 0,
            };
            if let (Some(pixels), Some(b)) = (&initial, &self.band) {
                self.queue.write_buffer(&b.pixels, 0, bytemuck::cast_slice(pixels));
            }
            self.queue.write_buffer(&self.band_uniform, 0, bytemuck::bytes_of(&band));
            if self.kernels.trace.is_some() {
                for slot in 0..samples {
                    self.drive(Stage::Trace, band, slot == 0, None, &mut costs)?;
                    self.drive(Stage::Shade, band, false, None, &mut costs)?;
                }
                on_tile(traced);
            } else {
                self.drive(Stage::Whole, band, true, Some((traced, on_tile)), &mut costs)?;
            }
            let pixels = self.read_band(count, &mut costs)?;
            // Bits other than SKIP_PIXEL: a loop the driver ended early (never, by the budget).
            truncated += pixels.iter().filter(|p| p.truncated & !SKIP_PIXEL != 0).count() as u64;
            merge_band(&mut out, [0, y0, w], &pixels, settings.spp);
        }
        if truncated > 0 {
            return Err(Error::Gpu(format!(
                "the driver ended a loop early in {truncated} pixel(s), although each dispatch stays within \
                 its budget of {} iterations; use --cpu",
                self.options.budget
            )));
        }
        self.timings.readback_ms = costs.readback.as_secs_f64() * 1e3;
        self.timings.advance_dispatches = costs.advance_dispatches;
        self.timings.submits = costs.submits;
        out.render_ms = start.elapsed().as_secs_f64() * 1e3;
        // What the trace and shade kernels took on the GPU.
        out.split = self.timer.as_ref().map(|_| TraceShadeSplit {
            trace_ms: costs.trace_ns / 1e6,
            shade_ms: costs.shade_ns / 1e6,
            ..TraceShadeSplit::default()
        });
        Ok(out)
    }

    /// Copies the band's `count` pixels back (after everything submitted so far) and returns
    /// them.
    fn read_band(&self, count: usize, costs: &mut Costs) -> Result<Vec<GpuPixel>> {
        let b = self.band.as_ref().expect("band buffers made before a render");
        let bytes = (count * size_of::<GpuPixel>()) as u64;
        let catch = ErrorCatch::new(&self.device);
        let mut encoder =
            self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("readback") });
        encoder.copy_buffer_to_buffer(&b.pixels, 0, &b.staging, 0, bytes);
        let index = self.queue.submit([encoder.finish()]);
        catch.check("the GPU rejected the image readback")?;
        let slice = b.staging.slice(..bytes);
        self.wait_mapped(&slice, index)?;
        let copy_start = Instant::now();
        let view = slice.get_mapped_range().map_err(|e| Error::Gpu(format!("cannot read the image back: {e}")))?;
        let pixels = bytemuck::pod_collect_to_vec::<u8, GpuPixel>(&view);
        drop(view);
        costs.readback += copy_start.elapsed();
        b.staging.unmap();
        Ok(pixels)
    }

    /// Runs `stage`'s kernel over `band` (after the init kernel when `init`) until no pixel is
    /// live: batches of advance dispatches, each ending with a copy of the live count, the
    /// next batch submitted before the last one's count is read. `progress`: the band's traced
    /// pixels and the callback told of each one as it finishes. `output`: the embedding
    /// kernel's texture group, in place of the stage's kernel.
    pub(super) fn drive(
        &self,
        stage: Stage,
        band: BandUniform,
        init: bool,
        progress: Option<(u64, &dyn Fn(u64))>,
        costs: &mut Costs,
    ) -> Result<()> {
        let kernel = match stage {
            Stage::Whole => self.kernels.advance.as_ref().expect("untimed kernel"),
            Stage::Trace => self.kernels.trace.as_ref().expect("timed kernels"),
            Stage::Shade => self.kernels.shade.as_ref().expect("timed kernels"),
        };
        self.drive_with(kernel, None, stage, band, init, progress, costs)
    }

    /// [`drive`](Self::drive) with any advance kernel and an optional third bind group.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn drive_with(
        &self,
        kernel: &wgpu::ComputePipeline,
        extra: Option<&wgpu::BindGroup>,
        stage: Stage,
        band: BandUniform,
        init: bool,
        progress: Option<(u64, &dyn Fn(u64))>,
        costs: &mut Costs,
    ) -> Result<()> {
        let frame_group = &self.band.as_ref().expect("band buffers made before a render").frame_group;
        let (gx, gy) = workgroups(band.width, band.height);
        // Live: anything but 0 makes the first band_args dispatch the whole band.
        self.queue.write_buffer(&self.control, 0, bytemuck::cast_slice(&[1u32, gx, gy, 0]));
        let mut pending: VecDeque<(usize, wgpu::SubmissionIndex)> = VecDeque::new();
        let mut batch = 0usize;
        let mut reported = 0u64;
        let mut done = false;
        while !done || !pending.is_empty() {
            if !done && pending.len() < IN_FLIGHT {
                let slot = batch % IN_FLIGHT;
                // Checked batch by batch: a rejected batch never updates the live count, so
                // waiting on it would never end.
                let catch = ErrorCatch::new(&self.device);
                let mut encoder =
                    self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("advance") });
                {
                    let timestamp_writes = self.timer.as_ref().map(|t| wgpu::ComputePassTimestampWrites {
                        query_set: &t.queries,
                        beginning_of_pass_write_index: Some(2 * slot as u32),
                        end_of_pass_write_index: Some(2 * slot as u32 + 1),
                    });
                    let mut pass = encoder
                        .begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("advance"), timestamp_writes });
                    pass.set_bind_group(0, &self.scene_group, &[]);
                    pass.set_bind_group(1, frame_group, &[]);
                    if let Some(group) = extra {
                        pass.set_bind_group(2, group, &[]);
                    }
                    if init && batch == 0 {
                        pass.set_pipeline(&self.kernels.init);
                        pass.dispatch_workgroups(gx, gy, 1);
                    }
                    if self.fault.take() {
                        pass.set_pipeline(&self.kernels.init);
                        pass.dispatch_workgroups(u32::MAX, 1, 1);
                    }
                    for _ in 0..self.options.rounds_per_submit {
                        pass.set_pipeline(&self.kernels.args);
                        pass.set_bind_group(0, &self.args_group, &[]);
                        pass.dispatch_workgroups(1, 1, 1);
                        pass.set_pipeline(kernel);
                        pass.set_bind_group(0, &self.scene_group, &[]);
                        pass.dispatch_workgroups_indirect(&self.args, 0);
                    }
                }
                encoder.copy_buffer_to_buffer(&self.control, 0, &self.readback[slot], 0, 16);
                if let Some(t) = &self.timer {
                    let q = 2 * slot as u32;
                    encoder.resolve_query_set(&t.queries, q..q + 2, &t.resolve, 256 * slot as u64);
                    encoder.copy_buffer_to_buffer(&t.resolve, 256 * slot as u64, &self.readback[slot], 16, 16);
                }
                let index = self.queue.submit([encoder.finish()]);
                catch.check("the GPU rejected a batch of dispatches")?;
                pending.push_back((slot, index));
                costs.submits += 1;
                batch += 1;
                if pending.len() < IN_FLIGHT && !done {
                    continue;
                }
            }
            let (slot, index) = pending.pop_front().expect("a batch in flight");
            let readback = &self.readback[slot];
            let slice = readback.slice(..);
            self.wait_mapped(&slice, index)?;
            let view = slice.get_mapped_range().map_err(|e| Error::Gpu(format!("cannot read the live count: {e}")))?;
            let words: &[u32] = bytemuck::cast_slice(&view);
            let (live, rounds) = (words[0], words[3]);
            let ticks: &[u64] = bytemuck::cast_slice(&view[16..32]);
            if let Some(t) = &self.timer {
                let ns = ticks[1].saturating_sub(ticks[0]) as f64 * t.period_ns;
                match stage {
                    Stage::Shade => costs.shade_ns += ns,
                    _ => costs.trace_ns += ns,
                }
            }
            drop(view);
            readback.unmap();
            if let Some((traced, on_tile)) = progress {
                let finished = traced.saturating_sub(live as u64);
                if finished > reported {
                    on_tile(finished - reported);
                    reported = finished;
                }
            }
            if live == 0 && !done {
                // control[3] counts from this drive's start: this read has them all.
                done = true;
                costs.advance_dispatches += rounds;
            }
        }
        Ok(())
    }

    /// Maps `slice` for reading once submission `index` is done; the wait is bounded by the
    /// timeout.
    fn wait_mapped(&self, slice: &wgpu::BufferSlice<'_>, index: wgpu::SubmissionIndex) -> Result<()> {
        let (sender, receiver) = mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = sender.send(r);
        });
        let wait = wgpu::PollType::Wait { submission_index: Some(index), timeout: Some(self.options.timeout) };
        self.device.poll(wait).map_err(|e| match e {
            wgpu::PollError::Timeout => Error::Gpu(format!(
                "the GPU did not finish {} advance dispatches within {:.0} s (try a smaller budget or a faster adapter)",
                self.options.rounds_per_submit,
                self.options.timeout.as_secs_f64()
            )),
            other => Error::Gpu(format!("waiting for the GPU failed (the device may be lost): {}", one_line(&other.to_string()))),
        })?;
        match receiver.recv_timeout(self.options.timeout) {
            Ok(Ok(())) => Ok(()),
            Ok(Err(e)) => Err(Error::Gpu(format!("cannot map a buffer for reading: {e}"))),
            Err(_) => Err(Error::Gpu("a readback never completed".into())),
        }
    }
}

impl crate::render::adaptive::SampleRenderer for GpuTracer {
    fn render_all(
        &mut self,
        frame: &CameraFrame,
        settings: &RenderSettings,
        on_tile: &(dyn Fn(u64) + Sync),
    ) -> Result<RenderOutput> {
        self.render(frame, settings, on_tile)
    }

    fn render_masked(
        &mut self,
        frame: &CameraFrame,
        settings: &RenderSettings,
        mask: &[bool],
        on_tile: &(dyn Fn(u64) + Sync),
    ) -> Result<RenderOutput> {
        GpuTracer::render_masked(self, frame, settings, mask, on_tile)
    }
}
