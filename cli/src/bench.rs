//! `gridtrace bench`: runs a sweep of scenes x backends x settings described in a JSON file
//! (`benches/sweep-quick.json`, `benches/sweep-full.json`), each configuration with a warm-up
//! and several timed repetitions, and reports the median and spread of the render time, the
//! shadow-ray time alone (the render minus the same render without lights), rays per second
//! by kind, cells and tests per ray, memory, and the image's error (RMSE, PSNR, FLIP) against a
//! reference render of the scene. Optional scaling series measure render time against triangle
//! count (generated height fields) and against pixel count. Benchmarks are not tests: nothing
//! asserts a time.
//!
//! Data flows one way: a [`Sweep`] is run into [`BenchResult`]s, which [`crate::plot`] draws.

use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::Vec3;
use serde::{Deserialize, Serialize};

use crate::metrics;
use gridtrace::accel::{AccelKind, AccelOptions, Structure};
use gridtrace::camera::{Camera, CameraOverrides};
use gridtrace::error::{Error, Result};
use gridtrace::gpu::{GpuContext, GpuOptions, GpuTracer};
use gridtrace::grid::{Grid, GridOptions, Storage, DEFAULT_DENSITY};
use gridtrace::job::shutter::{self, MAX_SHUTTER_SAMPLES};
use gridtrace::light_buffer::{LightBuffer, LightBufferOptions};
use gridtrace::render::{
    adaptive, CpuTracer, ReferenceTracer, RenderOutput, RenderSettings, TraceShadeSplit, MAX_LIGHT_SAMPLES, MAX_SPP,
    REFERENCE_SPP,
};
use gridtrace::scene::{self, procedural, LoadOptions, Scene};
use gridtrace::two_level::TwoLevelOptions;

/// What the reference images are, in words (also in every JSON line that has error metrics):
/// the f64 reference renderer ([`ReferenceTracer`], `render --reference`) at a high sample
/// count, so the error measured is a configuration's sampling (anti-aliasing) error plus its
/// f32 and backend differences.
pub const REFERENCE_KIND: &str = "f64 CPU reference renderer (render --reference) at reference_spp samples per pixel";

/// Default samples per pixel of the reference images (as `render --reference`).
pub const DEFAULT_REFERENCE_SPP: u32 = REFERENCE_SPP;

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
    /// Packets of coherent rays (beam tracing); absent: the backend's default (on for the CPU,
    /// off for the GPU).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub packets: Option<bool>,
    /// Light-buffer resolution, 0 for off.
    #[serde(default)]
    pub light_buffer: u32,
    /// Samples per pixel (with `adaptive`, the most a pixel gets).
    #[serde(default = "default_spp")]
    pub spp: u32,
    /// Adaptive supersampling threshold (`render --adaptive`); absent: uniform sampling.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptive: Option<f32>,
    /// Shadow rays per shaded point towards the emissive triangles (`render --light-samples`);
    /// such rows are measured against a reference that samples the area light too.
    #[serde(default)]
    pub light_samples: u32,
    /// Acceleration structure, `grid` or `two-level` (`render --accel`); absent: the backend's
    /// default (two-level on either). `grid_density` and `grid_storage`
    /// apply to the uniform grid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub accel: Option<String>,
    /// Diffuse bounces, path traced (`render --bounces`); such rows are measured against a
    /// reference that follows as many.
    #[serde(default)]
    pub bounces: u32,
    /// Thin-lens diameter (`render --aperture`; 0: a pinhole); needs `focus_distance`. Such rows
    /// are measured against a reference through the same lens.
    #[serde(default)]
    pub aperture: f32,
    /// Distance the lens focuses at, in scene units (`render --focus-distance`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub focus_distance: Option<f32>,
    /// The recursive ray tree's depth (`render --max-depth`: secondary rays per camera sample
    /// below mirrors and glass; 0: none); absent: the render's default. Such rows are
    /// measured against a reference of the same depth.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_depth: Option<u32>,
    /// The instant the scene is posed at, seconds on its animations' timeline (`render --time`;
    /// also the shutter's opening); absent: the nodes' own transforms. A configuration with a
    /// time or a shutter moves: see [`PreparedScene::time_samples`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time: Option<f32>,
    /// Motion blur: seconds the shutter stays open from `time` (`render --shutter`; 0: one
    /// instant). Such rows are measured against a reference over the same shutter.
    #[serde(default)]
    pub shutter: f32,
    /// Time samples over the shutter (`render --shutter-samples`); absent: the render's
    /// default for the configuration's spp.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shutter_samples: Option<u32>,
    /// Read the scene's textures (`render --textures`, default on); off, the scene is read
    /// again with its materials' factors only, and measured against the reference with
    /// textures, so its error includes what the textures add.
    #[serde(default = "default_textures")]
    pub textures: bool,
    /// Glossy continuations at a path's first glossy hit (`render --glossy-samples`; 0: glossy
    /// materials lit directly only). Every reference models glossy rays
    /// ([`REFERENCE_GLOSSY_SAMPLES`]).
    #[serde(default = "default_glossy_samples")]
    pub glossy_samples: u32,
    /// The scenes this configuration runs on: those whose entry names the same `group`
    /// (absent: the entries without one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub group: Option<String>,
}

/// What a configuration's reference image must model besides the scene's point lights: area
/// lights (sampled [`REFERENCE_LIGHT_SAMPLES`] times), diffuse bounces and a thin lens.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferenceModel {
    /// Area-light samples per shaded point (0: emissive triangles only glow).
    pub light_samples: u32,
    /// Diffuse bounces.
    pub bounces: u32,
    /// Aperture and focus distance (aperture 0: a pinhole).
    pub lens: (f32, f32),
    /// A moving configuration's instant (the shutter's opening) and shutter; `None`: the
    /// scene as loaded.
    pub motion: Option<(f32, f32)>,
    /// The ray tree's depth.
    pub max_depth: u32,
}

/// Largest generated height field of a triangle-scaling series.
pub const MAX_SCALING_TRIANGLES: usize = 1 << 26;

/// Most timed repetitions a sweep may ask for.
pub const MAX_REPETITIONS: usize = 1000;

impl BenchConfig {
    /// Refuses settings no backend can run: an unknown backend or storage, a density, sample
    /// count or light-sample count out of range, a bad adaptive threshold.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if !["cpu", "gpu"].contains(&self.backend.as_str()) {
            return Err(format!("unknown backend {} (cpu or gpu)", self.backend));
        }
        if let Some(a) = self.accel.as_deref().filter(|a| !["grid", "two-level"].contains(a)) {
            return Err(format!("unknown accel {a} (grid or two-level)"));
        }
        if !["dense", "hashed"].contains(&self.grid_storage.as_str()) {
            return Err(format!("unknown grid_storage {} (dense or hashed)", self.grid_storage));
        }
        if !(self.grid_density > 0.0 && self.grid_density.is_finite()) {
            return Err(format!("grid_density {} must be a number above 0", self.grid_density));
        }
        if self.spp == 0 || self.spp > MAX_SPP {
            return Err(format!("spp {} must be between 1 and {MAX_SPP}", self.spp));
        }
        if let Some(depth) = self.max_depth.filter(|&d| d > gridtrace::render::ray_tree::MAX_DEPTH) {
            return Err(format!("max_depth {depth} must be at most {}", gridtrace::render::ray_tree::MAX_DEPTH));
        }
        if self.bounces > gridtrace::render::ray_tree::MAX_BOUNCES {
            return Err(format!(
                "bounces {} must be at most {}",
                self.bounces,
                gridtrace::render::ray_tree::MAX_BOUNCES
            ));
        }
        if self.glossy_samples > gridtrace::render::ray_tree::MAX_GLOSSY_SAMPLES {
            return Err(format!(
                "glossy_samples {} must be at most {}",
                self.glossy_samples,
                gridtrace::render::ray_tree::MAX_GLOSSY_SAMPLES
            ));
        }
        if self.aperture != 0.0 && self.focus_distance.is_none() {
            return Err(format!("aperture {} needs a focus_distance", self.aperture));
        }
        gridtrace::camera::ThinLens::new(self.aperture, self.focus_distance.unwrap_or(1.0))
            .map_err(|e| e.to_string())?;
        if self.light_samples > MAX_LIGHT_SAMPLES {
            return Err(format!("light_samples {} must be at most {MAX_LIGHT_SAMPLES}", self.light_samples));
        }
        if let Some(threshold) = self.adaptive {
            adaptive::validate(self.spp, threshold).map_err(|e| e.to_string())?;
        }
        self.validate_motion()
    }

    /// The time settings: a finite instant, a finite non-negative shutter, from 1 to
    /// [`MAX_SHUTTER_SAMPLES`] time samples and at most the spp; a moving configuration runs on
    /// the CPU without adaptive sampling or a light buffer.
    fn validate_motion(&self) -> std::result::Result<(), String> {
        if let Some(t) = self.time.filter(|t| !t.is_finite()) {
            return Err(format!("time {t} must be a finite number of seconds"));
        }
        if !(self.shutter >= 0.0 && self.shutter.is_finite()) {
            return Err(format!("shutter {} must be a finite, non-negative number of seconds", self.shutter));
        }
        if self.shutter == 0.0 && self.shutter_samples.is_some() {
            return Err("shutter_samples needs a shutter".into());
        }
        let count = self.time_sample_count();
        if count == 0 || count > MAX_SHUTTER_SAMPLES || count > self.spp {
            return Err(format!(
                "shutter_samples {count} must be between 1 and {MAX_SHUTTER_SAMPLES} and at most spp {}",
                self.spp
            ));
        }
        if self.is_moving() {
            // Each instant's structure is built inside the timed render; the GPU tracer would
            // also upload and create its pipelines there, which is not what is measured.
            if self.backend != "cpu" {
                return Err("a configuration with a time or a shutter runs on the cpu backend only".into());
            }
            if self.adaptive.is_some() || self.light_buffer > 0 || !self.textures {
                return Err(
                    "a configuration with a time or a shutter takes neither adaptive, light_buffer nor textures off"
                        .into(),
                );
            }
        }
        Ok(())
    }

    /// Whether the configuration poses the scene at a time (and maybe blurs it over a shutter).
    pub fn is_moving(&self) -> bool {
        self.time.is_some() || self.shutter > 0.0
    }

    /// Time samples per image: `shutter_samples`, the render's default for the spp, or 1
    /// without a shutter.
    pub fn time_sample_count(&self) -> u32 {
        if self.shutter > 0.0 {
            self.shutter_samples.unwrap_or_else(|| shutter::default_samples(self.spp))
        } else {
            1
        }
    }
}

/// Area-light samples per shaded point of the references of `light_samples` rows.
pub const REFERENCE_LIGHT_SAMPLES: u32 = 64;

/// Glossy continuations per path of every reference image (a scene without glossy materials
/// is the same at any count): the glossy rows' error is measured against converged glossy
/// reflections, whatever their own `glossy_samples` (0 included).
pub const REFERENCE_GLOSSY_SAMPLES: u32 = 4;

impl BenchConfig {
    /// The default settings on the CPU.
    pub fn baseline() -> BenchConfig {
        BenchConfig {
            name: "baseline".into(),
            backend: default_backend(),
            grid_density: DEFAULT_DENSITY,
            grid_storage: default_storage(),
            mailbox: None,
            packets: None,
            light_buffer: 0,
            spp: 1,
            adaptive: None,
            light_samples: 0,
            accel: None,
            bounces: 0,
            aperture: 0.0,
            focus_distance: None,
            max_depth: None,
            time: None,
            shutter: 0.0,
            shutter_samples: None,
            textures: true,
            glossy_samples: default_glossy_samples(),
            group: None,
        }
    }

    /// What this configuration's reference image must model.
    pub fn reference_model(&self) -> ReferenceModel {
        ReferenceModel {
            light_samples: if self.light_samples > 0 { REFERENCE_LIGHT_SAMPLES } else { 0 },
            bounces: self.bounces,
            lens: (self.aperture, self.focus_distance.unwrap_or(1.0)),
            motion: self.is_moving().then(|| (self.time.unwrap_or(0.0), self.shutter)),
            max_depth: self.depth(),
        }
    }

    /// The ray tree's depth this configuration renders with.
    pub fn depth(&self) -> u32 {
        self.max_depth.unwrap_or(gridtrace::render::ray_tree::DEFAULT_MAX_DEPTH)
    }

    /// The thin lens of this configuration (`None`: a pinhole).
    pub fn lens(&self) -> Result<Option<gridtrace::camera::ThinLens>> {
        gridtrace::camera::ThinLens::new(self.aperture, self.focus_distance.unwrap_or(1.0))
    }

    /// The structure this configuration renders with.
    pub fn accel_kind(&self) -> AccelKind {
        match (self.accel.as_deref(), self.backend.as_str()) {
            (Some("two-level"), _) => AccelKind::TwoLevel,
            (Some(_), _) => AccelKind::Grid,
            (None, _) => AccelKind::TwoLevel,
        }
    }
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
fn default_textures() -> bool {
    true
}
fn default_glossy_samples() -> u32 {
    gridtrace::render::ray_tree::DEFAULT_GLOSSY_SAMPLES
}
fn default_reference_spp() -> u32 {
    DEFAULT_REFERENCE_SPP
}
fn default_scaling_configs() -> Vec<BenchConfig> {
    vec![BenchConfig::baseline()]
}

/// A sweep file: scenes (paths relative to the file, or `../shared/models/...` style), image
/// size, repetitions, the configurations to run on every scene, and optional scaling series.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sweep {
    /// Scene files, each a path or `{"path": ..., "width": W, "height": H, "reference_spp": S,
    /// "max_spp": M}`; missing files are skipped with a note (shared models may be absent).
    pub scenes: Vec<SceneEntry>,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Timed repetitions per configuration (after one warm-up).
    pub repetitions: usize,
    /// Samples per pixel of each scene's reference image (see [`REFERENCE_KIND`]).
    #[serde(default = "default_reference_spp")]
    pub reference_spp: u32,
    /// Configurations.
    pub configs: Vec<BenchConfig>,
    /// Render time against triangle count over generated height fields.
    #[serde(default)]
    pub scaling_triangles: Option<TriangleScaling>,
    /// Render time against pixel count on one scene.
    #[serde(default)]
    pub scaling_pixels: Option<PixelScaling>,
    /// Measure Embree on every scene's rays too (needs the `embree` cargo feature).
    #[serde(default)]
    pub embree: Option<EmbreeSweep>,
}

/// Embree beside gridtrace: each scene's triangles in Embree's BVH, cast with exactly the rays
/// gridtrace's CPU path traces at one sample per pixel (`crate::embree`, feature `embree`).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmbreeSweep {
    /// BVH quality the rays are cast through: `low`, `medium` (Embree's default) or `high`.
    #[serde(default = "default_embree_quality")]
    pub quality: String,
}

fn default_embree_quality() -> String {
    "high".into()
}

/// Embree's figures on one scene, measured on gridtrace's rays in the same run
/// (`crate::embree::measure`); rates in million rays per second.
#[derive(Clone, Debug, Default, Deserialize, Serialize)]
pub struct EmbreeRates {
    /// Build quality of the BVH the rays were cast through.
    pub quality: String,
    /// Copy-in plus BVH build at that quality, milliseconds.
    pub build_ms: f64,
    /// The same at Embree's default quality (medium), milliseconds.
    #[serde(default)]
    pub medium_build_ms: f64,
    /// Camera rays cast (one per pixel, through its centre).
    pub primary_rays: u64,
    /// Shadow rays cast (gridtrace's, from its own hit points).
    pub shadow_rays: u64,
    /// `rtcIntersect1` (median over the repetitions).
    pub primary_1: f64,
    /// `rtcOccluded1`.
    pub shadow_1: f64,
    /// `rtcIntersect8` on 8 neighbouring pixels of a row.
    pub primary_8: f64,
    /// `rtcOccluded8` on 8 consecutive shadow rays.
    pub shadow_8: f64,
    /// Share of pixels whose closest primitive (or miss) is the same in Embree and gridtrace.
    pub primary_agreement: f64,
    /// Share of shadow rays whose occlusion is the same.
    pub shadow_agreement: f64,
    /// Share of all rays whose result is the same in Embree's 8-ray packets and its single rays.
    #[serde(default)]
    pub packet_agreement: f64,
}

/// Measures Embree on `prepared`'s rays (see [`EmbreeRates`]).
#[cfg(feature = "embree")]
pub fn run_embree(prepared: &PreparedScene, sweep: &EmbreeSweep, repetitions: usize) -> Result<EmbreeRates> {
    use crate::embree::{measure, EmbreeScene, Quality};
    let quality = Quality::parse(&sweep.quality)
        .ok_or_else(|| Error::InvalidSetting(format!("unknown embree quality {}", sweep.quality)))?;
    let grid = Grid::build(&prepared.scene, &GridOptions::default())?;
    let tracer = CpuTracer::new(&prepared.scene, &grid);
    let frame = prepared.camera.frame(prepared.width, prepared.height)?;
    let mut rates = measure(&prepared.scene, &tracer, &frame, quality, repetitions)?;
    let builds: Vec<f64> = (0..repetitions.max(1))
        .map(|_| EmbreeScene::build(&prepared.scene, Quality::Medium, rayon::current_num_threads()).map(|e| e.build_ms))
        .collect::<Result<_>>()?;
    rates.medium_build_ms = median(builds);
    Ok(rates)
}

/// Without the `embree` feature there is no Embree to measure.
#[cfg(not(feature = "embree"))]
pub fn run_embree(_: &PreparedScene, _: &EmbreeSweep, _: usize) -> Result<EmbreeRates> {
    Err(Error::NotYet(
        "this build has no Embree: build gridtrace-cli with `--features embree` (needs libembree-dev)".into(),
    ))
}

/// gridtrace's primary and shadow rates as the CPU-speed issue defines them:
/// `primary_rays / trace_ms` and `shadow_rays / shade_ms` (million rays per second).
pub fn phase_rates(r: &BenchResult) -> Option<(f64, f64)> {
    let rate = |rays: u64, ms: f64| if ms > 0.0 { rays as f64 / (ms * 1e3) } else { 0.0 };
    Some((rate(r.primary_rays, r.trace_ms_median?), rate(r.shadow_rays, r.shade_ms_median?)))
}

/// One markdown row of Embree's figures on a scene.
pub fn embree_row(scene: &str, e: &EmbreeRates) -> String {
    format!(
        "| {scene} | embree {} | {:.1} | {:.1} | {:.2} / {:.2} | {:.2} / {:.2} | {:.4} / {:.4} |",
        e.quality,
        e.build_ms,
        e.medium_build_ms,
        e.primary_1,
        e.shadow_1,
        e.primary_8,
        e.shadow_8,
        100.0 * e.primary_agreement,
        100.0 * e.shadow_agreement,
    )
}

/// The header matching [`embree_row`].
pub const EMBREE_HEADER: &str = "| scene | BVH | build ms | medium build ms | 1-ray primary / shadow Mrays/s | 8-ray packets primary / shadow Mrays/s | same hits % primary / shadow |\n| --- | --- | ---: | ---: | ---: | ---: | ---: |";

/// gridtrace's shadow rate over the shadow ray searches alone (`shadow_rays /
/// shadow_search_ms`, million rays per second): the rays-only figure Embree's shadow rate is.
pub fn shadow_search_rate(r: &BenchResult) -> Option<f64> {
    let ms = r.shadow_search_ms_median?;
    Some(if ms > 0.0 { r.shadow_rays as f64 / (ms * 1e3) } else { 0.0 })
}

/// One markdown row comparing a gridtrace row with Embree on the same scene and rays.
pub fn ratio_row(r: &BenchResult, e: &EmbreeRates) -> String {
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { 0.0 };
    let search = match shadow_search_rate(r) {
        Some(s) => format!("{s:.2} | {:.2}x / {:.2}x", ratio(s, e.shadow_1), ratio(s, e.shadow_8)),
        None => "- | -".to_owned(),
    };
    match phase_rates(r) {
        Some((p, s)) => format!(
            "| {} | {} | {} | {:.2} / {:.2} | {:.2}x / {:.2}x | {:.2}x / {:.2}x | {search} | {:.1} / {:.1} ms |",
            r.scene,
            r.config.name,
            r.config.backend,
            p,
            s,
            ratio(p, e.primary_1),
            ratio(s, e.shadow_1),
            ratio(p, e.primary_8),
            ratio(s, e.shadow_8),
            r.build_ms,
            e.medium_build_ms,
        ),
        None => {
            format!(
                "| {} | {} | {} | no trace/shade split | - | - | - | - | - |",
                r.scene, r.config.name, r.config.backend
            )
        }
    }
}

/// The header matching [`ratio_row`].
pub const RATIO_HEADER: &str = "| scene | config | backend | primary / shadow Mrays/s (trace, shade phases) | vs Embree 1-ray | vs Embree 8-ray | shadow Mrays/s (searches alone) | its ratio vs Embree 1-ray / 8-ray | build ms, grid / Embree medium |\n| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |";

/// A series of generated height fields ([`procedural::height_field`]) of growing triangle
/// count, all rendered with the same camera, light and image size.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TriangleScaling {
    /// Triangle counts (each rounded to a square tessellation: `2 n^2`).
    pub triangles: Vec<usize>,
    /// Image width (default: the sweep's).
    #[serde(default)]
    pub width: Option<u32>,
    /// Image height (default: the sweep's).
    #[serde(default)]
    pub height: Option<u32>,
    /// Configurations to run at every count (default: the CPU baseline).
    #[serde(default = "default_scaling_configs")]
    pub configs: Vec<BenchConfig>,
}

/// One scene rendered at several image sizes.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PixelScaling {
    /// The scene file (relative to the sweep file).
    pub scene: PathBuf,
    /// Image sizes, `[width, height]`.
    pub sizes: Vec<[u32; 2]>,
    /// Configurations to run at every size (default: the CPU baseline).
    #[serde(default = "default_scaling_configs")]
    pub configs: Vec<BenchConfig>,
}

/// A scene of a sweep, optionally with its own image size, reference sample count and a cap on
/// the sample counts it is run at (slow scenes, like the teapot in a stadium, render less).
#[derive(Clone, Debug, Deserialize)]
#[serde(try_from = "serde_json::Value")]
pub struct SceneEntry {
    /// The file.
    pub path: PathBuf,
    /// Image width, instead of the sweep's.
    pub width: Option<u32>,
    /// Image height, instead of the sweep's.
    pub height: Option<u32>,
    /// Samples per pixel of this scene's reference, instead of the sweep's.
    pub reference_spp: Option<u32>,
    /// Configurations with more samples per pixel are skipped on this scene (with a note).
    pub max_spp: Option<u32>,
    /// Only configurations of this group run on this scene ([`BenchConfig::group`]); absent:
    /// those without a group.
    pub group: Option<String>,
    /// The view and light to render, instead of the scene's first camera and default light.
    pub view: ViewOverride,
}

/// A scene entry's own view: camera placement (`eye`, `target`, `up`, vertical `fov` in
/// degrees, as `render --eye/--target/--up/--fov`) and one point light at `light` replacing
/// the scene's lights (its intensity as the default light's). Every field is optional.
#[derive(Clone, Copy, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewOverride {
    /// Camera position.
    pub eye: Option<[f32; 3]>,
    /// Point looked at.
    pub target: Option<[f32; 3]>,
    /// Up vector.
    pub up: Option<[f32; 3]>,
    /// Vertical field of view, degrees.
    pub fov: Option<f32>,
    /// Position of the one point light.
    pub light: Option<[f32; 3]>,
}

/// The object form of a [`SceneEntry`], parsed strictly (an unknown field is an error).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneObject {
    path: PathBuf,
    width: Option<u32>,
    height: Option<u32>,
    reference_spp: Option<u32>,
    max_spp: Option<u32>,
    group: Option<String>,
    eye: Option<[f32; 3]>,
    target: Option<[f32; 3]>,
    up: Option<[f32; 3]>,
    fov: Option<f32>,
    light: Option<[f32; 3]>,
}

impl TryFrom<serde_json::Value> for SceneEntry {
    type Error = String;

    fn try_from(v: serde_json::Value) -> std::result::Result<Self, String> {
        match v {
            serde_json::Value::String(p) => Ok(SceneEntry::new(PathBuf::from(p))),
            v @ serde_json::Value::Object(_) => {
                let o: SceneObject = serde_json::from_value(v).map_err(|e| format!("scene entry: {e}"))?;
                if o.width.is_some() != o.height.is_some() {
                    return Err(format!("scene {}: give both width and height, or neither", o.path.display()));
                }
                Ok(SceneEntry {
                    path: o.path,
                    width: o.width,
                    height: o.height,
                    reference_spp: o.reference_spp,
                    max_spp: o.max_spp,
                    group: o.group,
                    view: ViewOverride { eye: o.eye, target: o.target, up: o.up, fov: o.fov, light: o.light },
                })
            }
            other => Err(format!("a scene entry is a path or an object with a \"path\", not {other}")),
        }
    }
}

impl SceneEntry {
    /// A scene at the sweep's settings.
    pub fn new(path: PathBuf) -> SceneEntry {
        SceneEntry {
            path,
            width: None,
            height: None,
            reference_spp: None,
            max_spp: None,
            group: None,
            view: ViewOverride::default(),
        }
    }

    /// The scene file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// This scene's image size in `sweep`.
    pub fn size(&self, sweep: &Sweep) -> (u32, u32) {
        match (self.width, self.height) {
            (Some(w), Some(h)) => (w, h),
            _ => (sweep.width, sweep.height),
        }
    }

    /// This scene's reference sample count in `sweep`.
    pub fn reference_spp(&self, sweep: &Sweep) -> u32 {
        self.reference_spp.unwrap_or(sweep.reference_spp)
    }

    /// False when `config` asks for more samples than this scene allows.
    pub fn allows(&self, config: &BenchConfig) -> bool {
        self.max_spp.is_none_or(|m| config.spp <= m)
    }

    /// Whether `config` runs on this scene at all: the same group ([`SceneEntry::group`]).
    pub fn in_group(&self, config: &BenchConfig) -> bool {
        self.group == config.group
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
            entry.path = base.join(&entry.path);
        }
        if let Some(p) = &mut sweep.scaling_pixels {
            p.scene = base.join(&p.scene);
        }
        let invalid = |m: String| Err(Error::InvalidSetting(format!("invalid sweep {}: {m}", path.display())));
        if sweep.repetitions == 0 || sweep.configs.is_empty() {
            return invalid("it needs repetitions and configs".into());
        }
        let spps = std::iter::once(sweep.reference_spp).chain(sweep.scenes.iter().filter_map(|s| s.reference_spp));
        if let Some(bad) = spps.into_iter().find(|s| *s == 0 || *s > MAX_SPP) {
            return invalid(format!("reference_spp {bad} must be between 1 and {MAX_SPP}"));
        }
        let configs: Vec<&BenchConfig> = sweep
            .configs
            .iter()
            .chain(sweep.scaling_triangles.iter().flat_map(|t| &t.configs))
            .chain(sweep.scaling_pixels.iter().flat_map(|p| &p.configs))
            .collect();
        for c in &configs {
            if let Err(m) = c.validate() {
                return invalid(format!("config \"{}\": {m}", c.name));
            }
        }
        let sizes = std::iter::once((sweep.width, sweep.height))
            .chain(sweep.scenes.iter().filter_map(|s| s.width.zip(s.height)))
            .chain(sweep.scaling_pixels.iter().flat_map(|p| p.sizes.iter().map(|&[w, h]| (w, h))))
            .chain(sweep.scaling_triangles.iter().filter_map(|t| t.width.zip(t.height)));
        let sizes: Vec<(u32, u32)> = sizes.collect();
        for &(width, height) in &sizes {
            let settings = RenderSettings { width, height, ..Default::default() };
            if let Err(e) = settings.validate() {
                return invalid(e.to_string());
            }
        }
        if sweep.repetitions > MAX_REPETITIONS {
            return invalid(format!("repetitions {} must be at most {MAX_REPETITIONS}", sweep.repetitions));
        }
        // Each render's rays (the camera ray, the one point light's shadow ray and the area-light
        // samples, per sample) within what one render may cast, as `render` checks its own.
        for c in &configs {
            for &(width, height) in &sizes {
                if let Err(e) = gridtrace::render::check_work(width, height, c.spp, 2 + c.light_samples as u64) {
                    return invalid(format!("config \"{}\": {e}", c.name));
                }
            }
        }
        if let Some(&n) =
            sweep.scaling_triangles.iter().flat_map(|t| &t.triangles).find(|&&n| n == 0 || n > MAX_SCALING_TRIANGLES)
        {
            return invalid(format!("scaling_triangles {n} must be between 1 and {MAX_SCALING_TRIANGLES}"));
        }
        if let Some(e) = sweep.embree.as_ref().filter(|e| !["low", "medium", "high"].contains(&e.quality.as_str())) {
            return invalid(format!("embree quality {} must be low, medium or high", e.quality));
        }
        Ok(sweep)
    }
}

/// What one configuration measured (one JSON line of `--out`; read back by `gridtrace plot`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BenchResult {
    /// Which part of the run this row belongs to: `sweep` (scenes x configs),
    /// `scaling-triangles` or `scaling-pixels`.
    pub series: String,
    /// Scene file name (or `height-field` for the generated scenes).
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
    /// Median over the repetitions of the render's trace phase (primary rays), as `--stats`
    /// reports it (`phases.trace_ms`); `None` where the backend does not measure it (a GPU
    /// without timestamp queries) and in result files written before it was recorded.
    #[serde(default)]
    pub trace_ms_median: Option<f64>,
    /// Median of the shade phase (shadow rays, area-light samples, shading arithmetic), likewise.
    #[serde(default)]
    pub shade_ms_median: Option<f64>,
    /// Median of the shade phase's point-light shadow ray searches alone
    /// (`phases.shadow_search_ms`): what Embree's shadow rate times. `None` where the render
    /// does not time them apart (GPU, light buffer, area lights) and in older result files.
    #[serde(default)]
    pub shadow_search_ms_median: Option<f64>,
    /// Camera rays of one render (one per sample, plus the centre ray when traced); absent
    /// (0) in result files written before it was recorded.
    #[serde(default)]
    pub primary_rays: u64,
    /// Shadow rays of one render (likewise).
    #[serde(default)]
    pub shadow_rays: u64,
    /// Rays of every kind (camera, shadow, reflection, refraction, bounces, glossy) over the pixels:
    /// the size of a pixel's ray tree, all samples; 0 in older result files.
    #[serde(default)]
    pub rays_per_pixel: f64,
    /// All rays (primary and shadow) per second (millions), over the median render time.
    pub mrays_per_s: f64,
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
    /// What the error metrics were measured against ([`REFERENCE_KIND`]); `None` for rows
    /// without a reference (the scaling series).
    pub reference: Option<String>,
    /// Samples per pixel of the reference image.
    pub reference_spp: Option<u32>,
    /// RMSE against the reference, linear color.
    pub rmse: Option<f64>,
    /// PSNR against the reference in dB (peak 1.0, linear); `None` also when the images are equal.
    pub psnr: Option<f64>,
    /// Mean FLIP error against the reference (8-bit sRGB images).
    pub flip: Option<f64>,
    /// Embree on the same scene and rays, when the sweep asked for it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub embree: Option<EmbreeRates>,
}

/// Reads the JSON lines `bench --out` wrote (blank lines are skipped).
pub fn read_results(path: &Path) -> Result<Vec<BenchResult>> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::InvalidSetting(format!("cannot read results {}: {e}", path.display())))?;
    let mut results = Vec::new();
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let r = serde_json::from_str(line).map_err(|e| {
            Error::InvalidSetting(format!("{} line {}: not a bench result: {e}", path.display(), i + 1))
        })?;
        results.push(r);
    }
    if results.is_empty() {
        return Err(Error::InvalidSetting(format!("{} holds no bench results", path.display())));
    }
    Ok(results)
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

/// A scene loaded once for all configurations: lights in place, its camera and image size.
pub struct PreparedScene {
    /// Name for tables and plots (the file name).
    pub name: String,
    /// The scene, with a default light when the file has none.
    pub scene: Scene,
    /// The view every configuration renders.
    pub camera: Camera,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// The scene file, which moving configurations pose at their instants (`None`: a
    /// generated scene).
    pub path: Option<PathBuf>,
    /// Whether `scene.lights` are the file's own (else the default light or the entry's).
    pub own_lights: bool,
}

/// One time sample of a moving configuration: the scene posed at its instant, the frame it is
/// seen through, and its share of the image's samples.
#[derive(Clone)]
pub struct TimeSample {
    /// The scene at this instant.
    pub scene: Scene,
    /// The prepared camera's frame, moved with a recentred scene's origin.
    pub frame: gridtrace::camera::CameraFrame,
    /// Camera samples rendered at this instant.
    pub spp: u32,
    /// Their seed.
    pub seed: u64,
    /// The instant's weight in the image: `spp` over the image's samples.
    pub weight: f32,
}

impl PreparedScene {
    /// Prepares `scene` (adds the default light it needs) for rendering at `width` x `height`.
    pub fn new(name: String, mut scene: Scene, width: u32, height: u32) -> Result<PreparedScene> {
        let grid = Grid::build(&scene, &GridOptions::default())?;
        let own_lights = !scene.lights.is_empty();
        let camera = prepare_view(&mut scene, &grid);
        Ok(PreparedScene { name, scene, camera, width, height, path: None, own_lights })
    }

    /// Loads a scene file.
    pub fn load(path: &Path, width: u32, height: u32) -> Result<PreparedScene> {
        let scene = scene::load(path, &LoadOptions::default())?;
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let prepared = PreparedScene::new(name, scene, width, height)?;
        Ok(PreparedScene { path: Some(path.to_owned()), ..prepared })
    }

    /// The scene file read again without its textures (`render --textures off`), with the
    /// prepared scene's lights where the file brings none of its own.
    pub fn without_textures(&self) -> Result<Scene> {
        let path = self.path.as_deref().ok_or_else(|| {
            Error::InvalidSetting(format!("{}: textures off needs a scene file to read again", self.name))
        })?;
        let mut scene = scene::load(path, &LoadOptions { textures: false, ..LoadOptions::default() })?;
        if !self.own_lights {
            let shift = (self.scene.origin - scene.origin).as_vec3();
            scene.lights = self.scene.lights.clone();
            for light in &mut scene.lights {
                light.position += shift;
            }
        }
        Ok(scene)
    }

    /// The time samples of a shutter opening at `open` for `shutter` seconds (0: the one
    /// instant `open`) in `count` strata, `spp` camera samples in all under `seed`: the
    /// instants, shares and seeds `render --shutter` takes. Each is the scene file posed at
    /// its instant; the prepared view is held still, and so are the lights the file does not
    /// bring itself (the default light, the entry's), moved only with a recentred scene's
    /// origin.
    pub fn time_samples(&self, open: f32, shutter: f32, count: u32, spp: u32, seed: u64) -> Result<Vec<TimeSample>> {
        let path = self.path.as_deref().ok_or_else(|| {
            Error::InvalidSetting(format!("{}: a time or a shutter needs a scene file to pose", self.name))
        })?;
        let instants = if shutter > 0.0 { shutter::times(open, shutter, count, seed) } else { vec![open] };
        let count = instants.len() as u32;
        let mut samples = Vec::with_capacity(instants.len());
        for (k, &t) in (0u32..).zip(&instants) {
            let mut scene = scene::load(path, &LoadOptions { time: Some(t), ..LoadOptions::default() })?;
            let shift = (self.scene.origin - scene.origin).as_vec3();
            if !self.own_lights {
                scene.lights = self.scene.lights.clone();
                for light in &mut scene.lights {
                    light.position += shift;
                }
            }
            let mut camera = self.camera;
            camera.eye += shift;
            camera.target += shift;
            let spp_k = shutter::samples_of(spp, count, k);
            samples.push(TimeSample {
                scene,
                frame: camera.frame(self.width, self.height)?,
                spp: spp_k,
                seed: shutter::seed_of(seed, k),
                weight: spp_k as f32 / spp as f32,
            });
        }
        Ok(samples)
    }

    /// Loads a sweep's scene entry at `width` x `height`, with the entry's own view and light.
    pub fn for_entry(entry: &SceneEntry, width: u32, height: u32) -> Result<PreparedScene> {
        let v = &entry.view;
        if v.eye.is_none() && v.target.is_none() && v.up.is_none() && v.fov.is_none() && v.light.is_none() {
            return PreparedScene::load(entry.path(), width, height);
        }
        let mut scene = scene::load(entry.path(), &LoadOptions::default())?;
        let name = entry.path().file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let overrides = CameraOverrides {
            eye: v.eye.map(Vec3::from),
            target: v.target.map(Vec3::from),
            up: v.up.map(Vec3::from),
            fov_degrees: v.fov,
        };
        let camera = overrides.apply(scene.cameras.first().copied().unwrap_or_else(|| scene.default_camera()));
        camera.frame(width, height)?;
        let own_lights = v.light.is_none() && !scene.lights.is_empty();
        if let Some(p) = v.light {
            let position = Vec3::from(p);
            if !position.is_finite() {
                return Err(Error::InvalidSetting(format!("{name}: light position {p:?} is not finite")));
            }
            scene.lights = vec![scene.point_light_at(position)];
        } else if scene.lights.is_empty() {
            let grid = Grid::build(&scene, &GridOptions::default())?;
            let probe = CpuTracer::new(&scene, &grid);
            let light = scene.default_light(&camera, |a, b| probe.segment_clear(a, b));
            scene.lights.push(light);
        }
        Ok(PreparedScene { name, scene, camera, width, height, path: Some(entry.path().to_owned()), own_lights })
    }

    /// The same scene at another image size.
    pub fn resized(&self, width: u32, height: u32) -> PreparedScene {
        PreparedScene {
            scene: self.scene.clone(),
            path: self.path.clone(),
            width,
            height,
            name: self.name.clone(),
            ..*self
        }
    }
}

/// A scene's reference image: see [`REFERENCE_KIND`].
#[derive(Clone, Debug)]
pub struct Reference {
    /// Samples per pixel.
    pub spp: u32,
    /// Linear RGB, row-major.
    pub color: Vec<Vec3>,
    /// How long it took to render.
    pub render_ms: f64,
}

/// Renders `prepared`'s reference image: the f64 reference renderer at `spp`, modelling what
/// `model` says (area-light samples, diffuse bounces, a thin lens, the ray tree's depth, motion).
pub fn render_reference(prepared: &PreparedScene, spp: u32, model: ReferenceModel) -> Result<Reference> {
    let settings = RenderSettings { width: prepared.width, height: prepared.height, spp, ..Default::default() };
    settings.validate()?;
    let lens = gridtrace::camera::ThinLens::new(model.lens.0, model.lens.1)?;
    let render =
        |scene: &Scene, frame: &gridtrace::camera::CameraFrame, settings: &RenderSettings| -> Result<RenderOutput> {
            let grid = Grid::build(scene, &GridOptions::default())?;
            let tracer = ReferenceTracer::new(scene, &grid)
                .with_area_lights(model.light_samples)
                .with_bounces(model.bounces)
                .with_max_depth(model.max_depth)
                .with_glossy_samples(REFERENCE_GLOSSY_SAMPLES);
            Ok(tracer.render(&frame.with_lens(lens), settings, &|_| {}))
        };
    let out = match model.motion {
        None => render(&prepared.scene, &prepared.camera.frame(settings.width, settings.height)?, &settings)?,
        Some((open, shutter)) => {
            // Two camera samples per instant, as the render's default, but without its cap of
            // 16 instants: more instants than any row of fewer samples takes.
            let count = (spp / 2).clamp(1, MAX_SHUTTER_SAMPLES);
            let samples = prepared.time_samples(open, shutter, count, spp, settings.seed)?;
            render_time_samples(&samples, &settings, |s, settings| render(&s.scene, &s.frame, settings))?
        }
    };
    Ok(Reference { spp, color: out.color, render_ms: out.render_ms })
}

/// Renders each time sample with its share of `settings`' samples and its seed, and averages
/// the images by their weights (as `render --shutter` does); counters and times are summed.
pub fn render_time_samples(
    samples: &[TimeSample],
    settings: &RenderSettings,
    mut render: impl FnMut(&TimeSample, &RenderSettings) -> Result<RenderOutput>,
) -> Result<RenderOutput> {
    let mut sum: Option<RenderOutput> = None;
    for s in samples {
        let out = render(s, &RenderSettings { spp: s.spp, seed: s.seed, ..*settings })?;
        match &mut sum {
            None => {
                let mut out = out;
                for c in &mut out.color {
                    *c *= s.weight;
                }
                sum = Some(out);
            }
            Some(sum) => shutter::add_weighted(sum, &out, s.weight),
        }
    }
    sum.ok_or_else(|| Error::InvalidSetting("no time samples to render".into()))
}

/// Runs one configuration on one prepared scene: a warm-up and `repetitions` timed renders,
/// lit and without lights; with a reference, the lit image's error against it.
pub fn run_config(
    prepared: &PreparedScene,
    repetitions: usize,
    config: &BenchConfig,
    gpu: Option<&GpuContext>,
    reference: Option<&Reference>,
) -> Result<BenchResult> {
    let untextured;
    let scene = match config.textures {
        true => &prepared.scene,
        false => {
            untextured = prepared.without_textures()?;
            &untextured
        }
    };
    let (width, height) = (prepared.width, prepared.height);
    let storage = match config.grid_storage.as_str() {
        "dense" => Storage::Dense,
        "hashed" => Storage::Hashed,
        other => return Err(Error::InvalidSetting(format!("unknown grid_storage {other}"))),
    };
    let structure = Structure::build(
        scene,
        &AccelOptions {
            kind: config.accel_kind(),
            grid: GridOptions { density: config.grid_density, storage, ..Default::default() },
            two_level: TwoLevelOptions::default(),
        },
    )?;
    let accel = structure.as_accel();
    let settings = RenderSettings { width, height, spp: config.spp, ..Default::default() };
    settings.validate()?;
    let frame = prepared.camera.frame(settings.width, settings.height)?.with_lens(config.lens()?);
    // A moving configuration's instants, posed before the timing; each one's structure is
    // built inside it, since a moving scene pays its build every frame.
    let moving = match config.is_moving() {
        true => Some(prepared.time_samples(
            config.time.unwrap_or(0.0),
            config.shutter,
            config.time_sample_count(),
            config.spp,
            settings.seed,
        )?),
        false => None,
    };
    let mut moving_builds = Vec::new();
    let light_buffer = (config.light_buffer > 0).then(|| {
        let tris: Vec<_> = (0..scene.triangle_count() as u32).map(|i| scene.triangle(i)).collect();
        LightBuffer::build(scene, &tris, &LightBufferOptions { resolution: config.light_buffer, ..Default::default() })
    });
    let mut dark = scene.clone();
    dark.lights.clear();
    // Times `render` once for warm-up and `repetitions` times; returns the times, each timed
    // render's trace/shade split, and the last output.
    type Timed = (Vec<f64>, Vec<Option<TraceShadeSplit>>, RenderOutput);
    let timed = |render: &mut dyn FnMut() -> Result<RenderOutput>| -> Result<Timed> {
        let mut out = render()?;
        let (mut times, mut splits) = (Vec::new(), Vec::new());
        for _ in 0..repetitions {
            let start = Instant::now();
            out = render()?;
            times.push(start.elapsed().as_secs_f64() * 1e3);
            splits.push(out.split);
        }
        Ok((times, splits, out))
    };
    let (lit, dark_times, adapter) = match (config.backend.as_str(), gpu) {
        ("cpu", _) => {
            let mailbox = config.mailbox.unwrap_or(true);
            let packets = config.packets.unwrap_or(true);
            let tracer = CpuTracer::new(scene, accel)
                .with_mailbox(mailbox)
                .with_packets(packets)
                .with_light_buffer(light_buffer.as_ref(), false)
                .with_area_lights(config.light_samples)
                .with_bounces(config.bounces)
                .with_max_depth(config.depth())
                .with_glossy_samples(config.glossy_samples);
            let dark_tracer = CpuTracer::new(&dark, accel)
                .with_mailbox(mailbox)
                .with_packets(packets)
                .with_max_depth(config.depth())
                .with_glossy_samples(config.glossy_samples);
            if let Some(samples) = &moving {
                let options = AccelOptions {
                    kind: config.accel_kind(),
                    grid: GridOptions { density: config.grid_density, storage, ..Default::default() },
                    two_level: TwoLevelOptions::default(),
                };
                let lens = config.lens()?;
                // Each instant: its structure built, then rendered; returns the image and the
                // builds' milliseconds.
                let render = |samples: &[TimeSample], lit: bool| -> Result<(RenderOutput, f64)> {
                    let mut build_ms = 0.0;
                    let out = render_time_samples(samples, &settings, |s, settings| {
                        let structure = Structure::build(&s.scene, &options)?;
                        build_ms += structure.as_accel().build_ms();
                        let tracer = CpuTracer::new(&s.scene, structure.as_accel())
                            .with_mailbox(mailbox)
                            .with_packets(packets)
                            .with_max_depth(config.depth())
                            .with_glossy_samples(config.glossy_samples);
                        let tracer = if lit {
                            tracer.with_area_lights(config.light_samples).with_bounces(config.bounces)
                        } else {
                            tracer
                        };
                        Ok(tracer.render(&s.frame.with_lens(lens), settings, &|_| {}))
                    })?;
                    Ok((out, build_ms))
                };
                let dark_samples: Vec<TimeSample> = samples
                    .iter()
                    .cloned()
                    .map(|mut s| {
                        s.scene.lights.clear();
                        s
                    })
                    .collect();
                let lit = timed(&mut || {
                    render(samples, true).map(|(out, build_ms)| {
                        moving_builds.push(build_ms);
                        out
                    })
                })?;
                let dark_times = timed(&mut || render(&dark_samples, false).map(|r| r.0))?;
                (lit, dark_times, None)
            } else {
                let lit = timed(&mut || match config.adaptive {
                    Some(threshold) => adaptive::render(&mut &tracer, &frame, &settings, threshold).map(|r| r.0),
                    None => Ok(tracer.render(&frame, &settings, &|_| {})),
                })?;
                let dark_times = timed(&mut || match config.adaptive {
                    Some(threshold) => adaptive::render(&mut &dark_tracer, &frame, &settings, threshold).map(|r| r.0),
                    None => Ok(dark_tracer.render(&frame, &settings, &|_| {})),
                })?;
                (lit, dark_times, None)
            }
        }
        ("gpu", Some(ctx)) => {
            let defaults = GpuOptions::default();
            let mailbox = config.mailbox.unwrap_or(defaults.mailbox);
            // The bench reports the trace/shade split, so it times the two kernels apart.
            let options = GpuOptions {
                mailbox,
                light_samples: config.light_samples,
                bounces: config.bounces,
                max_depth: config.depth(),
                glossy_samples: config.glossy_samples,
                phase_timing: true,
                packets: config.packets.unwrap_or(defaults.packets),
                ..defaults
            };
            let lb = light_buffer.as_ref();
            let mut t = GpuTracer::with_light_buffer(&ctx.device, &ctx.queue, scene, accel, lb, options)?;
            let mut td = GpuTracer::new(
                &ctx.device,
                &ctx.queue,
                &dark,
                accel,
                GpuOptions { light_samples: 0, bounces: 0, ..options },
            )?;
            let lit = timed(&mut || match config.adaptive {
                Some(threshold) => adaptive::render(&mut t, &frame, &settings, threshold).map(|r| r.0),
                None => t.render(&frame, &settings, &|_| {}),
            })?;
            let dark_times = timed(&mut || match config.adaptive {
                Some(threshold) => adaptive::render(&mut td, &frame, &settings, threshold).map(|r| r.0),
                None => td.render(&frame, &settings, &|_| {}),
            })?;
            (lit, dark_times, Some(ctx.describe()))
        }
        ("gpu", None) => return Err(Error::NotYet("no GPU adapter for a gpu configuration".into())),
        (other, _) => return Err(Error::InvalidSetting(format!("unknown backend {other}"))),
    };
    let ((times, splits, out), (dark_times, _, dark_out)) = (lit, dark_times);
    // Medians of the split's phases when every repetition measured them.
    let split_median = |phase: fn(&TraceShadeSplit) -> f64| -> Option<f64> {
        let v: Option<Vec<f64>> = splits.iter().map(|s| s.as_ref().map(phase)).collect();
        v.filter(|v| !v.is_empty()).map(median)
    };
    let errors = reference.map(|r| metrics::compare(width, height, &r.color, &out.color)).transpose()?;
    let render_ms_median = median(times.clone());
    let primary_only_ms_median = median(dark_times);
    let shadow_ms = (render_ms_median - primary_only_ms_median).max(0.0);
    let per = |x: u64, n: u64| if n == 0 { 0.0 } else { x as f64 / n as f64 };
    let rate = |rays: u64, ms: f64| if ms > 0.0 { rays as f64 / (ms * 1e3) } else { 0.0 };
    Ok(BenchResult {
        series: "sweep".into(),
        scene: prepared.name.clone(),
        triangles: scene.triangle_count(),
        config: config.clone(),
        adapter,
        width: settings.width,
        height: settings.height,
        // A moving configuration's: every instant's build, summed per image.
        build_ms: match &structure {
            _ if !moving_builds.is_empty() => median(moving_builds),
            Structure::Grid(g) => g.info.build_ms,
            Structure::TwoLevel(t) => t.info.build_ms,
        },
        light_buffer_build_ms: light_buffer.as_ref().map(|b| b.build_ms),
        render_ms_median,
        render_ms_min: times.iter().copied().fold(f64::MAX, f64::min),
        render_ms_max: times.iter().copied().fold(0.0, f64::max),
        primary_only_ms_median,
        shadow_ms,
        trace_ms_median: split_median(|s| s.trace_ms),
        shade_ms_median: split_median(|s| s.shade_ms),
        shadow_search_ms_median: {
            let v: Option<Vec<f64>> = splits.iter().map(|s| s.as_ref().and_then(|s| s.shadow_search_ms)).collect();
            v.filter(|v| !v.is_empty()).map(median)
        },
        mrays_per_s: rate(out.primary.rays + out.shadow.rays, render_ms_median),
        primary_rays: out.primary.rays,
        shadow_rays: out.shadow.rays,
        rays_per_pixel: per(
            out.primary.rays
                + out.shadow.rays
                + out.reflection.rays
                + out.refraction.rays
                + out.indirect.rays
                + out.glossy.rays,
            width as u64 * height as u64,
        ),
        primary_mrays_per_s: rate(dark_out.primary.rays, primary_only_ms_median),
        shadow_mrays_per_s: rate(out.shadow.rays, shadow_ms),
        primary_cells_per_ray: per(out.primary.cells, out.primary.rays),
        primary_tests_per_ray: per(out.primary.tests, out.primary.rays),
        shadow_cells_per_ray: per(out.shadow.cells, out.shadow.rays),
        shadow_tests_per_ray: per(out.shadow.tests, out.shadow.rays),
        grid_bytes: accel.memory_bytes(),
        light_buffer_bytes: light_buffer.as_ref().map_or(0, |b| b.memory_bytes()),
        reference: reference.map(|_| REFERENCE_KIND.to_owned()),
        reference_spp: reference.map(|r| r.spp),
        rmse: errors.map(|e| e.rmse),
        psnr: errors.map(|e| e.psnr_db).filter(|p| p.is_finite()),
        flip: errors.map(|e| e.flip),
        embree: None,
    })
}

/// The scenes of the triangle-count series: one generated height field per count, at `width` x `height`.
pub fn triangle_series<'a>(
    scaling: &'a TriangleScaling,
    sweep: &Sweep,
) -> impl Iterator<Item = Result<PreparedScene>> + 'a {
    let (w, h) = (scaling.width.unwrap_or(sweep.width), scaling.height.unwrap_or(sweep.height));
    scaling.triangles.iter().map(move |&n| PreparedScene::new("height-field".into(), procedural::height_field(n), w, h))
}

/// One markdown table row for a result.
pub fn table_row(r: &BenchResult) -> String {
    let opt = |v: Option<f64>, digits: usize| v.map_or("-".to_owned(), |v| format!("{v:.digits$}"));
    let psnr = match (r.psnr, r.rmse) {
        (None, Some(_)) => "inf".to_owned(),
        (p, _) => opt(p, 2),
    };
    format!(
        "| {} | {} | {} | {} | {:.1} ({:.1}-{:.1}) | {:.1} | {:.2} | {:.2} | {:.2} | {:.1} / {:.1} | {:.1} / {:.1} | {:.2} | {} | {} | {} | {:.2} |",
        r.scene,
        r.config.name,
        r.config.backend,
        r.config.spp,
        r.render_ms_median,
        r.render_ms_min,
        r.render_ms_max,
        r.shadow_ms,
        r.mrays_per_s,
        r.primary_mrays_per_s,
        r.shadow_mrays_per_s,
        r.primary_cells_per_ray,
        r.primary_tests_per_ray,
        r.shadow_cells_per_ray,
        r.shadow_tests_per_ray,
        (r.grid_bytes + r.light_buffer_bytes) as f64 / (1 << 20) as f64,
        opt(r.rmse, 5),
        psnr,
        opt(r.flip, 4),
        r.rays_per_pixel,
    )
}

/// The header matching [`table_row`].
pub const TABLE_HEADER: &str = "| scene | config | backend | spp | render ms median (min-max) | shadow ms | Mrays/s | primary Mrays/s | shadow Mrays/s | primary cells / tests per ray | shadow cells / tests per ray | memory MiB | RMSE | PSNR dB | FLIP | rays / px |\n| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |";

/// One markdown row of a scaling series.
pub fn scaling_row(r: &BenchResult) -> String {
    format!(
        "| {} | {} | {} | {} | {} | {} | {:.1} ({:.1}-{:.1}) | {:.1} | {:.2} |",
        r.series,
        r.scene,
        r.config.name,
        r.config.backend,
        r.triangles,
        r.width as u64 * r.height as u64,
        r.render_ms_median,
        r.render_ms_min,
        r.render_ms_max,
        r.build_ms,
        r.mrays_per_s,
    )
}

/// The header matching [`scaling_row`].
pub const SCALING_HEADER: &str = "| series | scene | config | backend | triangles | pixels | render ms median (min-max) | build ms | Mrays/s |\n| --- | --- | --- | --- | ---: | ---: | ---: | ---: | ---: |";

#[cfg(test)]
mod tests {
    use super::*;

    fn sweep(text: &str) -> Result<Sweep> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.json");
        std::fs::write(&path, text).unwrap();
        Sweep::load(&path)
    }

    #[test]
    fn every_committed_preset_loads() {
        let dir = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("benches");
        let mut presets: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "json"))
            .collect();
        presets.sort();
        assert!(presets.len() >= 6, "{presets:?}");
        for path in presets {
            let sweep = Sweep::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(!sweep.configs.is_empty(), "{}", path.display());
        }
    }

    #[test]
    fn sweep_files_parse_strictly() {
        let ok = sweep(
            r#"{"scenes": ["a.gltf", {"path": "b.glb", "width": 8, "height": 4, "max_spp": 2}],
               "width": 16, "height": 12, "repetitions": 1, "configs": [{"name": "x", "spp": 4}],
               "scaling_triangles": {"triangles": [100, 400]}}"#,
        )
        .unwrap();
        assert_eq!(ok.reference_spp, DEFAULT_REFERENCE_SPP);
        assert_eq!(ok.scenes[0].size(&ok), (16, 12));
        assert_eq!(ok.scenes[1].size(&ok), (8, 4));
        assert!(ok.scenes[1].path.ends_with("b.glb") && ok.scenes[1].path.is_absolute());
        assert!(ok.scenes[0].allows(&ok.configs[0]) && !ok.scenes[1].allows(&ok.configs[0]));
        assert_eq!(ok.scaling_triangles.unwrap().configs[0].backend, "cpu");
        let base = r#""width": 16, "height": 12, "repetitions": 1, "configs": [{"name": "x"}]"#;
        let err = |t: &str| sweep(t).unwrap_err().to_string();
        assert!(err(&format!(r#"{{"scenes": [], {base}, "colour": 1}}"#)).contains("unknown field `colour`"));
        assert!(
            err(&format!(r#"{{"scenes": [{{"path": "a", "widht": 3}}], {base}}}"#)).contains("unknown field `widht`")
        );
        assert!(
            err(&format!(r#"{{"scenes": [{{"path": "a", "width": 3}}], {base}}}"#)).contains("both width and height")
        );
        assert!(err(&format!(r#"{{"scenes": [3], {base}}}"#)).contains("scene entry"));
        assert!(err(&format!(r#"{{"scenes": [], {base}, "reference_spp": 0}}"#)).contains("reference_spp 0"));
        assert!(err(&format!(r#"{{"scenes": [], {base}, "scaling_pixels": {{"scene": "a", "size": []}}}}"#))
            .contains("unknown field `size`"));
        // A scene's own view and light, and the Embree section.
        let viewed = sweep(&format!(
            r#"{{"scenes": [{{"path": "a", "eye": [1, 2, 3], "target": [0, 0, 0], "fov": 30, "light": [0, 5, 0]}}],
                {base}, "embree": {{}}}}"#
        ))
        .unwrap();
        assert_eq!(viewed.scenes[0].view.eye, Some([1.0, 2.0, 3.0]));
        assert_eq!(viewed.scenes[0].view.light, Some([0.0, 5.0, 0.0]));
        assert_eq!((viewed.scenes[0].view.fov, viewed.scenes[0].view.up), (Some(30.0), None));
        assert_eq!(viewed.embree.unwrap().quality, "high");
        assert!(err(&format!(r#"{{"scenes": [{{"path": "a", "eye": [1, 2]}}], {base}}}"#)).contains("scene entry"));
        assert!(err(&format!(r#"{{"scenes": [], {base}, "embree": {{"quality": "ultra"}}}}"#))
            .contains("embree quality ultra"));
        assert!(err(&format!(r#"{{"scenes": [], {base}, "embree": {{"packets": 4}}}}"#)).contains("unknown field"));
        // Settings no backend can run are one error before any work.
        let with_config =
            |c: &str| format!(r#"{{"scenes": [], "width": 16, "height": 12, "repetitions": 1, "configs": [{c}]}}"#);
        assert!(err(&with_config(r#"{"name": "a", "spp": 0}"#)).contains("config \"a\": spp 0"));
        assert!(err(&with_config(r#"{"name": "a", "backend": "tpu"}"#)).contains("unknown backend tpu"));
        assert!(err(&with_config(r#"{"name": "a", "grid_density": -1}"#)).contains("grid_density -1"));
        assert!(err(&with_config(r#"{"name": "a", "grid_storage": "sparse"}"#)).contains("unknown grid_storage"));
        assert!(err(&with_config(r#"{"name": "a", "light_samples": 100000}"#)).contains("light_samples 100000"));
        assert!(err(&with_config(r#"{"name": "a", "spp": 2, "adaptive": 0.1}"#)).contains("--spp 4 or more"));
        assert!(err(&with_config(r#"{"name": "a", "accel": "bvh"}"#)).contains("unknown accel bvh"));
        assert!(err(&with_config(r#"{"name": "a", "bounces": 1000}"#)).contains("bounces 1000 must be at most"));
        assert!(err(&with_config(r#"{"name": "a", "aperture": 0.1}"#)).contains("needs a focus_distance"));
        assert!(err(&with_config(r#"{"name": "a", "aperture": -1, "focus_distance": 2}"#)).contains("--aperture -1"));
        assert!(err(&with_config(r#"{"name": "a", "max_depth": 65}"#)).contains("max_depth 65 must be at most 64"));
        assert!(err(&with_config(r#"{"name": "a", "shutter": -1}"#)).contains("shutter -1 must be"));
        assert!(err(&with_config(r#"{"name": "a", "shutter_samples": 2}"#)).contains("needs a shutter"));
        assert!(err(&with_config(r#"{"name": "a", "spp": 4, "shutter": 1, "shutter_samples": 8}"#))
            .contains("shutter_samples 8 must be"));
        assert!(err(&with_config(r#"{"name": "a", "backend": "gpu", "time": 1}"#)).contains("cpu backend only"));
        assert!(
            err(&with_config(r#"{"name": "a", "spp": 4, "shutter": 1, "adaptive": 0.1}"#)).contains("neither adaptive")
        );
        assert!(err(&with_config(r#"{"name": "a", "time": 1, "textures": false}"#)).contains("nor textures off"));
        // Each factor asks for a reference that models it; the same factors share one.
        let models = |c: &str| sweep(&with_config(c)).unwrap().configs[0].reference_model();
        let plain = models(r#"{"name": "a", "spp": 4}"#);
        assert_eq!(plain, models(r#"{"name": "b", "spp": 16, "packets": false}"#));
        for other in [
            r#"{"name": "a", "bounces": 1}"#,
            r#"{"name": "a", "light_samples": 2}"#,
            r#"{"name": "a", "aperture": 0.1, "focus_distance": 2}"#,
            r#"{"name": "a", "time": 0.5}"#,
            r#"{"name": "a", "max_depth": 0}"#,
            r#"{"name": "a", "spp": 4, "shutter": 0.5}"#,
        ] {
            assert_ne!(models(other), plain, "{other}");
        }
        let huge = r#"{"scenes": [], "width": 8192, "height": 8192, "repetitions": 1, "configs": [{"name": "a", "spp": 4096, "light_samples": 64}]}"#;
        assert!(err(huge).contains("more than the"), "{}", err(huge));
        let forever =
            r#"{"scenes": [], "width": 16, "height": 12, "repetitions": 1000000000, "configs": [{"name": "a"}]}"#;
        assert!(err(forever).contains("repetitions 1000000000 must be at most 1000"));
        let accel = |c: &str| sweep(&with_config(c)).unwrap().configs[0].accel_kind();
        assert_eq!(accel(r#"{"name": "a"}"#), AccelKind::TwoLevel);
        assert_eq!(accel(r#"{"name": "a", "accel": "grid"}"#), AccelKind::Grid);
        assert_eq!(accel(r#"{"name": "a", "backend": "gpu"}"#), AccelKind::TwoLevel);
        assert_eq!(accel(r#"{"name": "a", "backend": "gpu", "accel": "two-level"}"#), AccelKind::TwoLevel);
        assert!(err(r#"{"scenes": [], "width": 0, "height": 12, "repetitions": 1, "configs": [{"name": "x"}]}"#)
            .contains("zero side"));
        assert!(err(&format!(r#"{{"scenes": [], {base}, "scaling_triangles": {{"triangles": [1000000000000]}}}}"#))
            .contains("scaling_triangles 1000000000000"));
        assert!(err(&format!(r#"{{"scenes": [], {base}, "scaling_pixels": {{"scene": "a", "sizes": [[0, 4]]}}}}"#))
            .contains("zero side"));
    }

    #[test]
    fn error_metrics_fall_with_samples_and_vanish_against_oneself() {
        let prepared = PreparedScene::new("hf".into(), procedural::height_field(800), 48, 32).unwrap();
        let reference = render_reference(&prepared, 16, BenchConfig::baseline().reference_model()).unwrap();
        let run = |spp: u32, reference: &Reference| {
            let config = BenchConfig { spp, ..BenchConfig::baseline() };
            run_config(&prepared, 1, &config, None, Some(reference)).unwrap()
        };
        let (one, four, sixteen) = (run(1, &reference), run(4, &reference), run(16, &reference));
        assert!(one.rmse.unwrap() > four.rmse.unwrap() && four.rmse.unwrap() > 0.0, "{one:?} {four:?}");
        assert!(one.flip.unwrap() > four.flip.unwrap());
        assert!(four.psnr.unwrap().is_finite() && four.psnr.unwrap() > one.psnr.unwrap());
        // The f32 image at the reference's own samples differs from the f64 one by rounding only.
        assert!(sixteen.rmse.unwrap() < 0.1 * four.rmse.unwrap(), "{sixteen:?}");
        assert_eq!(one.reference_spp, Some(16));
        assert_eq!(one.series, "sweep");
        assert!(one.reference.as_deref().unwrap().contains("f64"));
        // Against an equal image: no error, and so no finite PSNR (null in JSON, inf in the table).
        let grid = Grid::build(&prepared.scene, &GridOptions::default()).unwrap();
        let settings = RenderSettings { width: 48, height: 32, ..Default::default() };
        let frame = prepared.camera.frame(48, 32).unwrap();
        let image = CpuTracer::new(&prepared.scene, &grid).render(&frame, &settings, &|_| {});
        let same = run(1, &Reference { spp: 1, color: image.color, render_ms: 0.0 });
        assert_eq!((same.rmse, same.flip, same.psnr), (Some(0.0), Some(0.0), None));
        assert!(table_row(&same).contains("| inf |"));
    }
}
