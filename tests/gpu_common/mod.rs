//! What every GPU test shares: a device, or a stated reason why there is none.

use glam::Vec3;
use gridtrace::gpu::GpuContext;
use gridtrace::output::to_srgb8;
use gridtrace::render::RenderOutput;

/// A device on the first adapter, or None with the reason printed. GPU tests never skip
/// silently, and on CI (`CI=true`) a missing adapter fails them instead.
#[allow(dead_code)]
pub fn context() -> Option<GpuContext> {
    match GpuContext::new(None) {
        Ok(c) => {
            eprintln!("adapter: {}", c.describe());
            Some(c)
        }
        Err(e) if std::env::var("CI").as_deref() == Ok("true") => panic!("CI=true but no GPU adapter: {e}"),
        Err(e) => {
            eprintln!("skipping GPU test: {e}");
            None
        }
    }
}

/// How closely a GPU render follows the CPU render of the same frame. The GPU mirrors the CPU's
/// arithmetic, but lavapipe's division, sqrt and reciprocal code paths depend on the host CPU,
/// so a few ulps may differ and flip a rare edge or shadow test: parity is measured, not assumed.
#[allow(dead_code)]
pub struct Parity {
    pub pixels: usize,
    pub hits: usize,
    /// Pixels whose every output (color, and each AOV present) is bit-identical.
    pub identical: usize,
    pub prim_match: f64,
    pub max_depth_rel: f32,
    pub max_color_diff: u8,
    /// Pixels (with the same primitive) whose sRGB color differs by more than 2/255.
    pub color_bad: usize,
    /// Pixels whose lit/shadowed mask (visibility > 0) agrees, as a fraction.
    pub visibility_match: f64,
}

#[allow(dead_code)]
pub fn parity(cpu: &RenderOutput, gpu: &RenderOutput) -> Parity {
    let n = cpu.color.len();
    assert_eq!(n, gpu.color.len(), "renders of different sizes");
    let none = |o: &Option<Vec<f32>>| o.clone().unwrap_or_else(|| vec![0.0; n]);
    let (cp, gp) = (none(&cpu.prim), none(&gpu.prim));
    let (cd, gd) = (none(&cpu.depth), none(&gpu.depth));
    let (cv, gv) = (none(&cpu.visibility), none(&gpu.visibility));
    let (cc, gc) = (to_srgb8(&cpu.color), to_srgb8(&gpu.color));
    let mut p = Parity {
        pixels: n,
        hits: cp.iter().filter(|&&id| id >= 0.0).count(),
        identical: 0,
        prim_match: 0.0,
        max_depth_rel: 0.0,
        max_color_diff: 0,
        color_bad: 0,
        visibility_match: 0.0,
    };
    let (mut same, mut vis_same) = (0usize, 0usize);
    for i in 0..n {
        let bits = |c: Vec3, d: f32, v: f32| (c.to_array().map(f32::to_bits), d.to_bits(), v.to_bits());
        p.identical +=
            (bits(cpu.color[i], cd[i], cv[i]) == bits(gpu.color[i], gd[i], gv[i]) && cp[i] == gp[i]) as usize;
        vis_same += ((cv[i] > 0.0) == (gv[i] > 0.0)) as usize;
        if cp[i] != gp[i] {
            continue;
        }
        same += 1;
        if cp[i] >= 0.0 && cpu.depth.is_some() {
            p.max_depth_rel = p.max_depth_rel.max((cd[i] - gd[i]).abs() / cd[i].abs().max(1e-30));
        }
        let diff = (0..3).map(|c| cc[3 * i + c].abs_diff(gc[3 * i + c])).max().unwrap_or(0);
        p.max_color_diff = p.max_color_diff.max(diff);
        p.color_bad += (diff > 2) as usize;
    }
    p.prim_match = same as f64 / n as f64;
    p.visibility_match = vis_same as f64 / n as f64;
    p
}

/// Asserts the parity every CPU/GPU comparison holds to: at least 99.9% of pixels agree on the
/// primitive hit and on being lit, depth within 1e-4 relative, color within 2/255 on all but
/// 0.1% of pixels, the same primary ray count, and a view that shows something.
#[allow(dead_code)]
pub fn assert_parity(name: &str, cpu: &RenderOutput, gpu: &RenderOutput) -> Parity {
    let p = parity(cpu, gpu);
    println!(
        "parity {name}: {} px, {} hit, {} bit-identical, prim {:.4}%, max depth rel err {:.2e}, \
         max color diff {}/255 ({} px > 2), visibility mask {:.4}%",
        p.pixels,
        p.hits,
        p.identical,
        100.0 * p.prim_match,
        p.max_depth_rel,
        p.max_color_diff,
        p.color_bad,
        100.0 * p.visibility_match,
    );
    assert!(p.prim_match >= 0.999, "{name}: primitive ids agree on only {:.4}%", 100.0 * p.prim_match);
    assert!(p.max_depth_rel <= 1e-4, "{name}: depth differs by {:.2e} relative", p.max_depth_rel);
    assert!(p.color_bad * 1000 <= p.pixels, "{name}: {} pixels differ by more than 2/255", p.color_bad);
    assert!(p.visibility_match >= 0.999, "{name}: visibility agrees on only {:.4}%", 100.0 * p.visibility_match);
    assert!(p.hits > 0, "{name}: the view shows nothing, so the comparison proves nothing");
    assert_eq!(cpu.primary.rays, gpu.primary.rays, "{name}: primary ray counts differ");
    p
}

/// The shared models the GPU tests render when `../shared/models` is present.
#[allow(dead_code)]
pub const MODELS: &[&str] = &[
    "Box/Box.gltf",
    "CornellBox/CornellBox-Original.gltf",
    "Duck/Duck.geom.gltf",
    "DamagedHelmet/DamagedHelmet.geom.gltf",
    "StanfordBunny/stanford-bunny.gltf",
    "GasStation/GasStation.geom.gltf",
    "2CylinderEngine/2CylinderEngine.gltf",
    "Sponza/Sponza.geom.gltf",
];

/// Every scene file in `scenes/` (sorted), then every shared model that is present.
#[allow(dead_code)]
pub fn scene_paths() -> Vec<std::path::PathBuf> {
    // The repository's root: this package's folder, or its parent for `cli/`'s tests.
    let manifest = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let root = if manifest.join("shaders").is_dir() { manifest } else { manifest.parent().expect("cli/ has a parent") };
    let mut paths: Vec<std::path::PathBuf> = std::fs::read_dir(root.join("scenes"))
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    paths.retain(|p| p.extension().is_some_and(|e| e == "gltf" || e == "glb"));
    paths.sort();
    paths.extend(MODELS.iter().map(|m| root.join("../shared/models").join(m)).filter(|p| p.exists()));
    paths
}

/// A scene as the command line prepares it: its first camera (or the default) and a default
/// light when it has none.
#[allow(dead_code)]
pub fn prepare(path: &std::path::Path) -> (gridtrace::scene::Scene, gridtrace::camera::Camera) {
    use gridtrace::grid::{Grid, GridOptions};
    let mut scene = gridtrace::scene::load(path, &gridtrace::scene::LoadOptions::default()).unwrap();
    let camera = scene.cameras.first().copied().unwrap_or_else(|| scene.default_camera());
    if scene.lights.is_empty() {
        let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
        let probe = gridtrace::render::CpuTracer::new(&scene, &grid);
        let light = scene.default_light(&camera, |a, b| probe.segment_clear(a, b));
        scene.lights.push(light);
    }
    (scene, camera)
}

/// Two triangles, the front one emissive, a camera looking at them, and no lights or normals:
/// what a kernel specialised for "no lights" must render.
#[allow(dead_code)]
pub fn emissive_only_scene() -> (gridtrace::scene::Scene, gridtrace::camera::Camera) {
    let tris = [
        [Vec3::new(-1.0, -1.0, 0.0), Vec3::new(1.0, -1.0, 0.0), Vec3::new(0.0, 1.0, 0.0)],
        [Vec3::new(-2.0, -2.0, -1.0), Vec3::new(2.0, -2.0, -1.0), Vec3::new(0.0, 2.0, -1.0)],
    ];
    let mut scene = gridtrace::scene::Scene::from_triangles(&tris);
    scene.materials[0].emissive = Vec3::new(0.25, 0.5, 0.75);
    let camera =
        gridtrace::camera::Camera { eye: Vec3::new(0.0, 0.0, 4.0), target: Vec3::ZERO, up: Vec3::Y, yfov: 1.0 };
    (scene, camera)
}
