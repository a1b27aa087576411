//! `--shutter`: motion blur by time samples. A generated file moves an emissive unit square
//! (black base color, so only its emission shows) along x at 3 units per second; with the
//! shutter open from 0 s to 1 s it must smear over exactly its travel, every point of the middle
//! of the path covered for a third of the shutter, the same on the CPU and the GPU. Bad shutter
//! settings are refused in one line.

mod common;

use std::path::Path;

use common::moving_square;
use glam::Vec3;
use gridtrace::camera::CameraOverrides;
use gridtrace::job::{shutter, Backend, JobSettings, RenderJob};
use gridtrace::scene::LoadOptions;

const WIDTH: u32 = 160;
const HEIGHT: u32 = 40;
const ROW: usize = 20;

/// Looking straight at the square's path from z = 6.
fn settings(backend: Backend) -> JobSettings {
    JobSettings {
        backend,
        width: Some(WIDTH),
        height: Some(HEIGHT),
        overrides: CameraOverrides {
            eye: Some(Vec3::new(1.5, 0.0, 6.0)),
            target: Some(Vec3::new(1.5, 0.0, 0.0)),
            fov_degrees: Some(40.0),
            ..Default::default()
        },
        ..JobSettings::default()
    }
}

/// The red channel of the middle row.
fn row(path: &Path, job: JobSettings) -> Vec<f32> {
    let image = RenderJob::new(path, job).run(&|_| {}).unwrap().image;
    (0..WIDTH as usize).map(|x| image.color[ROW * WIDTH as usize + x].x).collect()
}

/// First and last column lit (above half) in a row.
fn lit(row: &[f32]) -> (usize, usize) {
    let first = row.iter().position(|&c| c > 0.5).expect("something lit");
    let last = row.iter().rposition(|&c| c > 0.5).unwrap();
    (first, last)
}

#[test]
fn a_square_moving_at_constant_speed_smears_over_exactly_its_travel() {
    let dir = tempfile::tempdir().unwrap();
    let path = moving_square(dir.path());
    let at = |t: f32| {
        row(
            &path,
            JobSettings { load: LoadOptions { time: Some(t), ..LoadOptions::default() }, ..settings(Backend::Cpu) },
        )
    };
    let (start, end) = (at(0.0), at(1.0));
    let ((a0, b0), (a1, b1)) = (lit(&start), lit(&end));
    assert!(start.iter().all(|&c| c == 0.0 || c == 1.0), "the still square shows its emission, 1, or nothing");
    assert!(a1 > b0 + 5, "the square travels more than its width: {a0}..{b0} then {a1}..{b1}");
    let k = 32;
    let blurred_job = |backend| JobSettings {
        load: LoadOptions { time: Some(0.0), ..LoadOptions::default() },
        shutter: 1.0,
        shutter_samples: Some(k),
        spp: 2 * k,
        stats: true,
        ..settings(backend)
    };
    let rendered = RenderJob::new(&path, blurred_job(Backend::Cpu)).run(&|_| {}).unwrap();
    let blurred: Vec<f32> = (0..WIDTH as usize).map(|x| rendered.image.color[ROW * WIDTH as usize + x].x).collect();
    // Nothing outside the travel, one pixel of sub-pixel jitter aside; something at both ends.
    for (x, &c) in blurred.iter().enumerate() {
        if x + 1 < a0 || x > b1 + 1 {
            assert_eq!(c, 0.0, "column {x} lies outside the travel {a0}..{b1} but shows {c}");
        }
    }
    assert!(blurred[a0] > 0.0 && blurred[b1] > 0.0, "both ends of the travel show the square");
    // Between the square's right edge at 0 s and its left edge at 1 s, every point is covered
    // for 1/3 of the shutter (its width over its travel): one of the K strata either way.
    let third = 1.0 / 3.0;
    for (x, &c) in blurred.iter().enumerate().take(a1 - 1).skip(b0 + 2) {
        assert!((c - third).abs() <= 1.0 / k as f32 + 1e-6, "column {x}: {c}, expected {third} +- 1/{k}");
    }
    // And the ends ramp: the first column is covered less than the middle.
    assert!(blurred[a0] < third && blurred[b1] < third, "the ends are covered for less than a third");
    let stats = rendered.stats.unwrap();
    let times: Vec<f64> = stats["temporal"]["times"].as_array().unwrap().iter().map(|t| t.as_f64().unwrap()).collect();
    assert_eq!(times.len(), k as usize);
    for (i, t) in times.iter().enumerate() {
        assert_eq!((t * k as f64).floor() as usize, i, "time sample {i} at {t} lies in its own stratum");
    }
    assert_eq!(stats["temporal"]["build_ms"].as_array().unwrap().len(), k as usize, "a build per time sample");
    assert!(stats["factors"].as_array().unwrap().iter().any(|f| f == "temporal"), "{}", stats["factors"]);
    assert_eq!(stats["spp"], 2 * k);
    assert_eq!(
        shutter::times(0.0, 1.0, k, JobSettings::default().seed),
        times.iter().map(|&t| t as f32).collect::<Vec<_>>()
    );
    if common::gpu_context().is_some() {
        let gpu = RenderJob::new(&path, blurred_job(Backend::Gpu)).run(&|_| {}).unwrap().image;
        // The same instants and samples; lavapipe's reciprocals may flip a rare edge sample.
        let pixels = rendered.image.color.len();
        let differ =
            gpu.color.iter().zip(&rendered.image.color).filter(|(g, c)| (**g - **c).abs().max_element() > 1e-5).count();
        assert!(differ * 200 <= pixels, "{differ} of {pixels} pixels differ between the GPU's blur and the CPU's");
    }
}

#[test]
fn one_time_sample_at_the_shutters_opening_is_the_still_image() {
    let dir = tempfile::tempdir().unwrap();
    let path = moving_square(dir.path());
    let t = shutter::times(0.25, 0.5, 1, JobSettings::default().seed)[0];
    assert!((0.25..0.75).contains(&t));
    let blurred = row(
        &path,
        JobSettings {
            load: LoadOptions { time: Some(0.25), ..LoadOptions::default() },
            shutter: 0.5,
            shutter_samples: Some(1),
            ..settings(Backend::Cpu)
        },
    );
    let still = row(
        &path,
        JobSettings { load: LoadOptions { time: Some(t), ..LoadOptions::default() }, ..settings(Backend::Cpu) },
    );
    assert_eq!(blurred, still, "one instant of the shutter renders that instant");
}

#[test]
fn bad_shutter_settings_are_one_line_each() {
    let dir = tempfile::tempdir().unwrap();
    let path = moving_square(dir.path());
    let cases: [(JobSettings, &str); 5] = [
        (JobSettings { shutter: -1.0, ..settings(Backend::Cpu) }, "--shutter -1"),
        (JobSettings { shutter: f32::NAN, ..settings(Backend::Cpu) }, "--shutter NaN"),
        (JobSettings { shutter: 1.0, shutter_samples: Some(0), ..settings(Backend::Cpu) }, "--shutter-samples 0"),
        (
            JobSettings { shutter: 1.0, shutter_samples: Some(9), spp: 8, ..settings(Backend::Cpu) },
            "--shutter-samples 9 needs",
        ),
        (
            JobSettings { shutter_samples: Some(4), spp: 8, ..settings(Backend::Cpu) },
            "--shutter-samples needs --shutter",
        ),
    ];
    for (job, expected) in cases {
        let message = RenderJob::new(&path, job).run(&|_| {}).unwrap_err().to_string();
        assert!(message.contains(expected) && !message.contains('\n'), "{message}");
    }
    let adaptive = JobSettings { shutter: 1.0, spp: 8, adaptive: Some(0.05), ..settings(Backend::Cpu) };
    let message = RenderJob::new(&path, adaptive).run(&|_| {}).unwrap_err().to_string();
    assert!(message.contains("--adaptive"), "{message}");
}
