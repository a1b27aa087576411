//! The `gridtrace._native` Python module: one call, [`render`], over the renderer's own render
//! API ([`gridtrace::job::RenderJob`], the very code `gridtrace render` runs). It hands back raw
//! little-endian float32 buffers; `gridtrace/__init__.py` wraps them as numpy arrays, so this
//! crate needs no numpy headers.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use glam::Vec3;
use gridtrace::camera::CameraOverrides;
use gridtrace::job::tiles::Tile;
use gridtrace::job::{AccelChoice, Backend, Event, JobSettings, Outputs, RenderJob};
use gridtrace::render::AovSet;
use gridtrace::scene::LoadOptions;
use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

create_exception!(_native, Error, PyException, "A render that could not be done: the one-line message the CLI prints.");

/// A little-endian byte copy of `values`.
fn bytes_of(values: impl Iterator<Item = f32>) -> Vec<u8> {
    values.flat_map(f32::to_le_bytes).collect()
}

/// One of several names, or a one-line error naming them.
fn choose<T: Copy>(what: &str, given: &str, names: &[(&str, T)]) -> PyResult<T> {
    names.iter().find(|(n, _)| *n == given).map(|&(_, v)| v).ok_or_else(|| {
        let known: Vec<&str> = names.iter().map(|(n, _)| *n).collect();
        Error::new_err(format!("invalid {what} '{given}' (one of: {})", known.join(", ")))
    })
}

/// Renders the glTF file `path` and returns a dict: `width`, `height`, `color` (linear RGB,
/// float32, row-major from the top row), `depth`, `prim` and `visibility` (float32, where
/// asked for in `aovs`), and `stats` (the `--stats` JSON text, where `stats` is true).
/// Keyword arguments are `gridtrace render`'s flags (docs/cli.md); `tile` is `(i, n)` for
/// `--tile i/n`, `output` the `-o` image the CLI would write (written the same way, through a
/// temporary file and a rename). `progress(done, total)` is called as pixels finish. Errors
/// raise `gridtrace.Error` with the CLI's message.
#[pyfunction]
#[pyo3(signature = (
    path, *, backend = "cpu", adapter = None, width = None, height = None, camera = None,
    eye = None, target = None, up = None, fov = None, spp = 1, seed = None, adaptive = None,
    light_samples = 0, max_depth = None, bounces = None, glossy_samples = None, aperture = 0.0, focus_distance = None,
    time = None, shutter = 0.0, shutter_samples = None, accel = "auto", packets = None, tile = None, output = None,
    aovs = (true, true, true), stats = true, progress = None
))]
#[allow(clippy::too_many_arguments)]
fn render(
    py: Python<'_>,
    path: PathBuf,
    backend: &str,
    adapter: Option<String>,
    width: Option<u32>,
    height: Option<u32>,
    camera: Option<usize>,
    eye: Option<[f32; 3]>,
    target: Option<[f32; 3]>,
    up: Option<[f32; 3]>,
    fov: Option<f32>,
    spp: u32,
    seed: Option<u64>,
    adaptive: Option<f32>,
    light_samples: u32,
    max_depth: Option<u32>,
    bounces: Option<u32>,
    glossy_samples: Option<u32>,
    aperture: f32,
    focus_distance: Option<f32>,
    time: Option<f32>,
    shutter: f32,
    shutter_samples: Option<u32>,
    accel: &str,
    packets: Option<bool>,
    tile: Option<(u32, u32)>,
    output: Option<PathBuf>,
    aovs: (bool, bool, bool),
    stats: bool,
    progress: Option<PyObject>,
) -> PyResult<Py<PyDict>> {
    let defaults = JobSettings::default();
    let settings = JobSettings {
        backend: choose(
            "backend",
            backend,
            &[("cpu", Backend::Cpu), ("gpu", Backend::Gpu), ("reference", Backend::Reference)],
        )?,
        adapter,
        width,
        height,
        camera,
        overrides: CameraOverrides {
            eye: eye.map(Vec3::from),
            target: target.map(Vec3::from),
            up: up.map(Vec3::from),
            fov_degrees: fov,
        },
        spp,
        seed: seed.unwrap_or(defaults.seed),
        adaptive,
        light_samples,
        max_depth: max_depth.unwrap_or(defaults.max_depth),
        bounces: bounces.unwrap_or(defaults.bounces),
        glossy_samples: glossy_samples.unwrap_or(defaults.glossy_samples),
        aperture,
        focus_distance,
        accel: choose(
            "accel",
            accel,
            &[("auto", AccelChoice::Auto), ("grid", AccelChoice::Grid), ("two-level", AccelChoice::TwoLevel)],
        )?,
        packets,
        aovs: AovSet { depth: aovs.0, prim: aovs.1, visibility: aovs.2 },
        stats,
        load: LoadOptions { time, ..defaults.load.clone() },
        shutter,
        shutter_samples,
        tile: tile
            .map(|(i, n)| Tile::parse(&format!("{i}/{n}")))
            .transpose()
            .map_err(|e| Error::new_err(e.to_string()))?,
        ..defaults
    };
    let mut job = RenderJob::new(path, settings);
    if let Some(image) = output {
        job = job.with_outputs(Outputs::image(image));
    }
    // Progress from the render's threads, each call with the interpreter held; the first
    // exception the callback raises is raised once the render is done.
    let (done, total) = (AtomicU64::new(0), AtomicU64::new(0));
    let failed: Mutex<Option<PyErr>> = Mutex::new(None);
    let on_event = |event: Event<'_>| {
        let Some(callback) = &progress else { return };
        let now = match event {
            Event::Start { total: t } => {
                total.store(t, Ordering::Relaxed);
                0
            }
            Event::Progress(n) => done.fetch_add(n, Ordering::Relaxed) + n,
            _ => return,
        };
        Python::with_gil(|py| {
            if let Err(e) = callback.call1(py, (now, total.load(Ordering::Relaxed))) {
                failed.lock().expect("progress lock").get_or_insert(e);
            }
        });
    };
    let rendered = py.allow_threads(|| job.run(&on_event)).map_err(|e| Error::new_err(e.to_string()))?;
    if let Some(e) = failed.into_inner().expect("progress lock") {
        return Err(e);
    }
    let image = &rendered.image;
    let out = PyDict::new(py);
    out.set_item("width", image.width)?;
    out.set_item("height", image.height)?;
    let color = bytes_of(image.color.iter().flat_map(|c| c.to_array()));
    out.set_item("color", PyBytes::new(py, &color))?;
    for (name, values) in [("depth", &image.depth), ("prim", &image.prim), ("visibility", &image.visibility)] {
        if let Some(values) = values {
            out.set_item(name, PyBytes::new(py, &bytes_of(values.iter().copied())))?;
        }
    }
    if let Some(stats) = &rendered.stats {
        out.set_item("stats", stats.to_string())?;
    }
    Ok(out.unbind())
}

/// `gridtrace stitch`: stacks tile files (strips of rows, top first) into `output`.
#[pyfunction]
fn stitch(py: Python<'_>, tiles: Vec<PathBuf>, output: PathBuf) -> PyResult<()> {
    py.allow_threads(|| gridtrace::job::tiles::stitch(&tiles, &output)).map_err(|e| Error::new_err(e.to_string()))
}

/// `--frames`' file name of frame `frame`: `pattern` with its last run of `#` replaced by the
/// zero-padded number.
#[pyfunction]
fn frame_path(pattern: PathBuf, frame: u32) -> PyResult<PathBuf> {
    gridtrace::job::frames::frame_path(&pattern, frame).map_err(|e| Error::new_err(e.to_string()))
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(render, m)?)?;
    m.add_function(wrap_pyfunction!(stitch, m)?)?;
    m.add_function(wrap_pyfunction!(frame_path, m)?)?;
    m.add("Error", m.py().get_type::<Error>())?;
    Ok(())
}
