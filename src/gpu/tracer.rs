//! The GPU tracer: the scene and grid uploaded once to a caller's device, images rendered tile
//! by tile (one dispatch and one submit per tile and sample, so no single submission runs long
//! enough to trip a driver watchdog or to hang lavapipe, and every wait has a timeout) and read
//! back into the CPU path's [`RenderOutput`].

use std::sync::mpsc;
use std::time::{Duration, Instant};

use super::layout::{CameraUniform, GpuPixel, TileUniform, CENTRE_SAMPLE, SKIP_PIXEL};
use super::pipeline::{make_pipeline, workgroups, Specialisation};
use super::shaders;
use super::tiles::{bind_all, merge_tile};
use super::upload::{buffer_entry, scene_min_sizes, SceneHeap, HEAP_BINDINGS};
use crate::camera::CameraFrame;
use crate::error::{Error, Result};
use crate::grid::Grid;
use crate::light_buffer::LightBuffer;
use crate::render::area_lights::AreaLights;
use crate::render::{RenderOutput, RenderSettings};
use crate::scene::Scene;

/// How the GPU tracer compiles and schedules its work.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GpuOptions {
    /// Tile width in pixels (one dispatch each).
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
}

/// A scene ready to trace on a GPU.
pub struct GpuTracer {
    pub(super) device: wgpu::Device,
    pub(super) queue: wgpu::Queue,
    pipeline: wgpu::ComputePipeline,
    /// The TRI_UNROLL = 4 variant, compiled the first time a tile is cut short (see grid.wgsl).
    wide_pipeline: Option<wgpu::ComputePipeline>,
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
        let frame_group = bind_all(device, "frame", &frame_layout, &[camera.clone(), tile.clone(), pixels.clone()]);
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
        let source = shaders::render_source();
        let pipeline = make_pipeline(device, &[&scene_layout, &frame_layout], &spec, source, shaders::RENDER_ENTRY);
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::Gpu(format!("cannot set up the GPU tracer: {e}")));
        }
        let mut tracer = GpuTracer {
            device: device.clone(),
            queue: queue.clone(),
            pipeline,
            wide_pipeline: None,
            scene_group,
            frame_group,
            camera,
            tile,
            pixels,
            staging,
            options,
            timings: GpuTimings::default(),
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
        let mut warm_up = Duration::ZERO;
        tracer.trace_tile(&tracer.pipeline, [0, 0, 1, 1], &[CENTRE_SAMPLE], None, &mut warm_up)?;
        tracer.timings.upload_ms = start.elapsed().as_secs_f64() * 1e3;
        Ok(tracer)
    }

    /// The four-tests-per-iteration kernel, compiled on first use.
    fn wide_pipeline(&mut self) -> wgpu::ComputePipeline {
        if let Some(p) = &self.wide_pipeline {
            return p.clone();
        }
        let spec = Specialisation { unroll: 4, ..self.spec };
        let layouts = [&self.scene_layout, &self.frame_layout];
        let p = make_pipeline(&self.device, &layouts, &spec, shaders::render_source(), shaders::RENDER_ENTRY);
        self.wide_pipeline = Some(p.clone());
        p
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
        let mut readback = Duration::ZERO;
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
                let mut pixels = self.trace_tile(&self.pipeline, rect, samples, init, &mut readback)?;
                if pixels.iter().any(cut) {
                    // Cut short by the driver's loop cap: again with a quarter of the iterations.
                    let wide = self.wide_pipeline();
                    pixels = self.trace_tile(&wide, rect, samples, init, &mut readback)?;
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
        self.timings.readback_ms = readback.as_secs_f64() * 1e3;
        out.render_ms = start.elapsed().as_secs_f64() * 1e3;
        Ok(out)
    }

    /// Dispatches one tile, one submit per sample (the tile uniform is rewritten in between),
    /// then waits for it (bounded by the timeout) and returns its pixels.
    fn trace_tile(
        &self,
        pipeline: &wgpu::ComputePipeline,
        rect: [u32; 4],
        samples: &[u32],
        initial: Option<&[GpuPixel]>,
        readback: &mut Duration,
    ) -> Result<Vec<GpuPixel>> {
        let [x0, y0, width, height] = rect;
        let bytes = width as u64 * height as u64 * size_of::<GpuPixel>() as u64;
        if let Some(pixels) = initial {
            // Accumulate onto the given pixels (SKIP_PIXEL marks the ones to leave alone).
            self.queue.write_buffer(&self.pixels, 0, bytemuck::cast_slice(pixels));
        }
        for (i, &sample) in samples.iter().enumerate() {
            let first = (i == 0 && initial.is_none()) as u32;
            let tile = TileUniform { x0, y0, width, height, sample, first, _pad0: 0, _pad1: 0 };
            self.queue.write_buffer(&self.tile, 0, bytemuck::bytes_of(&tile));
            let mut encoder =
                self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("sample") });
            {
                let mut pass = encoder
                    .begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("trace"), timestamp_writes: None });
                pass.set_pipeline(pipeline);
                pass.set_bind_group(0, &self.scene_group, &[]);
                pass.set_bind_group(1, &self.frame_group, &[]);
                let (gx, gy) = workgroups(width, height);
                pass.dispatch_workgroups(gx, gy, 1);
            }
            self.queue.submit([encoder.finish()]);
        }
        let mut encoder =
            self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("readback") });
        encoder.copy_buffer_to_buffer(&self.pixels, 0, &self.staging, 0, bytes);
        let index = self.queue.submit([encoder.finish()]);
        let slice = self.staging.slice(..bytes);
        let (sender, receiver) = mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = sender.send(r);
        });
        let wait = wgpu::PollType::Wait { submission_index: Some(index), timeout: Some(self.options.timeout) };
        self.device.poll(wait).map_err(|e| match e {
            wgpu::PollError::Timeout => Error::Gpu(format!(
                "the GPU did not finish a {width}x{height} tile within {:.0} s (try smaller tiles or a faster adapter)",
                self.options.timeout.as_secs_f64()
            )),
            other => Error::Gpu(format!("waiting for the GPU failed: {other}")),
        })?;
        let mapped = match receiver.recv_timeout(self.options.timeout) {
            Ok(Ok(())) => {
                let copy_start = Instant::now();
                let view =
                    slice.get_mapped_range().map_err(|e| Error::Gpu(format!("cannot read the tile back: {e}")))?;
                let pixels = bytemuck::pod_collect_to_vec::<u8, GpuPixel>(&view);
                drop(view);
                *readback += copy_start.elapsed();
                pixels
            }
            Ok(Err(e)) => return Err(Error::Gpu(format!("cannot map the tile for reading: {e}"))),
            Err(_) => return Err(Error::Gpu("the tile readback never completed".into())),
        };
        self.staging.unmap();
        Ok(mapped)
    }
}

impl crate::render::adaptive::SampleRenderer for GpuTracer {
    fn render_all(&mut self, frame: &CameraFrame, settings: &RenderSettings) -> Result<RenderOutput> {
        self.render(frame, settings, &|_| {})
    }

    fn render_masked(&mut self, frame: &CameraFrame, settings: &RenderSettings, mask: &[bool]) -> Result<RenderOutput> {
        GpuTracer::render_masked(self, frame, settings, mask, &|_| {})
    }
}
