//! Temporal samples in the bench: a configuration with a `time` and a `shutter` renders the
//! image `render --time --shutter` renders (the same instants, shares and seeds, bit for bit),
//! builds a structure per instant inside its timing, and is measured against a reference over
//! the same shutter, the one `render --reference --shutter` gives.

#[path = "../../tests/common/mod.rs"]
mod common;

use glam::Vec3;
use gridtrace::camera::CameraOverrides;
use gridtrace::job::{Backend, JobSettings, RenderJob};
use gridtrace::scene::LoadOptions;
use gridtrace_cli::bench::{render_reference, run_config, PreparedScene, Reference, Sweep};

#[test]
fn a_moving_bench_row_renders_what_render_shutter_renders() {
    let dir = tempfile::tempdir().unwrap();
    let path = common::moving_square(dir.path());
    let sweep_path = dir.path().join("sweep.json");
    let sweep = serde_json::json!({
        "scenes": [{"path": path, "eye": [1.5, 0.0, 6.0], "target": [1.5, 0.0, 0.0], "fov": 40}],
        "width": 80, "height": 20, "repetitions": 2, "reference_spp": 64,
        "configs": [{"name": "blur", "spp": 8, "time": 0.25, "shutter": 0.5, "shutter_samples": 4}]
    });
    std::fs::write(&sweep_path, sweep.to_string()).unwrap();
    let sweep = Sweep::load(&sweep_path).unwrap();
    let config = &sweep.configs[0];
    let prepared = PreparedScene::for_entry(&sweep.scenes[0], 80, 20).unwrap();
    let job = |backend, spp, shutter_samples| JobSettings {
        backend,
        width: Some(80),
        height: Some(20),
        overrides: CameraOverrides {
            eye: Some(Vec3::new(1.5, 0.0, 6.0)),
            target: Some(Vec3::new(1.5, 0.0, 0.0)),
            fov_degrees: Some(40.0),
            ..Default::default()
        },
        spp,
        load: LoadOptions { time: Some(0.25), ..LoadOptions::default() },
        shutter: 0.5,
        shutter_samples,
        stats: true,
        ..JobSettings::default()
    };
    let rendered = RenderJob::new(&path, job(Backend::Cpu, 8, Some(4))).run(&|_| {}).unwrap();
    let stats = rendered.stats.unwrap();
    // The job's image as the row's reference: the row's error against it is exactly zero.
    let own = Reference { spp: 8, color: rendered.image.color.clone(), render_ms: 0.0 };
    let row = run_config(&prepared, 2, config, None, Some(&own)).unwrap();
    assert_eq!(row.rmse, Some(0.0), "the bench's blurred image is render --shutter's, bit for bit");
    assert!(rendered.image.color.iter().any(|c| c.x > 0.0 && c.x < 1.0), "the square is blurred");
    let builds: f64 = stats["temporal"]["build_ms"].as_array().unwrap().iter().map(|b| b.as_f64().unwrap()).sum();
    assert!(builds > 0.0 && row.build_ms > 0.0, "four builds per image: {} ms (the job's: {builds})", row.build_ms);
    assert_eq!(row.primary_rays, rendered.image.primary.rays, "the same camera rays");
    assert_eq!(row.shadow_rays, rendered.image.shadow.rays, "the same shadow rays");
    // The reference over the same shutter: render --reference's, two samples per instant.
    let reference = render_reference(&prepared, 64, config.reference_model()).unwrap();
    let job_reference = RenderJob::new(&path, job(Backend::Reference, 64, Some(32))).run(&|_| {}).unwrap().image;
    assert_eq!(reference.color, job_reference.color, "the bench's reference is render --reference --shutter's");
    assert_ne!(reference.color, own.color, "64 samples over the shutter are not 8");
}
