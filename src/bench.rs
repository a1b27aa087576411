//! `gridtrace bench`: runs a sweep of scenes x backends x settings described in a JSON file
//! (`benches/sweep-quick.json`, `benches/sweep-full.json`), each configuration with a warm-up
//! and several timed repetitions, and reports the median and spread of the render time, the
//! shadow-ray time alone (the render minus the same render without lights), rays per second
//! by kind, cells and tests per ray, and memory. Benchmarks are not tests: nothing asserts a time.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::gpu::{GpuContext, GpuOptions, GpuTracer};
use crate::grid::{Grid, GridOptions, Storage, DEFAULT_DENSITY};
use crate::light_buffer::{LightBuffer, LightBufferOptions};
use crate::render::{CpuTracer, RenderOutput, RenderSettings};
use crate::scene::{self, LoadOptions, Scene};

/// One point of a sweep: which scene, which backend, which settings.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct BenchConfig {
    /// Short label for tables.
    pub name: String,
    /// `cpu` or `gpu`.
    #[serde(default = "default_backend")]
    pub backend: String,
    /// Grid density lambda.
    #[serde(default = "default_density")]
    pub grid_density: f32,
    /// `dense` or `hashed`.
    #[serde(default = "default_storage")]
    pub grid_storage: String,
    /// Per-ray mailbox; absent: the backend's default (on for the CPU, off for the GPU, where
    /// it measured slower on lavapipe).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mailbox: Option<bool>,
    /// Light-buffer resolution, 0 for off.
    #[serde(default)]
    pub light_buffer: u32,
    /// Samples per pixel.
    #[serde(default = "default_spp")]
    pub spp: u32,
}

fn default_backend() -> String {
    "cpu".into()
}
fn default_density() -> f32 {
    DEFAULT_DENSITY
}
fn default_storage() -> String {
    "dense".into()
}
fn default_spp() -> u32 {
    1
}

/// A sweep file: scenes (paths relative to the file, or `../shared/models/...` style), image
/// size, repetitions and the configurations to run on every scene.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sweep {
    /// Scene files, each a path or `{"path": ..., "width": W, "height": H}` to render that
    /// scene at its own size; missing files are skipped with a note (shared models may be absent).
    pub scenes: Vec<SceneEntry>,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Timed repetitions per configuration (after one warm-up).
    pub repetitions: usize,
    /// Configurations.
    pub configs: Vec<BenchConfig>,
}

/// A scene of a sweep, optionally with its own image size.
#[derive(Clone, Debug, Deserialize)]
#[serde(untagged)]
pub enum SceneEntry {
    /// Just the file, at the sweep's size.
    Path(PathBuf),
    /// The file at its own size (slow scenes, like the teapot in a stadium, render smaller).
    Sized {
        /// The file.
        path: PathBuf,
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
    },
}

impl SceneEntry {
    /// The scene file.
    pub fn path(&self) -> &Path {
        match self {
            SceneEntry::Path(p) | SceneEntry::Sized { path: p, .. } => p,
        }
    }

    /// This scene's image size in `sweep`.
    pub fn size(&self, sweep: &Sweep) -> (u32, u32) {
        match self {
            SceneEntry::Path(_) => (sweep.width, sweep.height),
            SceneEntry::Sized { width, height, .. } => (*width, *height),
        }
    }
}

impl Sweep {
    /// Reads a sweep file; scene paths are resolved against the file's directory.
    pub fn load(path: &Path) -> Result<Sweep> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::InvalidSetting(format!("cannot read sweep {}: {e}", path.display())))?;
        let mut sweep: Sweep = serde_json::from_str(&text)
            .map_err(|e| Error::InvalidSetting(format!("invalid sweep {}: {e}", path.display())))?;
        let base = path.parent().unwrap_or(Path::new("."));
        for entry in &mut sweep.scenes {
            match entry {
                SceneEntry::Path(p) | SceneEntry::Sized { path: p, .. } => *p = base.join(&*p),
            }
        }
        if sweep.repetitions == 0 || sweep.configs.is_empty() {
            return Err(Error::InvalidSetting(format!("sweep {} needs repetitions and configs", path.display())));
        }
        Ok(sweep)
    }
}

/// What one configuration measured.
#[derive(Clone, Debug, Serialize)]
pub struct BenchResult {
    /// Scene file name.
    pub scene: String,
    /// Triangles in the scene.
    pub triangles: usize,
    /// The configuration.
    pub config: BenchConfig,
    /// GPU adapter, for GPU runs.
    pub adapter: Option<String>,
    /// Image size.
    pub width: u32,
    /// Image size.
    pub height: u32,
    /// Grid build time.
    pub build_ms: f64,
    /// Light-buffer build time, when used.
    pub light_buffer_build_ms: Option<f64>,
    /// Median render time over the repetitions.
    pub render_ms_median: f64,
    /// Fastest repetition.
    pub render_ms_min: f64,
    /// Slowest repetition.
    pub render_ms_max: f64,
    /// Median render time of the same view without lights (primary rays only).
    pub primary_only_ms_median: f64,
    /// Render minus primary-only: the time shadow rays (and their shading) cost.
    pub shadow_ms: f64,
    /// Primary rays per second (millions), from the primary-only render.
    pub primary_mrays_per_s: f64,
    /// Shadow rays per second (millions), from `shadow_ms`.
    pub shadow_mrays_per_s: f64,
    /// Cells visited per primary ray.
    pub primary_cells_per_ray: f64,
    /// Triangle tests per primary ray.
    pub primary_tests_per_ray: f64,
    /// Cells (light-buffer lookups) per shadow ray.
    pub shadow_cells_per_ray: f64,
    /// Triangle tests per shadow ray.
    pub shadow_tests_per_ray: f64,
    /// Bytes of the grid.
    pub grid_bytes: u64,
    /// Bytes of the light buffer.
    pub light_buffer_bytes: u64,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// A scene as the CLI prepares it: its first camera (or the default) and a default light
/// when it has none.
pub fn prepare_view(scene: &mut Scene, grid: &Grid) -> Camera {
    let camera = scene.cameras.first().copied().unwrap_or_else(|| scene.default_camera());
    if scene.lights.is_empty() {
        let probe = CpuTracer::new(scene, grid);
        let light = scene.default_light(&camera, |a, b| probe.segment_clear(a, b));
        scene.lights.push(light);
    }
    camera
}

/// Runs one configuration on one scene.
pub fn run_config(
    entry: &SceneEntry,
    sweep: &Sweep,
    config: &BenchConfig,
    gpu: Option<&GpuContext>,
) -> Result<BenchResult> {
    let path = entry.path();
    let (width, height) = entry.size(sweep);
    let mut scene = scene::load(path, &LoadOptions::default())?;
    let storage = match config.grid_storage.as_str() {
        "dense" => Storage::Dense,
        "hashed" => Storage::Hashed,
        other => return Err(Error::InvalidSetting(format!("unknown grid_storage {other}"))),
    };
    let grid = Grid::build(&scene, &GridOptions { density: config.grid_density, storage, ..Default::default() })?;
    let camera = prepare_view(&mut scene, &grid);
    let settings = RenderSettings { width, height, spp: config.spp, ..Default::default() };
    settings.validate()?;
    let frame = camera.frame(settings.width, settings.height)?;
    let light_buffer = (config.light_buffer > 0).then(|| {
        let tris: Vec<_> = (0..scene.triangle_count() as u32).map(|i| scene.triangle(i)).collect();
        LightBuffer::build(&scene, &tris, &LightBufferOptions { resolution: config.light_buffer, ..Default::default() })
    });
    let mut dark = scene.clone();
    dark.lights.clear();
    // Times `render` once for warm-up and `repetitions` times; returns the times and last output.
    let timed = |render: &mut dyn FnMut() -> Result<RenderOutput>| -> Result<(Vec<f64>, RenderOutput)> {
        let mut out = render()?;
        let mut times = Vec::new();
        for _ in 0..sweep.repetitions {
            let start = Instant::now();
            out = render()?;
            times.push(start.elapsed().as_secs_f64() * 1e3);
        }
        Ok((times, out))
    };
    let (lit, dark_times, adapter) = match (config.backend.as_str(), gpu) {
        ("cpu", _) => {
            let mailbox = config.mailbox.unwrap_or(true);
            let tracer =
                CpuTracer::new(&scene, &grid).with_mailbox(mailbox).with_light_buffer(light_buffer.as_ref(), false);
            let dark_tracer = CpuTracer::new(&dark, &grid).with_mailbox(mailbox);
            let lit = timed(&mut || Ok(tracer.render(&frame, &settings, &|_| {})))?;
            let dark_times = timed(&mut || Ok(dark_tracer.render(&frame, &settings, &|_| {})))?;
            (lit, dark_times, None)
        }
        ("gpu", Some(ctx)) => {
            let defaults = GpuOptions::default();
            let options = GpuOptions { mailbox: config.mailbox.unwrap_or(defaults.mailbox), ..defaults };
            let lb = light_buffer.as_ref();
            let mut t = GpuTracer::with_light_buffer(&ctx.device, &ctx.queue, &scene, &grid, lb, options)?;
            let mut td = GpuTracer::new(&ctx.device, &ctx.queue, &dark, &grid, options)?;
            let lit = timed(&mut || t.render(&frame, &settings, &|_| {}))?;
            let dark_times = timed(&mut || td.render(&frame, &settings, &|_| {}))?;
            (lit, dark_times, Some(ctx.describe()))
        }
        ("gpu", None) => return Err(Error::NotYet("no GPU adapter for a gpu configuration".into())),
        (other, _) => return Err(Error::InvalidSetting(format!("unknown backend {other}"))),
    };
    let ((times, out), (dark_times, dark_out)) = (lit, dark_times);
    let render_ms_median = median(times.clone());
    let primary_only_ms_median = median(dark_times);
    let shadow_ms = (render_ms_median - primary_only_ms_median).max(0.0);
    let per = |x: u64, n: u64| if n == 0 { 0.0 } else { x as f64 / n as f64 };
    let rate = |rays: u64, ms: f64| if ms > 0.0 { rays as f64 / (ms * 1e3) } else { 0.0 };
    Ok(BenchResult {
        scene: path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
        triangles: scene.triangle_count(),
        config: config.clone(),
        adapter,
        width: settings.width,
        height: settings.height,
        build_ms: grid.info.build_ms,
        light_buffer_build_ms: light_buffer.as_ref().map(|b| b.build_ms),
        render_ms_median,
        render_ms_min: times.iter().copied().fold(f64::MAX, f64::min),
        render_ms_max: times.iter().copied().fold(0.0, f64::max),
        primary_only_ms_median,
        shadow_ms,
        primary_mrays_per_s: rate(dark_out.primary.rays, primary_only_ms_median),
        shadow_mrays_per_s: rate(out.shadow.rays, shadow_ms),
        primary_cells_per_ray: per(out.primary.cells, out.primary.rays),
        primary_tests_per_ray: per(out.primary.tests, out.primary.rays),
        shadow_cells_per_ray: per(out.shadow.cells, out.shadow.rays),
        shadow_tests_per_ray: per(out.shadow.tests, out.shadow.rays),
        grid_bytes: grid.memory_bytes(),
        light_buffer_bytes: light_buffer.as_ref().map_or(0, |b| b.memory_bytes()),
    })
}

/// One markdown table row for a result.
pub fn table_row(r: &BenchResult) -> String {
    format!(
        "| {} | {} | {} | {:.1} ({:.1}-{:.1}) | {:.1} | {:.2} | {:.2} | {:.1} / {:.1} | {:.1} / {:.1} | {:.2} |",
        r.scene,
        r.config.name,
        r.config.backend,
        r.render_ms_median,
        r.render_ms_min,
        r.render_ms_max,
        r.shadow_ms,
        r.primary_mrays_per_s,
        r.shadow_mrays_per_s,
        r.primary_cells_per_ray,
        r.primary_tests_per_ray,
        r.shadow_cells_per_ray,
        r.shadow_tests_per_ray,
        (r.grid_bytes + r.light_buffer_bytes) as f64 / (1 << 20) as f64,
    )
}

/// The header matching [`table_row`].
pub const TABLE_HEADER: &str = "| scene | config | backend | render ms median (min-max) | shadow ms | primary Mrays/s | shadow Mrays/s | primary cells / tests per ray | shadow cells / tests per ray | memory MiB |\n| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |";
