//! Helpers shared by the integration tests: where the models are, and ray sets that cover the
//! cases the grid must get right (inside, outside, on faces, axis-parallel, camera rays).
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use base64::Engine;
use glam::Vec3;
use gridtrace::geometry::{Aabb, Ray};

/// The repository's root: the package's folder, or its parent for the command line's package
/// (`cli/`, whose tests include this file too).
pub fn repo_root() -> &'static Path {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    if manifest.join("shaders").is_dir() {
        manifest
    } else {
        manifest.parent().expect("cli/ lies in the repository")
    }
}

/// `../shared/models` beside the checkout (present in CI; absent in a bare clone).
pub fn models_dir() -> Option<PathBuf> {
    let dir = repo_root().join("../shared/models");
    dir.is_dir().then_some(dir)
}

/// Shared models that load as they are, with their triangle counts after instancing
/// (from `../shared/models/README.md`).
pub const MODELS: &[(&str, usize)] = &[
    ("Box/Box.gltf", 12),
    ("CornellBox/CornellBox-Original.gltf", 36),
    ("Duck/Duck.geom.gltf", 4_212),
    ("DamagedHelmet/DamagedHelmet.geom.gltf", 15_452),
    ("StanfordBunny/stanford-bunny.gltf", 69_451),
    ("GasStation/GasStation.geom.gltf", 99_002),
    ("2CylinderEngine/2CylinderEngine.gltf", 121_496),
    ("Sponza/Sponza.geom.gltf", 262_087),
];

/// The scenes committed in `scenes/`.
pub fn scene_files() -> Vec<PathBuf> {
    let dir = repo_root().join("scenes");
    let mut files: Vec<PathBuf> =
        std::fs::read_dir(dir).map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect()).unwrap_or_default();
    files.retain(|p| matches!(p.extension().and_then(|e| e.to_str()), Some("gltf" | "glb")));
    files.sort();
    files
}

/// Deterministic xorshift generator, so failures reproduce.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    pub fn f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.f32()
    }
    pub fn point_in(&mut self, b: &Aabb) -> Vec3 {
        Vec3::new(self.range(b.min.x, b.max.x), self.range(b.min.y, b.max.y), self.range(b.min.z, b.max.z))
    }
    pub fn unit(&mut self) -> Vec3 {
        loop {
            let v = Vec3::new(self.range(-1.0, 1.0), self.range(-1.0, 1.0), self.range(-1.0, 1.0));
            let l = v.length();
            if l > 0.05 && l <= 1.0 {
                return v / l;
            }
        }
    }
}

/// `n` rays of every kind for box `b`: origins inside, outside (aimed at a point inside),
/// exactly on the box faces, and axis-parallel rays (with +0 and -0 components).
pub fn test_rays(b: &Aabb, n: usize, seed: u64) -> Vec<Ray> {
    let mut rng = Rng(seed | 1);
    let mut rays = Vec::with_capacity(n);
    let c = b.center();
    let r = b.extent().length().max(1e-3);
    let axes = [Vec3::X, Vec3::Y, Vec3::Z];
    for i in 0..n {
        let ray = match i % 5 {
            0 => Ray::new(rng.point_in(b), rng.unit()),
            1 => {
                let o = c + rng.unit() * r * 1.5;
                let t = rng.point_in(b);
                Ray::new(o, (t - o).normalize())
            }
            2 => {
                // On a face: one coordinate pinned to the box's min or max.
                let mut o = rng.point_in(b);
                let a = (rng.next_u64() % 3) as usize;
                o[a] = if rng.next_u64() % 2 == 0 { b.min[a] } else { b.max[a] };
                Ray::new(o, rng.unit())
            }
            3 => {
                let a = (rng.next_u64() % 3) as usize;
                let sign = if rng.next_u64() % 2 == 0 { 1.0 } else { -1.0 };
                let mut d = axes[a] * sign;
                // Negative zeros in the other components.
                for k in 0..3 {
                    if k != a && rng.next_u64() % 2 == 0 {
                        d[k] = -0.0;
                    }
                }
                let mut o = rng.point_in(b);
                o[a] = if sign > 0.0 { b.min[a] - 0.1 * r } else { b.max[a] + 0.1 * r };
                if rng.next_u64() % 3 == 0 {
                    o[a] = rng.range(b.min[a], b.max[a]);
                }
                Ray::new(o, d)
            }
            _ => {
                // Axis-parallel from inside.
                let a = (rng.next_u64() % 3) as usize;
                let sign = if rng.next_u64() % 2 == 0 { 1.0 } else { -1.0 };
                Ray::new(rng.point_in(b), axes[a] * sign)
            }
        };
        rays.push(ray);
    }
    rays
}

/// A glTF file with one mesh in a base64 data URI. `extra` is merged into the top-level object.
pub fn write_gltf(path: &Path, positions: &[[f32; 3]], indices: Option<&[u32]>, extra: serde_json::Value) {
    let mut bin: Vec<u8> = positions.iter().flatten().flat_map(|f| f.to_le_bytes()).collect();
    let pos_len = bin.len();
    if let Some(ix) = indices {
        bin.extend(ix.iter().flat_map(|i| i.to_le_bytes()));
    }
    let mut lo = [f32::MAX; 3];
    let mut hi = [f32::MIN; 3];
    for p in positions {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let uri =
        format!("data:application/octet-stream;base64,{}", base64::engine::general_purpose::STANDARD.encode(&bin));
    let mut accessors = vec![serde_json::json!({
        "bufferView": 0, "componentType": 5126, "count": positions.len(), "type": "VEC3", "min": lo, "max": hi
    })];
    let mut views = vec![serde_json::json!({"buffer": 0, "byteOffset": 0, "byteLength": pos_len})];
    let mut primitive = serde_json::json!({"attributes": {"POSITION": 0}});
    if let Some(ix) = indices {
        views.push(serde_json::json!({"buffer": 0, "byteOffset": pos_len, "byteLength": ix.len() * 4}));
        accessors
            .push(serde_json::json!({"bufferView": 1, "componentType": 5125, "count": ix.len(), "type": "SCALAR"}));
        primitive["indices"] = serde_json::json!(1);
    }
    let doc = serde_json::json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [primitive]}],
        "buffers": [{"byteLength": bin.len(), "uri": uri}],
        "bufferViews": views,
        "accessors": accessors,
    });
    write_merged(path, doc, &extra);
}

/// Writes `doc` with the top-level entries of `extra` merged into it (replacing its own).
fn write_merged(path: &Path, mut doc: serde_json::Value, extra: &serde_json::Value) {
    if let (Some(d), Some(e)) = (doc.as_object_mut(), extra.as_object()) {
        for (k, v) in e {
            d.insert(k.clone(), v.clone());
        }
    }
    std::fs::write(path, serde_json::to_vec_pretty(&doc).unwrap()).unwrap();
}

/// One triangle primitive for [`write_gltf_meshes`].
#[derive(Clone, Copy, Default)]
pub struct Primitive<'a> {
    pub positions: &'a [[f32; 3]],
    /// Per-vertex NORMAL, parallel to `positions`.
    pub normals: Option<&'a [[f32; 3]]>,
    pub indices: Option<&'a [u32]>,
    /// Index into the `materials` that `extra` supplies.
    pub material: Option<usize>,
}

/// A glTF file whose mesh `m` holds the primitives `meshes[m]`, every accessor in one base64
/// data URI. By default node `m` instances mesh `m` and the scene lists every node; `extra`
/// (merged into the top-level object) replaces `nodes` and `scenes` where a test needs a
/// hierarchy, and adds `materials`, lights and cameras.
pub fn write_gltf_meshes(path: &Path, meshes: &[&[Primitive]], extra: serde_json::Value) {
    let mut bin: Vec<u8> = Vec::new();
    let mut views = Vec::new();
    let mut accessors = Vec::new();
    // Appends one accessor over `bytes` and returns its index.
    let mut push = |bytes: Vec<u8>, accessor: serde_json::Value| {
        views.push(serde_json::json!({"buffer": 0, "byteOffset": bin.len(), "byteLength": bytes.len()}));
        bin.extend(bytes);
        let mut accessor = accessor;
        accessor["bufferView"] = serde_json::json!(views.len() - 1);
        accessors.push(accessor);
        accessors.len() - 1
    };
    let vec3s = |v: &[[f32; 3]]| -> Vec<u8> { v.iter().flatten().flat_map(|f| f.to_le_bytes()).collect() };
    let mut json_meshes = Vec::new();
    for prims in meshes {
        let mut json_prims = Vec::new();
        for p in prims.iter() {
            let mut lo = [f32::MAX; 3];
            let mut hi = [f32::MIN; 3];
            for v in p.positions {
                for a in 0..3 {
                    lo[a] = lo[a].min(v[a]);
                    hi[a] = hi[a].max(v[a]);
                }
            }
            let count = p.positions.len();
            let position = push(
                vec3s(p.positions),
                serde_json::json!({"componentType": 5126, "count": count, "type": "VEC3", "min": lo, "max": hi}),
            );
            let mut prim = serde_json::json!({"attributes": {"POSITION": position}});
            if let Some(n) = p.normals {
                assert_eq!(n.len(), count, "one normal per vertex");
                let normal = push(vec3s(n), serde_json::json!({"componentType": 5126, "count": count, "type": "VEC3"}));
                prim["attributes"]["NORMAL"] = serde_json::json!(normal);
            }
            if let Some(ix) = p.indices {
                let bytes = ix.iter().flat_map(|i| i.to_le_bytes()).collect();
                let index =
                    push(bytes, serde_json::json!({"componentType": 5125, "count": ix.len(), "type": "SCALAR"}));
                prim["indices"] = serde_json::json!(index);
            }
            if let Some(m) = p.material {
                prim["material"] = serde_json::json!(m);
            }
            json_prims.push(prim);
        }
        json_meshes.push(serde_json::json!({"primitives": json_prims}));
    }
    let uri =
        format!("data:application/octet-stream;base64,{}", base64::engine::general_purpose::STANDARD.encode(&bin));
    let nodes: Vec<serde_json::Value> = (0..meshes.len()).map(|m| serde_json::json!({"mesh": m})).collect();
    let doc = serde_json::json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": (0..meshes.len()).collect::<Vec<_>>()}],
        "nodes": nodes,
        "meshes": json_meshes,
        "buffers": [{"byteLength": bin.len(), "uri": uri}],
        "bufferViews": views,
        "accessors": accessors,
    });
    write_merged(path, doc, &extra);
}

/// A GPU device, or `None` (with the reason printed) when there is no adapter; under `CI=true`
/// a missing adapter fails the test instead of skipping it silently.
pub fn gpu_context() -> Option<gridtrace::gpu::GpuContext> {
    match gridtrace::gpu::GpuContext::new(None) {
        Ok(c) => Some(c),
        Err(e) if std::env::var("CI").as_deref() == Ok("true") => panic!("CI=true but no GPU adapter: {e}"),
        Err(e) => {
            eprintln!("skipping the GPU half of this test: {e}");
            None
        }
    }
}

#[allow(dead_code)]
fn le_floats(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|f| f.to_le_bytes()).collect()
}

/// An emissive square (black base color: only its emission shows), [-0.5, 0.5]^2 at z = 0,
/// translated LINEAR from (0, 0, 0) at 0 s to (3, 0, 0) at 1 s: `moving-square.gltf` in `dir`.
#[allow(dead_code)]
pub fn moving_square(dir: &Path) -> PathBuf {
    let mut bin = Vec::new();
    let mut views = Vec::new();
    let mut view = |bytes: Vec<u8>| {
        views.push(serde_json::json!({"buffer": 0, "byteOffset": bin.len(), "byteLength": bytes.len()}));
        bin.extend(bytes);
        views.len() - 1
    };
    let positions = view(le_floats(&[
        -0.5, -0.5, 0.0, 0.5, -0.5, 0.0, 0.5, 0.5, 0.0, -0.5, -0.5, 0.0, 0.5, 0.5, 0.0, -0.5, 0.5, 0.0,
    ]));
    let times = view(le_floats(&[0.0, 1.0]));
    let translations = view(le_floats(&[0.0, 0.0, 0.0, 3.0, 0.0, 0.0]));
    let doc = serde_json::json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "material": 0}]}],
        "materials": [{
            "pbrMetallicRoughness": {"baseColorFactor": [0.0, 0.0, 0.0, 1.0], "metallicFactor": 0.0},
            "emissiveFactor": [1.0, 1.0, 1.0],
        }],
        "accessors": [
            {"bufferView": positions, "componentType": 5126, "count": 6, "type": "VEC3",
             "min": [-0.5, -0.5, 0.0], "max": [0.5, 0.5, 0.0]},
            {"bufferView": times, "componentType": 5126, "count": 2, "type": "SCALAR", "min": [0], "max": [1]},
            {"bufferView": translations, "componentType": 5126, "count": 2, "type": "VEC3"},
        ],
        "animations": [{
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "translation"}}],
            "samplers": [{"input": 1, "output": 2, "interpolation": "LINEAR"}],
        }],
        "bufferViews": views,
        "buffers": [{
            "byteLength": bin.len(),
            "uri": format!("data:application/octet-stream;base64,{}", base64::engine::general_purpose::STANDARD.encode(&bin)),
        }],
    });
    let path = dir.join("moving-square.gltf");
    std::fs::write(&path, serde_json::to_vec_pretty(&doc).unwrap()).unwrap();
    path
}
