//! The render itself: the chosen backend, adaptively where asked, reporting progress.

use super::{Backend, Event, JobSettings, Prepared};
use crate::error::{Error, Result};
use crate::gpu::{GpuContext, GpuOptions, GpuReport, GpuTracer};
use crate::render::adaptive::{self, AdaptiveReport};
use crate::render::{CpuTracer, ReferenceTracer, RenderOutput, RenderSettings};

/// A finished render and what the stats need to know of how it ran.
pub(super) struct Traced {
    pub image: RenderOutput,
    pub gpu_report: Option<GpuReport>,
    pub adaptive: Option<AdaptiveReport>,
    pub area_light_triangles: usize,
    /// Whether the tracer looked textures up (the GPU: compiled them into its kernel).
    pub textured: bool,
    /// Whether the tracer followed the ray tree (the GPU: compiled it into its kernel).
    pub ray_tree: bool,
    /// Whether the tracer shaded glossy materials (the GPU: compiled them into its kernel).
    pub glossy: bool,
}

/// Units of progress one trace of `settings` reports (pixels, twice over when adaptive).
pub(super) fn progress_total(job: &JobSettings, settings: &RenderSettings) -> u64 {
    match job.adaptive {
        Some(_) => adaptive::progress_total(settings.area().width, settings.area().height),
        None => settings.area().pixels(),
    }
}

/// Renders `p` as `job` says, on `ctx` for the GPU (the job's one device, made by the caller).
pub(super) fn trace(
    p: &Prepared,
    job: &JobSettings,
    ctx: Option<&GpuContext>,
    on_event: &(dyn Fn(Event<'_>) + Sync),
) -> Result<Traced> {
    let progress = |pixels: u64| on_event(Event::Progress(pixels));
    let (scene, settings, frame) = (&p.scene, &p.settings, &p.frame);
    let mut gpu_report = None;
    let mut adaptive_report = None;
    let mut area_light_triangles = 0;
    let mut textured = scene.has_textures();
    let mut glossy = scene.has_glossy();
    let ray_tree;
    let image = match job.backend {
        Backend::Gpu => {
            // Exactly what an embedding application does: its own device, then a tracer on it.
            let ctx = ctx.expect("the job makes the GPU context");
            let options = GpuOptions {
                mailbox: p.mailbox,
                light_buffer_cache: job.light_buffer_cache,
                light_samples: job.light_samples,
                max_depth: job.max_depth,
                bounces: job.bounces,
                glossy_samples: job.glossy_samples,
                // The trace/shade split only where it is reported: two timed kernels cost more.
                phase_timing: job.stats,
                // Counters cost a read and write of the pixel's counter words per dispatch.
                counters: job.stats,
                packets: job.packets.unwrap_or(GpuOptions::default().packets),
                ..GpuOptions::default()
            };
            let accel = p.structure.as_accel();
            let mut tracer =
                GpuTracer::with_light_buffer(&ctx.device, &ctx.queue, scene, accel, p.light_buffer.as_ref(), options)?;
            if job.gpu_fault_for_test {
                tracer.inject_fault_for_test();
            }
            let image = match job.adaptive {
                Some(threshold) => {
                    let (image, report) =
                        adaptive::render_with_progress(&mut tracer, frame, settings, threshold, &progress)?;
                    adaptive_report = Some(report);
                    image
                }
                None => tracer.render(frame, settings, &progress)?,
            };
            if let Some(fault) = ctx.fault() {
                return Err(Error::Gpu(fault));
            }
            gpu_report = Some(GpuReport::new(ctx, tracer.timings()));
            area_light_triangles = tracer.area_light_triangles();
            textured = tracer.textured();
            ray_tree = tracer.follows_ray_tree();
            glossy = tracer.glossy();
            image
        }
        Backend::Reference => {
            let tracer = ReferenceTracer::new(scene, p.structure.uniform_grid("--reference")?)
                .with_area_lights(job.light_samples)
                .with_max_depth(job.max_depth)
                .with_bounces(job.bounces)
                .with_glossy_samples(job.glossy_samples);
            ray_tree = tracer.follows_ray_tree();
            tracer.render(frame, settings, &progress)
        }
        Backend::Cpu => {
            let tracer = CpuTracer::new(scene, p.structure.as_accel())
                .with_mailbox(p.mailbox)
                .with_packets(job.packets.unwrap_or(true))
                .with_light_buffer(p.light_buffer.as_ref(), job.light_buffer_cache)
                .with_area_lights(job.light_samples)
                .with_max_depth(job.max_depth)
                .with_bounces(job.bounces)
                .with_glossy_samples(job.glossy_samples);
            area_light_triangles = tracer.area_light_triangles();
            ray_tree = tracer.follows_ray_tree();
            match job.adaptive {
                Some(threshold) => {
                    let (image, report) =
                        adaptive::render_with_progress(&mut &tracer, frame, settings, threshold, &progress)?;
                    adaptive_report = Some(report);
                    image
                }
                None => tracer.render(frame, settings, &progress),
            }
        }
    };
    Ok(Traced { image, gpu_report, adaptive: adaptive_report, area_light_triangles, textured, ray_tree, glossy })
}
