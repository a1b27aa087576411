//! The GPU tracer: the scene and grid uploaded once to a caller's device, images rendered tile
//! by tile (one submit per tile and sample, so no single submission runs long enough to trip a
//! driver watchdog or to hang lavapipe, and every wait has a timeout) and read back into the
//! CPU path's [`RenderOutput`]. Each submit holds one compute pass of the fused kernel (trace
//! and shade in one invocation) or, with [`GpuOptions::phase_timing`], two: the trace kernel
//! (primary rays into a per-tile hit buffer) and the shade kernel (the hits shaded into the
//! pixels), timed with timestamp queries when the device has `TIMESTAMP_QUERY`.

use std::sync::mpsc;
use std::time::{Duration, Instant};

use super::layout::{CameraUniform, GpuHit, GpuPixel, TileUniform, CENTRE_SAMPLE, SKIP_PIXEL};
use super::pipeline::{make_pipelines, workgroups, Specialisation};
use super::shaders;
use super::tiles::{bind_all, merge_tile};
use super::upload::{buffer_entry, scene_min_sizes, SceneHeap, HEAP_BINDINGS};
use crate::camera::CameraFrame;
use crate::error::{Error, Result};
use crate::grid::Grid;
use crate::light_buffer::LightBuffer;
use crate::render::area_lights::AreaLights;
use crate::render::{RenderOutput, RenderSettings, TraceShadeSplit};
use crate::scene::Scene;

/// How the GPU tracer compiles and schedules its work.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GpuOptions {
    /// Tile width in pixels (one trace and one shade dispatch per tile and sample).
    pub tile_width: u32,
    /// Tile height in pixels.
    pub tile_height: u32,
    /// Longest wait for one tile before giving up with an error.
    pub timeout: Duration,
    /// Keep naga's injected loop-bounding counters (off by default). Every loop in the kernels
    /// terminates on its own (the walk within `nx + ny + nz + 3` steps, triangle loops within a
    /// cell's entries, the light loop within a uniform count), so they are redundant; on
    /// lavapipe (Sponza, `examples/gpu_timing`) turning them off was 18-35% faster with
    /// 128x64 tiles and within noise with 256x128 tiles.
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
    /// triangle) at the cost of a dependent read per test. Off by default (see README for
    /// what each costs on lavapipe).
    pub indexed_triangles: bool,
    /// Emissive triangles as an area light with this many shadow rays per shaded point, as
    /// `CpuTracer::with_area_lights` (0: they only glow, the default; `HAS_AREA_LIGHTS`
    /// compiles the sampling away then, and for scenes without emissive triangles).
    pub light_samples: u32,
    /// Trace and shade as two kernels in two passes, each timed with timestamp queries where
    /// the device has them (`RenderOutput::split`: what `--stats` and the bench report). Off
    /// by default: one fused kernel per tile and sample traces and shades each pixel in one
    /// invocation, the same pixels and counters without the hit buffer's round trip through
    /// memory and the second dispatch (see README for what it saves on lavapipe).
    pub phase_timing: bool,
}

impl Default for GpuOptions {
    fn default() -> Self {
        GpuOptions {
            tile_width: 128,
            tile_height: 64,
            timeout: Duration::from_secs(120),
            loop_bounding: false,
            generic_lighting: false,
            max_chunk_bytes: None,
            mailbox: false,
            light_buffer_cache: false,
            indexed_triangles: false,
            light_samples: 0,
            phase_timing: false,
        }
    }
}

/// Costs of the GPU path that the CPU path does not have.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct GpuTimings {
    /// Building and uploading the scene buffers and compiling the pipeline, in ms.
    pub upload_ms: f64,
    /// Time spent copying mapped tile results back to the host in the last render, in ms
    /// (after the GPU finished each tile; waiting for the GPU counts as render time).
    pub readback_ms: f64,
    /// Tiles of the last render traced a second time, four triangles per loop iteration,
    /// because the driver's loop cap cut the first try short.
    pub retraced_tiles: u32,
    /// Whether renders time their trace and shade kernels (`RenderOutput::split`): asked for
    /// with `GpuOptions::phase_timing` and the device has `TIMESTAMP_QUERY`; else the split is
    /// `None`.
    pub timestamps: bool,
}

/// The trace, shade and fused kernels of one specialisation.
#[derive(Clone)]
struct Kernels {
    trace: wgpu::ComputePipeline,
    shade: wgpu::ComputePipeline,
    fused: wgpu::ComputePipeline,
}

impl Kernels {
    fn compile(device: &wgpu::Device, layouts: &[&wgpu::BindGroupLayout], spec: &Specialisation) -> Kernels {
        let entries = [shaders::TRACE_ENTRY, shaders::SHADE_ENTRY, shaders::FUSED_ENTRY];
        let [trace, shade, fused] = make_pipelines(device, layouts, spec, shaders::render_source(), entries);
        Kernels { trace, shade, fused }
    }
}

/// Samples whose two passes' timestamps (four queries each) the query set holds before they
/// are read back; a tile with more samples reads them back in chunks.
const TIMED_SAMPLES: u32 = 256;

/// Timestamp queries at the beginning and end of each trace and shade pass.
struct Timer {
    queries: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    staging: wgpu::Buffer,
    /// Nanoseconds per timestamp tick (`Queue::get_timestamp_period`).
    period_ns: f64,
}

/// What a render's tiles cost, summed over its tiles.
#[derive(Default)]
struct TileCosts {
    readback: Duration,
    trace_ns: f64,
    shade_ns: f64,
}

/// A scene ready to trace on a GPU.
pub struct GpuTracer {
    pub(super) device: wgpu::Device,
    pub(super) queue: wgpu::Queue,
    kernels: Kernels,
    /// The TRI_UNROLL = 4 variants, compiled the first time a tile is cut short (see grid.wgsl).
    wide_kernels: Option<Kernels>,
    /// The tile's hit records, from the trace kernel to the shade kernel (device only).
    _hits: wgpu::Buffer,
    /// Timestamp queries, when the device has `TIMESTAMP_QUERY`.
    timer: Option<Timer>,
    pub(super) scene_group: wgpu::BindGroup,
    pub(super) frame_group: wgpu::BindGroup,
    pub(super) camera: wgpu::Buffer,
    pub(super) tile: wgpu::Buffer,
    pixels: wgpu::Buffer,
    staging: wgpu::Buffer,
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
}

impl GpuTracer {
    /// Uploads `scene` and `grid` (built from `scene`) to `device` and compiles the kernel.
    /// The device and queue are the caller's; the tracer keeps handles to them, nothing more.
    pub fn new(
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        scene: &Scene,
        grid: &Grid,
        options: GpuOptions,
    ) -> Result<GpuTracer> {
        GpuTracer::with_light_buffer(device, queue, scene, grid, None, options)
    }

    /// [`GpuTracer::new`] with a light buffer (built for `scene`'s lights): shadow rays then
    /// test only their direction's list, as `CpuTracer::with_light_buffer` does, and
    /// `options.light_buffer_cache` turns on the per-cell last-occluder cache.
    pub fn with_light_buffer(
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        scene: &Scene,
        grid: &Grid,
        light_buffer: Option<&LightBuffer>,
        options: GpuOptions,
    ) -> Result<GpuTracer> {
        let start = Instant::now();
        if options.tile_width == 0 || options.tile_height == 0 {
            return Err(Error::InvalidSetting("GPU tile size has a zero side".into()));
        }
        let area_lights = (options.light_samples > 0).then(|| AreaLights::from_scene(scene)).flatten();
        let area = area_lights.as_ref().map(|a| (a, options.light_samples));
        let heap = SceneHeap::new(scene, grid, light_buffer, options.indexed_triangles, area)?;
        let shift = SceneHeap::chunk_shift(&device.limits(), options.max_chunk_bytes);
        let tile_bytes = options.tile_width as u64 * options.tile_height as u64 * size_of::<GpuPixel>() as u64;
        if tile_bytes > device.limits().max_storage_buffer_binding_size {
            return Err(Error::InvalidSetting("GPU tile is larger than one storage binding".into()));
        }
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
                buffer_entry(1, wgpu::BufferBindingType::Uniform, size_of::<TileUniform>() as u64),
                buffer_entry(2, wgpu::BufferBindingType::Storage { read_only: false }, size_of::<GpuPixel>() as u64),
                buffer_entry(3, wgpu::BufferBindingType::Storage { read_only: false }, size_of::<GpuHit>() as u64),
            ],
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
        let tile = uniform("tile", size_of::<TileUniform>());
        let pixels = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("tile pixels"),
            size: tile_bytes,
            // COPY_DST: adaptive refinement uploads the pixels it accumulates onto.
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let staging = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("tile readback"),
            size: tile_bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let hits = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("tile hits"),
            size: options.tile_width as u64 * options.tile_height as u64 * size_of::<GpuHit>() as u64,
            usage: wgpu::BufferUsages::STORAGE,
            mapped_at_creation: false,
        });
        let frame_buffers = [camera.clone(), tile.clone(), pixels.clone(), hits.clone()];
        let frame_group = bind_all(device, "frame", &frame_layout, &frame_buffers);
        // An embedding application's device may lack timestamp queries: then nothing is timed.
        let timed = options.phase_timing && device.features().contains(wgpu::Features::TIMESTAMP_QUERY);
        let timer = timed.then(|| {
            let bytes = TIMED_SAMPLES as u64 * 4 * size_of::<u64>() as u64;
            let buffer = |label, usage| {
                device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size: bytes,
                    usage,
                    mapped_at_creation: false,
                })
            };
            Timer {
                queries: device.create_query_set(&wgpu::QuerySetDescriptor {
                    label: Some("trace and shade timestamps"),
                    ty: wgpu::QueryType::Timestamp,
                    count: TIMED_SAMPLES * 4,
                }),
                resolve: buffer("timestamp resolve", wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC),
                staging: buffer("timestamp readback", wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST),
                period_ns: queue.get_timestamp_period() as f64,
            }
        });
        let spec = Specialisation {
            has_lights: heap.has_lights || options.generic_lighting,
            has_normals: heap.has_normals,
            hashed: heap.hashed,
            mailbox: options.mailbox,
            light_buffer: heap.light_buffer_cells.is_some(),
            light_buffer_cache: options.light_buffer_cache,
            indexed_triangles: heap.indexed_triangles,
            has_area_lights: heap.has_area_lights,
            shift,
            chunks,
            loop_bounding: options.loop_bounding,
            unroll: 1,
        };
        let kernels = Kernels::compile(device, &[&scene_layout, &frame_layout], &spec);
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::Gpu(format!("cannot set up the GPU tracer: {e}")));
        }
        let mut tracer = GpuTracer {
            device: device.clone(),
            queue: queue.clone(),
            kernels,
            wide_kernels: None,
            _hits: hits,
            timings: GpuTimings { timestamps: timer.is_some(), ..GpuTimings::default() },
            timer,
            scene_group,
            frame_group,
            camera,
            tile,
            pixels,
            staging,
            options,
            heap: (heap.words.len() as u64 * 4, chunks),
            spec,
            scene_layout,
            frame_layout,
            texture_kernels: Vec::new(),
            area_light_triangles: area_lights.as_ref().map_or(0, |a| a.triangles.len()),
        };
        // Drivers compile lazily, lavapipe at the first dispatch: one 1x1 dispatch here puts
        // that cost in upload_ms instead of the first render. The zeroed camera gives a
        // non-finite ray, which ends at once.
        let mut warm_up = TileCosts::default();
        let split = tracer.timer.is_some();
        tracer.trace_tile(&tracer.kernels, split, [0, 0, 1, 1], &[CENTRE_SAMPLE], None, &mut warm_up)?;
        tracer.timings.upload_ms = start.elapsed().as_secs_f64() * 1e3;
        Ok(tracer)
    }

    /// The four-tests-per-iteration kernels, compiled on first use.
    fn wide_kernels(&mut self) -> Kernels {
        if let Some(k) = &self.wide_kernels {
            return k.clone();
        }
        let spec = Specialisation { unroll: 4, ..self.spec };
        let k = Kernels::compile(&self.device, &[&self.scene_layout, &self.frame_layout], &spec);
        self.wide_kernels = Some(k.clone());
        k
    }

    /// Emissive triangles sampled as the area light (`GpuOptions::light_samples`).
    pub fn area_light_triangles(&self) -> usize {
        self.area_light_triangles
    }

    /// Bytes of scene data uploaded and how many storage bindings they were split over.
    pub fn heap_layout(&self) -> (u64, u32) {
        self.heap
    }

    /// Upload and readback costs so far.
    pub fn timings(&self) -> GpuTimings {
        self.timings
    }

    /// Sets the camera (and sampling parameters) for the next dispatches; the scene stays as
    /// uploaded. [`render`](Self::render) calls this itself.
    pub fn set_camera(&self, frame: &CameraFrame, settings: &RenderSettings) {
        self.queue.write_buffer(&self.camera, 0, bytemuck::bytes_of(&CameraUniform::new(frame, settings)));
    }

    /// Renders an image exactly as [`CpuTracer::render`](crate::render::CpuTracer::render) does:
    /// same rays, same AOVs, same counters. `on_tile(pixels)` is called as each tile finishes.
    pub fn render(
        &mut self,
        frame: &CameraFrame,
        settings: &RenderSettings,
        on_tile: &dyn Fn(u64),
    ) -> Result<RenderOutput> {
        settings.validate()?;
        // The centre ray first (AOVs, or the color at spp 1), then the samples in order.
        let want_centre = settings.spp == 1 || settings.aovs.any();
        let mut samples: Vec<u32> = if want_centre { vec![CENTRE_SAMPLE] } else { Vec::new() };
        if settings.spp > 1 {
            samples.extend(0..settings.spp);
        }
        self.render_tiles(frame, settings, &samples, None, on_tile)
    }

    /// Renders only the pixels where `mask` is true (row-major), `settings.spp` samples each,
    /// color only; the others stay black: [`CpuTracer::render_masked`] on the GPU, the
    /// refinement pass of adaptive supersampling. Tiles without a masked pixel are not
    /// dispatched; within a tile, unmasked pixels are marked `SKIP_PIXEL` and left alone.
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
        if mask.len() != settings.width as usize * settings.height as usize || settings.spp < 2 {
            return Err(Error::InvalidSetting("a refinement mask needs one entry per pixel and spp >= 2".into()));
        }
        let samples: Vec<u32> = (0..settings.spp).collect();
        self.render_tiles(frame, &settings, &samples, Some(mask), on_tile)
    }

    /// The tile loop of both renders: `samples` per pixel, on every pixel or (with `mask`) on
    /// the masked ones only; tiles the driver's loop cap cut short are traced again 4-wide.
    fn render_tiles(
        &mut self,
        frame: &CameraFrame,
        settings: &RenderSettings,
        samples: &[u32],
        mask: Option<&[bool]>,
        on_tile: &dyn Fn(u64),
    ) -> Result<RenderOutput> {
        let start = Instant::now();
        self.set_camera(frame, settings);
        let (w, h) = (settings.width, settings.height);
        let mut out = RenderOutput::blank(settings);
        let (tw, th) = (self.options.tile_width, self.options.tile_height);
        let mut costs = TileCosts::default();
        let mut truncated = 0u64;
        self.timings.retraced_tiles = 0;
        // Truncation flags; SKIP_PIXEL is the host's own mark, not the driver's.
        let cut = |p: &GpuPixel| p.truncated & !SKIP_PIXEL != 0;
        for y0 in (0..h).step_by(th as usize) {
            for x0 in (0..w).step_by(tw as usize) {
                let (width, height) = (tw.min(w - x0), th.min(h - y0));
                let rect = [x0, y0, width, height];
                // With a mask: the tile's starting pixels, SKIP_PIXEL on those to leave alone.
                let initial: Option<Vec<GpuPixel>> = mask.map(|m| {
                    (0..width * height)
                        .map(|i| {
                            let marked = m[((y0 + i / width) * w + x0 + i % width) as usize];
                            let truncated = if marked { 0 } else { SKIP_PIXEL };
                            GpuPixel { truncated, ..bytemuck::Zeroable::zeroed() }
                        })
                        .collect()
                });
                let traced = match &initial {
                    Some(pixels) => pixels.iter().filter(|p| p.truncated == 0).count() as u64,
                    None => (width * height) as u64,
                };
                if traced == 0 {
                    continue;
                }
                let init = initial.as_deref();
                let split = self.timer.is_some();
                let mut pixels = self.trace_tile(&self.kernels, split, rect, samples, init, &mut costs)?;
                if pixels.iter().any(cut) {
                    // Cut short by the driver's loop cap: again with a quarter of the iterations,
                    // and as the trace/shade pair, each kernel with a budget of its own.
                    let wide = self.wide_kernels();
                    pixels = self.trace_tile(&wide, true, rect, samples, init, &mut costs)?;
                    self.timings.retraced_tiles += 1;
                }
                truncated += pixels.iter().filter(|p| cut(p)).count() as u64;
                merge_tile(&mut out, [x0, y0, width], &pixels, settings.spp);
                on_tile(traced);
            }
        }
        if truncated > 0 {
            return Err(Error::Gpu(format!(
                "{truncated} pixel(s) needed more loop iterations than the driver runs in one invocation \
                 (llvmpipe stops at 65535), so the image would be wrong; use a finer grid (--grid-density) \
                 or --cpu"
            )));
        }
        self.timings.readback_ms = costs.readback.as_secs_f64() * 1e3;
        out.render_ms = start.elapsed().as_secs_f64() * 1e3;
        // The kernels' GPU time (retraced tiles included): what the trace and shade passes took.
        out.split = self.timer.as_ref().map(|_| TraceShadeSplit {
            trace_ms: costs.trace_ns / 1e6,
            shade_ms: costs.shade_ns / 1e6,
            ..TraceShadeSplit::default()
        });
        Ok(out)
    }

    /// Dispatches one tile, one submit per sample (the tile uniform is rewritten in between)
    /// holding the fused pass or (`split`) a trace pass and a shade pass, then waits for it
    /// (bounded by the timeout) and returns its pixels; adds the passes' timestamps (when timed)
    /// and the readback time to `costs`.
    fn trace_tile(
        &self,
        kernels: &Kernels,
        split: bool,
        rect: [u32; 4],
        samples: &[u32],
        initial: Option<&[GpuPixel]>,
        costs: &mut TileCosts,
    ) -> Result<Vec<GpuPixel>> {
        let [x0, y0, width, height] = rect;
        let bytes = width as u64 * height as u64 * size_of::<GpuPixel>() as u64;
        if let Some(pixels) = initial {
            // Accumulate onto the given pixels (SKIP_PIXEL marks the ones to leave alone).
            self.queue.write_buffer(&self.pixels, 0, bytemuck::cast_slice(pixels));
        }
        // Samples whose timestamps wait in the query set (read back with the pixels).
        let mut pending = 0u32;
        for (i, &sample) in samples.iter().enumerate() {
            let first = (i == 0 && initial.is_none()) as u32;
            let tile = TileUniform { x0, y0, width, height, sample, first, _pad0: 0, _pad1: 0 };
            self.queue.write_buffer(&self.tile, 0, bytemuck::bytes_of(&tile));
            let mut encoder =
                self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("sample") });
            let slot = pending;
            // Split: the trace pass, then the shade pass, their timestamps (when timed) at
            // 4 slot + 0..2 and + 2..4. Else the fused pass alone.
            let pair = [("trace", &kernels.trace, 4 * slot), ("shade", &kernels.shade, 4 * slot + 2)];
            let fused = [("trace and shade", &kernels.fused, 0)];
            let passes: &[_] = if split { &pair } else { &fused };
            for &(label, kernel, query) in passes {
                let timestamp_writes = self.timer.as_ref().map(|t| wgpu::ComputePassTimestampWrites {
                    query_set: &t.queries,
                    beginning_of_pass_write_index: Some(query),
                    end_of_pass_write_index: Some(query + 1),
                });
                let mut pass =
                    encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(label), timestamp_writes });
                pass.set_pipeline(kernel);
                pass.set_bind_group(0, &self.scene_group, &[]);
                pass.set_bind_group(1, &self.frame_group, &[]);
                let (gx, gy) = workgroups(width, height);
                pass.dispatch_workgroups(gx, gy, 1);
            }
            let last = i + 1 == samples.len();
            if let Some(timer) = &self.timer {
                pending += 1;
                if pending == TIMED_SAMPLES || last {
                    encoder.resolve_query_set(&timer.queries, 0..4 * pending, &timer.resolve, 0);
                    encoder.copy_buffer_to_buffer(&timer.resolve, 0, &timer.staging, 0, Self::timestamp_bytes(pending));
                }
            }
            let index = self.queue.submit([encoder.finish()]);
            if let (Some(timer), true) = (&self.timer, pending == TIMED_SAMPLES && !last) {
                // The query set is full: read its timestamps before the next sample reuses it.
                let slice = timer.staging.slice(..Self::timestamp_bytes(pending));
                self.wait_mapped(&[slice], index, rect)?;
                Self::add_timestamps(timer, pending, costs)?;
                pending = 0;
            }
        }
        let mut encoder =
            self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("readback") });
        encoder.copy_buffer_to_buffer(&self.pixels, 0, &self.staging, 0, bytes);
        let index = self.queue.submit([encoder.finish()]);
        let slice = self.staging.slice(..bytes);
        let timed = self.timer.as_ref().filter(|_| pending > 0);
        let mut slices = vec![slice];
        slices.extend(timed.map(|t| t.staging.slice(..Self::timestamp_bytes(pending))));
        self.wait_mapped(&slices, index, rect)?;
        let copy_start = Instant::now();
        let view = slice.get_mapped_range().map_err(|e| Error::Gpu(format!("cannot read the tile back: {e}")))?;
        let pixels = bytemuck::pod_collect_to_vec::<u8, GpuPixel>(&view);
        drop(view);
        costs.readback += copy_start.elapsed();
        self.staging.unmap();
        if let Some(timer) = timed {
            Self::add_timestamps(timer, pending, costs)?;
        }
        Ok(pixels)
    }

    /// Bytes of the timestamps of `samples` samples (four u64 queries each).
    fn timestamp_bytes(samples: u32) -> u64 {
        samples as u64 * 4 * size_of::<u64>() as u64
    }

    /// Maps `slices` for reading once submission `index` is done; every wait is bounded by the
    /// timeout (`rect`: the tile, for the error message).
    fn wait_mapped(
        &self,
        slices: &[wgpu::BufferSlice<'_>],
        index: wgpu::SubmissionIndex,
        rect: [u32; 4],
    ) -> Result<()> {
        let [_, _, width, height] = rect;
        let (sender, receiver) = mpsc::channel();
        for slice in slices {
            let sender = sender.clone();
            slice.map_async(wgpu::MapMode::Read, move |r| {
                let _ = sender.send(r);
            });
        }
        let wait = wgpu::PollType::Wait { submission_index: Some(index), timeout: Some(self.options.timeout) };
        self.device.poll(wait).map_err(|e| match e {
            wgpu::PollError::Timeout => Error::Gpu(format!(
                "the GPU did not finish a {width}x{height} tile within {:.0} s (try smaller tiles or a faster adapter)",
                self.options.timeout.as_secs_f64()
            )),
            other => Error::Gpu(format!("waiting for the GPU failed: {other}")),
        })?;
        for _ in slices {
            match receiver.recv_timeout(self.options.timeout) {
                Ok(Ok(())) => {}
                Ok(Err(e)) => return Err(Error::Gpu(format!("cannot map the tile for reading: {e}"))),
                Err(_) => return Err(Error::Gpu("the tile readback never completed".into())),
            }
        }
        Ok(())
    }

    /// Adds the mapped timestamps of `samples` samples to `costs` and unmaps them: per sample,
    /// the trace pass's end minus its beginning, and the shade pass's.
    fn add_timestamps(timer: &Timer, samples: u32, costs: &mut TileCosts) -> Result<()> {
        let slice = timer.staging.slice(..Self::timestamp_bytes(samples));
        let view = slice.get_mapped_range().map_err(|e| Error::Gpu(format!("cannot read the timestamps: {e}")))?;
        let ticks = bytemuck::pod_collect_to_vec::<u8, u64>(&view);
        drop(view);
        timer.staging.unmap();
        for q in ticks.chunks_exact(4) {
            costs.trace_ns += q[1].saturating_sub(q[0]) as f64 * timer.period_ns;
            costs.shade_ns += q[3].saturating_sub(q[2]) as f64 * timer.period_ns;
        }
        Ok(())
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
