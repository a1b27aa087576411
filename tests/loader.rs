//! glTF loading: every committed scene and shared model loads with the expected triangle count,
//! node transforms are applied, and unsupported input is refused with the right error.

mod common;

use common::{models_dir, scene_files, write_gltf, write_gltf_meshes, Primitive, MODELS};
use glam::{Quat, Vec3};
use gridtrace::scene::{self, LightKind, LoadOptions, Material};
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
        let options =
            LoadOptions { ignore_extensions: ignore.iter().map(|s| s.to_string()).collect(), ..Default::default() };
        let s = scene::load(&dir.join(file), &options).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(s.triangle_count(), expected, "{file}");
        // Textures on: the images present are decoded, the missing ones are named in a warning.
        let missing = s.warnings.iter().filter(|w| w.contains("name a missing image file")).count();
        let present = dir.join(file).parent().unwrap().read_dir().unwrap().any(|e| {
            let name = e.unwrap().file_name().to_string_lossy().to_lowercase();
            name.ends_with(".png") || name.ends_with(".jpg")
        });
        assert_eq!(s.has_textures(), present, "{file}: {:?}", s.warnings);
        assert_eq!(missing, images * (!present) as usize, "{file}: {:?}", s.warnings);
        // Textures off: no image is read, as before textures existed.
        let off = scene::load(&dir.join(file), &LoadOptions { textures: false, ..options }).unwrap();
        assert!(!off.has_textures() && off.texcoords.is_empty());
        let image_warnings = off.warnings.iter().filter(|w| w.contains("image(s) not read")).count();
        assert_eq!(image_warnings, images, "{file}: {:?}", off.warnings);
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
    // The unmodified helmet emits factor (1,1,1) times an emissive texture whose image the
    // shared copy lacks: the emission is left out, textures on or off.
    for textures in [true, false] {
        let options = LoadOptions { textures, ..Default::default() };
        let s = scene::load(&dir.join("DamagedHelmet/DamagedHelmet.gltf"), &options).unwrap();
        assert!(s.materials.iter().all(|m| m.emissive == Vec3::ZERO));
        assert!(!s.has_textures());
        let warned = s.warnings.iter().filter(|w| w.contains("emit through a texture")).count();
        assert_eq!(warned, 1, "{:?}", s.warnings);
    }
    // The geometry-only copy has lost the texture reference: its factor is plain emission.
    let g = scene::load(&dir.join("DamagedHelmet/DamagedHelmet.geom.gltf"), &LoadOptions::default()).unwrap();
    assert!(g.materials.iter().any(|m| m.emissive == Vec3::ONE));
}

#[test]
fn vertices_carried_beyond_f32_by_their_node_are_errors_naming_the_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("huge.gltf");
    let mesh = json!([{"name": "huge", "primitives": [{"attributes": {"POSITION": 0}}]}]);
    let far = [[0.0, 0.0, 0.0], [1e30, 0.0, 0.0], [0.0, 1.0, 0.0]];
    // Finite locally (so the local check passes) and finite as a scene at scale 1...
    write_gltf(&path, &far, None, json!({"meshes": mesh, "nodes": [{"mesh": 0}]}));
    assert!(scene::load(&path, &LoadOptions::default()).is_ok());
    // ...but 1e60 in world space, which f32 rounds to inf.
    write_gltf(&path, &far, None, json!({"meshes": mesh, "nodes": [{"mesh": 0, "scale": [1e30, 1e30, 1e30]}]}));
    match scene::load(&path, &LoadOptions::default()) {
        Err(e @ Error::BadMesh { .. }) => {
            let e = e.to_string();
            assert!(e.contains("mesh 0 (huge) primitive 0") && e.contains("vertex 1"), "{e}");
            assert!(e.contains("non-finite world position"), "{e}");
        }
        other => panic!("expected a bad-mesh error, got {:?}", other.map(|s| s.positions)),
    }
    // Two translations that are each finite in f32 but add up beyond it (a small mesh there).
    write_gltf(
        &path,
        &TRI,
        None,
        json!({"meshes": mesh, "scenes": [{"nodes": [1]}], "nodes": [
            {"mesh": 0, "translation": [3e38, 0.0, 0.0]},
            {"translation": [3e38, 0.0, 0.0], "children": [0]}
        ]}),
    );
    let e = scene::load(&path, &LoadOptions::default()).unwrap_err().to_string();
    assert!(e.contains("mesh 0 (huge)") && e.contains("vertex 0") && e.contains("non-finite world position"), "{e}");
}

/// A triangle tilted out of every axis plane.
const TILTED: [[f32; 3]; 3] = [[0.0, 0.0, 0.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0]];

#[test]
fn vertex_normals_go_to_world_space_by_the_inverse_transpose() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("normals.gltf");
    let e1 = Vec3::from(TILTED[1]) - Vec3::from(TILTED[0]);
    let e2 = Vec3::from(TILTED[2]) - Vec3::from(TILTED[0]);
    let face = e1.cross(e2).normalize();
    // The face normal at vertex 0; off-axis normals elsewhere (a diagonal scale keeps axes).
    let normals = [face.to_array(), Vec3::new(1.0, 1.0, 0.0).normalize().to_array(), [0.0, 0.6, 0.8]];
    let lit = Primitive { positions: &TILTED, normals: Some(&normals), ..Default::default() };
    let flat = Primitive { positions: &TRI, ..Default::default() };
    // Flat primitives before and after the one with normals: both fill paths of Scene::normals.
    let mesh: &[Primitive] = &[flat, lit, flat];
    let rotation = Quat::from_rotation_z(0.5) * Quat::from_rotation_x(0.3);
    let scale = Vec3::new(1.0, 4.0, 0.5);
    let q = rotation.to_array();
    write_gltf_meshes(
        &path,
        &[mesh],
        json!({"scenes": [{"nodes": [0, 1]}], "nodes": [
            {"mesh": 0, "rotation": q, "scale": scale.to_array()},
            // The same shape far smaller: in f32 its determinant (1e-42) would lose the inverse.
            {"mesh": 0, "rotation": q, "scale": (scale * 1e-14).to_array()}
        ]}),
    );
    let s = scene::load(&path, &LoadOptions::default()).unwrap();
    assert_eq!(s.positions.len(), 18);
    assert_eq!(s.normals.len(), s.positions.len(), "one normal per vertex once any primitive has normals");
    for instance in 0..2 {
        let base = instance * 9;
        for v in (base..base + 3).chain(base + 6..base + 9) {
            assert_eq!(s.normals[v], Vec3::ZERO, "vertex {v} has no normal: zero marks it flat");
        }
        let world: Vec<Vec3> = s.normals[base + 3..base + 6].to_vec();
        for (k, n) in world.iter().enumerate() {
            // M = R S, so M^-T = R S^-1: divide by the scale, then rotate.
            let want = (rotation * (Vec3::from(normals[k]) / scale)).normalize();
            assert!((*n - want).length() < 1e-5, "instance {instance} vertex {k}: {n} != {want}");
            assert!((n.length() - 1.0).abs() < 1e-6, "normalized: {n}");
            let naive = (rotation * (Vec3::from(normals[k]) * scale)).normalize();
            assert!((*n - naive).length() > 0.1, "the test tells M from M^-T at vertex {k}");
        }
        // The face normal stays perpendicular to the transformed triangle (what M^-T is for).
        if instance == 0 {
            let [p0, p1, p2] = [3, 4, 5].map(|i| s.positions[i]);
            for edge in [p1 - p0, p2 - p0] {
                assert!(world[0].dot(edge.normalize()).abs() < 1e-5, "{} . {edge}", world[0]);
            }
        }
    }
    // A scene where no primitive has normals stores none (every triangle is flat).
    write_gltf(&path, &TRI, None, json!({}));
    assert!(scene::load(&path, &LoadOptions::default()).unwrap().normals.is_empty());
}

#[test]
fn degenerate_normals_and_singular_nodes_give_flat_not_nan() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("zero.gltf");
    let normals = [[0.0, 0.0, 0.0], [f32::NAN, 0.0, 1.0], [0.0, 0.0, 1.0]];
    let mesh: &[Primitive] = &[Primitive { positions: &TRI, normals: Some(&normals), ..Default::default() }];
    // Node 1 has a zero scale on one axis (flattening the mesh): its matrix is singular.
    write_gltf_meshes(
        &path,
        &[mesh],
        json!({"scenes": [{"nodes": [0, 1]}], "nodes": [
            {"mesh": 0}, {"mesh": 0, "translation": [0.0, 0.0, 1.0], "scale": [1.0, 1.0, 0.0]}
        ]}),
    );
    let s = scene::load(&path, &LoadOptions::default()).unwrap();
    assert!(s.normals.iter().all(|n| n.is_finite()), "{:?}", s.normals);
    assert_eq!(&s.normals[..3], &[Vec3::ZERO, Vec3::ZERO, Vec3::Z]);
    assert_eq!(&s.normals[3..], &[Vec3::ZERO; 3]);
}

#[test]
fn material_factors_are_read_per_primitive_with_the_gltf_default() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("materials.gltf");
    let prim = |material| Primitive { positions: &TRI, material, ..Default::default() };
    let mesh: &[Primitive] = &[prim(Some(1)), prim(Some(0)), prim(None), prim(Some(2))];
    write_gltf_meshes(
        &path,
        &[mesh],
        json!({
            "extensionsUsed": ["KHR_materials_emissive_strength"],
            "materials": [
                {"pbrMetallicRoughness": {"baseColorFactor": [0.2, 0.4, 0.6, 0.5]}},
                {
                    "pbrMetallicRoughness": {"baseColorFactor": [0.9, 0.1, 0.3, 1.0], "metallicFactor": 0.0},
                    "emissiveFactor": [1.0, 0.5, 0.25],
                    "extensions": {"KHR_materials_emissive_strength": {"emissiveStrength": 4.0}}
                },
                {"name": "all defaults"}
            ]
        }),
    );
    let s = scene::load(&path, &LoadOptions::default()).unwrap();
    let of = |t: usize| s.materials[s.triangle_materials[t] as usize];
    assert_eq!(of(0), Material { base_color: Vec3::new(0.9, 0.1, 0.3), emissive: Vec3::new(4.0, 2.0, 1.0) });
    assert_eq!(of(1), Material { base_color: Vec3::new(0.2, 0.4, 0.6), emissive: Vec3::ZERO });
    // No material at all, and a material that sets nothing: glTF's defaults, white and dark.
    for t in [2, 3] {
        assert_eq!(of(t), Material { base_color: Vec3::ONE, emissive: Vec3::ZERO }, "triangle {t}");
    }
    assert_ne!(s.triangle_materials[2], s.triangle_materials[3], "the unset material is still its own");
}

#[test]
fn triangles_are_numbered_depth_first_over_nodes_then_primitives() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("order.gltf");
    // Primitive k: k + 1 triangles side by side, material k (so every range has its own count).
    let soups: Vec<Vec<[f32; 3]>> = (0..6)
        .map(|k| {
            (0..=k).flat_map(|j| [[0.0, j as f32, 0.0], [1.0, j as f32, 0.0], [0.0, j as f32 + 1.0, 0.0]]).collect()
        })
        .collect();
    let prim = |k: usize| Primitive { positions: &soups[k], material: Some(k), ..Default::default() };
    let (a, b, p, r): (&[Primitive], &[Primitive], &[Primitive], &[Primitive]) =
        (&[prim(0), prim(1)], &[prim(2), prim(3)], &[prim(4)], &[prim(5)]);
    let materials: Vec<_> = (0..6).map(|k| json!({"emissiveFactor": [k as f32 / 10.0, 0.0, 0.0]})).collect();
    // Node indices run against the visit order: the scene lists P then R; P's children are A
    // then B; P's own mesh comes before its children's.
    write_gltf_meshes(
        &path,
        &[a, b, p, r],
        json!({
            "materials": materials,
            "scenes": [{"nodes": [3, 0]}],
            "nodes": [
                {"mesh": 3, "translation": [40.0, 0.0, 0.0]},
                {"mesh": 1, "translation": [20.0, 0.0, 0.0]},
                {"mesh": 0, "translation": [10.0, 0.0, 0.0]},
                {"mesh": 2, "children": [2, 1]}
            ]
        }),
    );
    let s = scene::load(&path, &LoadOptions::default()).unwrap();
    // (primitive, node x) in visit order: P's, A's two, B's two, R's.
    let expected = [(4, 0.0), (0, 10.0), (1, 10.0), (2, 20.0), (3, 20.0), (5, 40.0)];
    let mut t = 0;
    for (k, x) in expected {
        for j in 0..=k {
            let material = s.materials[s.triangle_materials[t] as usize];
            assert_eq!(material.emissive.x, k as f32 / 10.0, "triangle {t} belongs to primitive {k}");
            let centroid = s.triangle(t as u32).iter().sum::<Vec3>() / 3.0 + s.origin.as_vec3();
            let want = Vec3::new(x + 1.0 / 3.0, j as f32 + 1.0 / 3.0, 0.0);
            assert!((centroid - want).length() < 1e-5, "triangle {t}: {centroid} != {want}");
            t += 1;
        }
    }
    assert_eq!(t, s.triangle_count());
}

#[test]
fn punctual_lights_keep_their_parameters_and_node_placement() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("lights.gltf");
    let parent_rotation = Quat::from_rotation_y(std::f32::consts::FRAC_PI_2);
    let parent_t = Vec3::new(1.0, 2.0, 3.0);
    let parent_s = Vec3::new(2.0, 3.0, 2.0);
    let child_rotation = Quat::from_rotation_x(-0.4);
    write_gltf(
        &path,
        &TRI,
        None,
        json!({
            "extensionsUsed": ["KHR_lights_punctual"],
            "extensions": {"KHR_lights_punctual": {"lights": [
                {"type": "point", "color": [0.5, 1.0, 0.25], "intensity": 7.0, "range": 12.0},
                {"type": "point"},
                {"type": "spot", "intensity": 3.0, "range": 5.0, "spot": {"innerConeAngle": 0.2, "outerConeAngle": 0.6}},
                {"type": "spot", "spot": {}},
                {"type": "directional", "color": [1.0, 0.9, 0.8], "intensity": 2.5}
            ]}},
            "scenes": [{"nodes": [0, 1]}],
            "nodes": [
                {"mesh": 0},
                {"translation": parent_t.to_array(), "rotation": parent_rotation.to_array(), "scale": parent_s.to_array(),
                 "children": [2, 3, 4, 5, 6]},
                {"extensions": {"KHR_lights_punctual": {"light": 0}}, "translation": [0.0, 0.0, 4.0]},
                {"extensions": {"KHR_lights_punctual": {"light": 1}}},
                {"extensions": {"KHR_lights_punctual": {"light": 2}}, "rotation": child_rotation.to_array()},
                {"extensions": {"KHR_lights_punctual": {"light": 3}}, "translation": [0.0, 1.0, 0.0]},
                {"extensions": {"KHR_lights_punctual": {"light": 4}}, "rotation": child_rotation.to_array()}
            ]
        }),
    );
    let s = scene::load(&path, &LoadOptions::default()).unwrap();
    assert_eq!(s.lights.len(), 5);
    // World placement: parent T R S applied to the child's own transform.
    let place = |p: Vec3| parent_t + parent_rotation * (parent_s * p);
    let aim = |local: Quat| (parent_rotation * (parent_s * (local * -Vec3::Z))).normalize();
    let close = |a: Vec3, b: Vec3| (a - b).length() < 1e-5;

    let point = s.lights[0];
    assert_eq!(point.kind, LightKind::Point);
    assert!(close(point.position, place(Vec3::new(0.0, 0.0, 4.0))), "{}", point.position);
    assert!(close(point.position, Vec3::new(9.0, 2.0, 3.0)), "{}", point.position);
    assert_eq!((point.color, point.intensity), (Vec3::new(0.5, 1.0, 0.25), 7.0));
    assert_eq!(point.range, Some(12.0), "range is the light's own, not scaled by the node");

    let default = s.lights[1];
    assert_eq!((default.color, default.intensity, default.range), (Vec3::ONE, 1.0, None), "glTF defaults");
    assert!(close(default.position, parent_t));

    let spot = s.lights[2];
    assert_eq!(spot.kind, LightKind::Spot { inner_cone: 0.2, outer_cone: 0.6 });
    assert_eq!((spot.intensity, spot.range), (3.0, Some(5.0)));
    assert!(close(spot.direction, aim(child_rotation)), "{} != {}", spot.direction, aim(child_rotation));
    assert!((spot.direction.length() - 1.0).abs() < 1e-6, "unit despite the non-uniform scale");

    let default_spot = s.lights[3];
    assert_eq!(default_spot.kind, LightKind::Spot { inner_cone: 0.0, outer_cone: std::f32::consts::FRAC_PI_4 });
    assert!(close(default_spot.position, place(Vec3::Y)), "{}", default_spot.position);
    assert!(close(default_spot.direction, aim(Quat::IDENTITY)), "{}", default_spot.direction);

    let sun = s.lights[4];
    assert_eq!(sun.kind, LightKind::Directional);
    assert_eq!((sun.color, sun.intensity, sun.range), (Vec3::new(1.0, 0.9, 0.8), 2.5, None));
    assert!(close(sun.direction, aim(child_rotation)), "{}", sun.direction);
}
