//! `--time`: glTF node animations evaluated at one instant. A generated file animates one
//! triangle with a LINEAR translation, a STEP rotation and a CUBICSPLINE scale, and its vertices
//! are checked against the pose worked out by hand at times inside, on and past the keys; bad
//! animation data is refused in one line; the shared InterpolationTest model poses differently
//! at different times, the same on the CPU and the GPU.

mod common;

use std::path::Path;

use base64::Engine;
use glam::Vec3;
use gridtrace::camera::CameraOverrides;
use gridtrace::job::{Backend, JobSettings, RenderJob};
use gridtrace::scene::{self, LoadOptions};
use gridtrace::Error;
use serde_json::json;

/// Bytes of little-endian f32s.
fn floats(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|f| f.to_le_bytes()).collect()
}

/// A triangle (1,0,0), (0,1,0), (0,0,0) in node 0, with three channels over keys at 0, 1, 2 s:
/// translation LINEAR (0,0,0) -> (2,0,0) -> (2,4,0); rotation STEP identity -> 90 degrees about
/// z -> 180 degrees about z; scale CUBICSPLINE 1 -> 3 -> 1 with zero tangents. `edit` may
/// change the JSON before it is written.
fn animated_triangle(dir: &Path, edit: impl FnOnce(&mut serde_json::Value)) -> std::path::PathBuf {
    let h = std::f32::consts::FRAC_1_SQRT_2;
    let mut bin = Vec::new();
    let mut views = Vec::new();
    let mut view = |bytes: Vec<u8>| {
        views.push(json!({"buffer": 0, "byteOffset": bin.len(), "byteLength": bytes.len()}));
        bin.extend(bytes);
        views.len() - 1
    };
    let positions = view(floats(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]));
    let times = view(floats(&[0.0, 1.0, 2.0]));
    let translations = view(floats(&[0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 2.0, 4.0, 0.0]));
    let rotations = view(floats(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, h, h, 0.0, 0.0, 1.0, 0.0]));
    // CUBICSPLINE: per key an in tangent, the value and an out tangent.
    let mut scales = Vec::new();
    for s in [1.0, 3.0, 1.0] {
        scales.extend([0.0, 0.0, 0.0, s, s, s, 0.0, 0.0, 0.0]);
    }
    let scales = view(floats(&scales));
    let accessor = |view: usize, count: usize, kind: &str| json!({"bufferView": view, "componentType": 5126, "count": count, "type": kind});
    let mut doc = json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "accessors": [
            {"bufferView": positions, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 0]},
            {"bufferView": times, "componentType": 5126, "count": 3, "type": "SCALAR", "min": [0], "max": [2]},
            accessor(translations, 3, "VEC3"),
            accessor(rotations, 3, "VEC4"),
            accessor(scales, 9, "VEC3"),
        ],
        "animations": [{
            "channels": [
                {"sampler": 0, "target": {"node": 0, "path": "translation"}},
                {"sampler": 1, "target": {"node": 0, "path": "rotation"}},
                {"sampler": 2, "target": {"node": 0, "path": "scale"}},
            ],
            "samplers": [
                {"input": 1, "output": 2, "interpolation": "LINEAR"},
                {"input": 1, "output": 3, "interpolation": "STEP"},
                {"input": 1, "output": 4, "interpolation": "CUBICSPLINE"},
            ],
        }],
    });
    doc["bufferViews"] = json!(views);
    let uri =
        format!("data:application/octet-stream;base64,{}", base64::engine::general_purpose::STANDARD.encode(&bin));
    doc["buffers"] = json!([{"byteLength": bin.len(), "uri": uri}]);
    edit(&mut doc);
    let path = dir.join("animated.gltf");
    std::fs::write(&path, serde_json::to_vec_pretty(&doc).unwrap()).unwrap();
    path
}

/// The triangle's world vertices at `time`.
fn vertices(path: &Path, time: Option<f32>) -> Vec<Vec3> {
    let s = scene::load(path, &LoadOptions { time, ..LoadOptions::default() }).unwrap();
    s.positions.iter().map(|p| (p.as_dvec3() + s.origin).as_vec3()).collect()
}

fn assert_close(got: &[Vec3], expected: &[[f32; 3]], what: &str) {
    for (g, e) in got.iter().zip(expected) {
        assert!((*g - Vec3::from(*e)).length() < 1e-5, "{what}: {got:?}, expected {expected:?}");
    }
}

#[test]
fn channels_pose_the_node_as_worked_out_by_hand() {
    let dir = tempfile::tempdir().unwrap();
    let path = animated_triangle(dir.path(), |_| {});
    // No --time: the node's own (identity) transform.
    assert_close(&vertices(&path, None), &[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]], "rest");
    // 0.5 s: translation (1,0,0), rotation still the first key, scale smoothstep(0.5) = 2.
    assert_close(&vertices(&path, Some(0.5)), &[[3.0, 0.0, 0.0], [1.0, 2.0, 0.0], [1.0, 0.0, 0.0]], "0.5 s");
    // On the key at 1 s: translation (2,0,0), 90 degrees, scale 3.
    assert_close(&vertices(&path, Some(1.0)), &[[2.0, 3.0, 0.0], [-1.0, 0.0, 0.0], [2.0, 0.0, 0.0]], "1 s");
    // 1.5 s: translation (2,2,0), the second rotation key held (STEP), scale back to 2.
    assert_close(&vertices(&path, Some(1.5)), &[[2.0, 4.0, 0.0], [0.0, 2.0, 0.0], [2.0, 2.0, 0.0]], "1.5 s");
    // Before the first key and past the last: the end keys' values.
    assert_close(&vertices(&path, Some(-3.0)), &[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]], "-3 s");
    assert_close(&vertices(&path, Some(7.0)), &[[1.0, 4.0, 0.0], [2.0, 3.0, 0.0], [2.0, 4.0, 0.0]], "7 s");
    let late = scene::load(&path, &LoadOptions { time: Some(7.0), ..LoadOptions::default() }).unwrap();
    assert!(late.warnings.iter().any(|w| w.contains("past the animations' end (2.000 s)")), "{:?}", late.warnings);
}

#[test]
fn bad_animation_data_is_refused_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    type Edit = Box<dyn FnOnce(&mut serde_json::Value)>;
    let cases: Vec<(Edit, &str)> = vec![
        // Key times 0, 1, 2 read from 4 bytes on: 1, 2 and past the view.
        (Box::new(|d| d["accessors"][1]["count"] = json!(4)), "accessor 1"),
        (
            Box::new(|d| d["animations"][0]["samplers"][2]["interpolation"] = json!("LINEAR")),
            "9 output value(s) for 3 key(s)",
        ),
        (Box::new(|d| d["accessors"][3]["type"] = json!("VEC3")), "glTF rotations are VEC4"),
        (Box::new(|d| d["accessors"][1]["type"] = json!("VEC2")), "key times are SCALAR of FLOAT"),
    ];
    for (edit, expected) in cases {
        let path = animated_triangle(dir.path(), edit);
        let e = scene::load(&path, &LoadOptions { time: Some(0.5), ..LoadOptions::default() }).unwrap_err();
        let message = e.to_string();
        assert!(matches!(e, Error::GltfInvalid { .. }), "{message}");
        assert!(message.contains(expected) && !message.contains('\n'), "{message}");
        // Without --time the animations are not read, and the file renders at rest.
        assert!(scene::load(&path, &LoadOptions::default()).is_ok(), "{message}");
    }
    // Decreasing key times, written straight into the buffer.
    let path = animated_triangle(dir.path(), |_| {});
    let text = std::fs::read_to_string(&path).unwrap();
    let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
    let uri = doc["buffers"][0]["uri"].as_str().unwrap();
    let mut bin = base64::engine::general_purpose::STANDARD.decode(uri.split(',').nth(1).unwrap()).unwrap();
    bin[36 + 4..36 + 8].copy_from_slice(&5.0f32.to_le_bytes());
    let path = animated_triangle(dir.path(), |d| {
        let uri =
            format!("data:application/octet-stream;base64,{}", base64::engine::general_purpose::STANDARD.encode(&bin));
        d["buffers"][0]["uri"] = json!(uri);
    });
    let e = scene::load(&path, &LoadOptions { time: Some(0.5), ..LoadOptions::default() }).unwrap_err();
    assert!(e.to_string().contains("key times must increase strictly, but key 2 (2) follows 5"), "{e}");
    for bad in [f32::NAN, f32::INFINITY] {
        let e = scene::load(&path, &LoadOptions { time: Some(bad), ..LoadOptions::default() }).unwrap_err();
        assert!(e.to_string().starts_with("--time must be a finite number"), "{e}");
    }
}

#[test]
fn a_scene_without_animations_says_time_changes_nothing() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell-box.gltf");
    let at = |time| scene::load(&path, &LoadOptions { time, ..LoadOptions::default() }).unwrap();
    let (rest, timed) = (at(None), at(Some(1.0)));
    assert_eq!(rest.positions, timed.positions);
    assert_eq!((rest.posed_at, timed.posed_at), (None, None), "nothing was posed");
    assert!(timed.warnings.iter().any(|w| w.contains("no animations")), "{:?}", timed.warnings);
    assert!(!rest.warnings.iter().any(|w| w.contains("no animations")));
}

#[test]
fn the_interpolation_test_model_moves_with_time_the_same_on_cpu_and_gpu() {
    let Some(dir) = common::models_dir() else {
        println!("../shared/models not present: skipping");
        return;
    };
    let path = dir.join("InterpolationTest/InterpolationTest.gltf");
    let settings = |backend, time| JobSettings {
        backend,
        width: Some(96),
        height: Some(72),
        overrides: CameraOverrides {
            eye: Some(Vec3::new(0.0, 0.0, 20.0)),
            target: Some(Vec3::ZERO),
            ..Default::default()
        },
        load: LoadOptions { time, ..LoadOptions::default() },
        ..JobSettings::default()
    };
    let render = |backend, time| RenderJob::new(&path, settings(backend, time)).run(&|_| {}).unwrap().image.color;
    let factors = |time| {
        let job = JobSettings { stats: true, ..settings(Backend::Cpu, time) };
        let stats = RenderJob::new(&path, job).run(&|_| {}).unwrap().stats.unwrap();
        stats["factors"].as_array().unwrap().iter().map(|f| f.as_str().unwrap().to_owned()).collect::<Vec<_>>()
    };
    assert!(factors(Some(0.5)).contains(&"animation".to_owned()), "--stats names the factor paid for");
    assert!(!factors(None).contains(&"animation".to_owned()));
    let (rest, start, later) =
        (render(Backend::Cpu, None), render(Backend::Cpu, Some(0.0)), render(Backend::Cpu, Some(1.0)));
    assert_ne!(start, later, "the nodes move between 0 s and 1 s");
    assert_ne!(rest, later);
    if common::gpu_context().is_some() {
        // The GPU follows the CPU's arithmetic; lavapipe's reciprocals may flip a rare edge.
        let gpu = render(Backend::Gpu, Some(1.0));
        let differ = gpu.iter().zip(&later).filter(|(g, c)| (**g - **c).abs().max_element() > 1e-3).count();
        assert!(differ * 200 <= later.len(), "{differ} of {} pixels differ between GPU and CPU", later.len());
    }
}
