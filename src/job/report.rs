//! After the render: the outputs written (all in full before any is renamed into place) and
//! the `--stats` object assembled.

use std::time::Instant;

use glam::Vec3;

use super::trace::Traced;
use super::{AovKind, JobSettings, Outputs, Prepared};
use crate::error::Result;
use crate::output::{self, Format};
use crate::render::RenderOutput;
use crate::stats::{LightBufferStats, Phases, RayTreeStats, RenderStats, TextureStats};

/// Writes every output, staged so that a failure leaves none; returns the milliseconds it took.
pub(super) fn write(outputs: &Outputs, image: &RenderOutput) -> Result<f64> {
    let gain = outputs.exposure.exp2();
    let color: Vec<Vec3> = match Format::from_path(&outputs.image, &[Format::Png]) {
        Ok(_) if gain != 1.0 => image.color.iter().map(|c| *c * gain).collect(),
        _ => image.color.clone(),
    };
    let start = Instant::now();
    let mut staged = vec![output::stage_rgb(&outputs.image, image.width, image.height, &color)?];
    for (kind, path) in &outputs.aovs {
        let (values, channel) = match kind {
            AovKind::Depth => (image.depth.as_ref(), "Z"),
            AovKind::Prim => (image.prim.as_ref(), "prim"),
            AovKind::Visibility => (image.visibility.as_ref(), "visibility"),
        };
        if let Some(v) = values {
            staged.push(output::stage_gray(path, image.width, image.height, v, channel)?);
        }
    }
    for file in staged {
        file.commit()?;
    }
    Ok(start.elapsed().as_secs_f64() * 1e3)
}

/// The `--stats` object (docs/stats.md): the structure, the render's counters, the phases and,
/// on the GPU, the device's report.
pub(super) fn stats(p: &Prepared, job: &JobSettings, traced: &Traced, write_ms: f64) -> serde_json::Value {
    let accel = p.structure.as_accel();
    let image = &traced.image;
    let mailbox = p.mailbox && job.backend != super::Backend::Reference;
    let mut stats =
        RenderStats::new(job.backend.name(), accel, image, p.settings.spp, p.scene.lights.len(), p.load_ms, mailbox);
    stats.light_buffer = p.light_buffer.as_ref().map(LightBufferStats::new);
    stats.world_origin = p.scene.origin.to_array();
    stats.adaptive = traced.adaptive;
    stats.light_samples = job.light_samples;
    stats.area_light_triangles = traced.area_light_triangles;
    stats.textures = if traced.textured { TextureStats::new(&p.scene) } else { None };
    stats.ray_tree = traced.ray_tree.then(|| RayTreeStats::new(image, job.max_depth, job.glossy_samples));
    let paid = [
        ("textures", traced.textured),
        ("ray_tree", traced.ray_tree),
        ("glossy", traced.glossy),
        ("area_lights", traced.area_light_triangles > 0),
        ("light_buffer", p.light_buffer.is_some()),
        ("adaptive", stats.adaptive.is_some()),
        ("focal", p.frame.lens.is_some()),
        ("indirect", job.bounces > 0),
        ("animation", p.scene.posed_at.is_some()),
    ];
    stats.factors = paid.iter().filter(|(_, on)| *on).map(|(name, _)| *name).collect();
    let gpu = traced.gpu_report.as_ref();
    stats.phases = Phases {
        load_ms: p.load_ms,
        grid_build_ms: accel.build_ms(),
        light_buffer_build_ms: p.light_buffer.as_ref().map(|b| b.build_ms),
        upload_ms: gpu.map(|r| r.upload_ms),
        readback_ms: gpu.map(|r| r.readback_ms),
        write_ms,
        ..Phases::default()
    };
    stats.phases.set_render(image);
    let mut json = serde_json::to_value(&stats).unwrap_or_default();
    if let Some(report) = gpu {
        report.merge_into(&mut json);
    }
    if let (Some(tile), Some(region)) = (job.tile, p.settings.region) {
        json["tile"] = serde_json::json!({
            "index": tile.index,
            "count": tile.count,
            "first_row": region.y0,
            "rows": region.height,
            "image_width": p.settings.width,
            "image_height": p.settings.height,
        });
    }
    json
}
