//! glTF loading: every committed scene and shared model loads with the expected triangle count,
//! node transforms are applied, and unsupported input is refused with the right error.

mod common;

use common::{models_dir, scene_files, write_gltf, MODELS};
use glam::Vec3;
use gridtrace::scene::{self, LightKind, LoadOptions};
use gridtrace::Error;
use serde_json::json;

#[test]
fn shared_models_load_with_expected_triangle_counts() {
    let Some(dir) = models_dir() else {
        println!("../shared/models not present: skipping");
        return;
    };
    for (file, count) in MODELS {
        let s = scene::load(&dir.join(file), &LoadOptions::default()).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(s.triangle_count(), *count, "{file}");
        assert_eq!(s.triangle_materials.len(), *count);
        assert!(s.positions.iter().all(|p| p.is_finite()));
    }
}

#[test]
fn unmodified_models_load_despite_missing_images_and_vendor_extensions() {
    let Some(dir) = models_dir() else {
        println!("../shared/models not present: skipping");
        return;
    };
    // (file, its geometry-only copy, required vendor extensions, whether it names images)
    for (file, geom, ignore, images) in [
        ("Duck/Duck.gltf", "Duck/Duck.geom.gltf", vec![], 1),
        ("DamagedHelmet/DamagedHelmet.gltf", "DamagedHelmet/DamagedHelmet.geom.gltf", vec![], 1),
        ("Sponza/Sponza.gltf", "Sponza/Sponza.geom.gltf", vec!["AMD_split_roughnessMetallic", "MSFT_texture_dds"], 1),
        ("GasStation/GasStation.gltf", "GasStation/GasStation.geom.gltf", vec!["MSFT_texture_dds"], 0),
    ] {
        let expected = scene::load(&dir.join(geom), &LoadOptions::default()).unwrap().triangle_count();
        if !ignore.is_empty() {
            match scene::load(&dir.join(file), &LoadOptions::default()) {
                Err(Error::UnsupportedExtension { name, .. }) => assert!(ignore.contains(&name.as_str()), "{name}"),
                other => panic!(
                    "{file}: expected an unsupported-extension error, got {:?}",
                    other.map(|s| s.triangle_count())
                ),
            }
        }
        let options = LoadOptions { ignore_extensions: ignore.iter().map(|s| s.to_string()).collect() };
        let s = scene::load(&dir.join(file), &options).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(s.triangle_count(), expected, "{file}");
        let image_warnings = s.warnings.iter().filter(|w| w.contains("image(s) not read")).count();
        assert_eq!(image_warnings, images, "{file}: {:?}", s.warnings);
    }
}

#[test]
fn committed_scenes_load_with_cameras_and_lights() {
    let files = scene_files();
    assert!(files.iter().any(|f| f.extension().is_some_and(|e| e == "glb")), "a .glb scene is committed");
    for path in files {
        let s = scene::load(&path, &LoadOptions::default()).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(s.triangle_count() > 10, "{}", path.display());
        assert!(!s.cameras.is_empty(), "{} has a camera", path.display());
        assert!(!s.lights.is_empty(), "{} has lights", path.display());
        assert!(s.warnings.is_empty(), "{}: {:?}", path.display(), s.warnings);
    }
}

const TRI: [[f32; 3]; 3] = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];

#[test]
fn node_hierarchy_is_flattened_with_trs_and_matrices() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nodes.gltf");
    // Parent: translate (10,0,0), rotate 90 degrees about Z, scale 2. Child: matrix translating (0,0,5).
    let s = std::f32::consts::FRAC_1_SQRT_2;
    write_gltf(
        &path,
        &TRI,
        None,
        json!({
            "scenes": [{"nodes": [1]}],
            "nodes": [
                {"mesh": 0},
                {"translation": [10.0, 0.0, 0.0], "rotation": [0.0, 0.0, s, s], "scale": [2.0, 2.0, 2.0], "children": [2]},
                {"matrix": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,5,1], "children": [0]}
            ]
        }),
    );
    let scene = scene::load(&path, &LoadOptions::default()).unwrap();
    // The triangle lies 7 times its size from the origin: recentred, world = local + origin.
    assert!(scene.origin.length() > 10.0, "{:?}", scene.origin);
    let p = scene.triangle(0).map(|v| (v.as_dvec3() + scene.origin).as_vec3());
    let close = |a: Vec3, b: Vec3| (a - b).length() < 1e-5;
    assert!(close(p[0], Vec3::new(10.0, 0.0, 10.0)), "{:?}", p[0]);
    assert!(close(p[1], Vec3::new(10.0, 2.0, 10.0)), "{:?}", p[1]);
    assert!(close(p[2], Vec3::new(8.0, 0.0, 10.0)), "{:?}", p[2]);
}

#[test]
fn cameras_and_punctual_lights_are_placed_in_world_space() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cam.gltf");
    let s = std::f32::consts::FRAC_1_SQRT_2;
    write_gltf(
        &path,
        &TRI,
        None,
        json!({
            "extensionsUsed": ["KHR_lights_punctual"],
            "extensionsRequired": ["KHR_lights_punctual"],
            "extensions": {"KHR_lights_punctual": {"lights": [
                {"type": "spot", "intensity": 5.0, "color": [1.0, 0.5, 0.25], "spot": {"innerConeAngle": 0.1, "outerConeAngle": 0.5}},
                {"type": "directional", "intensity": 2.0}
            ]}},
            "cameras": [{"type": "perspective", "perspective": {"yfov": 0.7, "znear": 0.1}}],
            "scenes": [{"nodes": [0, 1, 2, 3]}],
            "nodes": [
                {"mesh": 0},
                {"camera": 0, "translation": [0.0, 0.0, 5.0]},
                {"extensions": {"KHR_lights_punctual": {"light": 0}}, "translation": [1.0, 2.0, 3.0], "rotation": [-s, 0.0, 0.0, s]},
                {"extensions": {"KHR_lights_punctual": {"light": 1}}, "rotation": [0.0, s, 0.0, s]}
            ]
        }),
    );
    let scene = scene::load(&path, &LoadOptions::default()).unwrap();
    assert_eq!(scene.cameras.len(), 1);
    let cam = scene.cameras[0];
    assert_eq!(cam.eye, Vec3::new(0.0, 0.0, 5.0));
    assert!(((cam.target - cam.eye).normalize() - -Vec3::Z).length() < 1e-6 && (cam.yfov - 0.7).abs() < 1e-7);
    assert_eq!(scene.lights.len(), 2);
    let spot = scene.lights[0];
    assert!(matches!(spot.kind, LightKind::Spot { .. }));
    assert!((spot.position - Vec3::new(1.0, 2.0, 3.0)).length() < 1e-6);
    assert!((spot.direction - -Vec3::Y).length() < 1e-5, "spot points down: {:?}", spot.direction);
    assert_eq!(spot.color, Vec3::new(1.0, 0.5, 0.25));
    let sun = scene.lights[1];
    assert_eq!(sun.kind, LightKind::Directional);
    assert!((sun.direction - -Vec3::X).length() < 1e-5, "{:?}", sun.direction);
}

#[test]
fn strips_fans_are_converted_and_lines_are_reported() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("modes.gltf");
    let quad = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]];
    write_gltf(
        &path,
        &quad,
        None,
        json!({"meshes": [{"primitives": [
            {"attributes": {"POSITION": 0}, "mode": 5},
            {"attributes": {"POSITION": 0}, "mode": 6},
            {"attributes": {"POSITION": 0}, "mode": 1},
            {"attributes": {"POSITION": 0}, "mode": 0}
        ]}]}),
    );
    let scene = scene::load(&path, &LoadOptions::default()).unwrap();
    assert_eq!(scene.triangle_count(), 4);
    let w: Vec<&String> = scene.warnings.iter().filter(|w| w.contains("skipped 2 primitive")).collect();
    assert_eq!(w.len(), 1, "{:?}", scene.warnings);
    assert!(w[0].contains("1 lines") && w[0].contains("1 points"), "{}", w[0]);
}

#[test]
fn glb_files_load_like_gltf_files() {
    let Some(dir) = models_dir() else { return };
    let json_text = std::fs::read_to_string(dir.join("Box/Box.gltf")).unwrap();
    let mut doc: serde_json::Value = serde_json::from_str(&json_text).unwrap();
    doc["buffers"][0].as_object_mut().unwrap().remove("uri");
    let bin = std::fs::read(dir.join("Box/Box0.bin")).unwrap();
    let mut js = serde_json::to_vec(&doc).unwrap();
    while js.len() % 4 != 0 {
        js.push(b' ');
    }
    let mut bin_chunk = bin.clone();
    while bin_chunk.len() % 4 != 0 {
        bin_chunk.push(0);
    }
    let total = 12 + 8 + js.len() + 8 + bin_chunk.len();
    let mut glb = Vec::new();
    glb.extend(b"glTF");
    glb.extend(2u32.to_le_bytes());
    glb.extend((total as u32).to_le_bytes());
    glb.extend((js.len() as u32).to_le_bytes());
    glb.extend(b"JSON");
    glb.extend(&js);
    glb.extend((bin_chunk.len() as u32).to_le_bytes());
    glb.extend(b"BIN\0");
    glb.extend(&bin_chunk);
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("box.glb");
    std::fs::write(&path, &glb).unwrap();
    let a = scene::load(&path, &LoadOptions::default()).unwrap();
    let b = scene::load(&dir.join("Box/Box.gltf"), &LoadOptions::default()).unwrap();
    assert_eq!(a.positions, b.positions);
    assert_eq!(a.triangles, b.triangles);
    // A truncated GLB is an error, not a panic.
    std::fs::write(&path, &glb[..glb.len() - 40]).unwrap();
    assert!(scene::load(&path, &LoadOptions::default()).is_err());
}

#[test]
fn bad_meshes_are_errors_naming_the_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nan.gltf");
    write_gltf(
        &path,
        &[[0.0, 0.0, 0.0], [f32::NAN, 0.0, 0.0], [0.0, 1.0, 0.0]],
        None,
        json!({"meshes": [{"name": "broken", "primitives": [{"attributes": {"POSITION": 0}}]}]}),
    );
    let e = scene::load(&path, &LoadOptions::default()).unwrap_err().to_string();
    assert!(e.contains("mesh 0 (broken)") && e.contains("non-finite"), "{e}");
    write_gltf(&path, &TRI, Some(&[0, 1, 7]), json!({}));
    let e = scene::load(&path, &LoadOptions::default()).unwrap_err().to_string();
    assert!(e.contains("out of range"), "{e}");
    write_gltf(&path, &TRI, None, json!({"nodes": [{}]}));
    assert!(matches!(scene::load(&path, &LoadOptions::default()), Err(Error::EmptyScene { .. })));
}

#[test]
fn emission_through_an_unread_texture_is_left_out() {
    let Some(dir) = models_dir() else { return };
    // The unmodified helmet emits factor (1,1,1) times an emissive texture that is never read.
    let s = scene::load(&dir.join("DamagedHelmet/DamagedHelmet.gltf"), &LoadOptions::default()).unwrap();
    assert!(s.materials.iter().all(|m| m.emissive == Vec3::ZERO));
    assert_eq!(s.warnings.iter().filter(|w| w.contains("emit through a texture")).count(), 1, "{:?}", s.warnings);
    // The geometry-only copy has lost the texture reference: its factor is plain emission.
    let g = scene::load(&dir.join("DamagedHelmet/DamagedHelmet.geom.gltf"), &LoadOptions::default()).unwrap();
    assert!(g.materials.iter().any(|m| m.emissive == Vec3::ONE));
}
