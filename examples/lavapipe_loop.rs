//! Probe: what one loop iteration costs on lavapipe. The same 64 Moller-Trumbore tests per ray
//! (storage buffer, one triangle for all lanes) written as a 64-iteration loop, unrolled by 4,
//! as a loop whose body only reads, and straight-line code.
//!
//! `cargo run --release --example lavapipe_loop -- VARIANT` (noread, read1, readvec, reads, mtconst,
//! loop, coop, straight, unroll4, unroll8, divergent, iffalse, ifany, ifuniform); `SOURCE=uniform|shared` reads the triangles
//! from a uniform buffer or workgroup memory. Needs an adapter with subgroups. Figures: docs/gpu.md.
use std::time::Instant;
use wgpu::util::DeviceExt;

const TRIS: usize = 64;
const RAYS: u32 = 1 << 20;
const HEAD: &str = r#"
//DECL
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
fn mt(o: vec3<f32>, d: vec3<f32>, k: u32, best: f32) -> f32 {
    let a = tris[3u*k].xyz; let b = tris[3u*k+1u].xyz; let c = tris[3u*k+2u].xyz;
    let e1 = b - a; let e2 = c - a;
    let p = cross(d, e2); let det = dot(e1, p);
    let inv = 1.0 / det; let s = o - a;
    let u = dot(s, p) * inv; let q = cross(s, e1);
    let v = dot(d, q) * inv; let t = dot(e2, q) * inv;
    return select(best, t, abs(det) > 1e-12 && u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t > 0.0 && t < best);
}
fn mtc(o: vec3<f32>, d: vec3<f32>, k: u32, best: f32) -> f32 {
    let f = f32(k) * 0.01;
    let a = vec3<f32>(f - 0.3, f - 0.2, 0.1); let b = vec3<f32>(f + 0.2, f - 0.25, 0.2); let c = vec3<f32>(f, f + 0.3, 0.3);
    let e1 = b - a; let e2 = c - a;
    let p = cross(d, e2); let det = dot(e1, p);
    let inv = 1.0 / det; let s = o - a;
    let u = dot(s, p) * inv; let q = cross(s, e1);
    let v = dot(d, q) * inv; let t = dot(e2, q) * inv;
    return select(best, t, abs(det) > 1e-12 && u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t > 0.0 && t < best);
}
fn mtcoop(o: vec3<f32>, d: vec3<f32>, k: u32, lane: u32, best: f32) -> f32 {
    // Lane l reads word l of the triangle's first 8 and word 8 + l of the rest; shuffles share them.
    let w0 = tris[3u*k + lane / 4u][lane % 4u];
    let w1 = tris[3u*k + 2u][lane % 4u];
    let a = vec3<f32>(subgroupShuffle(w0, 0u), subgroupShuffle(w0, 1u), subgroupShuffle(w0, 2u));
    let b = vec3<f32>(subgroupShuffle(w0, 4u), subgroupShuffle(w0, 5u), subgroupShuffle(w0, 6u));
    let c = vec3<f32>(subgroupShuffle(w1, 0u), subgroupShuffle(w1, 1u), subgroupShuffle(w1, 2u));
    let e1 = b - a; let e2 = c - a;
    let p = cross(d, e2); let det = dot(e1, p);
    let inv = 1.0 / det; let s = o - a;
    let u = dot(s, p) * inv; let q = cross(s, e1);
    let v = dot(d, q) * inv; let t = dot(e2, q) * inv;
    return select(best, t, abs(det) > 1e-12 && u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t > 0.0 && t < best);
}
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) li: u32, @builtin(subgroup_invocation_id) lane: u32) {
    let i = gid.x;
    //GUARD
    let fx = f32(i % 1024u) / 1024.0 - 0.5;
    let fy = f32(i / 1024u) / 1024.0 - 0.5;
    let o = vec3<f32>(0.0, 0.0, -3.0);
    let d = normalize(vec3<f32>(fx, fy, 1.0));
    //PRE
    var best = 1e30 + tris[0].w;
"#;

fn body(variant: &str) -> String {
    match variant {
        "loop" => "for (var k = 0u; k < 64u; k++) { best = mt(o, d, k, best); }".into(),
        "unroll4" => "for (var k = 0u; k < 64u; k += 4u) { best = mt(o, d, k, best); best = mt(o, d, k + 1u, best); best = mt(o, d, k + 2u, best); best = mt(o, d, k + 3u, best); }".into(),
        "unroll8" => "for (var k = 0u; k < 64u; k += 8u) { for (var j = 0u; j < 8u; j++) { best = mt(o, d, k + j, best); } }".into(),
        "reads" => "for (var k = 0u; k < 64u; k++) { best = min(best, tris[3u*k].x + tris[3u*k+1u].y + tris[3u*k+2u].z + d.x); }".into(),
        "divergent" => "var k = i % 7u; loop { if k >= 64u + i % 7u { break; } best = mt(o, d, k % 64u, best); k++; }".into(),
        "noread" => "for (var k = 0u; k < 64u; k++) { best = min(best, f32(k) * d.x + d.y); }".into(),
        "read1" => "for (var k = 0u; k < 64u; k++) { best = min(best, tris[3u*k].x + d.x); }".into(),
        "readvec" => "for (var k = 0u; k < 64u; k++) { let a = tris[3u*k]; best = min(best, a.x + a.y + a.z + d.x); }".into(),
        "mtconst" => "for (var k = 0u; k < 64u; k++) { best = mtc(o, d, k, best); }".into(),
        "coop" => "for (var k = 0u; k < 64u; k++) { best = mtcoop(o, d, k, lane, best); }".into(),
        // Branch costs: a divergent condition false in every lane, the same behind a subgroup
        // vote, and a condition uniform by construction (from the storage buffer's first word).
        "iffalse" => "for (var k = 0u; k < 64u; k++) { if d.x > 10.0 { best = mt(o, d, k, best); } best = min(best, f32(k) * d.x + d.y); }".into(),
        "ifany" => "for (var k = 0u; k < 64u; k++) { if subgroupAny(d.x > 10.0) { best = mt(o, d, k, best); } best = min(best, f32(k) * d.x + d.y); }".into(),
        "ifuniform" => "for (var k = 0u; k < 64u; k++) { if tris[0].w > 10.0 { best = mt(o, d, k, best); } best = min(best, f32(k) * d.x + d.y); }".into(),
        "straight" => (0..TRIS).map(|k| format!("best = mt(o, d, {k}u, best);\n")).collect(),
        other => panic!("unknown variant {other}"),
    }
}

fn tris() -> Vec<[f32; 4]> {
    let mut v = Vec::new();
    let mut s = 12345u32;
    let mut r = || {
        s = s.wrapping_mul(1664525).wrapping_add(1013904223);
        (s >> 8) as f32 / 16777216.0 - 0.5
    };
    for _ in 0..TRIS {
        let (cx, cy) = (r(), r());
        for _ in 0..3 {
            v.push([cx + 0.3 * r(), cy + 0.3 * r(), r(), 0.0]);
        }
    }
    v
}

fn main() {
    let variant = std::env::args().nth(1).unwrap_or_else(|| "loop".into());
    let mut code = format!("{HEAD}{}\n    out[i] = best;\n}}\n", body(&variant));
    let (decl, pre) = match std::env::var("SOURCE").as_deref() {
        Ok("uniform") => ("@group(0) @binding(0) var<uniform> tris: array<vec4<f32>, 192>;", ""),
        Ok("shared") => (
            "@group(0) @binding(0) var<storage, read> trisrc: array<vec4<f32>>;\nvar<workgroup> tris: array<vec4<f32>, 192>;",
            "for (var j = li; j < 192u; j += 64u) { tris[j] = trisrc[j]; }\n    workgroupBarrier();",
        ),
        _ => ("@group(0) @binding(0) var<storage, read> tris: array<vec4<f32>>;", ""),
    };
    code = code.replace("//DECL", decl).replace("//PRE", pre);
    if std::env::var("GUARD").is_ok() {
        code = code.replace("//GUARD", "if i >= arrayLength(&out) { return; }");
    }
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
    let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default())).unwrap();
    let (device, queue) =
        pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            required_features: wgpu::Features::SUBGROUP,
            ..Default::default()
        }))
        .unwrap();
    let out = device.create_buffer(&wgpu::BufferDescriptor {
        label: None,
        size: RAYS as u64 * 4,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let readback = device.create_buffer(&wgpu::BufferDescriptor {
        label: None,
        size: RAYS as u64 * 4,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let t = tris();
    let tb = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: None,
        contents: bytemuck::cast_slice(&t),
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::UNIFORM,
    });
    let m = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: None,
        source: wgpu::ShaderSource::Wgsl(code.into()),
    });
    let p = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: None,
        layout: None,
        module: &m,
        entry_point: Some("main"),
        compilation_options: Default::default(),
        cache: None,
    });
    let bg = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout: &p.get_bind_group_layout(0),
        entries: &[
            wgpu::BindGroupEntry { binding: 0, resource: tb.as_entire_binding() },
            wgpu::BindGroupEntry { binding: 1, resource: out.as_entire_binding() },
        ],
    });
    for _ in 0..4 {
        let start = Instant::now();
        let mut enc = device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&p);
            pass.set_bind_group(0, &bg, &[]);
            pass.dispatch_workgroups(RAYS / 64, 1, 1);
        }
        queue.submit([enc.finish()]);
        device.poll(wgpu::PollType::wait_indefinitely()).unwrap();
        let secs = start.elapsed().as_secs_f64();
        println!("{variant}: {:.0} M tests/s ({:.0} ms)", RAYS as f64 * TRIS as f64 / secs / 1e6, secs * 1e3);
    }
    // The closest t of every ray, summed: the variants that test triangles must agree.
    let mut enc = device.create_command_encoder(&Default::default());
    enc.copy_buffer_to_buffer(&out, 0, &readback, 0, RAYS as u64 * 4);
    queue.submit([enc.finish()]);
    readback.slice(..).map_async(wgpu::MapMode::Read, |_| ());
    device.poll(wgpu::PollType::wait_indefinitely()).unwrap();
    let data = readback.slice(..).get_mapped_range().unwrap();
    let sum: f64 =
        bytemuck::cast_slice::<u8, f32>(&data).iter().map(|&x| if x < 1e29 { f64::from(x) } else { 0.0 }).sum();
    println!("{variant}: checksum {sum:.3}");
}
