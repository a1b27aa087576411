//! Writes gridtrace's example scenes (glTF 2.0) into a directory (default `scenes`):
//!
//! `cargo run --release --example make_scenes -- scenes`
//!
//! Self-contained on purpose (std, serde_json and base64 only; not the gridtrace library), so the scenes can be
//! regenerated while the renderer changes. Y is up, lengths are in metres, light intensities follow
//! KHR_lights_punctual (point and spot lights in candela, directional lights in lux).

use base64::Engine;
use serde_json::{json, Value};
use std::f32::consts::{PI, TAU};
use std::{io, path::Path};

type V3 = [f32; 3];
type Quat = [f32; 4];
/// A surface parameterisation: (u, v) in [0,1]^2 -> point or normal.
type Param<'a> = &'a dyn Fn(f32, f32) -> V3;

const UP: V3 = [0.0, 1.0, 0.0];
const DOWN: V3 = [0.0, -1.0, 0.0];
const BLACK: V3 = [0.0, 0.0, 0.0];

fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn mul(a: V3, s: f32) -> V3 {
    a.map(|x| x * s)
}
fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn normalize(a: V3) -> V3 {
    mul(a, 1.0 / dot(a, a).sqrt())
}

/// Rotation of `angle` radians about `axis`, as a glTF quaternion (x, y, z, w).
fn axis_angle(axis: V3, angle: f32) -> Quat {
    let a = mul(normalize(axis), (angle / 2.0).sin());
    [a[0], a[1], a[2], (angle / 2.0).cos()]
}

/// Rotation that turns local -Z (where glTF cameras and lights point) towards `dir` and keeps local +X horizontal:
/// a pitch about +X, then a yaw about +Y.
fn look_rotation(dir: V3) -> Quat {
    let d = normalize(dir);
    let (yaw, pitch) = ((-d[0]).atan2(-d[2]) / 2.0, d[1].asin() / 2.0);
    let ((sy, cy), (sp, cp)) = (yaw.sin_cos(), pitch.sin_cos());
    [cy * sp, sy * cp, -sy * sp, cy * cp]
}

/// Column-major 4x4 matrix of translation * rotation * scale (glTF's `matrix` layout).
fn trs_matrix(t: V3, q: Quat, s: V3) -> Vec<f32> {
    let (u, w) = ([q[0], q[1], q[2]], q[3]);
    let rotate = |v: V3| {
        let c = mul(cross(u, v), 2.0);
        add(add(v, mul(c, w)), cross(u, c))
    };
    let axis = |i: usize| rotate([0, 1, 2].map(|k| if k == i { s[i] } else { 0.0 }));
    let columns = [(axis(0), 0.0), (axis(1), 0.0), (axis(2), 0.0), (t, 1.0)];
    columns.iter().flat_map(|&(c, w)| [c[0], c[1], c[2], w]).collect()
}

/// A triangle mesh with per-vertex normals; triangles are counter-clockwise seen from the front.
#[derive(Default)]
struct Mesh {
    pos: Vec<V3>,
    nrm: Vec<V3>,
    idx: Vec<u32>,
}

impl Mesh {
    /// A flat convex polygon (corners in order around its edge), wound to face along `facing`.
    fn polygon(&mut self, pts: &[V3], facing: V3) {
        let n = cross(sub(pts[1], pts[0]), sub(pts[2], pts[0]));
        let flip = dot(n, facing) < 0.0;
        let (b, n) = (self.pos.len() as u32, normalize(if flip { mul(n, -1.0) } else { n }));
        self.pos.extend(pts);
        self.nrm.extend(vec![n; pts.len()]);
        for i in b + 1..b + pts.len() as u32 - 1 {
            self.idx.extend(if flip { [b, i + 1, i] } else { [b, i, i + 1] });
        }
    }

    /// A vertical prism over a footprint quad (x, z corners in order): sides, top and optionally the bottom, all
    /// facing outwards.
    fn prism(&mut self, f: [[f32; 2]; 4], y0: f32, y1: f32, bottom: bool) {
        let at = |i: usize, y: f32| [f[i % 4][0], y, f[i % 4][1]];
        let centre = mul((0..4).fold([0.0; 3], |c, i| add(c, at(i, 0.0))), 0.25);
        for i in 0..4 {
            let out = sub(add(at(i, 0.0), at(i + 1, 0.0)), mul(centre, 2.0));
            self.polygon(&[at(i, y0), at(i + 1, y0), at(i + 1, y1), at(i, y1)], out);
        }
        self.polygon(&[0, 1, 2, 3].map(|i| at(i, y1)), UP);
        if bottom {
            self.polygon(&[0, 1, 2, 3].map(|i| at(i, y0)), DOWN);
        }
    }

    /// A closed box with the given centre and half extents, turned by `yaw` radians about +Y.
    fn cuboid(&mut self, c: V3, h: V3, yaw: f32) {
        let (s, co) = yaw.sin_cos();
        let corner = |(a, b): (f32, f32)| {
            let (x, z) = (a * h[0], b * h[2]);
            [c[0] + co * x + s * z, c[2] - s * x + co * z]
        };
        let footprint = [(-1., -1.), (1., -1.), (1., 1.), (-1., 1.)].map(corner);
        self.prism(footprint, c[1] - h[1], c[1] + h[1], true);
    }

    /// A parametric surface sampled on an (n+1) x (n+1) grid, its triangles wound counter-clockwise around
    /// d/dv x d/du. Zero-area triangles (at poles) are left out.
    fn surface(&mut self, n: usize, point: Param, normal: Param) {
        let b = self.pos.len() as u32;
        for i in 0..=n {
            for j in 0..=n {
                let (u, v) = (i as f32 / n as f32, j as f32 / n as f32);
                self.pos.push(point(u, v));
                self.nrm.push(normal(u, v));
            }
        }
        let id = |i: usize, j: usize| b + (i * (n + 1) + j) as u32;
        for i in 0..n {
            for j in 0..n {
                let (a, c) = (id(i, j), id(i + 1, j + 1));
                for t in [[a, id(i, j + 1), c], [a, c, id(i + 1, j)]] {
                    let p = t.map(|k| self.pos[k as usize]);
                    let l = [0, 1, 2].map(|k| sub(p[(k + 1) % 3], p[k])).map(|e| dot(e, e)); // squared edge lengths
                    if l[0].min(l[1]).min(l[2]) > 1e-9 * l[0].max(l[1]).max(l[2]) {
                        self.idx.extend(t);
                    }
                }
            }
        }
    }
}

/// A square of half size `half` in the XZ plane facing +Y, tessellated into n x n quads.
fn plane(half: f32, n: usize) -> Mesh {
    let (mut m, at) = (Mesh::default(), |t: f32| half * (2.0 * t - 1.0));
    m.surface(n, &|u, v| [at(u), 0.0, at(v)], &|_, _| UP);
    m
}

/// A UV sphere of radius 1 with smooth normals, n x n quads.
fn sphere(n: usize) -> Mesh {
    let dir = |u: f32, v: f32| {
        let y = -(u * PI).cos();
        let r = (1.0 - y * y).max(0.0).sqrt(); // exactly 0 at the poles
        [r * (v * TAU).cos(), y, -r * (v * TAU).sin()]
    };
    let mut m = Mesh::default();
    m.surface(n, &dir, &dir);
    m
}

/// A square-based pyramid with its base centred on the origin (flat-shaded).
fn pyramid(half: f32, height: f32) -> Mesh {
    let mut m = Mesh::default();
    let c = [(-1., -1.), (1., -1.), (1., 1.), (-1., 1.)].map(|(x, z)| [x * half, 0.0, z * half]);
    for i in 0..4 {
        let (a, b) = (c[i], c[(i + 1) % 4]);
        m.polygon(&[a, b, [0.0, height, 0.0]], add(a, b));
    }
    m.polygon(&c, DOWN);
    m
}

/// Points written as "x,y,z", separated by white space.
fn parse_points(text: &str) -> Vec<V3> {
    let num = |x: &str| x.parse::<f32>().expect("a number");
    let point = |p: &str| {
        let c: Vec<f32> = p.split(',').map(num).collect();
        [c[0], c[1], c[2]]
    };
    text.split_whitespace().map(point).collect()
}

/// The cubic Bernstein polynomials at t, and their derivatives.
fn bernstein(t: f32) -> ([f32; 4], [f32; 4]) {
    let s = 1.0 - t;
    let b = [s * s * s, 3. * t * s * s, 3. * t * t * s, t * t * t];
    let d = [-s * s, s * (s - 2. * t), t * (2. * s - t), t * t].map(|x| 3. * x);
    (b, d)
}

/// The Utah teapot: every Bezier patch tessellated into n x n quads, turned to Y up, scaled.
fn teapot(n: usize, scale: f32) -> Mesh {
    // z up -> y up is a rotation, so the patches keep their orientation (outwards: d/dv x d/du).
    let points: Vec<V3> = parse_points(TEAPOT_POINTS).into_iter().map(|p| [p[0], p[2], -p[1]]).collect();
    let mut m = Mesh::default();
    for patch in TEAPOT_PATCHES.trim().lines() {
        let cp: Vec<V3> = patch.split(' ').map(|i| points[i.parse::<usize>().expect("an index")]).collect();
        // The surface at Bernstein weights (bu, bv): control point k is row k / 4, column k % 4.
        let eval =
            |bu: [f32; 4], bv: [f32; 4]| (0..16).fold([0.0; 3], |p, k| add(p, mul(cp[k], bu[k / 4] * bv[k % 4])));
        let point = |u: f32, v: f32| mul(eval(bernstein(u).0, bernstein(v).0), scale);
        let normal = |u: f32, v: f32| {
            // d/dv vanishes at the lid's and bottom's poles: step off them.
            let ((bu, du), (bv, dv)) = (bernstein(u.clamp(1e-3, 1.0 - 1e-3)), bernstein(v));
            normalize(cross(eval(bu, dv), eval(du, bv)))
        };
        m.surface(n, &point, &normal);
    }
    m
}

#[derive(Clone, Copy, PartialEq)]
enum Indices {
    U16,
    U32,
    None,
}

/// How `Gltf::write` stores the document and its buffer.
#[derive(Clone, Copy, PartialEq)]
enum Container {
    /// `.gltf` with the buffer as a base64 data URI.
    Embedded,
    /// `.gltf` plus a `.bin` file.
    External,
    /// Binary `.glb` with one BIN chunk.
    Glb,
}

/// The parts of one glTF 2.0 document, filled in by the scene functions and saved by `write`.
#[derive(Default)]
struct Gltf {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
    materials: Vec<Value>,
    meshes: Vec<Value>,
    nodes: Vec<Value>,
    roots: Vec<usize>,
    cameras: Vec<Value>,
    lights: Vec<Value>,
}

/// Pushes `v` and returns its index.
fn push(list: &mut Vec<Value>, v: Value) -> usize {
    list.push(v);
    list.len() - 1
}

impl Gltf {
    /// An accessor over its own, 4-byte aligned, buffer view.
    fn accessor(&mut self, bytes: Vec<u8>, target: u32, mut acc: Value) -> usize {
        let view = json!({"buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len(), "target": target});
        self.bin.extend(bytes);
        self.bin.resize(self.bin.len().next_multiple_of(4), 0);
        acc["bufferView"] = json!(push(&mut self.views, view));
        push(&mut self.accessors, acc)
    }

    /// A FLOAT VEC3 accessor with its min and max.
    fn vec3s(&mut self, v: &[V3]) -> usize {
        let bytes = v.iter().flatten().flat_map(|x| x.to_le_bytes()).collect();
        let (mut min, mut max) = ([f32::MAX; 3], [f32::MIN; 3]);
        for p in v {
            (min, max) = ([0, 1, 2].map(|i| min[i].min(p[i])), [0, 1, 2].map(|i| max[i].max(p[i])));
        }
        let acc = json!({"componentType": 5126, "count": v.len(), "type": "VEC3", "min": min, "max": max});
        self.accessor(bytes, 34962, acc)
    }

    /// Uploads a mesh as a triangle primitive (no material yet): POSITION, optionally NORMAL, and indices of the
    /// given type, or none (the vertices are then unrolled per triangle).
    fn primitive(&mut self, m: &Mesh, normals: bool, indices: Indices) -> Value {
        let unroll = |v: &[V3]| m.idx.iter().map(|&i| v[i as usize]).collect::<Vec<_>>();
        let (pos, nrm) = match indices {
            Indices::None => (unroll(&m.pos), unroll(&m.nrm)),
            _ => (m.pos.clone(), m.nrm.clone()),
        };
        let mut prim = json!({"attributes": {"POSITION": self.vec3s(&pos)}, "mode": 4});
        if normals {
            prim["attributes"]["NORMAL"] = json!(self.vec3s(&nrm));
        }
        assert!(indices != Indices::U16 || pos.len() <= 1 << 16, "too many vertices for u16 indices");
        let (bytes, component_type): (Vec<u8>, u32) = match indices {
            Indices::None => return prim,
            Indices::U16 => (m.idx.iter().flat_map(|&i| (i as u16).to_le_bytes()).collect(), 5123),
            Indices::U32 => (m.idx.iter().flat_map(|i| i.to_le_bytes()).collect(), 5125),
        };
        let acc = json!({"componentType": component_type, "count": m.idx.len(), "type": "SCALAR"});
        prim["indices"] = json!(self.accessor(bytes, 34963, acc));
        prim
    }

    /// A mesh of (primitive, material) pairs; one primitive may be used by several meshes.
    fn mesh(&mut self, name: &str, prims: &[(&Value, usize)]) -> usize {
        let with_material = |&(p, mat): &(&Value, usize)| {
            let mut p = p.clone();
            p["material"] = json!(mat);
            p
        };
        let prims: Vec<Value> = prims.iter().map(with_material).collect();
        push(&mut self.meshes, json!({"name": name, "primitives": prims}))
    }

    fn material(&mut self, name: &str, rgb: V3, emissive: V3) -> usize {
        let pbr = json!({"baseColorFactor": [rgb[0], rgb[1], rgb[2], 1.0], "metallicFactor": 0.0});
        push(&mut self.materials, json!({"name": name, "pbrMetallicRoughness": pbr, "emissiveFactor": emissive}))
    }

    fn node(&mut self, node: Value) -> usize {
        push(&mut self.nodes, node)
    }

    /// A node at the top of the scene.
    fn root(&mut self, node: Value) {
        let n = self.node(node);
        self.roots.push(n);
    }

    fn camera(&mut self, yfov: f32, aspect: f32, znear: f32, zfar: f32) -> usize {
        let p = json!({"yfov": yfov, "aspectRatio": aspect, "znear": znear, "zfar": zfar});
        push(&mut self.cameras, json!({"type": "perspective", "perspective": p}))
    }

    /// Adds a KHR_lights_punctual light; returns the node `extensions` object that places it.
    fn light(&mut self, light: Value) -> Value {
        json!({"KHR_lights_punctual": {"light": push(&mut self.lights, light)}})
    }

    /// Writes the document as `dir/name.gltf` (and `name.bin`) or `dir/name.glb`.
    fn write(mut self, dir: &Path, name: &str, container: Container) -> io::Result<()> {
        let mut buffer = json!({"byteLength": self.bin.len()});
        match container {
            Container::Embedded => {
                let b64 = base64::engine::general_purpose::STANDARD.encode(&self.bin);
                buffer["uri"] = json!(format!("data:application/octet-stream;base64,{b64}"));
            }
            Container::External => {
                buffer["uri"] = json!(format!("{name}.bin"));
                std::fs::write(dir.join(format!("{name}.bin")), &self.bin)?;
            }
            Container::Glb => {}
        }
        let doc = json!({
            "asset": {"version": "2.0", "generator": "gridtrace examples/make_scenes.rs"},
            "extensionsUsed": ["KHR_lights_punctual"],
            "extensions": {"KHR_lights_punctual": {"lights": self.lights}},
            "scene": 0,
            "scenes": [{"name": name, "nodes": self.roots}],
            "nodes": self.nodes, "meshes": self.meshes, "materials": self.materials, "cameras": self.cameras,
            "accessors": self.accessors, "bufferViews": self.views, "buffers": [buffer],
        });
        if container != Container::Glb {
            let text = serde_json::to_string_pretty(&doc).expect("serialise glTF JSON");
            return std::fs::write(dir.join(format!("{name}.gltf")), text);
        }
        let mut js = serde_json::to_vec(&doc).expect("serialise glTF JSON");
        js.resize(js.len().next_multiple_of(4), b' ');
        let word = |w: usize| (w as u32).to_le_bytes();
        let total = 12 + 8 + js.len() + 8 + self.bin.len();
        let mut glb = [0x4654_6C67, 2, total, js.len(), 0x4E4F_534A].map(word).concat(); // "glTF" v2, "JSON" chunk
        glb.extend(js);
        glb.extend([self.bin.len(), 0x004E_4942].map(word).concat()); // "BIN\0" chunk
        glb.append(&mut self.bin);
        std::fs::write(dir.join(format!("{name}.glb")), glb)
    }
}

/// A KHR_lights_punctual point light of `candela` luminous intensity.
fn point_light(name: &str, rgb: V3, candela: f32) -> Value {
    json!({"type": "point", "name": name, "color": rgb, "intensity": candela})
}

/// The Cornell box in its original 555-unit data, one quad a line: floor, ceiling, back, left and right walls, and
/// the light's quad (here 0.5 units under the ceiling).
const CORNELL_ROOM: &str = "
552.8,0,0 0,0,0 0,0,559.2 549.6,0,559.2
556,548.8,0 556,548.8,559.2 0,548.8,559.2 0,548.8,0
549.6,0,559.2 0,0,559.2 0,548.8,559.2 556,548.8,559.2
552.8,0,0 549.6,0,559.2 556,548.8,559.2 556,548.8,0
0,0,559.2 0,0,0 0,548.8,0 0,548.8,559.2
343,548.3,227 343,548.3,332 213,548.3,332 213,548.3,227";

/// The Cornell box, scaled to about 1 m, lit by a 3 x 3 array of point lights just under an emissive quad on the
/// ceiling.
fn cornell_box(dir: &Path) -> io::Result<()> {
    let mut g = Gltf::default();
    let white = g.material("white", [0.725, 0.71, 0.68], BLACK);
    let red = g.material("red", [0.63, 0.065, 0.05], BLACK);
    let green = g.material("green", [0.14, 0.45, 0.091], BLACK);
    let lamp = g.material("light", BLACK, [1.0, 1.0, 1.0]);
    let s = 1.0 / 555.0;
    let mut quads = Vec::new();
    for line in CORNELL_ROOM.trim().lines() {
        let p: Vec<V3> = parse_points(line).iter().map(|&p| mul(p, s)).collect();
        let mut m = Mesh::default();
        m.polygon(&p, sub([0.5; 3], p[0])); // facing into the box
        quads.push(g.primitive(&m, true, Indices::U16));
    }
    let walls: Vec<_> = quads.iter().zip([white, white, white, red, green]).collect();
    let (room, light) = (g.mesh("room", &walls), g.mesh("light", &[(&quads[5], lamp)]));
    g.root(json!({"name": "room", "mesh": room}));
    g.root(json!({"name": "light", "mesh": light}));
    let short = [[130., 65.], [82., 225.], [240., 272.], [290., 114.]];
    let tall = [[423., 247.], [265., 296.], [314., 456.], [472., 406.]];
    for (name, footprint, height) in [("short_block", short, 165.), ("tall_block", tall, 330.)] {
        let mut m = Mesh::default();
        m.prism(footprint.map(|[x, z]| [x * s, z * s]), 0.0, height * s, false);
        let prim = g.primitive(&m, true, Indices::U16);
        let mesh = g.mesh(name, &[(&prim, white)]);
        g.root(json!({"name": name, "mesh": mesh}));
    }
    // 9 x 0.3 cd from 0.98 m: about 2.8 lx, radiance ~0.65 on the floor below.
    for i in 0..9 {
        let (x, z) = (213.0 + 130.0 * ((i % 3) as f32 + 0.5) / 3.0, 227.0 + 105.0 * ((i / 3) as f32 + 0.5) / 3.0);
        let light = g.light(point_light(&format!("ceiling_{i}"), [1.0, 0.9, 0.75], 0.3));
        g.root(json!({"name": format!("ceiling_{i}"), "translation": mul([x, 543.0, z], s), "extensions": light}));
    }
    // The original pinhole camera: 35 mm focal length, 25 mm film.
    let cam = g.camera(2.0 * (12.5f32 / 35.0).atan(), 1.0, 0.01, 100.0);
    let (eye, rot) = (mul([278.0, 273.0, -800.0], s), look_rotation([0.0, 0.0, 1.0]));
    g.root(json!({"name": "camera", "translation": eye, "rotation": rot, "camera": cam}));
    g.write(dir, "cornell-box", Container::Embedded)
}

/// "Teapot in a stadium", the classic worst case for uniform grids: a 16k-triangle Utah teapot about 3 m wide in a
/// stadium about 1300 m across.
fn teapot_stadium(dir: &Path) -> io::Result<()> {
    let mut g = Gltf::default();
    let porcelain = g.material("porcelain", [0.8, 0.76, 0.7], BLACK);
    let grass = g.material("grass", [0.2, 0.42, 0.16], BLACK);
    let concrete = g.material("concrete", [0.55, 0.55, 0.58], BLACK);
    let brick = g.material("brick", [0.6, 0.3, 0.22], BLACK);
    let (mut stands, mut walls, segments) = (Mesh::default(), Mesh::default(), 64);
    for i in 0..segments {
        let a = i as f32 * TAU / segments as f32;
        let at = |r: f32, y: f32| [r * a.cos(), y, -r * a.sin()];
        let half_width = |r: f32| 0.49 * TAU * r / segments as f32;
        for tier in 0..4 {
            let (r, h) = (425.0 + 50.0 * tier as f32, 10.0 + 15.0 * tier as f32);
            stands.cuboid(at(r, h / 2.0), [25.0, h / 2.0, half_width(r)], -a);
        }
        walls.cuboid(at(630.0, 40.0), [5.0, 40.0, half_width(630.0)], -a);
        if i % 16 == 8 {
            walls.cuboid(at(660.0, 75.0), [4.0, 75.0, 4.0], -a); // floodlight towers
        }
    }
    let parts = [
        ("teapot", teapot(16, 0.5), Indices::U32, porcelain),
        ("floor", plane(1000.0, 1), Indices::U16, grass),
        ("stands", stands, Indices::U16, concrete),
        ("outer_wall", walls, Indices::U16, brick),
    ];
    for (name, mesh, indices, mat) in parts {
        let prim = g.primitive(&mesh, true, indices);
        let mesh = g.mesh(name, &[(&prim, mat)]);
        g.root(json!({"name": name, "mesh": mesh}));
    }
    let (eye, target) = ([2.4, 1.3, 4.0], [0.1, 0.65, 0.0]);
    let (cam, rot) = (g.camera(0.7, 16.0 / 9.0, 0.05, 5000.0), look_rotation(sub(target, eye)));
    g.root(json!({"name": "camera", "translation": eye, "rotation": rot, "camera": cam}));
    let key = g.light(point_light("key", [1.0, 0.95, 0.85], 40.0)); // ~1.6 lx on the teapot
    g.root(json!({"name": "key_light", "translation": [2.5, 4.0, 3.0], "extensions": key}));
    let sun = g.light(json!({"type": "directional", "name": "sun", "color": [1.0, 0.97, 0.9], "intensity": 3.0}));
    let rot = look_rotation([-0.3, -0.8, -0.5]);
    g.root(json!({"name": "sun", "translation": [0.0, 100.0, 0.0], "rotation": rot, "extensions": sun}));
    g.write(dir, "teapot-stadium", Container::Glb)
}

/// 183 nodes: rings of instanced boxes and pyramids and a tower of spheres, in a hierarchy up to 6 levels deep that
/// mixes `matrix` and TRS (with non-uniform scale) nodes.
fn many_nodes(dir: &Path) -> io::Result<()> {
    let mut g = Gltf::default();
    let colours = [
        ("grey", [0.5, 0.5, 0.5]),
        ("red", [0.8, 0.15, 0.1]),
        ("green", [0.15, 0.6, 0.2]),
        ("blue", [0.15, 0.3, 0.8]),
        ("yellow", [0.85, 0.7, 0.15]),
        ("white", [0.8, 0.8, 0.8]),
    ];
    let [grey, red, green, blue, yellow, white] = colours.map(|(name, rgb)| g.material(name, rgb, BLACK));
    // Ground and sphere: normals, u16 indices. Box: no normals, u32 indices. Pyramid: normals, no indices.
    let ground = g.primitive(&plane(1.0, 16), true, Indices::U16);
    let ball = g.primitive(&sphere(16), true, Indices::U16);
    let mut cube = Mesh::default();
    cube.cuboid([0.0, 0.5, 0.0], [0.5; 3], 0.0);
    let cube = g.primitive(&cube, false, Indices::U32);
    let pyramid = g.primitive(&pyramid(0.5, 1.0), true, Indices::None);
    let (ground, ball) = (g.mesh("ground", &[(&ground, grey)]), g.mesh("sphere", &[(&ball, white)]));
    let boxes = [("box_red", red), ("box_blue", blue), ("box_white", white)];
    let [box_red, box_blue, box_white] = boxes.map(|(name, mat)| g.mesh(name, &[(&cube, mat)]));
    let pyramids = [("pyramid_green", green), ("pyramid_yellow", yellow)];
    let pyramids = pyramids.map(|(name, mat)| g.mesh(name, &[(&pyramid, mat)]));

    let yaw = |a: f32| axis_angle(UP, a);
    let on_ring = |r: f32, a: f32| [r * a.cos(), 0.0, -r * a.sin()];
    let mut groups = Vec::new();
    // Ring 0: 24 TRS slots, each holding a tall, non-uniformly scaled box.
    let mut slots = Vec::new();
    for i in 0..24 {
        let (a, mesh, height) = (i as f32 * TAU / 24.0, [box_red, box_blue][i % 2], 1.5 + (i % 3) as f32);
        let pillar = g.node(json!({"name": "pillar", "scale": [0.6, height, 0.6], "mesh": mesh}));
        let slot = json!({"name": format!("ring0_{i}"), "translation": on_ring(7.0, a), "rotation": yaw(a),
                          "children": [pillar]});
        slots.push(g.node(slot));
    }
    groups.push(g.node(json!({"name": "ring0", "rotation": yaw(0.1), "children": slots})));
    // Ring 1: 36 `matrix` slots with stretched pyramids, every third one tipped onto a base edge.
    let mut slots = Vec::new();
    for i in 0..36 {
        let (a, tip) = (i as f32 * TAU / 36.0, if i % 3 == 0 { 0.5f32 } else { 0.0 });
        let (t, r) = ([0.0, 0.4 * tip.sin(), 0.0], axis_angle([1.0, 0.0, 0.0], tip));
        let pyr = json!({"name": "pyramid", "translation": t, "rotation": r, "scale": [1.2, 1.8, 0.8],
                         "mesh": pyramids[i % 2]});
        let (pyr, m) = (g.node(pyr), trs_matrix(on_ring(11.0, a), yaw(a), [1.0; 3]));
        slots.push(g.node(json!({"name": format!("ring1_{i}"), "matrix": m, "children": [pyr]})));
    }
    let m = trs_matrix(BLACK, yaw(0.05), [1.0; 3]);
    groups.push(g.node(json!({"name": "ring1", "matrix": m, "children": slots})));
    // Ring 2: 48 spinning, stretched cubes (`matrix` nodes) on a ring tilted by 10 degrees.
    let mut cubes = Vec::new();
    for i in 0..48 {
        let a = i as f32 * TAU / 48.0;
        let m = trs_matrix(on_ring(15.0, a), axis_angle([1.0, 1.0, 0.0], 3.0 * a), [0.8, 0.5, 1.1]);
        cubes.push(g.node(json!({"name": format!("ring2_{i}"), "matrix": m, "mesh": box_white})));
    }
    let tilt = axis_angle([1.0, 0.0, 0.3], 10f32.to_radians());
    groups.push(g.node(json!({"name": "ring2", "translation": [0.0, 4.0, 0.0], "rotation": tilt, "children": cubes})));
    // Centre: a tower of spheres, each a child of the one below (the scales accumulate), with a box on top.
    let top = json!({"name": "top_box", "translation": [0.0, 1.0, 0.0], "rotation": yaw(0.7), "scale": [0.5, 0.5, 0.5],
                     "mesh": box_red});
    let mut top = g.node(top);
    for (i, (y, s)) in [(1.5, 0.5), (1.6, 0.7), (2.2, 1.2)].into_iter().enumerate() {
        let (t, r) = ([0.0, y, 0.0], yaw(0.3 * i as f32));
        let sphere = json!({"name": format!("sphere{}", 3 - i), "translation": t, "rotation": r, "scale": [s, s, s],
                            "mesh": ball, "children": [top]});
        top = g.node(sphere);
    }
    let base = g.node(json!({"name": "tower_base", "rotation": yaw(0.4), "scale": [2.0, 1.0, 2.0], "mesh": box_blue}));
    groups.push(g.node(json!({"name": "tower", "children": [base, top]})));
    g.root(json!({"name": "world", "matrix": trs_matrix(BLACK, yaw(0.2), [1.0; 3]), "children": groups}));
    g.root(json!({"name": "ground", "scale": [20.0, 1.0, 20.0], "mesh": ground}));

    // The camera sits on a rig turned 30 degrees about +Y, looking at the tower.
    let (cam, rot) = (g.camera(0.8, 1.5, 0.1, 200.0), look_rotation([0.0, -13.0, -34.0]));
    let cam = g.node(json!({"name": "camera", "translation": [0.0, 14.0, 34.0], "rotation": rot, "camera": cam}));
    g.root(json!({"name": "camera_rig", "rotation": yaw(30f32.to_radians()), "children": [cam]}));
    let spot = json!({"type": "spot", "name": "spot", "color": [1.0, 0.95, 0.9], "intensity": 1500.0,
                      "spot": {"innerConeAngle": 0.5, "outerConeAngle": 0.8}}); // 5.9 lx on the ground below
    let (spot, rot) = (g.light(spot), look_rotation(DOWN));
    g.root(json!({"name": "spot", "translation": [0.0, 16.0, 0.0], "rotation": rot, "extensions": spot}));
    let fill = g.light(point_light("fill", [0.8, 0.9, 1.0], 500.0));
    g.root(json!({"name": "fill", "translation": [-12.0, 8.0, 10.0], "extensions": fill}));
    g.write(dir, "many-nodes", Container::External)
}

fn main() -> io::Result<()> {
    let dir = std::env::args().nth(1).unwrap_or_else(|| "scenes".into());
    let dir = Path::new(&dir);
    std::fs::create_dir_all(dir)?;
    cornell_box(dir)?;
    teapot_stadium(dir)?;
    many_nodes(dir)?;
    println!("wrote cornell-box.gltf, teapot-stadium.glb, many-nodes.gltf + .bin to {}", dir.display());
    Ok(())
}

/// Newell's teapot: 32 bicubic Bezier patches, one a line, each 16 zero-based indices into TEAPOT_POINTS (row by row).
const TEAPOT_PATCHES: &str = "
0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15
3 16 17 18 7 19 20 21 11 22 23 24 15 25 26 27
18 28 29 30 21 31 32 33 24 34 35 36 27 37 38 39
30 40 41 0 33 42 43 4 36 44 45 8 39 46 47 12
12 13 14 15 48 49 50 51 52 53 54 55 56 57 58 59
15 25 26 27 51 60 61 62 55 63 64 65 59 66 67 68
27 37 38 39 62 69 70 71 65 72 73 74 68 75 76 77
39 46 47 12 71 78 79 48 74 80 81 52 77 82 83 56
56 57 58 59 84 85 86 87 88 89 90 91 92 93 94 95
59 66 67 68 87 96 97 98 91 99 100 101 95 102 103 104
68 75 76 77 98 105 106 107 101 108 109 110 104 111 112 113
77 82 83 56 107 114 115 84 110 116 117 88 113 118 119 92
120 121 122 123 124 125 126 127 128 129 130 131 132 133 134 135
123 136 137 120 127 138 139 124 131 140 141 128 135 142 143 132
132 133 134 135 144 145 146 147 148 149 150 151 68 152 153 154
135 142 143 132 147 155 156 144 151 157 158 148 154 159 160 68
161 162 163 164 165 166 167 168 169 170 171 172 173 174 175 176
164 177 178 161 168 179 180 165 172 181 182 169 176 183 184 173
173 174 175 176 185 186 187 188 189 190 191 192 193 194 195 196
176 183 184 173 188 197 198 185 192 199 200 189 196 201 202 193
203 203 203 203 206 207 208 209 210 210 210 210 211 212 213 214
203 203 203 203 209 216 217 218 210 210 210 210 214 219 220 221
203 203 203 203 218 223 224 225 210 210 210 210 221 226 227 228
203 203 203 203 225 229 230 206 210 210 210 210 228 231 232 211
211 212 213 214 233 234 235 236 237 238 239 240 241 242 243 244
214 219 220 221 236 245 246 247 240 248 249 250 244 251 252 253
221 226 227 228 247 254 255 256 250 257 258 259 253 260 261 262
228 231 232 211 256 263 264 233 259 265 266 237 262 267 268 241
269 269 269 269 278 279 280 281 274 275 276 277 270 271 272 273
269 269 269 269 281 288 289 290 277 285 286 287 273 282 283 284
269 269 269 269 290 297 298 299 287 294 295 296 284 291 292 293
269 269 269 269 299 304 305 278 296 302 303 274 293 300 301 270";
/// The teapot's 306 control points, x,y,z with z up.
const TEAPOT_POINTS: &str = "
1.4,0,2.4 1.4,-0.784,2.4 0.784,-1.4,2.4 0,-1.4,2.4 1.3375,0,2.53125 1.3375,-0.749,2.53125 0.749,-1.3375,2.53125
0,-1.3375,2.53125 1.4375,0,2.53125 1.4375,-0.805,2.53125 0.805,-1.4375,2.53125 0,-1.4375,2.53125 1.5,0,2.4
1.5,-0.84,2.4 0.84,-1.5,2.4 0,-1.5,2.4 -0.784,-1.4,2.4 -1.4,-0.784,2.4 -1.4,0,2.4 -0.749,-1.3375,2.53125
-1.3375,-0.749,2.53125 -1.3375,0,2.53125 -0.805,-1.4375,2.53125 -1.4375,-0.805,2.53125 -1.4375,0,2.53125
-0.84,-1.5,2.4 -1.5,-0.84,2.4 -1.5,0,2.4 -1.4,0.784,2.4 -0.784,1.4,2.4 0,1.4,2.4 -1.3375,0.749,2.53125
-0.749,1.3375,2.53125 0,1.3375,2.53125 -1.4375,0.805,2.53125 -0.805,1.4375,2.53125 0,1.4375,2.53125 -1.5,0.84,2.4
-0.84,1.5,2.4 0,1.5,2.4 0.784,1.4,2.4 1.4,0.784,2.4 0.749,1.3375,2.53125 1.3375,0.749,2.53125 0.805,1.4375,2.53125
1.4375,0.805,2.53125 0.84,1.5,2.4 1.5,0.84,2.4 1.75,0,1.875 1.75,-0.98,1.875 0.98,-1.75,1.875 0,-1.75,1.875 2,0,1.35
2,-1.12,1.35 1.12,-2,1.35 0,-2,1.35 2,0,0.9 2,-1.12,0.9 1.12,-2,0.9 0,-2,0.9 -0.98,-1.75,1.875 -1.75,-0.98,1.875
-1.75,0,1.875 -1.12,-2,1.35 -2,-1.12,1.35 -2,0,1.35 -1.12,-2,0.9 -2,-1.12,0.9 -2,0,0.9 -1.75,0.98,1.875
-0.98,1.75,1.875 0,1.75,1.875 -2,1.12,1.35 -1.12,2,1.35 0,2,1.35 -2,1.12,0.9 -1.12,2,0.9 0,2,0.9 0.98,1.75,1.875
1.75,0.98,1.875 1.12,2,1.35 2,1.12,1.35 1.12,2,0.9 2,1.12,0.9 2,0,0.45 2,-1.12,0.45 1.12,-2,0.45 0,-2,0.45 1.5,0,0.225
1.5,-0.84,0.225 0.84,-1.5,0.225 0,-1.5,0.225 1.5,0,0.15 1.5,-0.84,0.15 0.84,-1.5,0.15 0,-1.5,0.15 -1.12,-2,0.45
-2,-1.12,0.45 -2,0,0.45 -0.84,-1.5,0.225 -1.5,-0.84,0.225 -1.5,0,0.225 -0.84,-1.5,0.15 -1.5,-0.84,0.15 -1.5,0,0.15
-2,1.12,0.45 -1.12,2,0.45 0,2,0.45 -1.5,0.84,0.225 -0.84,1.5,0.225 0,1.5,0.225 -1.5,0.84,0.15 -0.84,1.5,0.15
0,1.5,0.15 1.12,2,0.45 2,1.12,0.45 0.84,1.5,0.225 1.5,0.84,0.225 0.84,1.5,0.15 1.5,0.84,0.15 -1.6,0,2.025
-1.6,-0.3,2.025 -1.5,-0.3,2.25 -1.5,0,2.25 -2.3,0,2.025 -2.3,-0.3,2.025 -2.5,-0.3,2.25 -2.5,0,2.25 -2.7,0,2.025
-2.7,-0.3,2.025 -3,-0.3,2.25 -3,0,2.25 -2.7,0,1.8 -2.7,-0.3,1.8 -3,-0.3,1.8 -3,0,1.8 -1.5,0.3,2.25 -1.6,0.3,2.025
-2.5,0.3,2.25 -2.3,0.3,2.025 -3,0.3,2.25 -2.7,0.3,2.025 -3,0.3,1.8 -2.7,0.3,1.8 -2.7,0,1.575 -2.7,-0.3,1.575
-3,-0.3,1.35 -3,0,1.35 -2.5,0,1.125 -2.5,-0.3,1.125 -2.65,-0.3,0.9375 -2.65,0,0.9375 -2,-0.3,0.9 -1.9,-0.3,0.6
-1.9,0,0.6 -3,0.3,1.35 -2.7,0.3,1.575 -2.65,0.3,0.9375 -2.5,0.3,1.125 -1.9,0.3,0.6 -2,0.3,0.9 1.7,0,1.425
1.7,-0.66,1.425 1.7,-0.66,0.6 1.7,0,0.6 2.6,0,1.425 2.6,-0.66,1.425 3.1,-0.66,0.825 3.1,0,0.825 2.3,0,2.1
2.3,-0.25,2.1 2.4,-0.25,2.025 2.4,0,2.025 2.7,0,2.4 2.7,-0.25,2.4 3.3,-0.25,2.4 3.3,0,2.4 1.7,0.66,0.6 1.7,0.66,1.425
3.1,0.66,0.825 2.6,0.66,1.425 2.4,0.25,2.025 2.3,0.25,2.1 3.3,0.25,2.4 2.7,0.25,2.4 2.8,0,2.475 2.8,-0.25,2.475
3.525,-0.25,2.49375 3.525,0,2.49375 2.9,0,2.475 2.9,-0.15,2.475 3.45,-0.15,2.5125 3.45,0,2.5125 2.8,0,2.4
2.8,-0.15,2.4 3.2,-0.15,2.4 3.2,0,2.4 3.525,0.25,2.49375 2.8,0.25,2.475 3.45,0.15,2.5125 2.9,0.15,2.475 3.2,0.15,2.4
2.8,0.15,2.4 0,0,3.15 0,-0.002,3.15 0.002,0,3.15 0.8,0,3.15 0.8,-0.45,3.15 0.45,-0.8,3.15 0,-0.8,3.15 0,0,2.85
0.2,0,2.7 0.2,-0.112,2.7 0.112,-0.2,2.7 0,-0.2,2.7 -0.002,0,3.15 -0.45,-0.8,3.15 -0.8,-0.45,3.15 -0.8,0,3.15
-0.112,-0.2,2.7 -0.2,-0.112,2.7 -0.2,0,2.7 0,0.002,3.15 -0.8,0.45,3.15 -0.45,0.8,3.15 0,0.8,3.15 -0.2,0.112,2.7
-0.112,0.2,2.7 0,0.2,2.7 0.45,0.8,3.15 0.8,0.45,3.15 0.112,0.2,2.7 0.2,0.112,2.7 0.4,0,2.55 0.4,-0.224,2.55
0.224,-0.4,2.55 0,-0.4,2.55 1.3,0,2.55 1.3,-0.728,2.55 0.728,-1.3,2.55 0,-1.3,2.55 1.3,0,2.4 1.3,-0.728,2.4
0.728,-1.3,2.4 0,-1.3,2.4 -0.224,-0.4,2.55 -0.4,-0.224,2.55 -0.4,0,2.55 -0.728,-1.3,2.55 -1.3,-0.728,2.55 -1.3,0,2.55
-0.728,-1.3,2.4 -1.3,-0.728,2.4 -1.3,0,2.4 -0.4,0.224,2.55 -0.224,0.4,2.55 0,0.4,2.55 -1.3,0.728,2.55 -0.728,1.3,2.55
0,1.3,2.55 -1.3,0.728,2.4 -0.728,1.3,2.4 0,1.3,2.4 0.224,0.4,2.55 0.4,0.224,2.55 0.728,1.3,2.55 1.3,0.728,2.55
0.728,1.3,2.4 1.3,0.728,2.4 0,0,0 1.5,0,0.15 1.5,0.84,0.15 0.84,1.5,0.15 0,1.5,0.15 1.5,0,0.075 1.5,0.84,0.075
0.84,1.5,0.075 0,1.5,0.075 1.425,0,0 1.425,0.798,0 0.798,1.425,0 0,1.425,0 -0.84,1.5,0.15 -1.5,0.84,0.15 -1.5,0,0.15
-0.84,1.5,0.075 -1.5,0.84,0.075 -1.5,0,0.075 -0.798,1.425,0 -1.425,0.798,0 -1.425,0,0 -1.5,-0.84,0.15 -0.84,-1.5,0.15
0,-1.5,0.15 -1.5,-0.84,0.075 -0.84,-1.5,0.075 0,-1.5,0.075 -1.425,-0.798,0 -0.798,-1.425,0 0,-1.425,0 0.84,-1.5,0.15
1.5,-0.84,0.15 0.84,-1.5,0.075 1.5,-0.84,0.075 0.798,-1.425,0 1.425,-0.798,0";
