//! The library's render job is what `gridtrace render` runs: the same files, the same stats, the
//! same refusals, and its progress, notes and warnings arrive as events in order.

use std::path::Path;
use std::process::Command;
use std::sync::Mutex;

use gridtrace::job::{AccelChoice, Backend, Event, JobSettings, Outputs, RenderJob};

fn scene(name: &str) -> std::path::PathBuf {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("scenes").join(name)
}

/// What a job reported, in order, as text.
fn collect(job: &RenderJob) -> (gridtrace::Result<gridtrace::job::Rendered>, Vec<String>) {
    let events = Mutex::new(Vec::new());
    let result = job.run(&|e| {
        let text = match e {
            Event::Progress(n) => format!("progress {n}"),
            other => format!("{other:?}"),
        };
        events.lock().unwrap().push(text);
    });
    (result, events.into_inner().unwrap())
}

#[test]
fn a_job_writes_the_files_the_cli_writes() {
    let dir = tempfile::tempdir().unwrap();
    let (cli_png, cli_depth) = (dir.path().join("cli.png"), dir.path().join("cli-depth.pfm"));
    let out = Command::new(env!("CARGO_BIN_EXE_gridtrace"))
        .args(["render", scene("many-nodes.gltf").to_str().unwrap(), "-o", cli_png.to_str().unwrap()])
        .args(["--width", "48", "--spp", "4", "--aov", &format!("depth={}", cli_depth.display()), "--exposure", "1"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    let (png, depth) = (dir.path().join("job.png"), dir.path().join("job-depth.pfm"));
    let settings = JobSettings { width: Some(48), spp: 4, ..JobSettings::default() };
    let outputs =
        Outputs { image: png.clone(), aovs: vec![(gridtrace::job::AovKind::Depth, depth.clone())], exposure: 1.0 };
    let (rendered, events) = collect(&RenderJob::new(scene("many-nodes.gltf"), settings).with_outputs(outputs));
    let rendered = rendered.unwrap();
    assert_eq!(std::fs::read(&png).unwrap(), std::fs::read(&cli_png).unwrap());
    assert_eq!(std::fs::read(&depth).unwrap(), std::fs::read(&cli_depth).unwrap());
    assert!(rendered.stats.is_none() && rendered.image.depth.is_some());

    // The CLI's notes are the job's notes; progress adds up to what Start announced.
    let stderr = String::from_utf8_lossy(&out.stderr);
    let notes: Vec<&String> = events.iter().filter(|e| e.starts_with("Note")).collect();
    assert_eq!(notes.len(), stderr.lines().filter(|l| l.starts_with("note: ")).count(), "{events:?}");
    let start = events.iter().position(|e| e.starts_with("Start")).expect("a Start event");
    let total: u64 = events[start].trim_start_matches("Start { total: ").trim_end_matches(" }").parse().unwrap();
    let done: u64 = events.iter().filter_map(|e| e.strip_prefix("progress ")).map(|n| n.parse::<u64>().unwrap()).sum();
    let pixels = rendered.image.width as u64 * rendered.image.height as u64;
    assert_eq!((total, done), (pixels, pixels));
    assert_eq!(events.last().map(String::as_str), Some("Finish"));
    assert!(events[..start].iter().all(|e| !e.starts_with("progress")));
}

#[test]
fn a_job_in_memory_reports_the_cli_stats() {
    let settings = JobSettings { width: Some(32), height: Some(32), stats: true, ..JobSettings::default() };
    let (rendered, _) = collect(&RenderJob::new(scene("cornell-box.gltf"), settings));
    let rendered = rendered.unwrap();
    let stats = rendered.stats.expect("stats asked for");
    assert_eq!(stats["backend"], "cpu");
    assert_eq!(stats["accel"], "two-level");
    assert_eq!((stats["width"].as_u64(), stats["height"].as_u64()), (Some(32), Some(32)));
    assert_eq!(stats["primary_rays"].as_u64(), Some(32 * 32));
    assert_eq!(rendered.image.color.len(), 32 * 32);
}

#[test]
fn a_job_refuses_what_the_cli_refuses_before_reading_the_scene() {
    let refused = |settings: JobSettings, outputs: Option<Outputs>| {
        let mut job = RenderJob::new("no-such-scene.gltf", settings);
        job.outputs = outputs;
        let (result, events) = collect(&job);
        assert!(events.is_empty(), "{events:?}");
        result.expect_err("refused").to_string()
    };
    let two_level_reference =
        JobSettings { backend: Backend::Reference, accel: AccelChoice::TwoLevel, ..JobSettings::default() };
    assert_eq!(
        refused(two_level_reference, None),
        "--accel two-level is not for --reference: the reference walks the uniform grid (use --accel grid)"
    );
    let few = JobSettings { spp: 2, adaptive: Some(0.1), ..JobSettings::default() };
    assert!(refused(few, None).contains("--adaptive needs --spp 4 or more"));
    let bmp = Outputs::image("x.bmp");
    assert!(refused(JobSettings::default(), Some(bmp)).contains("bmp"));
    // All settings fine: the missing scene is the error.
    assert!(refused(JobSettings::default(), None).contains("no-such-scene.gltf"));
}
