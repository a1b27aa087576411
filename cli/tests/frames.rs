//! `--frames A..B`: frames of an animation as independent jobs. Each frame is the still image at
//! its time, written under its own number; bad ranges and patterns are one line; a render
//! killed mid-sequence leaves only complete frames, and running it again completes the sequence
//! with the same images.

#[path = "../../tests/common/mod.rs"]
mod common;

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::moving_square;

fn gridtrace(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gridtrace")).args(args).output().expect("run gridtrace")
}

const VIEW: [&str; 8] = ["--eye", "1.5,0,6", "--target", "1.5,0,0", "--fov", "40", "-q", "--seed=7"];

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn each_frame_is_the_still_image_at_its_time() {
    let dir = tempfile::tempdir().unwrap();
    let scene = moving_square(dir.path());
    let pattern = dir.path().join("f_##.png");
    let out = gridtrace(
        &[
            &[
                "render",
                s(&scene),
                "-o",
                s(&pattern),
                "--frames",
                "0..3",
                "--fps",
                "2",
                "--width",
                "160",
                "--height",
                "40",
            ][..],
            &VIEW,
        ]
        .concat(),
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let frames: Vec<Vec<u8>> =
        (0..4).map(|f| std::fs::read(dir.path().join(format!("f_{f:02}.png"))).unwrap()).collect();
    assert_ne!(frames[0], frames[1], "the square moves between frames");
    for (f, bytes) in frames.iter().enumerate() {
        let single = dir.path().join(format!("single_{f}.png"));
        let time = format!("{}", f as f32 / 2.0);
        let out = gridtrace(
            &[&["render", s(&scene), "-o", s(&single), "--time", &time, "--width", "160", "--height", "40"][..], &VIEW]
                .concat(),
        );
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert!(std::fs::read(&single).unwrap() == *bytes, "frame {f} differs from --time {time}");
    }
}

#[test]
fn bad_ranges_and_patterns_are_one_line_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let scene = moving_square(dir.path());
    let numbered = dir.path().join("f_#.png");
    let plain = dir.path().join("f.png");
    let cases: [(Vec<&str>, &str); 6] = [
        (vec!["-o", s(&plain), "--frames", "0..2"], "needs a run of '#'"),
        (vec!["-o", s(&numbered), "--frames", "3..1"], "A..B"),
        (vec!["-o", s(&numbered), "--frames", "x"], "A..B"),
        (vec!["-o", s(&numbered), "--frames", "0..2", "--time", "1"], "leave out --time"),
        (vec!["-o", s(&numbered), "--frames", "0..2", "--fps", "0"], "--fps 0"),
        (vec!["-o", s(&plain), "--fps", "30"], "--fps needs --frames"),
    ];
    for (args, expected) in cases {
        let out = gridtrace(&[&["render", s(&scene)][..], &args, &VIEW].concat());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(expected) && err.trim().lines().count() == 1, "{args:?}: {err}");
    }
    let written: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(written.len(), 1, "only the scene is there: {written:?}");
}

#[test]
fn a_sequence_killed_midway_keeps_only_complete_frames_and_a_rerun_completes_it() {
    let dir = tempfile::tempdir().unwrap();
    let scene = moving_square(dir.path());
    let pattern = dir.path().join("k_##.png");
    let frames = "0..5";
    let size = ["--width", "960", "--height", "240", "--spp", "16"];
    let args = [&["render", s(&scene), "-o", s(&pattern), "--frames", frames, "--fps", "5"][..], &size, &VIEW].concat();
    let frame = |f: u32| dir.path().join(format!("k_{f:02}.png"));
    let mut child = Command::new(env!("CARGO_BIN_EXE_gridtrace"))
        .args(&args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Killed once the first frame is on disk: in the middle of a later one.
    let start = Instant::now();
    while !frame(0).exists() && start.elapsed() < Duration::from_secs(120) {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the render ended ({status}) before writing frame 0");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let _ = child.kill();
    let _ = child.wait();
    let done: Vec<u32> = (0..6).filter(|&f| frame(f).exists()).collect();
    assert!(done.contains(&0), "frame 0 was written before the kill");
    for &f in &done {
        let image = image::open(frame(f)).unwrap_or_else(|e| panic!("frame {f} is not a complete PNG: {e}"));
        assert_eq!((image.width(), image.height()), (960, 240), "frame {f}");
    }
    let kept: Vec<Vec<u8>> = done.iter().map(|&f| std::fs::read(frame(f)).unwrap()).collect();
    let out = gridtrace(&args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for f in 0..6 {
        assert!(frame(f).exists(), "the rerun wrote frame {f}");
    }
    for (&f, bytes) in done.iter().zip(&kept) {
        assert!(std::fs::read(frame(f)).unwrap() == *bytes, "frame {f} rendered again is the same image");
    }
    println!("killed after {:?} with frames {done:?} on disk; the rerun completed 0..=5", start.elapsed());
}
