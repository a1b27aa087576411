//! Before the render: the settings checked in a fixed order (the first problem is the one
//! reported), then the scene loaded, its camera, size and default light decided, and the
//! acceleration structure and light buffer built.

use std::path::Path;
use std::time::Instant;

use glam::Vec3;

use super::{AccelChoice, Backend, Event, JobSettings, Outputs};
use crate::accel::{AccelKind, AccelOptions, Structure};
use crate::camera::{Camera, CameraFrame, CameraOverrides, ThinLens};
use crate::error::{Error, Result};
use crate::grid::Insertion;
use crate::light_buffer::LightBuffer;
use crate::render::{adaptive, CpuTracer, RenderSettings, REFERENCE_SPP};
use crate::scene::{self, Scene};
use crate::{output, render};

/// The thin lens of `job` for `frame`: `None` for aperture 0; focused at `job.focus_distance`,
/// or by default where the ray through the image centre (along `forward`) first hits the
/// scene, or at the camera's target if it hits nothing.
fn lens_for(
    job: &JobSettings,
    scene: &Scene,
    structure: &Structure,
    camera: &Camera,
    frame: &CameraFrame,
) -> Result<Option<ThinLens>> {
    if job.aperture == 0.0 {
        return ThinLens::new(job.aperture, 1.0);
    }
    let focus = job.focus_distance.unwrap_or_else(|| {
        let probe = CpuTracer::new(scene, structure.as_accel());
        let centre = crate::geometry::Ray::new(frame.eye, frame.forward);
        let mut counters = crate::grid::TraversalCounters::default();
        match probe.closest_hit(&centre, &mut counters) {
            Some(hit) => hit.t,
            None => (camera.target - camera.eye).length(),
        }
    });
    ThinLens::new(job.aperture, focus)
}

/// What [`check`] decided from the settings alone.
#[derive(Clone, Copy, Debug)]
pub(super) struct Checked {
    /// Size, samples, seed and AOVs; the size is final only once the camera is known.
    pub settings: RenderSettings,
    /// The structure to build.
    pub accel: AccelKind,
}

/// Which structure each backend walks: `Auto` picks (the two-level grid on the CPU and the GPU,
/// measured faster on both: docs/gpu.md), and a structure a backend cannot walk is refused (the
/// reference walks only the uniform grid).
fn accel_for(backend: Backend, choice: AccelChoice) -> Result<AccelKind> {
    let uniform_only = backend == Backend::Reference;
    match choice {
        AccelChoice::TwoLevel if uniform_only => Err(Error::InvalidSetting(
            "--accel two-level is not for --reference: the reference walks the uniform grid (use --accel grid)".into(),
        )),
        AccelChoice::Auto if uniform_only => Ok(AccelKind::Grid),
        AccelChoice::Auto | AccelChoice::TwoLevel => Ok(AccelKind::TwoLevel),
        AccelChoice::Grid => Ok(AccelKind::Grid),
    }
}

/// Checks everything that can be checked before the scene is read, in the order the CLI always
/// has (so a command with two problems names the same one).
pub(super) fn check(job: &JobSettings, outputs: Option<&Outputs>) -> Result<Checked> {
    let (width, height) = scene::image_size(job.width, job.height, None);
    let spp = if job.backend == Backend::Reference && job.spp == 1 { REFERENCE_SPP } else { job.spp };
    let settings = RenderSettings { width, height, spp, seed: job.seed, aovs: job.aovs, region: None };
    settings.validate()?;
    if let Some(threshold) = job.adaptive {
        adaptive::validate(spp, threshold)?;
        if job.tile.is_some() {
            return Err(Error::InvalidSetting(
                "--tile does not go with --adaptive: which pixels are refined depends on their neighbours across \
                 the tile's edges"
                    .into(),
            ));
        }
    }
    if job.bounces > render::ray_tree::MAX_BOUNCES {
        return Err(Error::InvalidSetting(format!(
            "--bounces {} must be at most {}",
            job.bounces,
            render::ray_tree::MAX_BOUNCES
        )));
    }
    if job.glossy_samples > render::ray_tree::MAX_GLOSSY_SAMPLES {
        return Err(Error::InvalidSetting(format!(
            "--glossy-samples {} must be at most {}",
            job.glossy_samples,
            render::ray_tree::MAX_GLOSSY_SAMPLES
        )));
    }
    ThinLens::new(job.aperture, 1.0)?;
    if let Some(focus) = job.focus_distance {
        ThinLens::check_focus_distance(focus)?;
    }
    // Every density is checked, also those of the structure not chosen: bad input is an error.
    for (what, lambda) in [
        ("grid density", job.grid.density),
        ("top-level density", job.two_level.top_density),
        ("leaf-level density", job.two_level.leaf_density),
    ] {
        if !(lambda > 0.0 && lambda.is_finite()) {
            return Err(Error::InvalidSetting(format!("{what} {lambda} must be a positive number")));
        }
    }
    let accel = accel_for(job.backend, job.accel)?;
    if let Some(fov) = job.overrides.fov_degrees.filter(|f| !(*f > 0.0 && *f < 180.0)) {
        return Err(Error::InvalidSetting(format!("--fov {fov} must be between 0 and 180 degrees")));
    }
    if let Some(exposure) = outputs.map(|o| o.exposure).filter(|e| !e.is_finite() || e.abs() > 64.0) {
        return Err(Error::InvalidSetting(format!("--exposure {exposure} must be between -64 and 64 stops")));
    }
    if job.light_samples > render::MAX_LIGHT_SAMPLES {
        return Err(Error::InvalidSetting(format!(
            "--light-samples {} must be at most {}",
            job.light_samples,
            render::MAX_LIGHT_SAMPLES
        )));
    }
    if job.max_depth > render::ray_tree::MAX_DEPTH {
        return Err(Error::InvalidSetting(format!(
            "--max-depth {} must be at most {}",
            job.max_depth,
            render::ray_tree::MAX_DEPTH
        )));
    }
    if let Some(outputs) = outputs {
        use output::Format;
        Format::from_path(&outputs.image, &[Format::Png, Format::Exr, Format::Pfm])?;
        output::check_writable(&outputs.image)?;
        for (_, path) in &outputs.aovs {
            Format::from_path(path, &[Format::Pfm, Format::Exr])?;
            output::check_writable(path)?;
        }
        output::check_distinct(std::iter::once(&outputs.image).chain(outputs.aovs.iter().map(|(_, p)| p)))?;
    }
    super::shutter::check(job, spp)?;
    Ok(Checked { settings, accel })
}

/// A scene ready to render: loaded, its camera, size and lights decided, its structures built.
/// [`RenderJob`](super::RenderJob) renders it; an application with a tracer of its own (its
/// own GPU device, its own frame loop) can start from it too.
pub struct Prepared {
    /// The scene, with the default light added where it had none.
    pub scene: Scene,
    /// The acceleration structure.
    pub structure: Structure,
    /// The light buffer, where asked for and the scene has lights.
    pub light_buffer: Option<LightBuffer>,
    /// The camera the job renders from (overrides applied, scene-local coordinates).
    pub camera: Camera,
    /// That camera's frame at the final size.
    pub frame: CameraFrame,
    /// Final size, samples, seed and AOVs.
    pub settings: RenderSettings,
    /// Whether the per-ray mailbox is on.
    pub mailbox: bool,
    /// Milliseconds spent reading the scene file.
    pub load_ms: f64,
    /// The scene has no camera: `camera` is the default one framing its box.
    pub default_camera: bool,
    /// The scene has no light: its last light is the default one.
    pub default_light: bool,
}

impl Prepared {
    /// Checks `job` (no outputs), loads `path` and builds what the render needs.
    pub fn new(path: &Path, job: &JobSettings, on_event: &(dyn Fn(Event<'_>) + Sync)) -> Result<Prepared> {
        Prepared::load(path, job, check(job, None)?, on_event)
    }

    pub(super) fn load(
        path: &Path,
        job: &JobSettings,
        checked: Checked,
        on_event: &(dyn Fn(Event<'_>) + Sync),
    ) -> Result<Prepared> {
        let load_start = Instant::now();
        let mut scene = scene::load(path, &job.load)?;
        let load_ms = load_start.elapsed().as_secs_f64() * 1e3;
        for w in &scene.warnings {
            on_event(Event::Warning(w));
        }
        let camera_index = match job.camera {
            Some(i) if i >= scene.cameras.len() => {
                return Err(Error::NoSuchCamera { index: i, count: scene.cameras.len() })
            }
            Some(i) => Some(i),
            None => (!scene.cameras.is_empty()).then_some(0),
        };
        let (base_camera, aspect) = match camera_index {
            Some(i) => (scene.cameras[i], scene.camera_aspect_ratios.get(i).copied().flatten()),
            None => {
                on_event(Event::Note("the scene has no camera: using a default camera framing its bounding box"));
                (scene.default_camera(), None)
            }
        };
        let (width, height) = scene::image_size(job.width, job.height, aspect);
        let region = job.tile.map(|t| t.region(width, height)).transpose()?;
        let settings = RenderSettings { width, height, region, ..checked.settings };
        settings.validate()?;
        // Per sample: the camera ray, a shadow ray per point light (the default light if none),
        // and the area-light samples; as many again at each level of a ray tree the scene follows
        // (of each glossy continuation's).
        let specular = if scene.has_glossy() {
            job.max_depth as u64 * job.glossy_samples.max(1) as u64
        } else if scene.has_ray_tree() {
            job.max_depth as u64
        } else {
            0
        };
        let levels = 1 + specular + job.bounces as u64;
        let rays_per_sample = (1 + scene.lights.len().max(1) as u64 + job.light_samples as u64) * levels;
        let area = settings.area();
        render::check_work(area.width, area.height, settings.spp, rays_per_sample)?;
        // The overrides are world coordinates; a recentred scene is traced relative to its origin.
        let local = |p: Vec3| (p.as_dvec3() - scene.origin).as_vec3();
        let overrides = CameraOverrides {
            eye: job.overrides.eye.map(local),
            target: job.overrides.target.map(local),
            ..job.overrides
        };
        let camera = overrides.apply(base_camera);
        let frame = camera.frame(settings.width, settings.height).map_err(|e| match camera_index {
            // The default camera stands back from the scene's box by its size: beyond f32 for a
            // scene near f32's limits. Say that, not that "the camera" (the scene has none) is bad.
            None if !(camera.eye.is_finite() && camera.target.is_finite()) => Error::InvalidSetting(format!(
                "the scene has no camera, and its box (size {:e}) is too large for a default one: give --eye and --target",
                scene.bounds().extent().max_element()
            )),
            _ => e,
        })?;
        let options = AccelOptions { kind: checked.accel, grid: job.grid, two_level: job.two_level };
        let mut structure = Structure::build(&scene, &options)?;
        let frame = frame.with_lens(lens_for(job, &scene, &structure, &camera, &frame)?);
        if let (true, Structure::Grid(grid)) = (job.stats, &mut structure) {
            if grid.info.references_exact.is_none() {
                // Report what exact insertion would store too, so the two methods can be compared.
                grid.info.references_exact = Some(grid.count_references(&scene, Insertion::Exact));
            }
        }
        let default_light = scene.lights.is_empty();
        if default_light {
            on_event(Event::Note("the scene has no lights: adding a default point light near the camera"));
            let probe = CpuTracer::new(&scene, structure.as_accel());
            let light = scene.default_light(&camera, |from, to| probe.segment_clear(from, to));
            scene.lights.push(light);
        }
        let mailbox = match job.mailbox {
            None if job.backend == Backend::Gpu => crate::gpu::GpuOptions::default().mailbox,
            None => true,
            Some(on) => on,
        };
        let light_buffer = job.light_buffer.as_ref().filter(|_| !scene.lights.is_empty()).map(|options| {
            let triangles: Vec<[Vec3; 3]> = (0..scene.triangle_count() as u32).map(|i| scene.triangle(i)).collect();
            LightBuffer::build(&scene, &triangles, options)
        });
        for w in light_buffer.iter().flat_map(|b| &b.warnings) {
            on_event(Event::Warning(w));
        }
        let default_camera = camera_index.is_none();
        Ok(Prepared {
            scene,
            structure,
            light_buffer,
            camera,
            frame,
            settings,
            mailbox,
            load_ms,
            default_camera,
            default_light,
        })
    }
}
