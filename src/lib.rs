//! gridtrace: a ray tracer whose acceleration structure is a uniform grid, flattened into two
//! arrays (`cell_start`, `prim_ids`) that a CPU reference tracer and WGSL compute shaders share.
//!
//! Data flows one way: [`scene`] (glTF in) -> [`grid`] (acceleration structure) ->
//! [`render`] (tracer) -> [`output`] (image files). [`job::RenderJob`] does all of it for one
//! file and a set of settings, as `gridtrace render` does; the pieces below are for callers
//! that need their own.
//!
//! This crate is the renderer alone: the command line, the bench, its plots and image metrics
//! live in `gridtrace-cli` (`cli/`), the Python binding in `python/`, each a layer over this
//! one.
//!
//! ```no_run
//! use gridtrace::{grid::{Grid, GridOptions}, render::{CpuTracer, RenderSettings}, scene};
//! let scene = scene::load("model.gltf".as_ref(), &scene::LoadOptions::default())?;
//! let grid = Grid::build(&scene, &GridOptions::default())?;
//! let settings = RenderSettings::default();
//! let frame = scene.default_camera().frame(settings.width, settings.height)?;
//! let image = CpuTracer::new(&scene, &grid).render(&frame, &settings, &|_| {});
//! gridtrace::output::write_rgb("out.png".as_ref(), image.width, image.height, &image.color)?;
//! # Ok::<(), gridtrace::Error>(())
//! ```
#![deny(missing_docs)]

pub mod accel;
pub mod brute;
pub mod camera;
pub mod error;
pub mod geometry;
pub mod gpu;
pub mod grid;
pub mod job;
pub mod light_buffer;
pub mod memory;
pub mod output;
pub mod packet;
pub mod render;
pub mod scene;
pub mod stats;
pub mod two_level;

pub use error::{Error, Result};
