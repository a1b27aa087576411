//! Packets (beam tracing) find, ray for ray, exactly the hits single rays find: the same
//! triangle, the same `t`, `u` and `v` bits, the same occlusion answers, on the uniform and the
//! two-level grid, with AVX2 and with the portable build. Rays: camera blocks of every committed
//! scene and shared model, and the hard sets of `common::test_rays` (axis-parallel, on faces,
//! inside, outside) grouped by axis frame into packets of random sizes. Guessed occluders
//! (tried before an any-hit packet's walk) change no answer.

mod common;

use glam::Vec3;
use gridtrace::accel::{Accel, Traversal};
use gridtrace::geometry::{intersect_triangle, Ray};
use gridtrace::grid::{Grid, GridOptions, Hit, Mailbox, TraversalCounters};
use gridtrace::packet::{PacketAccel, RayPacket, SimdLevel, MAX_RAYS};
use gridtrace::scene::{self, LoadOptions, Scene};
use gridtrace::two_level::{TwoLevelGrid, TwoLevelOptions};

fn triangles(scene: &Scene) -> Vec<[Vec3; 3]> {
    (0..scene.triangle_count() as u32).map(|i| scene.triangle(i)).collect()
}

/// Bit-exact comparison of two hits.
fn same(a: &Option<Hit>, b: &Option<Hit>) -> bool {
    match (a, b) {
        (None, None) => true,
        (Some(a), Some(b)) => {
            a.prim == b.prim
                && a.t.to_bits() == b.t.to_bits()
                && a.u.to_bits() == b.u.to_bits()
                && a.v.to_bits() == b.v.to_bits()
        }
        _ => false,
    }
}

/// Checks one packet of `rays` (one axis frame) against single rays on `accel`; returns
/// (rays, mismatches).
fn check_packet(
    what: &str,
    accel: Accel,
    packet_accel: &PacketAccel,
    tris: &[[Vec3; 3]],
    rays: &[(Ray, f32, f32)],
) -> usize {
    let packet = RayPacket::new(rays).expect("one axis frame");
    let mut bad = 0;
    for level in [SimdLevel::Avx2, SimdLevel::Portable] {
        let hits = packet_accel.closest_hits_on(level, tris, &packet, &mut TraversalCounters::default());
        for (l, &(ray, t_min, t_max)) in rays.iter().enumerate() {
            let mut c = TraversalCounters::default();
            let single = accel.closest_hit_filtered(tris, &ray, t_min, t_max, &mut c, &mut Mailbox::default());
            if !same(&single, &hits[l]) {
                if bad < 5 {
                    eprintln!("{what} {level:?} lane {l}: single {single:?}, packet {:?}, ray {ray:?}", hits[l]);
                }
                bad += 1;
            }
        }
        assert!(hits[rays.len()..].iter().all(|h| h.is_none()), "{what}: lanes past the packet stay empty");
    }
    let occluded = packet_accel.occluded(tris, &packet, &mut TraversalCounters::default());
    for (l, &(ray, t_min, t_max)) in rays.iter().enumerate() {
        let single = accel.any_hit(tris, &ray, t_min, t_max, &mut TraversalCounters::default());
        if single != (occluded >> l & 1 == 1) {
            if bad < 5 {
                eprintln!("{what} lane {l}: any-hit single {single}, packet {}", occluded >> l & 1);
            }
            bad += 1;
        }
    }
    assert_eq!(
        occluded.checked_shr(rays.len() as u32).unwrap_or(0),
        0,
        "{what}: lanes past the packet are never occluded"
    );
    // Guessed occluders change nothing but the work: a blocking triangle, one that blocks
    // nothing, and ids from all over; each blocked lane names a triangle on its ray.
    let first = packet_accel.occluded_guessing(tris, &packet, &[], &mut TraversalCounters::default());
    let blocker = (0..rays.len()).find(|&l| first.blocked >> l & 1 == 1).map(|l| first.by[l]);
    let n = tris.len() as u32;
    let guesses: Vec<u32> = blocker.into_iter().chain([0, n / 3, n - 1]).collect();
    for guesses in [&guesses[..], &guesses[1..]] {
        let guessed = packet_accel.occluded_guessing(tris, &packet, guesses, &mut TraversalCounters::default());
        assert_eq!(guessed.blocked, occluded, "{what}: guesses {guesses:?} change the answers");
        for (l, &(ray, t_min, t_max)) in rays.iter().enumerate().filter(|&(l, _)| guessed.blocked >> l & 1 == 1) {
            let by = guessed.by[l] as usize;
            assert!(
                intersect_triangle(&ray, &tris[by], t_min, t_max).is_some(),
                "{what} lane {l}: triangle {by} does not block it"
            );
        }
    }
    bad
}

/// Camera rays of `scene` in 8 x 8 blocks (split by axis frame) and its hard ray sets, on both
/// structures.
fn check_scene(name: &str, scene: &Scene, size: u32) {
    let tris = triangles(scene);
    let grid = Grid::build(scene, &GridOptions::default()).unwrap();
    let two = TwoLevelGrid::build(scene, &TwoLevelOptions::default()).unwrap();
    let camera = scene.cameras.first().copied().unwrap_or_else(|| scene.default_camera());
    let frame = camera.frame(size, size).unwrap();
    let mut sets: Vec<Vec<(Ray, f32, f32)>> = Vec::new();
    for by in (0..size).step_by(8) {
        for bx in (0..size).step_by(8) {
            let block: Vec<Ray> = (by..(by + 8).min(size))
                .flat_map(|y| (bx..(bx + 8).min(size)).map(move |x| (x, y)))
                .map(|(x, y)| frame.ray(x as f32 + 0.5, y as f32 + 0.5))
                .collect();
            sets.extend(by_frame(&block, 0.0, f32::MAX));
        }
    }
    // Hard rays, in packets of 1 to 64 of one frame, with finite reaches too.
    let hard = common::test_rays(&grid.bounds, 2000, 0x9ac7);
    let mut rng = common::Rng(0x5151);
    for chunk in hard.chunks(64) {
        let reach = grid.bounds.extent().length() * rng.range(0.05, 1.5);
        for set in by_frame(chunk, 0.0, reach) {
            let n = 1 + (rng.next_u64() as usize % set.len());
            sets.extend(set.chunks(n).map(|c| c.to_vec()));
        }
    }
    let mut rays = 0;
    for (label, accel, packet_accel) in [
        ("grid", Accel::Grid(&grid), PacketAccel::Grid(&grid)),
        ("two-level", Accel::TwoLevel(&two), PacketAccel::TwoLevel(&two)),
    ] {
        let mut bad = 0;
        for set in &sets {
            bad += check_packet(&format!("{name} {label}"), accel, &packet_accel, &tris, set);
            rays += set.len();
        }
        assert_eq!(bad, 0, "{name} {label}: {bad} rays differ between packets and single rays");
    }
    println!("{name}: {rays} rays in {} packets agree", sets.len() * 2);
}

/// Splits rays into groups of one axis frame (order kept), each with `(t_min, t_max)`.
fn by_frame(rays: &[Ray], t_min: f32, t_max: f32) -> Vec<Vec<(Ray, f32, f32)>> {
    let mut groups: Vec<Vec<(Ray, f32, f32)>> = Vec::new();
    for &r in rays.iter().filter(|r| r.is_finite()) {
        match groups.iter_mut().find(|g| g[0].0.axes == r.axes && g.len() < MAX_RAYS) {
            Some(g) => g.push((r, t_min, t_max)),
            None => groups.push(vec![(r, t_min, t_max)]),
        }
    }
    groups
}

#[test]
fn packets_match_single_rays_on_the_committed_scenes() {
    for path in common::scene_files() {
        let scene = scene::load(&path, &LoadOptions::default()).unwrap();
        check_scene(&path.file_name().unwrap().to_string_lossy(), &scene, 48);
    }
}

#[test]
fn packets_match_single_rays_on_the_shared_models() {
    let Some(dir) = common::models_dir() else { return };
    for (file, _) in common::MODELS {
        let scene = scene::load(&dir.join(file), &LoadOptions::default()).unwrap();
        check_scene(file, &scene, 64);
    }
}

/// Rays that share the packet's frame but start in different places and have wildly different
/// reaches, over a scene of huge and tiny triangles: the packet's rectangles must still cover
/// every cell each ray crosses.
#[test]
fn scattered_origins_and_reaches_match_single_rays() {
    let mut rng = common::Rng(0xbeef);
    let mut tris = Vec::new();
    for _ in 0..3000 {
        let c = Vec3::new(rng.range(-50.0, 50.0), rng.range(-50.0, 50.0), rng.range(-50.0, 50.0));
        let size = if rng.next_u64() % 10 == 0 { 30.0 } else { rng.range(0.01, 2.0) };
        tris.push([c, c + rng.unit() * size, c + rng.unit() * size]);
    }
    let scene = Scene::from_triangles(&tris);
    let tris = triangles(&scene);
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let two = TwoLevelGrid::build(&scene, &TwoLevelOptions::default()).unwrap();
    let mut bad = 0;
    for round in 0..200 {
        let d = rng.unit();
        let mut rays = Vec::new();
        while rays.len() < 1 + round % MAX_RAYS {
            let dir = (d + rng.unit() * 0.3).normalize();
            let ray = Ray::new(rng.point_in(&grid.bounds) * 1.2, dir);
            if ray.axes == Ray::new(Vec3::ZERO, d).axes {
                let t_min = if rng.next_u64() % 4 == 0 { rng.range(0.0, 20.0) } else { 0.0 };
                let t_max = if rng.next_u64() % 3 == 0 { t_min + rng.range(0.0, 80.0) } else { f32::MAX };
                rays.push((ray, t_min, t_max));
            }
        }
        bad += check_packet("scattered grid", Accel::Grid(&grid), &PacketAccel::Grid(&grid), &tris, &rays);
        bad += check_packet("scattered two-level", Accel::TwoLevel(&two), &PacketAccel::TwoLevel(&two), &tris, &rays);
    }
    assert_eq!(bad, 0, "{bad} rays differ");
}

#[test]
fn a_packet_refuses_mixed_frames_and_non_finite_rays() {
    let a = Ray::new(Vec3::ZERO, Vec3::X);
    let b = Ray::new(Vec3::ZERO, -Vec3::X);
    assert!(RayPacket::new(&[(a, 0.0, 1.0), (b, 0.0, 1.0)]).is_none(), "two frames");
    let nan = Ray::new(Vec3::splat(f32::NAN), Vec3::X);
    assert!(RayPacket::new(&[(a, 0.0, 1.0), (nan, 0.0, 1.0)]).is_none(), "non-finite");
    assert!(RayPacket::new(&vec![(a, 0.0, 1.0); MAX_RAYS + 1]).is_none(), "too many");
    assert!(RayPacket::new(&[]).is_none(), "empty");
    assert_eq!(RayPacket::new(&[(a, 0.0, 1.0); 3]).unwrap().len(), 3);
}
