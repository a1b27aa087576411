//! What `--stats` adds for the GPU path: which adapter ran and what the upload and readback cost.

use serde::Serialize;

use super::{GpuContext, GpuTimings};

/// GPU facts merged into the `--stats` JSON object.
#[derive(Clone, Debug, Serialize)]
pub struct GpuReport {
    /// Adapter name as the driver reports it.
    pub adapter: String,
    /// Driver name and version.
    pub driver: String,
    /// wgpu backend (Vulkan, Metal, Dx12, Gl).
    pub gpu_backend: String,
    /// Scene upload plus pipeline compilation, ms.
    pub upload_ms: f64,
    /// The part of `upload_ms` spent compiling the kernels (pipeline creation and the warm-up
    /// dispatch, where lavapipe compiles), ms.
    pub compile_ms: f64,
    /// Mapping and copying results back, ms.
    pub readback_ms: f64,
    /// Advance dispatches of the render that had a live pixel (each runs every live pixel for
    /// at most the budget of loop iterations), and the submits they went in.
    pub advance_dispatches: u32,
    /// Submits of the render (batches of advance dispatches, and the readback).
    pub submits: u32,
    /// Whether the device has timestamp queries, which `phases.trace_ms` and `shade_ms` need.
    pub timestamp_queries: bool,
}

impl GpuReport {
    /// From the context the tracer ran on and the tracer's timings.
    pub fn new(ctx: &GpuContext, timings: GpuTimings) -> GpuReport {
        let info = &ctx.info;
        GpuReport {
            adapter: info.name.clone(),
            driver: format!("{} {}", info.driver, info.driver_info).trim().to_owned(),
            gpu_backend: format!("{:?}", info.backend),
            upload_ms: timings.upload_ms,
            compile_ms: timings.compile_ms,
            readback_ms: timings.readback_ms,
            advance_dispatches: timings.advance_dispatches,
            submits: timings.submits,
            timestamp_queries: timings.timestamps,
        }
    }

    /// Adds these fields to a serialized stats object (`backend` is set to "gpu").
    pub fn merge_into(&self, stats: &mut serde_json::Value) {
        if let (Some(map), Ok(serde_json::Value::Object(extra))) = (stats.as_object_mut(), serde_json::to_value(self)) {
            map.insert("backend".into(), "gpu".into());
            map.extend(extra);
        }
    }
}
