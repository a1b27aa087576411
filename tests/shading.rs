//! Direct lighting against the analytic values of `KHR_lights_punctual`: a Lambertian floor
//! reflects `albedo / pi * E * cos`, with E = I / d^2 for point and spot lights (times the
//! range window and the cone falloff the extension defines) and E in lux for directional
//! lights; a shadowed point shows its emission only. The expected values are worked out here in
//! f64 from those definitions, per pixel, from where the pixel's centre ray meets the floor.

use std::f64::consts::PI;

use glam::{DVec3, Vec3};
use gridtrace::camera::Camera;
use gridtrace::grid::{Grid, GridOptions};
use gridtrace::render::{AovSet, CpuTracer, RenderSettings};
use gridtrace::scene::{Light, LightKind, Material, Scene};

const ALBEDO: Vec3 = Vec3::new(0.8, 0.5, 0.25);
const WIDTH: u32 = 24;
const HEIGHT: u32 = 18;
/// Relative tolerance of a lit pixel: f32 shading against f64 arithmetic.
const TOLERANCE: f64 = 1e-4;

/// The camera 5 above the floor z = 0 looking straight down; it sees |x| < 2.06, |y| < 1.55.
fn camera() -> Camera {
    Camera { eye: Vec3::new(0.0, 0.0, 5.0), target: Vec3::ZERO, up: Vec3::Y, yfov: 0.6 }
}

/// An occluder at z = 0.5 over x in [2, 3.2], y in [-0.8, 0.8]: outside the camera's view there
/// (which ends at |x| = 1.86), so it only casts shadows.
const OCCLUDER: [f64; 4] = [2.0, 3.2, -0.8, 0.8];
const OCCLUDER_Z: f64 = 0.5;

/// A 40 x 40 floor in the plane z = 0 of albedo `ALBEDO` emitting `emissive`, lit by `light`,
/// with the occluder when asked.
fn scene(light: Light, emissive: Vec3, occluder: bool) -> Scene {
    let v = |x: f64, y: f64, z: f64| Vec3::new(x as f32, y as f32, z as f32);
    let mut tris = vec![
        [v(-20.0, -20.0, 0.0), v(20.0, -20.0, 0.0), v(20.0, 20.0, 0.0)],
        [v(-20.0, -20.0, 0.0), v(20.0, 20.0, 0.0), v(-20.0, 20.0, 0.0)],
    ];
    if occluder {
        let [x0, x1, y0, y1] = OCCLUDER;
        let z = OCCLUDER_Z;
        tris.push([v(x0, y0, z), v(x1, y0, z), v(x1, y1, z)]);
        tris.push([v(x0, y0, z), v(x1, y1, z), v(x0, y1, z)]);
    }
    let mut scene = Scene::from_triangles(&tris);
    scene.materials[0] = Material { base_color: ALBEDO, emissive };
    scene.lights.push(light);
    scene
}

/// One pixel: where its centre ray meets the floor (f64), and the rendered radiance.
struct Pixel {
    x: u32,
    y: u32,
    floor: DVec3,
    color: DVec3,
}

/// Renders `scene` with one centre ray per pixel; every pixel must see the floor (prim 0 or 1).
fn render(scene: &Scene) -> Vec<Pixel> {
    render_with_visibility(scene).0
}

/// [`render`] and the visibility AOV.
fn render_with_visibility(scene: &Scene) -> (Vec<Pixel>, Vec<f32>) {
    let grid = Grid::build(scene, &GridOptions::default()).unwrap();
    let settings = RenderSettings {
        width: WIDTH,
        height: HEIGHT,
        spp: 1,
        aovs: AovSet { prim: true, visibility: true, ..Default::default() },
        ..Default::default()
    };
    let frame = camera().frame(WIDTH, HEIGHT).unwrap();
    let out = CpuTracer::new(scene, &grid).render(&frame, &settings, &|_| {});
    let prim = out.prim.unwrap();
    let mut pixels = Vec::new();
    for y in 0..HEIGHT {
        for x in 0..WIDTH {
            let i = (y * WIDTH + x) as usize;
            assert!(prim[i] == 0.0 || prim[i] == 1.0, "pixel {x},{y} sees primitive {}, not the floor", prim[i]);
            let ray = frame.ray(x as f32 + 0.5, y as f32 + 0.5);
            let (o, d) = (ray.origin.as_dvec3(), ray.dir.as_dvec3());
            let floor = o + d * (-o.z / d.z);
            pixels.push(Pixel { x, y, floor, color: out.color[i].as_dvec3() });
        }
    }
    (pixels, out.visibility.unwrap())
}

/// `albedo / pi * E * cos` for irradiance `e` (RGB, on a surface facing the light) arriving
/// along `to_light` at the floor, whose normal is +Z.
fn lambert(e: DVec3, to_light: DVec3) -> DVec3 {
    ALBEDO.as_dvec3() / PI * e * to_light.normalize().z
}

/// Point-light irradiance at `p` per the extension: I / d^2 times the range window
/// `clamp(1 - (d / range)^4, 0, 1)`.
fn point_irradiance(light: &Light, p: DVec3) -> DVec3 {
    let d = light.position.as_dvec3().distance(p);
    let window = light.range.map_or(1.0, |r| (1.0 - (d / r as f64).powi(4)).clamp(0.0, 1.0));
    (light.color * light.intensity).as_dvec3() * window / (d * d)
}

fn assert_close(p: &Pixel, want: DVec3, what: &str) {
    let err = (p.color - want).abs().max_element();
    assert!(err <= TOLERANCE * want.max_element(), "{what}: pixel {},{} is {}, expected {want}", p.x, p.y, p.color);
}

fn point_light(position: Vec3, intensity: f32, range: Option<f32>) -> Light {
    Light { kind: LightKind::Point, position, direction: -Vec3::Z, color: Vec3::new(1.0, 0.8, 0.6), intensity, range }
}

#[test]
fn point_light_reflects_albedo_over_pi_times_intensity_over_d_squared_times_cos() {
    let light = point_light(Vec3::new(0.5, 0.3, 2.0), 10.0, None);
    let pixels = render(&scene(light, Vec3::ZERO, false));
    for p in &pixels {
        let want = lambert(point_irradiance(&light, p.floor), light.position.as_dvec3() - p.floor);
        assert_close(p, want, "point light");
    }
    // The image varies (it is not one value that happens to match everywhere).
    let (lo, hi) = pixels.iter().fold((f64::MAX, 0.0f64), |(lo, hi), p| (lo.min(p.color.x), hi.max(p.color.x)));
    assert!(hi > 1.5 * lo, "{lo} .. {hi}");
}

#[test]
fn point_light_range_window_fades_to_exactly_zero() {
    let light = point_light(Vec3::new(0.3, -0.2, 1.0), 6.0, Some(1.6));
    let (mut inside, mut beyond) = (0, 0);
    for p in render(&scene(light, Vec3::ZERO, false)) {
        let d = light.position.as_dvec3().distance(p.floor);
        if d < 0.97 * 1.6 {
            // Away from the window's edge, where 1 - (d/r)^4 cancels in f32.
            inside += 1;
            let to_light = light.position.as_dvec3() - p.floor;
            assert_close(&p, lambert(point_irradiance(&light, p.floor), to_light), "point light in range");
            // d >= 1 here, so the window takes at least 15% off: the render did apply it.
            let unwindowed = lambert(point_irradiance(&Light { range: None, ..light }, p.floor), to_light);
            assert!(p.color.x < 0.9 * unwindowed.x, "pixel {},{}: {} vs {unwindowed}", p.x, p.y, p.color);
        } else if d > 1.6 {
            beyond += 1;
            assert_eq!(p.color, DVec3::ZERO, "pixel {},{} lies beyond the range", p.x, p.y);
        }
    }
    assert!(inside > 20 && beyond > 20, "{inside} pixels in range, {beyond} beyond");
}

#[test]
fn directional_light_reflects_albedo_over_pi_times_lux_times_cos() {
    let direction = Vec3::new(0.3, -0.4, -1.0).normalize();
    let light = Light {
        kind: LightKind::Directional,
        position: Vec3::new(100.0, 100.0, 100.0),
        direction,
        color: Vec3::new(1.0, 1.0, 0.5),
        intensity: 2.5,
        range: None,
    };
    let e = (light.color * light.intensity).as_dvec3();
    for p in render(&scene(light, Vec3::ZERO, false)) {
        // The same everywhere: E does not fall off, and the cosine is -direction.z.
        assert_close(&p, lambert(e, -direction.as_dvec3()), "directional light");
    }
}

#[test]
fn spot_light_is_a_point_light_inside_its_inner_cone_and_dark_outside_its_outer_cone() {
    let (inner, outer) = (0.3f32, 0.5f32);
    let axis = Vec3::new(0.2, 0.1, -1.0).normalize();
    let light = Light {
        kind: LightKind::Spot { inner_cone: inner, outer_cone: outer },
        direction: axis,
        ..point_light(Vec3::new(0.0, 0.0, 2.0), 8.0, None)
    };
    let (mut full, mut between, mut dark) = (0, 0, 0);
    for p in render(&scene(light, Vec3::ZERO, false)) {
        let from_light = p.floor - light.position.as_dvec3();
        let angle = axis.as_dvec3().angle_between(from_light);
        let point = lambert(point_irradiance(&light, p.floor), -from_light);
        if angle < inner as f64 - 0.02 {
            full += 1;
            assert_close(&p, point, "inside the inner cone");
        } else if angle > outer as f64 + 0.02 {
            dark += 1;
            assert_eq!(p.color, DVec3::ZERO, "pixel {},{} is outside the outer cone", p.x, p.y);
        } else {
            // The extension's falloff: the square of the cosine's position between the cones.
            let (cos_inner, cos_outer) = ((inner as f64).cos(), (outer as f64).cos());
            let t = ((angle.cos() - cos_outer) / (cos_inner - cos_outer)).clamp(0.0, 1.0);
            if t > 0.2 && t < 0.99 {
                between += 1;
                assert_close(&p, point * t * t, "between the cones");
            }
        }
    }
    assert!(full > 10 && between > 10 && dark > 10, "{full} full, {between} between, {dark} dark pixels");
}

/// Whether the segment from the floor point `p` to `light` crosses the occluder (`Some(true)`),
/// misses it (`Some(false)`) or passes within `margin` of its edge (`None`: not judged).
fn shadowed(p: DVec3, to_light: DVec3, margin: f64) -> Option<bool> {
    let q = p + to_light * (OCCLUDER_Z / to_light.z);
    let [x0, x1, y0, y1] = OCCLUDER;
    let inside = |m: f64| q.x > x0 + m && q.x < x1 - m && q.y > y0 + m && q.y < y1 - m;
    if inside(margin) {
        Some(true)
    } else if !inside(-margin) {
        Some(false)
    } else {
        None
    }
}

#[test]
fn an_occluder_leaves_exactly_the_emission_and_spares_the_rest() {
    let point = point_light(Vec3::new(4.0, 0.0, 1.0), 20.0, None);
    let sun = Light {
        kind: LightKind::Directional,
        direction: Vec3::new(-1.0, 0.0, -1.0).normalize(),
        intensity: 3.0,
        ..point
    };
    for emissive in [Vec3::ZERO, Vec3::new(0.05, 0.02, 0.01)] {
        for light in [point, sun] {
            let (mut dark, mut lit) = (0, 0);
            for p in render(&scene(light, emissive, true)) {
                let (to_light, e) = if light.kind == LightKind::Directional {
                    (-light.direction.as_dvec3(), (light.color * light.intensity).as_dvec3())
                } else {
                    (light.position.as_dvec3() - p.floor, point_irradiance(&light, p.floor))
                };
                match shadowed(p.floor, to_light, 0.05) {
                    Some(true) => {
                        dark += 1;
                        assert_eq!(p.color, emissive.as_dvec3(), "pixel {},{} is in shadow", p.x, p.y);
                    }
                    Some(false) => {
                        lit += 1;
                        assert_close(&p, emissive.as_dvec3() + lambert(e, to_light), "beside the shadow");
                    }
                    None => {}
                }
            }
            assert!(dark > 10 && lit > 10, "{:?}: {dark} shadowed, {lit} lit pixels", light.kind);
        }
    }
}

/// Rec. 709 luminance, the visibility AOV's weight of each light's contribution.
fn luminance(c: DVec3) -> f64 {
    0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z
}

#[test]
fn visibility_is_the_unshadowed_share_and_zero_where_no_light_could_reach() {
    // Below the floor: it faces away from every pixel, so nothing is possible and nothing seen.
    let below = point_light(Vec3::new(0.0, 0.0, -2.0), 50.0, None);
    let (pixels, visibility) = render_with_visibility(&scene(below, Vec3::ZERO, false));
    for (p, v) in pixels.iter().zip(&visibility) {
        assert_eq!((p.color, *v), (DVec3::ZERO, 0.0), "pixel {},{}: a light under the floor", p.x, p.y);
    }
    // Two lights: one the occluder shadows in part of the image, one above the camera it never does.
    let (shadowing, open) =
        (point_light(Vec3::new(4.0, 0.0, 1.0), 20.0, None), point_light(Vec3::new(0.0, 0.0, 6.0), 9.0, None));
    let mut s = scene(shadowing, Vec3::ZERO, true);
    s.lights.push(open);
    let (pixels, visibility) = render_with_visibility(&s);
    let (mut partial, mut full) = (0, 0);
    for (p, v) in pixels.iter().zip(&visibility) {
        let weight = |l: &Light| {
            let to_light = l.position.as_dvec3() - p.floor;
            luminance(point_irradiance(l, p.floor) * to_light.normalize().z)
        };
        let (a, b) = (weight(&shadowing), weight(&open));
        let want = match shadowed(p.floor, shadowing.position.as_dvec3() - p.floor, 0.05) {
            Some(true) => {
                partial += 1;
                b / (a + b)
            }
            Some(false) => {
                full += 1;
                1.0
            }
            None => continue,
        };
        assert!((*v as f64 - want).abs() <= 1e-5, "pixel {},{}: visibility {v}, expected {want}", p.x, p.y);
    }
    assert!(partial > 10 && full > 10, "{partial} half-shadowed, {full} unshadowed pixels");
}
