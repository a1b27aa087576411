//! One render, start to finish: "render this file with these settings". A [`RenderJob`] checks
//! its settings (and its output paths) before any work, loads the scene, fills in the default
//! camera and light where the scene has none, builds the acceleration structure and the light
//! buffer, renders on the chosen backend (adaptively where asked), writes the outputs (all or
//! none) and reports what it cost. The `gridtrace render` command is a thin caller of it, as
//! is any application or binding that wants the same render.
//!
//! ```no_run
//! use gridtrace::job::{JobSettings, Outputs, RenderJob};
//! let settings = JobSettings { width: Some(320), spp: 4, stats: true, ..JobSettings::default() };
//! let job = RenderJob::new("scenes/cornell-box.gltf", settings).with_outputs(Outputs::image("c.png"));
//! let rendered = job.run(&|event| eprintln!("{event:?}"))?;
//! println!("{} x {} px, stats {}", rendered.image.width, rendered.image.height, rendered.stats.unwrap());
//! # Ok::<(), gridtrace::Error>(())
//! ```
//!
//! Progress, warnings and notes arrive as [`Event`]s through the callback; nothing is printed.
//! Errors are the library's [`Error`](crate::Error), with the same one-line messages the CLI
//! prints.

pub mod frames;
mod prepare;
mod report;
pub mod shutter;
pub mod tiles;
mod trace;

use std::path::PathBuf;

pub use prepare::Prepared;

use crate::camera::CameraOverrides;
use crate::error::Result;
use crate::gpu::GpuContext;
use crate::grid::GridOptions;
use crate::light_buffer::LightBufferOptions;
use crate::render::{AovSet, RenderOutput};
use crate::scene::LoadOptions;
use crate::two_level::TwoLevelOptions;

/// Which tracer renders the job.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Backend {
    /// The CPU tracer (f32, packets, the two-level grid by default).
    #[default]
    Cpu,
    /// WGSL compute shaders through wgpu, on a device of the job's own.
    Gpu,
    /// The f64 ground truth on the CPU, for error metrics.
    Reference,
}

impl Backend {
    /// The name `--stats` reports.
    pub fn name(self) -> &'static str {
        match self {
            Backend::Cpu => "cpu",
            Backend::Gpu => "gpu",
            Backend::Reference => "reference",
        }
    }
}

/// Which acceleration structure to build.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum AccelChoice {
    /// The two-level grid on the CPU, the uniform grid for the GPU and the reference.
    #[default]
    Auto,
    /// The uniform grid.
    Grid,
    /// The two-level grid (a top grid whose non-empty cells hold their own grids).
    TwoLevel,
}

/// Everything a render can be asked to do, as `gridtrace render`'s flags do (docs/cli.md);
/// `Default` is the command without flags.
#[derive(Clone, Debug)]
pub struct JobSettings {
    /// The tracer.
    pub backend: Backend,
    /// With [`Backend::Gpu`]: the first adapter whose name contains this (case-insensitive).
    pub adapter: Option<String>,
    /// Image width; `None` follows the height and the camera's aspect ratio (640 when both are
    /// `None`).
    pub width: Option<u32>,
    /// Image height; `None` follows the width and the camera's aspect ratio (4:3 without one).
    pub height: Option<u32>,
    /// The scene's camera N; `None`: its first, or a camera framing the scene's box.
    pub camera: Option<usize>,
    /// Eye, target, up and field of view over the chosen camera, in world coordinates.
    pub overrides: CameraOverrides,
    /// Samples per pixel; 1 traces the pixel centre (the reference then takes 64).
    pub spp: u32,
    /// Seed of the sample jitter.
    pub seed: u64,
    /// Adaptive supersampling's threshold (needs `spp` >= 4).
    pub adaptive: Option<f32>,
    /// Area-light shadow rays per shaded point; 0: emitters only glow.
    pub light_samples: u32,
    /// The ray tree's depth: secondary rays per camera sample below mirrors and glass.
    pub max_depth: u32,
    /// Indirect light: most diffuse bounces per camera sample (path tracing); 0: direct light.
    pub bounces: u32,
    /// Glossy rays: continuations of a path at its first glossy hit (one at deeper ones); 0:
    /// glossy materials lit directly only.
    pub glossy_samples: u32,
    /// The thin lens's diameter in scene units; 0: the pinhole camera.
    pub aperture: f32,
    /// The distance in focus along the view direction; `None`: where the ray through the image
    /// centre first hits the scene (the distance to the camera's target if it hits nothing).
    pub focus_distance: Option<f32>,
    /// The acceleration structure.
    pub accel: AccelChoice,
    /// The uniform grid's settings.
    pub grid: GridOptions,
    /// The two-level grid's settings.
    pub two_level: TwoLevelOptions,
    /// The per-ray mailbox; `None`: on for the CPU, the GPU's default for the GPU.
    pub mailbox: Option<bool>,
    /// Trace primary and point-light shadow rays as packets; `None`: on for the CPU, the GPU's
    /// default (off) for the GPU.
    pub packets: Option<bool>,
    /// Shadow rays through a light buffer; `None`: the grid's any-hit.
    pub light_buffer: Option<LightBufferOptions>,
    /// Try each light-buffer cell's last occluder first.
    pub light_buffer_cache: bool,
    /// AOVs to fill besides those [`Outputs`] names.
    pub aovs: AovSet,
    /// Collect `--stats` (docs/stats.md): on the GPU this also times the trace/shade kernels
    /// apart and keeps the counters, which cost a little.
    pub stats: bool,
    /// How the scene file is read (by default only from inside its folder: `gridtrace` itself
    /// reads anywhere unless `--confine-reads`), and the instant it is posed at (`load.time`,
    /// also the shutter's opening).
    pub load: LoadOptions,
    /// Motion blur: seconds the shutter stays open from `load.time` (0: one instant).
    pub shutter: f32,
    /// Time samples over the shutter; `None`: [`shutter::default_samples`] of the spp.
    pub shutter_samples: Option<u32>,
    /// Render one strip of the image (`--tile i/n`); `None`: all of it.
    pub tile: Option<tiles::Tile>,
    /// For the tests: make the GPU reject a command, to check that this ends in one error.
    #[doc(hidden)]
    pub gpu_fault_for_test: bool,
}

impl Default for JobSettings {
    fn default() -> Self {
        JobSettings {
            backend: Backend::Cpu,
            adapter: None,
            width: None,
            height: None,
            camera: None,
            overrides: CameraOverrides::default(),
            spp: 1,
            seed: 0x5eed,
            adaptive: None,
            light_samples: 0,
            bounces: crate::render::ray_tree::DEFAULT_BOUNCES,
            glossy_samples: crate::render::ray_tree::DEFAULT_GLOSSY_SAMPLES,
            aperture: 0.0,
            focus_distance: None,
            max_depth: crate::render::ray_tree::DEFAULT_MAX_DEPTH,
            accel: AccelChoice::Auto,
            grid: GridOptions::default(),
            two_level: TwoLevelOptions::default(),
            mailbox: None,
            packets: None,
            light_buffer: None,
            light_buffer_cache: false,
            aovs: AovSet::default(),
            stats: false,
            load: LoadOptions::default(),
            shutter: 0.0,
            shutter_samples: None,
            tile: None,
            gpu_fault_for_test: false,
        }
    }
}

/// An arbitrary output variable written beside the image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AovKind {
    /// Hit distance along the unit primary direction.
    Depth,
    /// Triangle index as a float.
    Prim,
    /// Lit fraction of the first hit.
    Visibility,
}

/// The files a job writes: all of them in full, or none.
#[derive(Clone, Debug)]
pub struct Outputs {
    /// The image: `.png` (8-bit sRGB), `.exr` or `.pfm` (linear).
    pub image: PathBuf,
    /// AOVs, each to a `.pfm` or `.exr`.
    pub aovs: Vec<(AovKind, PathBuf)>,
    /// Stops of exposure applied to a PNG (linear files are written unscaled).
    pub exposure: f32,
}

impl Outputs {
    /// Just the image, unscaled.
    pub fn image(path: impl Into<PathBuf>) -> Outputs {
        Outputs { image: path.into(), aovs: Vec::new(), exposure: 0.0 }
    }
}

/// What a job tells its caller while it runs.
#[derive(Clone, Copy, Debug)]
pub enum Event<'a> {
    /// Something of the input was ignored or left out (the CLI prints `warning: ...`).
    Warning(&'a str),
    /// A default was filled in: a camera or a light (the CLI prints `note: ...`).
    Note(&'a str),
    /// The GPU adapter and driver the job renders on.
    Adapter(&'a str),
    /// Rendering starts: this many units of progress (pixels, twice over when adaptive) follow.
    Start {
        /// Units of progress in all.
        total: u64,
    },
    /// This many more units are done.
    Progress(u64),
    /// Rendering has ended (before the outputs are written).
    Finish,
}

/// A finished job.
#[derive(Clone, Debug)]
pub struct Rendered {
    /// The image and its AOVs, unscaled, with the render's counters.
    pub image: RenderOutput,
    /// The `--stats` object (docs/stats.md), when [`JobSettings::stats`] asked for it.
    pub stats: Option<serde_json::Value>,
}

/// A scene file, the settings to render it with, and optionally the files to write.
#[derive(Clone, Debug)]
pub struct RenderJob {
    /// The `.gltf` or `.glb` file.
    pub scene: PathBuf,
    /// How to render it.
    pub settings: JobSettings,
    /// Where to write the result; `None` keeps it in memory only.
    pub outputs: Option<Outputs>,
}

impl RenderJob {
    /// A job that renders `scene` with `settings` and keeps the result in memory.
    pub fn new(scene: impl Into<PathBuf>, settings: JobSettings) -> RenderJob {
        RenderJob { scene: scene.into(), settings, outputs: None }
    }

    /// The same job, writing `outputs` too.
    pub fn with_outputs(self, outputs: Outputs) -> RenderJob {
        RenderJob { outputs: Some(outputs), ..self }
    }

    /// Runs the job: every setting and output path is checked before the scene is read, and
    /// an output is written only once all of them are rendered. `on_event` hears progress,
    /// warnings and notes (from several threads).
    pub fn run(&self, on_event: &(dyn Fn(Event<'_>) + Sync)) -> Result<Rendered> {
        let mut settings = self.settings.clone();
        if let Some(outputs) = &self.outputs {
            for (kind, _) in &outputs.aovs {
                match kind {
                    AovKind::Depth => settings.aovs.depth = true,
                    AovKind::Prim => settings.aovs.prim = true,
                    AovKind::Visibility => settings.aovs.visibility = true,
                }
            }
        }
        let checked = prepare::check(&settings, self.outputs.as_ref())?;
        let ctx = match settings.backend {
            Backend::Gpu => {
                let ctx = GpuContext::new(settings.adapter.as_deref())?;
                on_event(Event::Adapter(&ctx.describe()));
                Some(ctx)
            }
            _ => None,
        };
        let (prepared, traced, temporal) = if settings.shutter > 0.0 {
            let count = shutter::sample_count(&settings, checked.settings.spp);
            let mut started = false;
            let (p, image, traced, temporal) = shutter::render(
                &settings,
                checked,
                on_event,
                |job, checked, on_event| Prepared::load(&self.scene, job, checked, on_event),
                |p, job| {
                    if !started {
                        // Each time sample reports its pixels: all of them make the whole.
                        on_event(Event::Start { total: count as u64 * trace::progress_total(job, &p.settings) });
                        started = true;
                    }
                    let traced = trace::trace(p, job, ctx.as_ref(), on_event)?;
                    Ok((traced.image.clone(), traced))
                },
            )?;
            (p, trace::Traced { image, ..traced }, Some(temporal))
        } else {
            let prepared = Prepared::load(&self.scene, &settings, checked, on_event)?;
            on_event(Event::Start { total: trace::progress_total(&settings, &prepared.settings) });
            let traced = trace::trace(&prepared, &settings, ctx.as_ref(), on_event)?;
            (prepared, traced, None)
        };
        on_event(Event::Finish);
        let write_ms = match &self.outputs {
            Some(outputs) => report::write(outputs, &traced.image)?,
            None => 0.0,
        };
        let stats = settings.stats.then(|| {
            let mut stats = report::stats(&prepared, &settings, &traced, write_ms);
            if let Some(temporal) = &temporal {
                stats["temporal"] = serde_json::to_value(temporal).unwrap_or_default();
                // The sampling factor the lecture's cost model names.
                if let Some(factors) = stats["factors"].as_array_mut() {
                    factors.push("temporal".into());
                }
                stats["spp"] = settings.spp.into();
            }
            stats
        });
        Ok(Rendered { image: traced.image, stats })
    }
}
