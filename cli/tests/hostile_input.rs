//! A corpus of bad inputs, generated here from one valid glTF (a lit triangle with normals,
//! indices and a camera) by mutating one thing at a time: every case must end in exactly one
//! stderr line that names the problem, exit code 1 (never a panic's 101 or the panic guard's
//! 70), and no output file. The oddities that are legal glTF must keep rendering.

use std::path::Path;
use std::process::{Command, Output};

use base64::Engine;
use serde_json::{json, Value};

/// 3 positions, 3 normals, 3 u16 indices (+2 bytes of padding): 80 bytes.
fn base_bin() -> Vec<u8> {
    let mut b = Vec::new();
    for p in [[-1.0f32, -1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 1.0, 0.0]] {
        p.iter().for_each(|x| b.extend_from_slice(&x.to_le_bytes()));
    }
    for _ in 0..3 {
        [0.0f32, 0.0, 1.0].iter().for_each(|x| b.extend_from_slice(&x.to_le_bytes()));
    }
    for i in [0u16, 1, 2] {
        b.extend_from_slice(&i.to_le_bytes());
    }
    b.extend_from_slice(&[0, 0]);
    b
}

fn base_gltf() -> Value {
    json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0, 1, 2]}],
        "nodes": [
            {"mesh": 0},
            {"camera": 0, "translation": [0.0, 0.0, 4.0]},
            {"translation": [0.0, 0.0, 3.0], "extensions": {"KHR_lights_punctual": {"light": 0}}}
        ],
        "extensionsUsed": ["KHR_lights_punctual"],
        "extensions": {"KHR_lights_punctual": {"lights": [{"type": "point", "intensity": 20.0}]}},
        "cameras": [{"type": "perspective", "perspective": {"yfov": 0.8, "znear": 0.01}}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1}, "indices": 2}]}],
        "buffers": [{"uri": "base.bin", "byteLength": 80}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 36, "target": 34962},
            {"buffer": 0, "byteOffset": 36, "byteLength": 36, "target": 34962},
            {"buffer": 0, "byteOffset": 72, "byteLength": 6, "target": 34963}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
             "min": [-1.0, -1.0, 0.0], "max": [1.0, 1.0, 0.0]},
            {"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC3"},
            {"bufferView": 2, "componentType": 5123, "count": 3, "type": "SCALAR"}
        ]
    })
}

/// One bad input: a name, the files to write (the scene is `scene.gltf` or `scene.glb`), and
/// the words the one error line must contain.
struct Case {
    name: String,
    files: Vec<(&'static str, Vec<u8>)>,
    scene: &'static str,
    expect: String,
}

fn gltf_case(name: impl Into<String>, expect: impl Into<String>, mutate: impl FnOnce(&mut Value)) -> Case {
    let mut v = base_gltf();
    mutate(&mut v);
    Case {
        name: name.into(),
        files: vec![("scene.gltf", serde_json::to_vec(&v).unwrap()), ("base.bin", base_bin())],
        scene: "scene.gltf",
        expect: expect.into(),
    }
}

fn glb(json: &[u8], bin: Option<&[u8]>) -> Vec<u8> {
    let pad = |mut v: Vec<u8>, with: u8| {
        while v.len() % 4 != 0 {
            v.push(with);
        }
        v
    };
    let json = pad(json.to_vec(), b' ');
    let mut body = Vec::new();
    body.extend_from_slice(&(json.len() as u32).to_le_bytes());
    body.extend_from_slice(b"JSON");
    body.extend_from_slice(&json);
    if let Some(bin) = bin {
        let bin = pad(bin.to_vec(), 0);
        body.extend_from_slice(&(bin.len() as u32).to_le_bytes());
        body.extend_from_slice(b"BIN\0");
        body.extend_from_slice(&bin);
    }
    let mut out = b"glTF".to_vec();
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(12 + body.len() as u32).to_le_bytes());
    out.extend_from_slice(&body);
    out
}

fn glb_json() -> Vec<u8> {
    let mut v = base_gltf();
    v["buffers"] = json!([{"byteLength": 80}]);
    serde_json::to_vec(&v).unwrap()
}

/// A tiny valid PNG (2 x 2 RGBA) and JPEG (8 x 8 gray), for the image cases.
fn png_bytes() -> Vec<u8> {
    let mut out = Vec::new();
    image::RgbaImage::from_pixel(2, 2, image::Rgba([200, 100, 50, 255]))
        .write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png)
        .unwrap();
    out
}

fn jpeg_bytes() -> Vec<u8> {
    let mut out = Vec::new();
    image::GrayImage::from_pixel(8, 8, image::Luma([90]))
        .write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Jpeg)
        .unwrap();
    out
}

/// The base file with a base color texture whose image is `image` (a glTF image object).
fn with_texture(v: &mut Value, image: Value) {
    v["materials"] = json!([{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]);
    v["meshes"][0]["primitives"][0]["material"] = json!(0);
    v["textures"] = json!([{"source": 0}]);
    v["images"] = json!([image]);
}

fn data_uri(mime: &str, bytes: &[u8]) -> String {
    format!("data:{mime};base64,{}", base64::engine::general_purpose::STANDARD.encode(bytes))
}

/// Images a texture uses that cannot be read: each one line naming the image.
fn image_cases() -> Vec<Case> {
    let png = png_bytes();
    let jpeg = jpeg_bytes();
    let mut flipped = png.clone();
    let mid = flipped.len() / 2;
    flipped[mid..mid + 8].iter_mut().for_each(|b| *b ^= 0x5a);
    let mut cases = Vec::new();
    for (name, bytes, expect) in [
        ("image that is text", b"hello, not an image".to_vec(), "neither a PNG nor a JPEG"),
        ("image that is empty", Vec::new(), "image 0"),
        ("PNG truncated", png[..png.len() / 2].to_vec(), "cannot decode"),
        ("PNG with flipped bytes", flipped, "cannot decode"),
        ("PNG header only", png[..8].to_vec(), "cannot decode"),
        ("JPEG truncated", jpeg[..jpeg.len() / 3].to_vec(), "cannot decode"),
        ("JPEG header only", jpeg[..4].to_vec(), "image 0"),
    ] {
        let uri = data_uri("image/png", &bytes);
        cases.push(gltf_case(format!("{name} (data URI)"), expect, move |v| with_texture(v, json!({"uri": uri}))));
        let mut case = gltf_case(format!("{name} (file)"), expect, |v| with_texture(v, json!({"uri": "tex.png"})));
        case.files.push(("tex.png", bytes));
        cases.push(case);
    }
    cases.push(gltf_case("image data URI not base64", "base64", |v| {
        with_texture(v, json!({"uri": "data:image/png;base64,@@@@"}))
    }));
    cases.push(gltf_case("image data URI without ;base64,", "without ;base64", |v| {
        with_texture(v, json!({"uri": "data:image/png,abc"}))
    }));
    cases.push(gltf_case("image with an http: uri", "http: uri", |v| {
        with_texture(v, json!({"uri": "http://example.com/t.png"}))
    }));
    cases.push(gltf_case("image in a view past its buffer", "bufferView", |v| {
        v["bufferViews"].as_array_mut().unwrap().push(json!({"buffer": 0, "byteOffset": 60, "byteLength": 40}));
        with_texture(v, json!({"bufferView": 3, "mimeType": "image/png"}))
    }));
    cases.push(gltf_case("image in a view of 80 bytes of vertices", "neither a PNG nor a JPEG", |v| {
        v["bufferViews"].as_array_mut().unwrap().push(json!({"buffer": 0, "byteOffset": 0, "byteLength": 80}));
        with_texture(v, json!({"bufferView": 3, "mimeType": "image/png"}))
    }));
    cases.push(gltf_case("texture source out of range", "", |v| {
        with_texture(v, json!({"uri": "tex.png"}));
        v["textures"][0]["source"] = json!(7);
    }));
    cases.push(gltf_case("TEXCOORD_0 as VEC3", "TEXCOORD_0", |v| {
        with_texture(v, json!({"uri": data_uri("image/png", &png_bytes())}));
        v["meshes"][0]["primitives"][0]["attributes"]["TEXCOORD_0"] = json!(0);
    }));
    cases
}

fn corpus() -> Vec<Case> {
    let mut cases = image_cases();
    // Accessor type and component type: POSITION and NORMAL must be VEC3 of FLOAT; indices
    // SCALAR of an unsigned type. Every other pairing is refused by name.
    let types = ["SCALAR", "VEC2", "VEC3", "VEC4", "MAT2", "MAT3", "MAT4"];
    let components = [5120, 5121, 5122, 5123, 5125, 5126];
    for (accessor, what) in [(0, "POSITION"), (1, "NORMAL"), (2, "indices")] {
        for t in types {
            for c in components {
                let valid = match accessor {
                    0 | 1 => t == "VEC3" && c == 5126,
                    _ => t == "SCALAR" && [5121, 5123, 5125].contains(&c),
                };
                if valid {
                    continue;
                }
                cases.push(gltf_case(format!("{what} as {t} of {c}"), what, |v| {
                    v["accessors"][accessor]["type"] = json!(t);
                    v["accessors"][accessor]["componentType"] = json!(c);
                    v["accessors"][accessor].as_object_mut().unwrap().remove("min");
                    v["accessors"][accessor].as_object_mut().unwrap().remove("max");
                }));
            }
        }
        // Counts and offsets that read past the view, or are misaligned.
        for (count, expect) in [(0u64, "count 0"), (4, "bufferView"), (1 << 31, "bufferView"), (1 << 40, "bufferView")]
        {
            // Indices that many are refused earlier, as a scene of too many triangles.
            let expect = if accessor == 2 && count > 4 { "triangles" } else { expect };
            cases.push(gltf_case(format!("{what} count {count}"), expect, |v| {
                v["accessors"][accessor]["count"] = json!(count)
            }));
        }
        for (offset, expect) in
            [(1u64, "aligned"), (2, "aligned"), (4, "bufferView"), (36, "bufferView"), (1 << 33, "")]
        {
            let expect = if accessor == 2 && offset == 2 { "bufferView" } else { expect };
            cases.push(gltf_case(format!("{what} byteOffset {offset}"), expect, |v| {
                v["accessors"][accessor]["byteOffset"] = json!(offset)
            }));
        }
        cases.push(gltf_case(format!("{what} normalized"), what, |v| {
            v["accessors"][accessor]["normalized"] = json!(true)
        }));
        cases.push(gltf_case(format!("{what} bufferView 99"), "", |v| {
            v["accessors"][accessor]["bufferView"] = json!(99)
        }));
        cases.push(gltf_case(format!("{what} without bufferView or sparse"), "bufferView", |v| {
            v["accessors"][accessor].as_object_mut().unwrap().remove("bufferView");
        }));
        // Buffer views: lengths, offsets and strides.
        for (length, expect) in [(0u64, ""), (1, "bufferView"), (5, "bufferView"), (1000, "bufferView")] {
            cases.push(gltf_case(format!("view {accessor} byteLength {length}"), expect, |v| {
                v["bufferViews"][accessor]["byteLength"] = json!(length)
            }));
        }
        for offset in [77u64, 80, 1 << 40] {
            cases.push(gltf_case(format!("view {accessor} byteOffset {offset}"), "", |v| {
                v["bufferViews"][accessor]["byteOffset"] = json!(offset)
            }));
        }
        cases.push(gltf_case(format!("view {accessor} buffer 5"), "", |v| {
            v["bufferViews"][accessor]["buffer"] = json!(5)
        }));
    }
    for stride in [4u64, 8, 10] {
        cases.push(gltf_case(format!("POSITION byteStride {stride}"), "byteStride", |v| {
            v["bufferViews"][0]["byteStride"] = json!(stride)
        }));
    }
    cases.push(gltf_case("POSITION byteStride 14", "aligned", |v| v["bufferViews"][0]["byteStride"] = json!(14)));
    for stride in [16u64, 252] {
        // A legal stride that reads past the 36-byte view.
        cases.push(gltf_case(format!("POSITION byteStride {stride} past the view"), "bufferView", |v| {
            v["bufferViews"][0]["byteStride"] = json!(stride)
        }));
    }
    cases.push(gltf_case("indices with a byteStride", "byteStride", |v| v["bufferViews"][2]["byteStride"] = json!(4)));
    // Index values: out of range, and the primitive-restart values glTF disallows.
    let index_bin = |values: &[u32], component: u32| -> Vec<u8> {
        let mut b = base_bin()[..72].to_vec();
        for &x in values {
            match component {
                5121 => b.push(x as u8),
                5123 => b.extend_from_slice(&(x as u16).to_le_bytes()),
                _ => b.extend_from_slice(&x.to_le_bytes()),
            }
        }
        while b.len() < 96 {
            b.push(0);
        }
        b
    };
    for (values, component, expect) in [
        (vec![0u32, 1, 3], 5123, "out of range"),
        (vec![0, 1, 65535], 5123, "primitive-restart"),
        (vec![0, 1, 255], 5121, "primitive-restart"),
        (vec![0, 1, u32::MAX], 5125, "primitive-restart"),
        (vec![0, 1, 1 << 20], 5125, "out of range"),
    ] {
        let size = match component {
            5121 => 1,
            5123 => 2,
            _ => 4,
        };
        let mut v = base_gltf();
        v["buffers"][0]["byteLength"] = json!(96);
        v["bufferViews"][2]["byteLength"] = json!(3 * size);
        v["accessors"][2]["componentType"] = json!(component);
        cases.push(Case {
            name: format!("index values {values:?} as {component}"),
            files: vec![("scene.gltf", serde_json::to_vec(&v).unwrap()), ("base.bin", index_bin(&values, component))],
            scene: "scene.gltf",
            expect: expect.into(),
        });
    }
    // Sparse accessors.
    let sparse = |count: u64, indices_view: u64, values_view: u64| {
        json!({"count": count, "indices": {"bufferView": indices_view, "componentType": 5123},
               "values": {"bufferView": values_view}})
    };
    cases.push(gltf_case("sparse count 0", "sparse count", |v| v["accessors"][0]["sparse"] = sparse(0, 2, 0)));
    cases.push(gltf_case("sparse count above the accessor's", "sparse count", |v| {
        v["accessors"][0]["sparse"] = sparse(4, 2, 0)
    }));
    cases.push(gltf_case("sparse index past the count", "past its count", |v| {
        // Bytes 2..4 of the buffer (the high half of -1.0f32) read as u16: 49024.
        v["bufferViews"].as_array_mut().unwrap().push(json!({"buffer": 0, "byteOffset": 2, "byteLength": 2}));
        v["accessors"][0]["sparse"] = sparse(1, 3, 0);
    }));
    cases.push(gltf_case("sparse values view missing", "", |v| v["accessors"][0]["sparse"] = sparse(3, 2, 9)));
    cases.push(gltf_case("sparse indices not increasing", "strictly increasing", |v| {
        // The padding bytes 76..80 read as two u16 indices: 0 and 0.
        v["bufferViews"].as_array_mut().unwrap().push(json!({"buffer": 0, "byteOffset": 76, "byteLength": 4}));
        v["accessors"][0]["sparse"] = sparse(2, 3, 0);
    }));
    cases.push(gltf_case("sparse indices signed", "sparse.indices", |v| {
        let mut s = sparse(1, 2, 0);
        s["indices"]["componentType"] = json!(5122);
        v["accessors"][0]["sparse"] = s;
    }));
    // Buffers.
    for (uri, expect) in [
        ("%FF%FE.bin", "not UTF-8"),
        ("%G0.bin", "percent-escape"),
        ("missing.bin", "cannot read"),
        ("/dev/zero", "not a regular file"),
        (".", "not a regular file"),
        ("data:application/octet-stream;base64,!!!!", "base64"),
        ("data:application/octet-stream,abc", ";base64,"),
    ] {
        cases.push(gltf_case(format!("buffer uri {uri}"), expect, |v| v["buffers"][0]["uri"] = json!(uri)));
    }
    let short = base64::engine::general_purpose::STANDARD.encode([0u8; 12]);
    cases.push(gltf_case("data uri shorter than byteLength", "declares 80", |v| {
        v["buffers"][0]["uri"] = json!(format!("data:application/octet-stream;base64,{short}"))
    }));
    for length in [81u64, 1000, 1 << 40] {
        cases.push(gltf_case(format!("buffer byteLength {length}"), "declares", |v| {
            v["buffers"][0]["byteLength"] = json!(length)
        }));
    }
    cases.push(gltf_case("buffer without uri in a .gltf", "GLB binary chunk", |v| {
        v["buffers"][0].as_object_mut().unwrap().remove("uri");
    }));
    // asset.version and minVersion.
    for (version, min, expect) in [
        ("1.0", None, "glTF 1.0"),
        ("3.0", None, "not a glTF 2.x"),
        ("2", None, "not a glTF 2.x"),
        ("two", None, "not a glTF 2.x"),
        ("2.0", Some("2.1"), "minVersion"),
        ("2.0", Some("3.0"), "minVersion"),
        ("2.0", Some("x"), "minVersion"),
    ] {
        cases.push(gltf_case(format!("asset version {version} min {min:?}"), expect, |v| {
            v["asset"]["version"] = json!(version);
            if let Some(m) = min {
                v["asset"]["minVersion"] = json!(m);
            }
        }));
    }
    cases.push(gltf_case("no asset", "asset", |v| {
        v.as_object_mut().unwrap().remove("asset");
    }));
    cases.push(gltf_case("asset version a number", "asset.version", |v| v["asset"]["version"] = json!(2.0)));
    // Nodes: a DAG that would flatten into 2^40 instances, cycles, bad children.
    cases.push(gltf_case("node DAG of 40 layers", "form trees", |v| {
        let mut nodes = vec![json!({"children": [1, 2]})];
        for layer in 0..40 {
            let (a, b) = (1 + 2 * layer, 2 + 2 * layer);
            let children = if layer == 39 { json!([]) } else { json!([a + 2, b + 2]) };
            nodes.push(json!({"mesh": 0, "children": children.clone()}));
            nodes.push(json!({"mesh": 0, "children": children}));
        }
        v["nodes"] = Value::Array(nodes);
        v["scenes"] = json!([{"nodes": [0]}]);
    }));
    cases.push(gltf_case("node is its own child", "", |v| v["nodes"][0]["children"] = json!([0])));
    cases.push(gltf_case("two-node cycle", "", |v| {
        v["nodes"][0]["children"] = json!([1]);
        v["nodes"][1]["children"] = json!([0]);
    }));
    cases.push(gltf_case("child out of range", "", |v| v["nodes"][0]["children"] = json!([42])));
    cases.push(gltf_case("scene root is a child", "", |v| v["nodes"][0]["children"] = json!([2])));
    cases.push(gltf_case("scene lists a node twice", "twice", |v| v["scenes"][0]["nodes"] = json!([0, 0, 1])));
    cases.push(gltf_case("node mesh out of range", "", |v| v["nodes"][0]["mesh"] = json!(3)));
    cases.push(gltf_case("scene out of range", "", |v| v["scene"] = json!(4)));
    cases.push(gltf_case("a million instances of one mesh over the triangle limit", "triangles", |v| {
        // 300 nodes of a mesh declaring 2^30 indices: far beyond the triangle limit.
        v["accessors"][2]["count"] = json!(1u64 << 30);
        v["nodes"] = Value::Array((0..300).map(|_| json!({"mesh": 0})).collect());
        v["scenes"] = json!([{"nodes": (0..300).collect::<Vec<_>>()}]);
    }));
    // Cameras whose type and projection object disagree.
    cases.push(gltf_case("perspective camera without perspective", "no perspective object", |v| {
        v["cameras"][0] =
            json!({"type": "perspective", "orthographic": {"xmag": 1, "ymag": 1, "zfar": 10, "znear": 0.1}})
    }));
    cases.push(gltf_case("orthographic camera without orthographic", "no orthographic object", |v| {
        v["cameras"][0] = json!({"type": "orthographic", "perspective": {"yfov": 0.8, "znear": 0.01}})
    }));
    cases.push(gltf_case("camera type unknown", "", |v| v["cameras"][0]["type"] = json!("fisheye")));
    cases.push(gltf_case("camera index out of range", "", |v| v["nodes"][1]["camera"] = json!(7)));
    // Attributes.
    cases.push(gltf_case("POSITION accessor out of range", "", |v| {
        v["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = json!(17)
    }));
    cases.push(gltf_case("NORMAL accessor out of range", "", |v| {
        v["meshes"][0]["primitives"][0]["attributes"]["NORMAL"] = json!(17)
    }));
    cases.push(gltf_case("indices accessor out of range", "", |v| {
        v["meshes"][0]["primitives"][0]["indices"] = json!(17)
    }));
    cases.push(gltf_case("no POSITION", "POSITION", |v| {
        v["meshes"][0]["primitives"][0]["attributes"].as_object_mut().unwrap().remove("POSITION");
    }));
    cases.push(gltf_case("no camera, and a box too large for a default one", "too large for a default one", |v| {
        // The triangle's box spans 2e38: a default camera would stand beyond f32.
        v["nodes"][0]["scale"] = json!([1e38, 1e38, 1.0]);
        v["nodes"][1].as_object_mut().unwrap().remove("camera");
    }));
    cases.push(gltf_case("unsupported required extension", "", |v| v["extensionsRequired"] = json!(["EXT_unknown"])));
    // Not JSON, not glTF.
    for (name, bytes) in [
        ("empty file", b"".to_vec()),
        ("not JSON", b"hello".to_vec()),
        ("JSON array", b"[1, 2]".to_vec()),
        ("truncated JSON", serde_json::to_vec(&base_gltf()).unwrap()[..100].to_vec()),
    ] {
        cases.push(Case {
            name: name.into(),
            files: vec![("scene.gltf", bytes), ("base.bin", base_bin())],
            scene: "scene.gltf",
            expect: String::new(),
        });
    }
    // GLB framing.
    let good = glb(&glb_json(), Some(&base_bin()));
    let mut header_12 = good.clone();
    header_12[8..12].copy_from_slice(&12u32.to_le_bytes());
    let mut header_long = good.clone();
    header_long[8..12].copy_from_slice(&(good.len() as u32 + 100).to_le_bytes());
    let mut bad_chunk = good.clone();
    bad_chunk[16..20].copy_from_slice(b"JSOX");
    let mut version_1 = good.clone();
    version_1[4..8].copy_from_slice(&1u32.to_le_bytes());
    for (name, bytes, expect) in [
        ("GLB header length 12", header_12, "GLB"),
        ("GLB header length past the file", header_long, ""),
        ("GLB first chunk not JSON", bad_chunk, ""),
        ("GLB version 1", version_1, ""),
        ("GLB truncated", good[..40].to_vec(), ""),
        ("GLB magic only", b"glTF".to_vec(), ""),
        ("GLB without its BIN chunk", glb(&glb_json(), None), "GLB binary chunk"),
        ("GLB with JSON that is not JSON", glb(b"{nope", Some(&base_bin())), ""),
        ("GLB with a short BIN chunk", glb(&glb_json(), Some(&base_bin()[..40])), "declares"),
    ] {
        cases.push(Case {
            name: name.into(),
            files: vec![("scene.glb", bytes)],
            scene: "scene.glb",
            expect: expect.into(),
        });
    }
    cases
}

fn run_case(dir: &Path, case: &Case) -> (Output, bool) {
    for (name, bytes) in &case.files {
        std::fs::write(dir.join(name), bytes).unwrap();
    }
    let out = dir.join("out.png");
    let r = Command::new(env!("CARGO_BIN_EXE_gridtrace"))
        .args(["render", dir.join(case.scene).to_str().unwrap(), "-o", out.to_str().unwrap(), "--width", "16"])
        .output()
        .expect("run gridtrace");
    let left = std::fs::read_dir(dir).unwrap().any(|e| {
        let name = e.unwrap().file_name();
        let name = name.to_string_lossy();
        name.starts_with("out") || name.contains(".tmp")
    });
    for (name, _) in &case.files {
        let _ = std::fs::remove_file(dir.join(name));
    }
    (r, left)
}

#[test]
fn every_bad_input_is_one_line_exit_1_and_no_file() {
    let dir = tempfile::tempdir().unwrap();
    let cases = corpus();
    println!("{} bad inputs", cases.len());
    assert!(cases.len() >= 250, "the corpus has {} cases", cases.len());
    let mut failures = Vec::new();
    for case in &cases {
        let (r, left) = run_case(dir.path(), case);
        let stderr = String::from_utf8_lossy(&r.stderr);
        let lines: Vec<&str> =
            stderr.lines().filter(|l| !l.starts_with("warning:") && !l.starts_with("note:")).collect();
        let ok = r.status.code() == Some(1)
            && lines.len() == 1
            && lines[0].starts_with("error: ")
            && lines[0].contains(case.expect.as_str())
            && !left;
        if !ok {
            failures.push(format!("{}: exit {:?}, file left: {left}, stderr: {stderr:?}", case.name, r.status.code()));
        }
    }
    assert!(failures.is_empty(), "{} of {} cases failed:\n{}", failures.len(), cases.len(), failures.join("\n"));
}

/// Legal oddities keep rendering: the base file itself, a GLB of it, strides and offsets
/// that are legal, sparse substitution, an accessor without a view filled by sparse values,
/// a percent-escaped file name, a data URI, and unsigned-byte indices.
#[test]
fn legal_oddities_keep_rendering() {
    let dir = tempfile::tempdir().unwrap();
    let sparse_positions = {
        // Positions all zero but for sparse values: vertices 1 and 2 from the position view.
        json!({"count": 2,
               "indices": {"bufferView": 3, "componentType": 5121},
               "values": {"bufferView": 4}})
    };
    let mut cases: Vec<Case> = vec![
        gltf_case("the base file", "", |_| {}),
        gltf_case("positions with byteStride 12", "", |v| v["bufferViews"][0]["byteStride"] = json!(12)),
        gltf_case("indices as unsigned bytes", "", |v| {
            // Bytes 72..75 are [0, 0, 1]: u8 indices 0, 0, 1: a degenerate triangle, so add a second
            // primitive without indices to keep something to render.
            v["accessors"][2]["componentType"] = json!(5121);
            v["meshes"][0]["primitives"].as_array_mut().unwrap().push(json!({"attributes": {"POSITION": 0}}));
        }),
        gltf_case("no indices", "", |v| {
            v["meshes"][0]["primitives"][0].as_object_mut().unwrap().remove("indices");
        }),
        gltf_case("a percent-escaped file name", "", |v| v["buffers"][0]["uri"] = json!("base%2Ebin")),
        gltf_case("an accessor without a view, filled by sparse values", "", move |v| {
            v["bufferViews"].as_array_mut().unwrap().push(json!({"buffer": 0, "byteOffset": 78, "byteLength": 2}));
            v["bufferViews"].as_array_mut().unwrap().push(json!({"buffer": 0, "byteOffset": 12, "byteLength": 24}));
            v["accessors"][0].as_object_mut().unwrap().remove("bufferView");
            v["accessors"][0]["sparse"] = sparse_positions;
        }),
    ];
    cases.push(gltf_case("an animation channel without a target node (ignored, as glTF says)", "", |v| {
        v["accessors"].as_array_mut().unwrap().push(
            json!({"bufferView": 2, "componentType": 5126, "count": 1, "type": "SCALAR", "min": [0.0], "max": [0.0]}),
        );
        v["animations"] = json!([{"channels": [{"sampler": 0, "target": {"path": "translation"}}],
                                   "samplers": [{"input": 3, "output": 0}]}]);
    }));
    let data = base64::engine::general_purpose::STANDARD.encode(base_bin());
    cases.push(gltf_case("a data URI", "", |v| {
        v["buffers"][0]["uri"] = json!(format!("data:application/octet-stream;base64,{data}"))
    }));
    cases.push(Case {
        name: "GLB".into(),
        files: vec![("scene.glb", glb(&glb_json(), Some(&base_bin())))],
        scene: "scene.glb",
        expect: String::new(),
    });
    // Textures: a PNG and a JPEG (data URI, file), an image file that is missing (a warning:
    // the factors only), a texture on TEXCOORD_1 (a warning: left out).
    let (png, jpeg) = (data_uri("image/png", &png_bytes()), data_uri("image/jpeg", &jpeg_bytes()));
    cases.push(gltf_case("a PNG base color texture", "", |v| with_texture(v, json!({"uri": png}))));
    cases.push(gltf_case("a JPEG base color texture", "", |v| with_texture(v, json!({"uri": jpeg}))));
    let mut file = gltf_case("a PNG file texture", "", |v| with_texture(v, json!({"uri": "t%20x.png"})));
    file.files.push(("t x.png", png_bytes()));
    cases.push(file);
    cases.push(gltf_case("a missing image file", "", |v| with_texture(v, json!({"uri": "missing.png"}))));
    cases.push(gltf_case("a texture on TEXCOORD_1", "", |v| {
        with_texture(v, json!({"uri": "missing.png"}));
        v["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"]["texCoord"] = json!(1);
    }));
    // The sparse case needs bytes 78..80 to be the indices [1, 2].
    let mut sparse_bin = base_bin();
    sparse_bin[78] = 1;
    sparse_bin[79] = 2;
    cases[5].files[1].1 = sparse_bin;
    for case in &cases {
        let (r, _) = run_case(dir.path(), case);
        assert_eq!(r.status.code(), Some(0), "{}: {}", case.name, String::from_utf8_lossy(&r.stderr));
    }
}

/// The panic guard: a panic still ends in one line and a non-zero exit (70), with no output.
#[test]
fn a_panic_is_one_line_and_exit_70() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.png");
    let scene = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("scenes/cornell-box.gltf");
    let r = Command::new(env!("CARGO_BIN_EXE_gridtrace"))
        .args(["render", scene.to_str().unwrap(), "-o", out.to_str().unwrap(), "--width", "8"])
        .env("GRIDTRACE_PANIC_FOR_TEST", "1")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(70), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.starts_with("error: internal error (panic asked for by GRIDTRACE_PANIC_FOR_TEST at cli/src/main.rs:")
    );
    assert!(!out.exists());
}

/// A reader that closes gridtrace's stdout (`gridtrace render ... --stats | head -c 0`) is not a
/// bug: the command ends quietly with SIGPIPE's status (141), not "internal error".
#[test]
fn a_closed_stdout_ends_quietly() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.png");
    let scene = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("scenes/cornell-box.gltf");
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let r = Command::new(env!("CARGO_BIN_EXE_gridtrace"))
        .args(["render", scene.to_str().unwrap(), "-o", out.to_str().unwrap(), "--width", "8", "--stats", "-q"])
        .stdout(writer)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(141), "{stderr}");
    assert!(!stderr.contains("internal error"), "{stderr}");
}

/// Flags whose values imply unbounded work or a meaningless image are refused up front.
#[test]
fn flags_out_of_range_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.png");
    let scene = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("scenes/cornell-box.gltf");
    for (flag, value, expect) in [
        ("--exposure", "nan", "--exposure NaN must be between"),
        ("--exposure", "inf", "--exposure inf must be between"),
        ("--exposure", "100", "--exposure 100 must be between"),
        ("--light-samples", "1000000000", "--light-samples 1000000000 must be at most 4096"),
    ] {
        let r = Command::new(env!("CARGO_BIN_EXE_gridtrace"))
            .args(["render", scene.to_str().unwrap(), "-o", out.to_str().unwrap(), "--width", "8", flag, value])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(1), "{flag} {value}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{stderr}");
        assert!(stderr.contains(expect), "{flag} {value}: {stderr}");
        assert!(!out.exists());
    }
}

/// Flags each within its cap whose product asks for more rays than one render may cast are
/// refused before any work; one ray fewer a sample than the cap allows renders.
#[test]
fn combined_work_is_bounded() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.png");
    let scene = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("scenes/cornell-box.gltf");
    // 1024 x 1024 x 1024 spp x (1 + its lights + 4096 area samples) > 4.3e12 rays > 2^40.
    let r = Command::new(env!("CARGO_BIN_EXE_gridtrace"))
        .args(["render", scene.to_str().unwrap(), "-o", out.to_str().unwrap()])
        .args(["--width", "1024", "--height", "1024", "--spp", "1024", "--light-samples", "4096"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(1), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("1024x1024 pixels x 1024 spp x ") && stderr.contains("rays, more than the 1099511627776"),
        "{stderr}"
    );
    assert!(!out.exists());
    // At the cap exactly it is accepted (checked without rendering it).
    gridtrace::render::check_work(1 << 10, 1 << 10, 1 << 10, 1 << 10).unwrap();
    assert!(gridtrace::render::check_work(1 << 10, 1 << 10, 1 << 10, (1 << 10) + 1).is_err());
}

/// `compare --diff` never overwrites one of the images it compares.
#[test]
fn compare_refuses_a_diff_path_that_is_an_input() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.png"), dir.path().join("b.png"));
    image::RgbImage::from_pixel(4, 4, image::Rgb([10, 20, 30])).save(&a).unwrap();
    image::RgbImage::from_pixel(4, 4, image::Rgb([40, 50, 60])).save(&b).unwrap();
    let before = std::fs::read(&a).unwrap();
    let alias = dir.path().join(".").join("a.png");
    for diff in [&a, &b, &alias] {
        let r = Command::new(env!("CARGO_BIN_EXE_gridtrace"))
            .args(["compare", a.to_str().unwrap(), b.to_str().unwrap(), "--diff", diff.to_str().unwrap()])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(1), "{stderr}");
        assert!(stderr.contains("is one of the images compared"), "{stderr}");
    }
    assert_eq!(std::fs::read(&a).unwrap(), before, "the reference is untouched");
}

/// Every leaf of a JSON document, as a JSON pointer.
fn leaf_pointers(v: &Value, at: String, out: &mut Vec<String>) {
    match v {
        Value::Object(m) => m.iter().for_each(|(k, c)| leaf_pointers(c, format!("{at}/{k}"), out)),
        Value::Array(a) => a.iter().enumerate().for_each(|(i, c)| leaf_pointers(c, format!("{at}/{i}"), out)),
        _ => out.push(at),
    }
}

/// Values that break assumptions: zero, negatives, fractions, huge and overflowing numbers,
/// the wrong JSON kind, the names of other glTF types.
fn hostile_value(k: usize) -> Value {
    let values = [
        json!(0),
        json!(1),
        json!(-1),
        json!(2),
        json!(3),
        json!(4),
        json!(7),
        json!(255),
        json!(65535),
        json!(1u64 << 31),
        json!(1u64 << 32),
        json!(u64::MAX),
        json!(1e308),
        json!(-0.5),
        json!(0.1),
        json!("x"),
        json!(""),
        Value::Null,
        json!([]),
        json!({}),
        json!(true),
        json!("VEC2"),
        json!("SCALAR"),
        json!("MAT4"),
        json!(5120),
        json!(5121),
        json!(5123),
        json!(5125),
        json!(5126),
        json!([0, 0]),
        json!("data:application/octet-stream;base64,AAAA"),
        json!("../../../etc/passwd"),
    ];
    values[k % values.len()].clone()
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig {
        cases: std::env::var("GRIDTRACE_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(1500),
        failure_persistence: None,
        ..Default::default()
    })]

    /// Structure-aware fuzzing of the loader: up to four leaves of the valid file replaced by
    /// hostile values, and bytes of its buffer flipped, as `.gltf` and as `.glb`. The loader
    /// must return (a scene or an error), never panic. A short run is part of the tests
    /// (`GRIDTRACE_FUZZ_CASES`, default 1500); docs/robustness.md has the long run.
    #[test]
    fn the_loader_never_panics_on_mutated_gltf(
        edits in proptest::collection::vec((0usize..10_000, 0usize..10_000), 1..5),
        flips in proptest::collection::vec((0usize..80, proptest::num::u8::ANY), 0..4),
        as_glb in proptest::bool::ANY,
    ) {
        let mut v = base_gltf();
        let mut pointers = Vec::new();
        leaf_pointers(&v, String::new(), &mut pointers);
        for (p, value) in &edits {
            if let Some(slot) = v.pointer_mut(&pointers[p % pointers.len()]) {
                *slot = hostile_value(*value);
            }
        }
        let mut bin = base_bin();
        for (at, byte) in &flips {
            bin[*at] = *byte;
        }
        let dir = tempfile::tempdir().unwrap();
        let path = if as_glb {
            if let Some(b) = v.pointer_mut("/buffers/0") {
                if let Some(o) = b.as_object_mut() {
                    o.remove("uri");
                }
            }
            let p = dir.path().join("scene.glb");
            std::fs::write(&p, glb(&serde_json::to_vec(&v).unwrap(), Some(&bin))).unwrap();
            p
        } else {
            std::fs::write(dir.path().join("base.bin"), &bin).unwrap();
            let p = dir.path().join("scene.gltf");
            std::fs::write(&p, serde_json::to_vec(&v).unwrap()).unwrap();
            p
        };
        let result = std::panic::catch_unwind(|| {
            gridtrace::scene::load(&path, &gridtrace::scene::LoadOptions::default()).map(|s| s.triangle_count())
        });
        proptest::prop_assert!(result.is_ok(), "the loader panicked on {}", serde_json::to_string(&v).unwrap());
    }
}

/// Buffer files outside the scene's folder are read by the CLI (the user names their own
/// files) unless `--confine-reads`, and never by the library's default options; schemes other
/// than `data:` are refused everywhere.
#[test]
fn reads_outside_the_scene_folder_follow_the_confinement_option() {
    let dir = tempfile::tempdir().unwrap();
    let inner = dir.path().join("inner");
    std::fs::create_dir(&inner).unwrap();
    std::fs::write(dir.path().join("outside.bin"), base_bin()).unwrap();
    let absolute = dir.path().join("outside.bin");
    let out = dir.path().join("x.png");
    for (uri, confined_error) in [("../outside.bin", true), (absolute.to_str().unwrap(), true)] {
        let mut v = base_gltf();
        v["buffers"][0]["uri"] = json!(uri);
        let scene = inner.join("scene.gltf");
        std::fs::write(&scene, serde_json::to_vec(&v).unwrap()).unwrap();
        let run = |extra: &[&str]| {
            let mut args = vec!["render", scene.to_str().unwrap(), "-o", out.to_str().unwrap(), "--width", "8"];
            args.extend_from_slice(extra);
            Command::new(env!("CARGO_BIN_EXE_gridtrace")).args(&args).output().unwrap()
        };
        let free = run(&[]);
        assert_eq!(free.status.code(), Some(0), "{uri}: {}", String::from_utf8_lossy(&free.stderr));
        std::fs::remove_file(&out).unwrap();
        let confined = run(&["--confine-reads"]);
        let stderr = String::from_utf8_lossy(&confined.stderr);
        assert_eq!(confined.status.code(), Some(1), "{uri}: {stderr}");
        assert_eq!(confined_error, stderr.contains("outside the scene's folder"), "{uri}: {stderr}");
        assert!(!out.exists());
        let library = gridtrace::scene::load(&scene, &gridtrace::scene::LoadOptions::default());
        assert!(library.unwrap_err().to_string().contains("outside the scene's folder"));
    }
    let mut v = base_gltf();
    v["buffers"][0]["uri"] = json!(format!("file://{}", absolute.display()));
    let scene = inner.join("scene.gltf");
    std::fs::write(&scene, serde_json::to_vec(&v).unwrap()).unwrap();
    let options = gridtrace::scene::LoadOptions { confine_reads: false, ..Default::default() };
    let err = gridtrace::scene::load(&scene, &options).unwrap_err().to_string();
    assert!(err.contains("file: uri"), "{err}");
}

/// An image whose buffers would not fit in the memory available is refused before rendering,
/// with the sizes in the message (the available memory capped through the environment).
#[test]
fn an_image_larger_than_memory_is_refused_up_front() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.png");
    let scene = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("scenes/cornell-box.gltf");
    let run = |cap: &str| {
        Command::new(env!("CARGO_BIN_EXE_gridtrace"))
            .args([
                "render",
                scene.to_str().unwrap(),
                "-o",
                out.to_str().unwrap(),
                "--width",
                "4096",
                "--height",
                "4096",
            ])
            .args(["--grid-density", "0.5"])
            .env("GRIDTRACE_MEMORY_AVAILABLE", cap)
            .output()
            .unwrap()
    };
    // 16.8 M pixels at 64 bytes: about 1 GiB.
    let r = run("500000000");
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("resolution 4096x4096 needs about 1.0 GiB"), "{stderr}");
    assert!(stderr.contains("0.5 GiB of memory available"), "{stderr}");
    assert!(!out.exists());
}
