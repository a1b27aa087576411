//! The GPU path: the CPU tracer's algorithm as WGSL compute shaders over the same flattened
//! grid, through wgpu. [`GpuContext`] opens a headless device (for the command line and tests);
//! [`GpuTracer`] takes any caller's device and queue, so an application can embed it.
//!
//! ```no_run
//! use gridtrace::{gpu::{GpuContext, GpuOptions, GpuTracer}, grid::{Grid, GridOptions}, render::RenderSettings, scene};
//! let scene = scene::load("model.gltf".as_ref(), &scene::LoadOptions::default())?;
//! let grid = Grid::build(&scene, &GridOptions::default())?;
//! let ctx = GpuContext::new(None)?;
//! let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, GpuOptions::default())?;
//! let settings = RenderSettings::default();
//! let frame = scene.default_camera().frame(settings.width, settings.height)?;
//! let image = tracer.render(&frame, &settings, &|_| {})?;
//! # Ok::<(), gridtrace::Error>(())
//! ```

mod band;
mod context;
pub mod layout;
mod pipeline;
mod report;
pub mod shaders;
mod texture;
mod tracer;
mod upload;
pub mod walk;

pub use context::GpuContext;
pub use report::GpuReport;
pub use tracer::{GpuOptions, GpuTimings, GpuTracer};
