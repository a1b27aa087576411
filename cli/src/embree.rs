//! Embree 3 beside the grid (cargo feature `embree`): the scene's triangles in Embree's BVH,
//! and exactly the rays gridtrace traces (its camera rays; its shadow rays from its own hit
//! points, offsets and lights) cast through `rtcIntersect1` / `rtcOccluded1` and 8-ray packets
//! on the same rayon threads, so `bench` prints gridtrace's rates as ratios of Embree's
//! measured in the same run. Embree is a yardstick here, never a renderer.

use std::ffi::CString;
use std::time::Instant;

use embree::sys::{
    rtcAttachGeometry, rtcCommitGeometry, rtcCommitScene, rtcGetDeviceError, rtcIntersect1, rtcIntersect8,
    rtcNewDevice, rtcNewGeometry, rtcNewScene, rtcOccluded1, rtcOccluded8, rtcReleaseDevice, rtcReleaseGeometry,
    rtcReleaseScene, rtcSetNewGeometryBuffer, rtcSetSceneBuildQuality, RTCBufferType, RTCBuildQuality, RTCDevice,
    RTCError, RTCFormat, RTCGeometryType, RTCHit, RTCHit8, RTCIntersectContext, RTCIntersectContextFlags, RTCRay,
    RTCRay8, RTCRayHit, RTCRayHit8, RTCScene,
};
use rayon::prelude::*;

use crate::bench::EmbreeRates;
use gridtrace::camera::CameraFrame;
use gridtrace::geometry::Ray;
use gridtrace::grid::TraversalCounters;
use gridtrace::render::CpuTracer;
use gridtrace::scene::Scene;
use gridtrace::{Error, Result};

/// Embree's invalid geometry id: the ray hit nothing.
const INVALID_ID: u32 = u32::MAX;

/// Embree's BVH build quality (`rtcSetSceneBuildQuality`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Quality {
    /// Morton build: fastest build, slowest rays.
    Low,
    /// Embree's default: binned SAH.
    Medium,
    /// SAH with spatial splits: slowest build, fastest rays.
    #[default]
    High,
}

impl Quality {
    /// Parses `low`, `medium` or `high`.
    pub fn parse(name: &str) -> Option<Quality> {
        match name {
            "low" => Some(Quality::Low),
            "medium" => Some(Quality::Medium),
            "high" => Some(Quality::High),
            _ => None,
        }
    }

    /// The lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            Quality::Low => "low",
            Quality::Medium => "medium",
            Quality::High => "high",
        }
    }

    fn raw(self) -> RTCBuildQuality {
        match self {
            Quality::Low => RTCBuildQuality::LOW,
            Quality::Medium => RTCBuildQuality::MEDIUM,
            Quality::High => RTCBuildQuality::HIGH,
        }
    }
}

/// A committed Embree scene holding one triangle mesh: the scene's triangles with their global
/// primitive ids as Embree's `primID`.
pub struct EmbreeScene {
    device: RTCDevice,
    scene: RTCScene,
    /// Wall time of copying the triangles in and building the BVH (`rtcCommitScene`).
    pub build_ms: f64,
}

// Embree scenes may be queried from any number of threads once committed.
unsafe impl Send for EmbreeScene {}
unsafe impl Sync for EmbreeScene {}

impl Drop for EmbreeScene {
    fn drop(&mut self) {
        // SAFETY: both handles were created by `build` and are released once.
        unsafe {
            rtcReleaseScene(self.scene);
            rtcReleaseDevice(self.device);
        }
    }
}

fn intersect_context() -> RTCIntersectContext {
    RTCIntersectContext { flags: RTCIntersectContextFlags::INCOHERENT, filter: None, instID: [INVALID_ID; 1] }
}

fn device_error(device: RTCDevice, what: &str) -> Result<()> {
    // SAFETY: `device` is a live device handle.
    let code = unsafe { rtcGetDeviceError(device) };
    if code == RTCError::NONE {
        Ok(())
    } else {
        Err(Error::InvalidSetting(format!("embree: {what} failed ({code:?})")))
    }
}

fn raw_ray(ray: &Ray, t_max: f32) -> RTCRay {
    RTCRay {
        org_x: ray.origin.x,
        org_y: ray.origin.y,
        org_z: ray.origin.z,
        tnear: 0.0,
        dir_x: ray.dir.x,
        dir_y: ray.dir.y,
        dir_z: ray.dir.z,
        time: 0.0,
        tfar: t_max,
        mask: u32::MAX,
        id: 0,
        flags: 0,
    }
}

fn no_hit() -> RTCHit {
    RTCHit {
        Ng_x: 0.0,
        Ng_y: 0.0,
        Ng_z: 0.0,
        u: 0.0,
        v: 0.0,
        primID: INVALID_ID,
        geomID: INVALID_ID,
        instID: [INVALID_ID; 1],
    }
}

/// Eight rays in Embree's SoA packet layout, aligned as `rtcIntersect8` requires.
#[repr(C, align(32))]
struct Packet8(RTCRayHit8);

impl Packet8 {
    /// A packet of `rays` (at most 8) and the `valid` mask of its lanes.
    fn new(rays: &[(Ray, f32)]) -> (Packet8, [i32; 8]) {
        let mut ray = RTCRay8 {
            org_x: [0.0; 8],
            org_y: [0.0; 8],
            org_z: [0.0; 8],
            tnear: [0.0; 8],
            dir_x: [0.0; 8],
            dir_y: [0.0; 8],
            dir_z: [1.0; 8],
            time: [0.0; 8],
            tfar: [0.0; 8],
            mask: [u32::MAX; 8],
            id: [0; 8],
            flags: [0; 8],
        };
        let mut valid = [0i32; 8];
        for (k, (r, t_max)) in rays.iter().enumerate() {
            ray.org_x[k] = r.origin.x;
            ray.org_y[k] = r.origin.y;
            ray.org_z[k] = r.origin.z;
            ray.dir_x[k] = r.dir.x;
            ray.dir_y[k] = r.dir.y;
            ray.dir_z[k] = r.dir.z;
            ray.tfar[k] = *t_max;
            valid[k] = -1;
        }
        let hit = RTCHit8 {
            Ng_x: [0.0; 8],
            Ng_y: [0.0; 8],
            Ng_z: [0.0; 8],
            u: [0.0; 8],
            v: [0.0; 8],
            primID: [INVALID_ID; 8],
            geomID: [INVALID_ID; 8],
            instID: [[INVALID_ID; 8]; 1],
        };
        (Packet8(RTCRayHit8 { ray, hit }), valid)
    }
}

impl EmbreeScene {
    /// Copies `scene`'s triangles into a new Embree device (`threads` build threads, 0 for
    /// Embree's choice) and builds its BVH at `quality`.
    pub fn build(scene: &Scene, quality: Quality, threads: usize) -> Result<EmbreeScene> {
        let config = CString::new(format!("threads={threads}")).expect("no NUL in the config");
        // SAFETY: a NUL-terminated config string; the handle is checked before use.
        let device = unsafe { rtcNewDevice(config.as_ptr()) };
        if device.is_null() {
            return Err(Error::InvalidSetting("embree: rtcNewDevice failed (is libembree3 installed?)".into()));
        }
        let start = Instant::now();
        // SAFETY: every buffer is allocated by Embree with the element count and stride given
        // and written within those bounds; handles come from the live device.
        let scene_handle = unsafe {
            let scene_handle = rtcNewScene(device);
            let geometry = rtcNewGeometry(device, RTCGeometryType::TRIANGLE);
            let vertices = rtcSetNewGeometryBuffer(
                geometry,
                RTCBufferType::VERTEX,
                0,
                RTCFormat::FLOAT3,
                12,
                scene.positions.len().max(1),
            ) as *mut f32;
            let indices =
                rtcSetNewGeometryBuffer(geometry, RTCBufferType::INDEX, 0, RTCFormat::UINT3, 12, scene.triangles.len())
                    as *mut u32;
            if vertices.is_null() || (indices.is_null() && !scene.triangles.is_empty()) {
                rtcReleaseGeometry(geometry);
                rtcReleaseScene(scene_handle);
                rtcReleaseDevice(device);
                return Err(Error::InvalidSetting("embree: cannot allocate the triangle buffers".into()));
            }
            let vertices = std::slice::from_raw_parts_mut(vertices, 3 * scene.positions.len());
            for (out, p) in vertices.chunks_exact_mut(3).zip(&scene.positions) {
                out.copy_from_slice(&p.to_array());
            }
            let indices = std::slice::from_raw_parts_mut(indices, 3 * scene.triangles.len());
            for (out, t) in indices.chunks_exact_mut(3).zip(&scene.triangles) {
                out.copy_from_slice(t);
            }
            rtcCommitGeometry(geometry);
            rtcAttachGeometry(scene_handle, geometry);
            rtcReleaseGeometry(geometry);
            rtcSetSceneBuildQuality(scene_handle, quality.raw());
            rtcCommitScene(scene_handle);
            scene_handle
        };
        let build_ms = start.elapsed().as_secs_f64() * 1e3;
        let built = EmbreeScene { device, scene: scene_handle, build_ms };
        device_error(device, "the BVH build")?;
        Ok(built)
    }

    /// Closest hit on `(0, t_max]`: primitive id and distance.
    pub fn intersect1(&self, ray: &Ray, t_max: f32) -> Option<(u32, f32)> {
        let mut ctx = intersect_context();
        let mut rayhit = RTCRayHit { ray: raw_ray(ray, t_max), hit: no_hit() };
        // SAFETY: a committed scene and properly initialised structures.
        unsafe { rtcIntersect1(self.scene, &mut ctx, &mut rayhit) };
        (rayhit.hit.geomID != INVALID_ID).then_some((rayhit.hit.primID, rayhit.ray.tfar))
    }

    /// True when any triangle lies on the ray within `[0, t_max]`.
    pub fn occluded1(&self, ray: &Ray, t_max: f32) -> bool {
        let mut ctx = intersect_context();
        let mut raw = raw_ray(ray, t_max);
        // SAFETY: as `intersect1`.
        unsafe { rtcOccluded1(self.scene, &mut ctx, &mut raw) };
        // Embree marks an occluded ray by setting tfar to -inf.
        raw.tfar < 0.0
    }

    /// Closest hits of up to 8 rays in one packet (`rtcIntersect8`), written to `out`.
    pub fn intersect8(&self, rays: &[(Ray, f32)], out: &mut [Option<(u32, f32)>]) {
        let (mut packet, valid) = Packet8::new(rays);
        let mut ctx = intersect_context();
        ctx.flags = RTCIntersectContextFlags::COHERENT;
        // SAFETY: the packet is 32-byte aligned; invalid lanes are masked out.
        unsafe { rtcIntersect8(valid.as_ptr(), self.scene, &mut ctx, &mut packet.0) };
        for (k, o) in out.iter_mut().enumerate().take(rays.len()) {
            *o = (packet.0.hit.geomID[k] != INVALID_ID).then_some((packet.0.hit.primID[k], packet.0.ray.tfar[k]));
        }
    }

    /// Occlusion of up to 8 rays in one packet (`rtcOccluded8`), written to `out`.
    pub fn occluded8(&self, rays: &[(Ray, f32)], out: &mut [bool]) {
        let (mut packet, valid) = Packet8::new(rays);
        let mut ctx = intersect_context();
        ctx.flags = RTCIntersectContextFlags::COHERENT;
        // SAFETY: as `intersect8`; RTCRay8 is the first member of the aligned RTCRayHit8.
        unsafe { rtcOccluded8(valid.as_ptr(), self.scene, &mut ctx, &mut packet.0.ray) };
        for (k, o) in out.iter_mut().enumerate().take(rays.len()) {
            *o = packet.0.ray.tfar[k] < 0.0;
        }
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Times `f` once for warm-up and `repetitions` times (at least once); the median in ms.
fn timed_ms(repetitions: usize, mut f: impl FnMut()) -> f64 {
    f();
    let times = (0..repetitions.max(1))
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    median(times)
}

/// Measures Embree (built at `quality`) on the rays the CPU `tracer` traces for `frame` at one
/// sample per pixel: its camera rays, and the point-light shadow rays it casts from its own
/// closest hits. Runs on rayon's global pool, the threads the CPU tracer renders on.
pub fn measure(
    scene: &Scene,
    tracer: &CpuTracer,
    frame: &CameraFrame,
    quality: Quality,
    repetitions: usize,
) -> Result<EmbreeRates> {
    let threads = rayon::current_num_threads();
    let embree = EmbreeScene::build(scene, quality, threads)?;
    let (w, h) = (frame.width, frame.height);
    let camera_ray = |i: usize| frame.ray((i as u32 % w) as f32 + 0.5, (i as u32 / w) as f32 + 0.5);
    let pixels = w as usize * h as usize;
    // gridtrace's own hits and shadow rays: the rays both sides cast.
    let grid_hits: Vec<Option<u32>> = (0..pixels)
        .into_par_iter()
        .map(|i| tracer.closest_hit(&camera_ray(i), &mut TraversalCounters::default()).map(|hit| hit.prim))
        .collect();
    let shadow_rays: Vec<(Ray, f32)> = (0..pixels)
        .into_par_iter()
        .flat_map_iter(|i| {
            let ray = camera_ray(i);
            let hit = tracer.closest_hit(&ray, &mut TraversalCounters::default());
            hit.map(|hit| tracer.point_light_shadow_rays(&ray, &hit)).unwrap_or_default()
        })
        .collect();
    let grid_blocked: Vec<bool> = shadow_rays
        .par_iter()
        .map(|(ray, t_max)| tracer.any_hit(ray, 0.0, *t_max, &mut TraversalCounters::default()))
        .collect();
    let rate = |rays: usize, ms: f64| if ms > 0.0 { rays as f64 / (ms * 1e3) } else { 0.0 };

    let mut primary = vec![None; pixels];
    let primary_ms = timed_ms(repetitions, || {
        primary.par_chunks_mut(w as usize).enumerate().for_each(|(y, row)| {
            for (x, out) in row.iter_mut().enumerate() {
                *out = embree.intersect1(&camera_ray(y * w as usize + x), f32::MAX);
            }
        })
    });
    let mut blocked = vec![false; shadow_rays.len()];
    let shadow_ms = timed_ms(repetitions, || {
        blocked.par_chunks_mut(256).zip(shadow_rays.par_chunks(256)).for_each(|(out, rays)| {
            for (o, (ray, t_max)) in out.iter_mut().zip(rays) {
                *o = embree.occluded1(ray, *t_max);
            }
        })
    });
    let mut primary8 = vec![None; pixels];
    let primary8_ms = timed_ms(repetitions, || {
        primary8.par_chunks_mut(w as usize).enumerate().for_each(|(y, row)| {
            for (x0, out) in row.chunks_mut(8).enumerate() {
                let rays: Vec<(Ray, f32)> =
                    (0..out.len()).map(|k| (camera_ray(y * w as usize + x0 * 8 + k), f32::MAX)).collect();
                embree.intersect8(&rays, out);
            }
        })
    });
    let mut blocked8 = vec![false; shadow_rays.len()];
    let shadow8_ms = timed_ms(repetitions, || {
        blocked8.par_chunks_mut(256).zip(shadow_rays.par_chunks(256)).for_each(|(out, rays)| {
            for (o, r) in out.chunks_mut(8).zip(rays.chunks(8)) {
                embree.occluded8(r, o);
            }
        })
    });
    let share = |same: usize, n: usize| if n == 0 { 1.0 } else { same as f64 / n as f64 };
    let same_prim = primary.iter().zip(&grid_hits).filter(|(e, g)| e.map(|e| e.0) == **g).count();
    let same_blocked = blocked.iter().zip(&grid_blocked).filter(|(e, g)| e == g).count();
    // Embree's packet kernels round differently from its single-ray ones: say how often they agree.
    let same_packet_prim = primary8.iter().zip(&primary).filter(|(a, b)| a.map(|a| a.0) == b.map(|b| b.0)).count();
    let same_packet_blocked = blocked8.iter().zip(&blocked).filter(|(a, b)| a == b).count();
    Ok(EmbreeRates {
        quality: quality.name().to_owned(),
        build_ms: embree.build_ms,
        medium_build_ms: 0.0,
        primary_rays: pixels as u64,
        shadow_rays: shadow_rays.len() as u64,
        primary_1: rate(pixels, primary_ms),
        shadow_1: rate(shadow_rays.len(), shadow_ms),
        primary_8: rate(pixels, primary8_ms),
        shadow_8: rate(shadow_rays.len(), shadow8_ms),
        primary_agreement: share(same_prim, pixels),
        shadow_agreement: share(same_blocked, shadow_rays.len()),
        packet_agreement: share(same_packet_prim + same_packet_blocked, pixels + shadow_rays.len()),
    })
}
