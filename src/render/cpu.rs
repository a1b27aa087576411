//! The CPU reference tracer: primary rays through the grid, one any-hit shadow ray per light
//! per hit, parallel over image tiles with rayon. Each tile traces all its primary rays of a
//! sample into a buffer of hits, then shades the buffer, so the two phases are timed apart
//! (`RenderOutput::split`).

use std::f32::consts::PI;
use std::time::{Duration, Instant};

use glam::Vec3;
use rayon::prelude::*;

use super::area_lights::{stream_key, uniform, AreaLights};
use super::ray_tree::{self, Branch, GlossyChoice, RayKind, TreeHit, NO_MEDIUM};
use super::{incident_light, luminance, AovSet, RenderOutput, RenderSettings, SampleStrata, TraceShadeSplit};
use crate::accel::{Accel, Traversal};
use crate::camera::CameraFrame;
use crate::geometry::Ray;
use crate::grid::{Hit, Mailbox, TraversalCounters};
use crate::light_buffer::LightBuffer;
use crate::packet::{
    self, frame_of, PacketAccel, PointLight, RayPacket, ShadowBlock, SurfaceGroup, SurfaceInput, SurfaceLanes,
    SurfacePoint, FRAMES, LANES, MAX_RAYS, MIN_PACKET,
};
use crate::scene::{GlossyPoint, LightKind, Scene};

/// Fraction of the distance to a point light a shadow ray covers.
pub const SHADOW_REACH: f32 = 1.0 - 1.0 / 65536.0;

/// Tile edge in pixels: small enough to balance load, large enough to amortise scheduling.
const TILE: u32 = 32;

/// Shading result of one primary ray.
#[derive(Clone, Copy, Debug, Default)]
struct Shaded {
    color: Vec3,
    visibility: f32,
}

/// A scene ready to trace on the CPU: the acceleration structure (either kind) plus triangles
/// gathered by primitive id.
pub struct CpuTracer<'a> {
    scene: &'a Scene,
    accel: Accel<'a>,
    triangles: Vec<[Vec3; 3]>,
    mailbox: bool,
    light_buffer: Option<(&'a LightBuffer, bool)>,
    /// Emissive triangles as an area light, and the shadow rays per shaded point.
    area_lights: Option<(AreaLights, u32)>,
    /// Trace coherent rays as packets ([`crate::packet`]).
    packets: bool,
    /// Most secondary rays per camera sample ([`ray_tree`]; 0: none).
    max_depth: u32,
    /// Whether some material is smooth (asked once, not per hit).
    has_ray_tree: bool,
    /// Most diffuse bounces per camera sample (indirect light; 0: none).
    bounces: u32,
    /// Whether some material is glossy (asked once, not per hit).
    has_glossy: bool,
    /// Glossy continuations at a path's first glossy hit (0: no glossy rays).
    glossy_samples: u32,
}

/// One path of the ray tree being followed: its pixel, its random stream, whether it split at
/// a glossy hit already, where its light goes (`None`: straight to the pixel; else a
/// continuation's slot, added after the rest in `ray_tree.wgsl`'s order) and its next ray.
struct PathItem {
    pixel: usize,
    key: u32,
    split: bool,
    slot: Option<usize>,
    branch: Branch,
}

impl<'a> CpuTracer<'a> {
    /// Prepares `scene` (already indexed by `accel`: a `&Grid`, a `&TwoLevelGrid` or an
    /// [`Accel`]) for tracing.
    pub fn new(scene: &'a Scene, accel: impl Into<Accel<'a>>) -> Self {
        let triangles = (0..scene.triangle_count() as u32).map(|i| scene.triangle(i)).collect();
        CpuTracer {
            scene,
            accel: accel.into(),
            triangles,
            mailbox: true,
            light_buffer: None,
            area_lights: None,
            packets: true,
            max_depth: ray_tree::DEFAULT_MAX_DEPTH,
            has_ray_tree: scene.has_ray_tree(),
            bounces: ray_tree::DEFAULT_BOUNCES,
            has_glossy: scene.has_glossy(),
            glossy_samples: ray_tree::DEFAULT_GLOSSY_SAMPLES,
        }
    }

    /// Glossy rays: `samples` continuations of a path at its first glossy hit, each weighted
    /// 1 / `samples`, one at its deeper glossy hits ([`ray_tree`]; default
    /// [`ray_tree::DEFAULT_GLOSSY_SAMPLES`]). 0: none, glossy materials are lit directly only.
    pub fn with_glossy_samples(mut self, samples: u32) -> Self {
        self.glossy_samples = samples;
        self
    }

    /// Indirect light: at most `bounces` diffuse bounces per camera sample, path traced with
    /// the shadow rays as next-event estimation and Russian roulette ([`ray_tree`]; default
    /// [`ray_tree::DEFAULT_BOUNCES`], direct light only).
    pub fn with_bounces(mut self, bounces: u32) -> Self {
        self.bounces = bounces;
        self
    }

    /// Follows at most `depth` secondary rays (mirror reflection, refraction) per camera sample
    /// below hits on perfectly smooth materials ([`ray_tree`]; default
    /// [`ray_tree::DEFAULT_MAX_DEPTH`]). 0, or a scene without mirrors or glass, traces exactly
    /// the rays of direct lighting alone.
    pub fn with_max_depth(mut self, depth: u32) -> Self {
        self.max_depth = depth;
        self
    }

    /// Whether renders follow the ray tree: some material is smooth (or glossy, with glossy
    /// samples) and the depth allows it, or diffuse bounces are asked for.
    pub fn follows_ray_tree(&self) -> bool {
        (self.max_depth > 0 && (self.has_ray_tree || (self.has_glossy && self.glossy_samples > 0))) || self.bounces > 0
    }

    /// Lights every shaded point also by the scene's emissive triangles, with `samples` shadow
    /// rays per point (0: emissive triangles only glow, the default). A scene without emissive
    /// triangles is unchanged.
    pub fn with_area_lights(mut self, samples: u32) -> Self {
        self.area_lights = (samples > 0).then(|| AreaLights::from_scene(self.scene)).flatten().map(|a| (a, samples));
        self
    }

    /// Emissive triangles sampled as area lights, when [`with_area_lights`](Self::with_area_lights)
    /// found any.
    pub fn area_light_triangles(&self) -> usize {
        self.area_lights.as_ref().map_or(0, |a| a.0.triangles.len())
    }

    /// Turns the per-ray mailbox on or off (on by default). The image is the same either way;
    /// only the number of triangle tests changes.
    pub fn with_mailbox(mut self, on: bool) -> Self {
        self.mailbox = on;
        self
    }

    /// Traces primary rays (8 x 8 blocks of pixels) and point-light shadow rays (those of such a
    /// block towards one light) as packets, slice by slice through the grid (on by default). The
    /// hits, and so the image, are the same either way, bit for bit; the counters count per ray,
    /// a packet's cells for every ray in the slice. Packets need the mailbox (theirs is one per
    /// group of eight rays): with the mailbox off, rays are traced one at a time.
    pub fn with_packets(mut self, on: bool) -> Self {
        self.packets = on;
        self
    }

    /// The structure as packets walk it, when packets are on.
    fn packet_accel(&self) -> Option<PacketAccel<'a>> {
        (self.packets && self.mailbox).then_some(match self.accel {
            Accel::Grid(g) => PacketAccel::Grid(g),
            Accel::TwoLevel(g) => PacketAccel::TwoLevel(g),
        })
    }

    /// Closest hits of `rays` (each `t` in `(0, t_max]`; `None`: no ray, its hit left as
    /// it is) into `hits`, in packets as [`CpuTracer::batch`] makes them.
    fn closest_hits(&self, rays: &[Option<(Ray, f32)>], hits: &mut [Option<Hit>], counters: &mut TraversalCounters) {
        self.batch(
            rays,
            hits,
            counters,
            |accel, packet, counters| accel.closest_hits(&self.triangles, packet, counters),
            |(ray, t_max), counters| self.closest_hit_within(ray, *t_max, counters),
        );
    }

    /// Answers `rays` (each with its `t_max`, `t_min` 0; `None` a place without a ray) into
    /// `out`: with `packet` for the packets of the rays of one axis frame within each run of
    /// [`MAX_RAYS`] places, each ray in the lane of its place (the caller orders rays so a run
    /// is a coherent block, 8 x 8 pixels, and a group of lanes 4 x 2 of them), with `single`
    /// where packets are off or fewer than [`MIN_PACKET`] share a frame.
    fn batch<T: Copy>(
        &self,
        rays: &[Option<(Ray, f32)>],
        out: &mut [T],
        counters: &mut TraversalCounters,
        packet: impl Fn(&PacketAccel, &RayPacket, &mut TraversalCounters) -> [T; MAX_RAYS],
        single: impl Fn(&(Ray, f32), &mut TraversalCounters) -> T,
    ) {
        let Some(accel) = self.packet_accel() else {
            for (ray, o) in rays.iter().zip(out.iter_mut()) {
                if let Some(ray) = ray {
                    *o = single(ray, counters);
                }
            }
            return;
        };
        for (block, block_out) in rays.chunks(MAX_RAYS).zip(out.chunks_mut(MAX_RAYS)) {
            // The block's lanes by axis frame, without allocating: bit `l` of `lanes[f]` for a
            // ray of frame `f` at place `l`; non-finite rays go one at a time.
            let mut lanes = [0u64; FRAMES];
            for (i, ray) in block.iter().enumerate() {
                let Some(ray) = ray else { continue };
                match frame_index(&ray.0) {
                    Some(f) => lanes[f] |= 1 << i,
                    None => block_out[i] = single(ray, counters),
                }
            }
            for &mask in lanes.iter().filter(|&&m| m != 0) {
                // The places of the mask's rays, in order.
                let places = || {
                    let mut m = mask;
                    std::iter::from_fn(move || {
                        (m != 0).then(|| {
                            let l = m.trailing_zeros() as usize;
                            m &= m - 1;
                            l
                        })
                    })
                };
                let gathered = (mask.count_ones() as usize >= MIN_PACKET)
                    .then(|| {
                        RayPacket::gather_lanes(mask, |l| {
                            let (ray, t_max) = block[l].expect("a lane of the mask holds a ray");
                            (ray, 0.0, t_max)
                        })
                    })
                    .flatten();
                match gathered {
                    Some(p) => {
                        let answers = packet(&accel, &p, counters);
                        places().for_each(|l| block_out[l] = answers[l]);
                    }
                    None => places().for_each(|l| block_out[l] = single(block[l].as_ref().expect("a ray"), counters)),
                }
            }
        }
    }

    /// Triangles by global primitive id, as the traversal reads them.
    pub fn triangles(&self) -> &[[Vec3; 3]] {
        &self.triangles
    }

    /// Shadow rays use `buffer` (built for this scene's lights) instead of the grid; with
    /// `cache`, each cell's last occluder is tried first. The image is the same either way.
    pub fn with_light_buffer(mut self, buffer: Option<&'a LightBuffer>, cache: bool) -> Self {
        self.light_buffer = buffer.map(|b| (b, cache));
        self
    }

    /// Closest hit of a ray (t in `(0, inf)`).
    pub fn closest_hit(&self, ray: &Ray, counters: &mut TraversalCounters) -> Option<Hit> {
        self.closest_hit_within(ray, f32::MAX, counters)
    }

    /// Closest hit of a ray with `t` in `(0, t_max]`.
    fn closest_hit_within(&self, ray: &Ray, t_max: f32, counters: &mut TraversalCounters) -> Option<Hit> {
        if self.mailbox {
            let mut mailbox = Mailbox::default();
            let hit = self.accel.closest_hit_filtered(&self.triangles, ray, 0.0, t_max, counters, &mut mailbox);
            counters.mailbox_skips += mailbox.skipped;
            hit
        } else {
            self.accel.closest_hit(&self.triangles, ray, 0.0, t_max, counters)
        }
    }

    /// True when a triangle lies on the ray within `(t_min, t_max]` (shadow rays).
    pub fn any_hit(&self, ray: &Ray, t_min: f32, t_max: f32, counters: &mut TraversalCounters) -> bool {
        if self.mailbox {
            let mut mailbox = Mailbox::default();
            let hit = self.accel.any_hit_filtered(&self.triangles, ray, t_min, t_max, counters, &mut mailbox);
            counters.mailbox_skips += mailbox.skipped;
            hit
        } else {
            self.accel.any_hit(&self.triangles, ray, t_min, t_max, counters)
        }
    }

    /// True when nothing blocks the open segment between two points.
    pub fn segment_clear(&self, from: Vec3, to: Vec3) -> bool {
        let d = to - from;
        let len = d.length();
        if len == 0.0 {
            return true;
        }
        let ray = Ray::new(from, d / len);
        !self.any_hit(&ray, 0.0, len, &mut TraversalCounters::default())
    }

    /// Renders an image. `on_tile(pixels)` is called as each tile finishes (for progress bars).
    pub fn render(
        &self,
        frame: &CameraFrame,
        settings: &RenderSettings,
        on_tile: &(dyn Fn(u64) + Sync),
    ) -> RenderOutput {
        self.render_where(frame, settings, None, on_tile)
    }

    /// Renders only the pixels where `mask` is true (row-major over `settings.area()`),
    /// `settings.spp` samples each, color only (no centre ray, no AOVs); the others stay black.
    /// The refinement pass of adaptive supersampling (`render::adaptive`).
    pub fn render_masked(
        &self,
        frame: &CameraFrame,
        settings: &RenderSettings,
        mask: &[bool],
        on_tile: &(dyn Fn(u64) + Sync),
    ) -> RenderOutput {
        let settings = RenderSettings { aovs: AovSet::default(), ..*settings };
        self.render_where(frame, &settings, Some(mask), on_tile)
    }

    fn render_where(
        &self,
        frame: &CameraFrame,
        settings: &RenderSettings,
        mask: Option<&[bool]>,
        on_tile: &(dyn Fn(u64) + Sync),
    ) -> RenderOutput {
        let start = Instant::now();
        // The whole image's tiles that meet the area, so a region's pixels are traced in the
        // very packets the whole image traces them in.
        let area = settings.area();
        let (tx0, ty0) = (area.x0 / TILE, area.y0 / TILE);
        let (tx1, ty1) = ((area.x0 + area.width).div_ceil(TILE), (area.y0 + area.height).div_ceil(TILE));
        let tiles: Vec<(u32, u32)> = (ty0..ty1).flat_map(|ty| (tx0..tx1).map(move |tx| (tx, ty))).collect();
        let results: Vec<TileResult> = tiles
            .par_iter()
            .map(|&(tx, ty)| {
                let r = self.render_tile(frame, settings, tx * TILE, ty * TILE, mask);
                on_tile(r.color.len() as u64);
                r
            })
            .collect();

        let mut out = RenderOutput::blank(settings);
        let (mut trace, mut shade, mut search) = (Duration::ZERO, Duration::ZERO, Duration::ZERO);
        for r in &results {
            out.primary.add(&r.primary);
            out.shadow.add(&r.shadow);
            out.reflection.add(&r.reflection);
            out.refraction.add(&r.refraction);
            out.indirect.add(&r.indirect);
            out.glossy.add(&r.glossy);
            trace += r.trace;
            shade += r.shade;
            search += r.shadow_search;
        }
        // The pixels, a row of tiles at a time in parallel: each row's tiles write only the
        // band of image rows they cover.
        let width = area.width as usize;
        let rows: Vec<(u32, usize)> = (ty0..ty1)
            .map(|ty| {
                let (y0, y1) = ((ty * TILE).max(area.y0), ((ty + 1) * TILE).min(area.y0 + area.height));
                (y0, (y1 - y0) as usize * width)
            })
            .collect();
        let mut depths = out.depth.as_deref_mut().map(|d| split_rows(d, &rows).into_iter());
        let mut prims = out.prim.as_deref_mut().map(|d| split_rows(d, &rows).into_iter());
        let mut visibilities = out.visibility.as_deref_mut().map(|d| split_rows(d, &rows).into_iter());
        let bands: Vec<Band> = split_rows(&mut out.color, &rows)
            .into_iter()
            .zip(&rows)
            .map(|(color, &(y0, _))| Band {
                y0,
                color,
                depth: depths.as_mut().and_then(Iterator::next),
                prim: prims.as_mut().and_then(Iterator::next),
                visibility: visibilities.as_mut().and_then(Iterator::next),
            })
            .collect();
        let tiles_across = (tx1 - tx0) as usize;
        bands.into_par_iter().zip(results.par_chunks(tiles_across.max(1))).for_each(|(mut band, row)| {
            for r in row {
                for (i, &(x, y)) in r.pixels.iter().enumerate() {
                    let p = (y - band.y0) as usize * width + (x - area.x0) as usize;
                    band.color[p] = r.color[i];
                    if let Some(d) = &mut band.depth {
                        d[p] = r.depth[i];
                    }
                    if let Some(d) = &mut band.prim {
                        d[p] = r.prim[i];
                    }
                    if let Some(d) = &mut band.visibility {
                        d[p] = r.visibility[i];
                    }
                }
            }
        });
        out.render_ms = start.elapsed().as_secs_f64() * 1e3;
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        let split = TraceShadeSplit::from_thread_times(out.render_ms, ms(trace), ms(shade));
        // Every shadow ray went through the timed searches only without the light buffer and
        // area lights.
        let timed_apart = self.light_buffer.is_none() && self.area_lights.is_none();
        out.split = Some(if timed_apart { split.with_shadow_search(out.render_ms, ms(search)) } else { split });
        out
    }

    /// One tile: for the centre ray and then for each sample in order, first a trace loop
    /// (every primary ray of the tile into `hits`), then a shade loop over `hits`, each loop
    /// timed as a whole. Per pixel the arithmetic and its order are the pixel-at-a-time
    /// loop's: the samples' colors are summed in sample order and divided by spp.
    fn render_tile(
        &self,
        frame: &CameraFrame,
        settings: &RenderSettings,
        x0: u32,
        y0: u32,
        mask: Option<&[bool]>,
    ) -> TileResult {
        let mut r = TileResult::default();
        let spp = settings.spp;
        // The tile's pixels, kept apart from `r` while its counters are borrowed.
        let mut pixels = Vec::new();
        let area = settings.area();
        for y in y0.max(area.y0)..(y0 + TILE).min(area.y0 + area.height) {
            for x in x0.max(area.x0)..(x0 + TILE).min(area.x0 + area.width) {
                if mask.is_none_or(|m| m[area.index(x, y)]) {
                    pixels.push((x, y));
                }
            }
        }
        let n = pixels.len();
        // The pixels block by block (8 x 8), each block a packet's worth of coherent rays, and
        // within a block 4 x 2 at a time: the eight rays a triangle test takes at once lie as
        // close together as they can.
        let order = block_order(&pixels, x0, y0);
        let mut hits: Vec<(Ray, Option<Hit>)> = Vec::with_capacity(n);
        // The centre ray gives the AOVs, and the color too when spp is 1 (not when refining
        // masked pixels, which only add samples).
        if mask.is_none() && (spp == 1 || settings.aovs.any()) {
            let centre = |x: u32, y: u32| ((x as f32 + 0.5, y as f32 + 0.5), (0.5, 0.5));
            r.trace += self.trace_pass(frame, &pixels, &order, centre, &mut hits, &mut r.primary);
            let started = Instant::now();
            let key = |i: usize| stream_key(pixels[i].0, pixels[i].1, u32::MAX, settings.seed);
            let mut shaded = self.shade_pass(&hits, &order, key, |_| true, &mut r.shadow, &mut r.shadow_search);
            self.follow_tree(&hits, &mut shaded, key, &mut r);
            // Only the channels the output keeps.
            let aovs = settings.aovs;
            if spp == 1 {
                r.color = shaded.iter().map(|s| s.color).collect();
            }
            if aovs.depth {
                r.depth = hits.iter().map(|(_, hit)| hit.map_or(f32::INFINITY, |h| h.t)).collect();
            }
            if aovs.prim {
                r.prim = hits.iter().map(|(_, hit)| hit.map_or(-1.0, |h| h.prim as f32)).collect();
            }
            if aovs.visibility {
                r.visibility = shaded.iter().map(|s| s.visibility).collect();
            }
            r.shade += started.elapsed();
        }
        if spp > 1 {
            let mut sums = vec![Vec3::ZERO; n];
            let strata = SampleStrata::new(spp);
            for s in 0..spp {
                let position = |x: u32, y: u32| {
                    let (dx, dy) = strata.offset(x, y, s, settings.seed);
                    let lens = match frame.lens {
                        Some(_) => strata.lens_offset(x, y, s, settings.seed),
                        None => (0.5, 0.5),
                    };
                    ((x as f32 + dx, y as f32 + dy), lens)
                };
                r.trace += self.trace_pass(frame, &pixels, &order, position, &mut hits, &mut r.primary);
                let started = Instant::now();
                let key = |i: usize| stream_key(pixels[i].0, pixels[i].1, s, settings.seed);
                let mut shaded = self.shade_pass(&hits, &order, key, |_| true, &mut r.shadow, &mut r.shadow_search);
                self.follow_tree(&hits, &mut shaded, key, &mut r);
                for (shaded, sum) in shaded.into_iter().zip(&mut sums) {
                    *sum += shaded.color;
                }
                r.shade += started.elapsed();
            }
            r.color = sums.into_iter().map(|sum| sum / spp as f32).collect();
        } else if r.color.is_empty() {
            // spp 1 without the centre ray (a masked pass): black, as nothing was traced.
            r.color = vec![Vec3::ZERO; n];
        }
        r.pixels = pixels;
        r
    }

    /// The trace loop of one tile and sample: the primary ray through image position
    /// `position(x, y).0` (from lens position `.1` when the frame has a lens) of every pixel
    /// and its closest hit into `hits` (in pixel order), traced in `order` (8 x 8 blocks, for
    /// packets). Returns the loop's time.
    fn trace_pass(
        &self,
        frame: &CameraFrame,
        pixels: &[(u32, u32)],
        order: &[usize],
        position: impl Fn(u32, u32) -> ((f32, f32), (f32, f32)),
        hits: &mut Vec<(Ray, Option<Hit>)>,
        primary: &mut TraversalCounters,
    ) -> Duration {
        let started = Instant::now();
        hits.clear();
        hits.resize(pixels.len(), (Ray::new(glam::Vec3::ZERO, glam::Vec3::Z), None));
        if let Some(accel) = self.packet_accel().filter(|_| frame.lens.is_none()) {
            self.trace_blocks(&accel, frame, pixels, order, &position, hits, primary);
            return started.elapsed();
        }
        // The rays made eight at a time: `frame.ray` of each position, bit for bit, at an
        // eighth of the divisions' and square roots' latency (they cost a third as much as the
        // search itself one at a time: perf, Stanford bunny).
        let mut rays: Vec<Option<(Ray, f32)>> = Vec::with_capacity(order.len());
        if frame.lens.is_some() {
            rays.extend(order.iter().map(|&i| {
                let ((px, py), (u, v)) = position(pixels[i].0, pixels[i].1);
                Some((frame.lens_ray(px, py, u, v), f32::MAX))
            }));
        }
        for group in order.chunks(LANES).filter(|_| frame.lens.is_none()) {
            let (mut px, mut py) = ([0.0; LANES], [0.0; LANES]);
            for (k, &i) in group.iter().enumerate() {
                (px[k], py[k]) = position(pixels[i].0, pixels[i].1).0;
            }
            let made = packet::camera_rays(frame, &px, &py);
            rays.extend(made[..group.len()].iter().map(|&ray| Some((ray, f32::MAX))));
        }
        let mut found = vec![None; rays.len()];
        self.closest_hits(&rays, &mut found, primary);
        for ((&i, ray), hit) in order.iter().zip(rays).zip(found) {
            hits[i] = (ray.expect("every pixel has a ray").0, hit);
        }
        started.elapsed()
    }

    /// [`CpuTracer::trace_pass`] with packets and a pinhole: each block of [`MAX_RAYS`]
    /// pixels of `order` made straight into one packet ([`packet::camera_packet`]) where its
    /// rays share an axis frame (nearly always), else through [`CpuTracer::closest_hits`]; the
    /// same packets, hits and counts either way.
    #[allow(clippy::too_many_arguments)]
    fn trace_blocks(
        &self,
        accel: &PacketAccel,
        frame: &CameraFrame,
        pixels: &[(u32, u32)],
        order: &[usize],
        position: &impl Fn(u32, u32) -> ((f32, f32), (f32, f32)),
        hits: &mut [(Ray, Option<Hit>)],
        primary: &mut TraversalCounters,
    ) {
        for block in order.chunks(MAX_RAYS) {
            let (mut px, mut py) = ([0.0; MAX_RAYS], [0.0; MAX_RAYS]);
            for (k, &i) in block.iter().enumerate() {
                (px[k], py[k]) = position(pixels[i].0, pixels[i].1).0;
            }
            let lanes = if block.len() == MAX_RAYS { u64::MAX } else { (1u64 << block.len()) - 1 };
            match packet::camera_packet(frame, &px, &py, lanes).filter(|_| block.len() >= MIN_PACKET) {
                Some(p) => {
                    let found = accel.closest_hits(&self.triangles, &p, primary);
                    for (k, &i) in block.iter().enumerate() {
                        hits[i] = (p.ray(k), found[k]);
                    }
                }
                None => {
                    let rays: Vec<Option<(Ray, f32)>> =
                        (0..block.len()).map(|k| Some((frame.ray(px[k], py[k]), f32::MAX))).collect();
                    let mut found = vec![None; rays.len()];
                    self.closest_hits(&rays, &mut found, primary);
                    for ((&i, ray), hit) in block.iter().zip(rays).zip(found) {
                        hits[i] = (ray.expect("every pixel has a ray").0, hit);
                    }
                }
            }
        }
    }

    /// Direct lighting at a hit: emission plus, per light, Lambertian reflection of the light's
    /// irradiance, if an any-hit shadow ray reaches the light; then the area light's samples
    /// (random numbers from the camera sample's stream `key`). `answered`: the hit's surface and
    /// its point-light shadow queries with their answers, when they were traced beforehand (as
    /// packets).
    fn shade(
        &self,
        ray: &Ray,
        hit: Option<&Hit>,
        key: u32,
        shadow: &mut TraversalCounters,
        answered: Option<Answered>,
        emit: bool,
    ) -> Shaded {
        let Some(hit) = hit else {
            return Shaded::default();
        };
        let at = match &answered {
            Some(a) => *a.at,
            None => self.surface_point(ray, hit),
        };
        let SurfacePoint { p, ng, n, origin } = at;
        // The factors, times the textures at the hit where the material has any.
        let material = &self.scene.material_at(hit.prim, 1.0 - hit.u - hit.v, hit.u, hit.v);
        // A smooth material's Lambertian part (the rest goes to the ray tree).
        let albedo = self.albedo(ray, hit, n, material.base_color);
        // A glossy material's BRDF there, where it is glossy.
        let glossy = self.glossy_point(hit, material.base_color);
        let view = -ray.dir;
        // What a light of irradiance e from unit l brings: e times the BRDF.
        let reflect = |l: Vec3| match &glossy {
            Some(g) => ray_tree::glossy_brdf(g, view, n, l),
            None => albedo * (1.0 / PI),
        };
        let mut color = if emit { material.emissive } else { Vec3::ZERO };
        let (mut reaching, mut possible) = (0.0, 0.0);
        // Each point light's share, blocked or not, summed in light order either way.
        let mut add = |e: Vec3, l: Vec3, blocked: bool| {
            let weight = luminance(e);
            possible += weight;
            if !blocked {
                color += reflect(l) * e;
                reaching += weight;
            }
        };
        match &answered {
            Some(a) => {
                for (index, answer) in a.lights.iter().enumerate() {
                    let Some((e, blocked)) = *answer else { continue };
                    // The shadow query's direction (a glossy point's BRDF depends on it).
                    let l = match glossy {
                        Some(_) => incident_light(&self.scene.lights[index], p).map_or(n, |i| i.to_light),
                        None => n,
                    };
                    add(e, l, blocked);
                }
            }
            None => self.for_each_shadow_query(&at, |index, shadow_ray, t_max, e| {
                let blocked = match self.light_buffer {
                    Some((buffer, cache)) => buffer.occluded(index, &self.triangles, &shadow_ray, t_max, cache, shadow),
                    None => self.any_hit(&shadow_ray, 0.0, t_max, shadow),
                };
                add(e, shadow_ray.dir, blocked);
            }),
        }
        if let Some((area, samples)) = &self.area_lights {
            for k in 0..*samples {
                let u = [uniform(key, k, 0), uniform(key, k, 1), uniform(key, k, 2)];
                let sample = area.sample(&self.triangles, u);
                if sample.triangle == hit.prim {
                    continue;
                }
                let d = sample.point - p;
                let dist2 = d.length_squared();
                if dist2 <= 0.0 || dist2.is_nan() {
                    continue;
                }
                let to_light = d / dist2.sqrt();
                let (cos, cos_light) = (n.dot(to_light), sample.normal.dot(to_light).abs());
                if cos <= 0.0 || ng.dot(to_light) <= 0.0 || cos_light <= 0.0 {
                    continue;
                }
                // Irradiance of this sample: L cos_light / d^2 / pdf, averaged over the samples.
                let emitted = self.scene.material_at(sample.triangle, sample.b0, sample.b1, sample.b2).emissive;
                let e = emitted * (cos * cos_light / (dist2 * sample.pdf_area * *samples as f32));
                let weight = luminance(e);
                possible += weight;
                let shadow_ray = Ray::new(origin, to_light);
                let t_max = (sample.point - origin).length() * SHADOW_REACH;
                if !self.any_hit(&shadow_ray, 0.0, t_max, shadow) {
                    color += reflect(to_light) * e;
                    reaching += weight;
                }
            }
        }
        let visibility = if possible > 0.0 { reaching / possible } else { 0.0 };
        Shaded { color, visibility }
    }

    /// [`CpuTracer::shade`] of an answered hit where nothing but point lights' answers shade
    /// it: no glossy materials, no area lights (the caller checks). The same operations in the
    /// same order, on values kept in registers: `shade`'s general form copies the surface and
    /// the glossy point through the stack, and stalled on those copies (perf, bunny).
    #[inline]
    fn shade_lambert(&self, ray: &Ray, hit: &Hit, n: Vec3, lights: &[Option<(Vec3, bool)>], emit: bool) -> Shaded {
        let material = self.scene.material_at(hit.prim, 1.0 - hit.u - hit.v, hit.u, hit.v);
        let brdf = self.albedo(ray, hit, n, material.base_color) * (1.0 / PI);
        let mut color = if emit { material.emissive } else { Vec3::ZERO };
        let (mut reaching, mut possible) = (0.0, 0.0);
        for &(e, blocked) in lights.iter().flatten() {
            let weight = luminance(e);
            possible += weight;
            if !blocked {
                color += brdf * e;
                reaching += weight;
            }
        }
        let visibility = if possible > 0.0 { reaching / possible } else { 0.0 };
        Shaded { color, visibility }
    }

    /// The glossy material at `hit` of base color `base`, where it is glossy there.
    #[inline]
    fn glossy_point(&self, hit: &Hit, base: Vec3) -> Option<GlossyPoint> {
        if !self.has_glossy {
            return None;
        }
        self.scene.glossy_at(hit.prim, 1.0 - hit.u - hit.v, hit.u, hit.v, base)
    }

    /// The albedo the lights see at `hit` (shading normal `n`, base color `base`): `base`, or
    /// a smooth material's Lambertian lobe when the ray tree is followed.
    fn albedo(&self, ray: &Ray, hit: &Hit, n: Vec3, base: Vec3) -> Vec3 {
        if !self.follows_ray_tree() {
            return base;
        }
        match self.scene.specular_of(self.scene.triangle_materials[hit.prim as usize]) {
            Some(spec) => ray_tree::lobes(spec, base, ray.dir, n, self.entering(ray, hit)).albedo,
            None => base,
        }
    }

    /// Whether `ray` meets `hit`'s triangle on its front face (by winding): the test
    /// [`CpuTracer::surface`] flips the normal by.
    fn entering(&self, ray: &Ray, hit: &Hit) -> bool {
        let tri = &self.triangles[hit.prim as usize];
        let ng = (tri[1] - tri[0]).cross(tri[2] - tri[0]).normalize();
        let d = ng.dot(ray.dir);
        d <= 0.0 || d.is_nan()
    }

    /// The ray tree's next ray from `hit` of `ray`, for a path of `throughput` in `medium`
    /// that has traced `depth` secondary rays (`key`: its camera sample's stream).
    /// `bounces`: the diffuse bounces the path has made; it may make another while fewer than
    /// `--bounces`, and another specular one (mirror, glass or glossy) while its specular rays
    /// (`depth - bounces`) are fewer than `--max-depth`. `stratum`: the glossy direction's
    /// stratum `(j, n)` at a split ([`ray_tree::GlossyChoice`]).
    #[allow(clippy::too_many_arguments)]
    fn branch_at(
        &self,
        ray: &Ray,
        hit: &Hit,
        throughput: Vec3,
        medium: u32,
        bounces: u32,
        key: u32,
        depth: u32,
        stratum: (u32, u32),
    ) -> Option<Branch> {
        let material = self.scene.triangle_materials[hit.prim as usize];
        let spec = self.scene.specular_of(material);
        let specular = depth - bounces < self.max_depth;
        let bounce = bounces < self.bounces;
        if self.has_glossy {
            let base = self.scene.material_at(hit.prim, 1.0 - hit.u - hit.v, hit.u, hit.v).base_color;
            if let Some(g) = self.glossy_point(hit, base) {
                let choice = GlossyChoice { glossy: specular && self.glossy_samples > 0, bounce, stratum };
                if !choice.glossy && !bounce {
                    return None;
                }
                let SurfacePoint { p, ng, n, .. } = self.surface_point(ray, hit);
                let at = TreeHit { dir: ray.dir, p, ng, n, entering: self.entering(ray, hit), material };
                return ray_tree::glossy_branch(&at, &g, choice, throughput, medium, bounces, key, depth);
            }
        }
        if (spec.is_none() || !specular) && !bounce {
            return None;
        }
        let SurfacePoint { p, ng, n, .. } = self.surface_point(ray, hit);
        let entering = self.entering(ray, hit);
        let base = self.scene.material_at(hit.prim, 1.0 - hit.u - hit.v, hit.u, hit.v).base_color;
        let at = TreeHit { dir: ray.dir, p, ng, n, entering, material };
        let (spec, lobes) = match spec {
            // Past the specular depth limit only its Lambertian part may bounce on.
            Some(spec) if !specular => {
                let lobes = ray_tree::lobes(spec, base, ray.dir, n, entering);
                (*spec, ray_tree::Lobes { reflect: Vec3::ZERO, transmit: Vec3::ZERO, ..lobes })
            }
            Some(spec) => (*spec, ray_tree::lobes(spec, base, ray.dir, n, entering)),
            // A rough material: its Lambertian part alone, as the shadow rays light it.
            None => (ray_tree::ROUGH, ray_tree::Lobes::lambertian(base)),
        };
        let diffuse = if bounce { lobes.albedo } else { Vec3::ZERO };
        ray_tree::next_branch(&at, &spec, &lobes, diffuse, throughput, medium, bounces, key, depth)
    }

    /// The ray tree below every hit of a pass (`shaded`, the hits' direct light, becomes each
    /// path's radiance): generation by generation, every path's next ray is traced (reflection
    /// and refraction rays apart, for their counters), shaded like a camera ray's hit (its
    /// shadow rays into `shadow`) and weighted by the path's throughput, in the order
    /// `ray_tree.wgsl` adds them (counters and shadow search time into the tile's `r`).
    /// Nothing happens unless [`CpuTracer::follows_ray_tree`].
    fn follow_tree(
        &self,
        hits: &[(Ray, Option<Hit>)],
        shaded: &mut [Shaded],
        keys: impl Fn(usize) -> u32,
        r: &mut TileResult,
    ) {
        if !self.follows_ray_tree() {
            return;
        }
        let TileResult { shadow, reflection, refraction, indirect, glossy, shadow_search, .. } = r;
        let mut radiance: Vec<Vec3> = shaded.iter().map(|s| Vec3::ZERO + Vec3::ONE * s.color).collect();
        let mut paths: Vec<PathItem> = Vec::new();
        // The continuations of paths split at a glossy hit: each one's pixel and light in the
        // order it was found, added to the pixel after the rest, continuation by continuation.
        let mut slots: Vec<(usize, Vec<Vec3>)> = Vec::new();
        for (i, (ray, hit)) in hits.iter().enumerate() {
            if let Some(h) = hit {
                let path = (i, keys(i), false, None);
                self.continue_path(&mut paths, &mut slots, path, ray, h, Vec3::ONE, NO_MEDIUM, 0, 0);
            }
        }
        let mut depth = 1;
        while !paths.is_empty() {
            let mut found = vec![None; paths.len()];
            for (kind, counters) in [
                (RayKind::Reflection, &mut *reflection),
                (RayKind::Refraction, &mut *refraction),
                (RayKind::Indirect, &mut *indirect),
                (RayKind::Glossy, &mut *glossy),
            ] {
                let members: Vec<usize> = (0..paths.len()).filter(|&j| paths[j].branch.kind == kind).collect();
                let rays: Vec<Option<(Ray, f32)>> = members
                    .iter()
                    .map(|&j| Some((Ray::new(paths[j].branch.origin, paths[j].branch.dir), f32::MAX)))
                    .collect();
                let mut answers = vec![None; rays.len()];
                self.closest_hits(&rays, &mut answers, counters);
                for (&j, hit) in members.iter().zip(answers) {
                    found[j] = hit;
                }
            }
            let secondary: Vec<(Ray, Option<Hit>)> =
                paths.iter().zip(found).map(|(p, hit)| (Ray::new(p.branch.origin, p.branch.dir), hit)).collect();
            let order: Vec<usize> = (0..secondary.len()).collect();
            // A diffuse bounce's or glossy ray's hit adds no emission where the area lights'
            // samples counted it.
            let sampled = self.area_lights.is_some();
            let emits = |j: usize| !(sampled && matches!(paths[j].branch.kind, RayKind::Indirect | RayKind::Glossy));
            let colors = self.shade_pass(&secondary, &order, |j| paths[j].key, emits, shadow, shadow_search);
            let mut next = Vec::new();
            for ((p, (ray, hit)), color) in paths.iter().zip(&secondary).zip(colors) {
                let b = &p.branch;
                let mut throughput = b.throughput;
                if let (Some(h), Some(spec)) = (hit, self.scene.specular_of(b.medium)) {
                    throughput *= ray_tree::attenuation(spec.attenuation, h.t);
                }
                match p.slot {
                    Some(slot) => slots[slot].1.push(throughput * color.color),
                    None => radiance[p.pixel] += throughput * color.color,
                }
                if let Some(h) = hit {
                    let path = (p.pixel, p.key, p.split, p.slot);
                    self.continue_path(&mut next, &mut slots, path, ray, h, throughput, b.medium, b.bounces, depth);
                }
            }
            paths = next;
            depth += 1;
        }
        for (pixel, light) in slots {
            for c in light {
                radiance[pixel] += c;
            }
        }
        for (s, r) in shaded.iter_mut().zip(radiance) {
            s.color = r;
        }
    }

    /// Pushes onto `out` the next ray of `path` (pixel, stream, split already, slot) at `hit`
    /// of `ray` ([`CpuTracer::branch_at`]); at the path's first glossy hit with glossy samples
    /// N above 1, its N continuations instead, each of throughput / N, stream
    /// [`ray_tree::sub_key`] and stratum j of N, and a slot of its own (in `slots`).
    #[allow(clippy::too_many_arguments)]
    fn continue_path(
        &self,
        out: &mut Vec<PathItem>,
        slots: &mut Vec<(usize, Vec<Vec3>)>,
        path: (usize, u32, bool, Option<usize>),
        ray: &Ray,
        hit: &Hit,
        throughput: Vec3,
        medium: u32,
        bounces: u32,
        depth: u32,
    ) {
        let (pixel, key, split, slot) = path;
        if !split && self.splits_at(hit, bounces, depth) {
            let n = self.glossy_samples;
            let through = throughput / n as f32;
            for j in 0..n {
                let key = ray_tree::sub_key(key, j);
                if let Some(branch) = self.branch_at(ray, hit, through, medium, bounces, key, depth, (j, n)) {
                    slots.push((pixel, Vec::new()));
                    out.push(PathItem { pixel, key, split: true, slot: Some(slots.len() - 1), branch });
                }
            }
        } else if let Some(branch) = self.branch_at(ray, hit, throughput, medium, bounces, key, depth, (0, 1)) {
            out.push(PathItem { pixel, key, split, slot, branch });
        }
    }

    /// Whether a path not split yet splits at `hit`: more than one glossy sample, a glossy
    /// point, and a specular ray left (`ray_tree.wgsl` `tree_glossy_at_hit`'s test).
    fn splits_at(&self, hit: &Hit, bounces: u32, depth: u32) -> bool {
        if !self.has_glossy || self.glossy_samples <= 1 || depth - bounces >= self.max_depth {
            return false;
        }
        let base = self.scene.material_at(hit.prim, 1.0 - hit.u - hit.v, hit.u, hit.v).base_color;
        self.glossy_point(hit, base).is_some()
    }

    /// The surface at `hit` of `ray` and the origin of its shadow rays.
    fn surface_point(&self, ray: &Ray, hit: &Hit) -> SurfacePoint {
        self.surface_input(ray, hit).surface()
    }

    /// What the surface at `hit` of `ray` is computed from.
    fn surface_input(&self, ray: &Ray, hit: &Hit) -> SurfaceInput {
        let normals = (!self.scene.normals.is_empty()).then(|| {
            let ns = &self.scene.normals;
            self.scene.triangles[hit.prim as usize].map(|v| ns[v as usize])
        });
        SurfaceInput { corners: self.triangles[hit.prim as usize], normals, u: hit.u, v: hit.v, dir: ray.dir }
    }

    /// The shadow rays towards the scene's lights that shading `hit` of `ray` casts, with their
    /// `t_max`, in light order (the same origin offset, direction, reach and culling as the
    /// shade loop): what `bench` hands Embree, so both trace exactly the same rays.
    pub fn point_light_shadow_rays(&self, ray: &Ray, hit: &Hit) -> Vec<(Ray, f32)> {
        let mut rays = Vec::new();
        self.for_each_shadow_query(&self.surface_point(ray, hit), |_, ray, t_max, _| rays.push((ray, t_max)));
        rays
    }

    /// Calls `query(light, shadow ray, t_max, irradiance)` for each point light that can light
    /// the hit at `at`, in light order.
    fn for_each_shadow_query(&self, at: &SurfacePoint, mut query: impl FnMut(usize, Ray, f32, Vec3)) {
        for index in 0..self.scene.lights.len() {
            if let Some((ray, t_max, e)) = self.shadow_query(index, at) {
                query(index, ray, t_max, e);
            }
        }
    }

    /// The shadow ray from the hit at `at` towards light `index` with its `t_max`, and the
    /// irradiance it brings if it reaches the light; `None` where the light cannot light the
    /// hit: the one place that decides which shadow rays shading casts and what each brings
    /// ([`PointLight::query`] is its point-light case, made eight at a time).
    fn shadow_query(&self, index: usize, at: &SurfacePoint) -> Option<(Ray, f32, Vec3)> {
        let SurfacePoint { p, ng, n, origin } = *at;
        let light = &self.scene.lights[index];
        let inc = incident_light(light, p)?;
        let cos = n.dot(inc.to_light);
        if cos <= 0.0 || ng.dot(inc.to_light) <= 0.0 {
            return None;
        }
        // Stop just short of the light: a surface at the light itself does not shadow it.
        let t_max = if inc.distance == f32::MAX { f32::MAX } else { (light.position - origin).length() * SHADOW_REACH };
        Some((Ray::new(origin, inc.to_light), t_max, inc.irradiance * cos))
    }

    /// Light `index` as [`PointLight`], where it is one (a point light without a range window).
    fn simple_point_light(&self, index: usize) -> Option<PointLight> {
        let light = &self.scene.lights[index];
        let windowed = matches!(light.range, Some(r) if r > 0.0);
        (light.kind == LightKind::Point && !windowed).then(|| PointLight {
            position: light.position,
            radiant: light.color * light.intensity,
            reach: SHADOW_REACH,
        })
    }

    /// The surfaces of `hits`, eight at a time in `order`: group `g` holds the pixels
    /// `order[8 g..8 g + 8]` in its lanes, with the lanes that have a hit set in its mask (the
    /// other lanes hold junk).
    fn surface_groups(&self, hits: &[(Ray, Option<Hit>)], order: &[usize]) -> Vec<(SurfaceGroup, u8)> {
        let with_normals = !self.scene.normals.is_empty();
        let mut lanes = SurfaceLanes::default();
        order
            .chunks(LANES)
            .map(|chunk| {
                let mut present = 0u8;
                for (l, &i) in chunk.iter().enumerate() {
                    let (ray, Some(h)) = &hits[i] else { continue };
                    let normals = if with_normals {
                        let ns = &self.scene.normals;
                        self.scene.triangles[h.prim as usize].map(|v| ns[v as usize])
                    } else {
                        [Vec3::ZERO; 3]
                    };
                    lanes.set(l, &self.triangles[h.prim as usize], normals, h.u, h.v, ray.dir);
                    present |= 1 << l;
                }
                match present {
                    0 => (SurfaceGroup::default(), 0),
                    _ => (packet::surface_group(&lanes, with_normals), present),
                }
            })
            .collect()
    }

    /// Which rays of `block` are blocked (bit `l` for lane `l`): in packets of one axis frame
    /// where at least [`MIN_PACKET`] share it and packets are on, else one at a time. The
    /// packets try `guesses` first, and leave in it the triangles that blocked their rays
    /// (at most [`OCCLUDER_GUESSES`]: the next block's guesses); the answers do not depend on
    /// them.
    fn occluded_block(&self, block: &mut ShadowBlock, guesses: &mut Vec<u32>, counters: &mut TraversalCounters) -> u64 {
        // One at a time, the rays of the lanes `m`.
        let each = |block: &ShadowBlock, mut m: u64, counters: &mut TraversalCounters| {
            let mut blocked = 0;
            while m != 0 {
                let l = m.trailing_zeros() as usize;
                m &= m - 1;
                let (ray, t_max) = block.ray(l);
                blocked |= u64::from(self.any_hit(&ray, 0.0, t_max, counters)) << l;
            }
            blocked
        };
        let Some(accel) = self.packet_accel() else { return each(block, block.casting, counters) };
        let (frames, other) = block.by_frame();
        let mut blocked = each(block, other, counters);
        let (mut found, mut count) = ([u32::MAX; OCCLUDER_GUESSES], 0);
        for &lanes in frames.iter().filter(|&&m| m != 0) {
            blocked |= if lanes.count_ones() as usize >= MIN_PACKET {
                let o = block.with_packet(lanes, |p| accel.occluded_guessing(&self.triangles, p, guesses, counters));
                let mut m = o.blocked & lanes;
                while m != 0 && count < OCCLUDER_GUESSES {
                    let l = m.trailing_zeros() as usize;
                    m &= m - 1;
                    if !found[..count].contains(&o.by[l]) {
                        found[count] = o.by[l];
                        count += 1;
                    }
                }
                o.blocked & lanes
            } else {
                each(block, lanes, counters)
            };
        }
        guesses.clear();
        guesses.extend_from_slice(&found[..count]);
        blocked
    }

    /// Shades every hit of a trace pass (`keys[i]` the random stream of pixel `i`). Without
    /// the light buffer, the point-light shadow rays are traced first, light by light, in the
    /// pass's block order (`order`), as packets where packets are on, and the time of those
    /// searches is added to `search`; the arithmetic of each pixel's color is the same either
    /// way.
    #[allow(clippy::too_many_arguments)]
    fn shade_pass(
        &self,
        hits: &[(Ray, Option<Hit>)],
        order: &[usize],
        keys: impl Fn(usize) -> u32,
        emits: impl Fn(usize) -> bool,
        shadow: &mut TraversalCounters,
        search: &mut Duration,
    ) -> Vec<Shaded> {
        if self.light_buffer.is_some() {
            return hits
                .iter()
                .enumerate()
                .map(|(i, (ray, hit))| self.shade(ray, hit.as_ref(), keys(i), shadow, None, emits(i)))
                .collect();
        }
        let lights = self.scene.lights.len();
        let groups = self.surface_groups(hits, order);
        // Where pixel i's surface lies: lane `slot[i] % 8` of group `slot[i] / 8` (none
        // without a hit).
        let mut slot = vec![usize::MAX; hits.len()];
        for (k, &i) in order.iter().enumerate() {
            if groups[k / LANES].1 >> (k % LANES) & 1 == 1 {
                slot[i] = k;
            }
        }
        let point_of = |i: usize| (slot[i] != usize::MAX).then(|| groups[slot[i] / LANES].0.point(slot[i] % LANES));
        // Lights other than simple point lights take the surfaces one at a time.
        let points: Vec<Option<SurfacePoint>> = match (0..lights).all(|k| self.simple_point_light(k).is_some()) {
            true => Vec::new(),
            false => (0..hits.len()).map(point_of).collect(),
        };
        // Point lights alone on Lambertian (or smooth) surfaces: the lean form of `shade`.
        let lambert = !self.has_glossy && self.area_lights.is_none();
        // Pixel i's answer for light k at `i * lights + k`: the irradiance the light brings if
        // its shadow ray is clear, and whether it is blocked (`None`: no ray).
        let mut answers: Vec<Option<(Vec3, bool)>> = vec![None; hits.len() * lights];
        let mut block = ShadowBlock::default();
        let mut guesses = Vec::with_capacity(OCCLUDER_GUESSES);
        // Light by light, each block's rays in its pixels' lanes (none where a pixel casts
        // none), so a packet is one block's rays in their own lanes.
        for light in 0..lights {
            guesses.clear();
            let point = self.simple_point_light(light);
            for (b, pixels) in order.chunks(MAX_RAYS).enumerate() {
                block.clear();
                for (g, group) in pixels.chunks(LANES).enumerate() {
                    let base = g * LANES;
                    match &point {
                        Some(point) => {
                            let (surfaces, present) = &groups[b * (MAX_RAYS / LANES) + g];
                            block.fill_group(base, surfaces, *present, point);
                        }
                        None => {
                            for (l, &i) in group.iter().enumerate() {
                                if let Some((ray, t_max, e)) = points[i].and_then(|at| self.shadow_query(light, &at)) {
                                    block.set(base + l, &ray, t_max, e);
                                }
                            }
                        }
                    }
                }
                let started = Instant::now();
                let blocked = self.occluded_block(&mut block, &mut guesses, shadow);
                *search += started.elapsed();
                let mut m = block.casting;
                while m != 0 {
                    let l = m.trailing_zeros() as usize;
                    m &= m - 1;
                    answers[pixels[l] * lights + light] = Some((block.irradiance[l], blocked >> l & 1 == 1));
                }
            }
        }
        hits.iter()
            .enumerate()
            .map(|(i, (ray, hit))| {
                let answers = &answers[i * lights..(i + 1) * lights];
                if let (true, Some(hit), true) = (lambert, hit, slot[i] != usize::MAX) {
                    let n = groups[slot[i] / LANES].0.normal(slot[i] % LANES);
                    return self.shade_lambert(ray, hit, n, answers, emits(i));
                }
                let at = point_of(i);
                let answered = at.as_ref().map(|at| Answered { at, lights: answers });
                // The random stream feeds the area-light samples only (three hashes a pixel).
                let key = if self.area_lights.is_some() { keys(i) } else { 0 };
                self.shade(ray, hit.as_ref(), key, shadow, answered, emits(i))
            })
            .collect()
    }
}

/// The image rows one row of tiles covers, in each of the output's channels.
struct Band<'a> {
    /// The band's first image row.
    y0: u32,
    color: &'a mut [Vec3],
    depth: Option<&'a mut [f32]>,
    prim: Option<&'a mut [f32]>,
    visibility: Option<&'a mut [f32]>,
}

/// `data` cut into consecutive pieces of `rows[i].1` elements.
fn split_rows<'a, T>(mut data: &'a mut [T], rows: &[(u32, usize)]) -> Vec<&'a mut [T]> {
    rows.iter()
        .map(|&(_, len)| {
            let (piece, rest) = std::mem::take(&mut data).split_at_mut(len);
            data = rest;
            piece
        })
        .collect()
}

/// Most triangles a shadow packet tries before its walk: the distinct occluders of the block
/// before it, first met first.
const OCCLUDER_GUESSES: usize = 4;

/// A hit's shadow queries, answered: its surface, and per light the irradiance the light
/// brings if its ray is clear and whether the ray was blocked (`None`: no ray).
struct Answered<'q> {
    at: &'q SurfacePoint,
    lights: &'q [Option<(Vec3, bool)>],
}

#[derive(Default)]
struct TileResult {
    pixels: Vec<(u32, u32)>,
    color: Vec<Vec3>,
    depth: Vec<f32>,
    prim: Vec<f32>,
    visibility: Vec<f32>,
    primary: TraversalCounters,
    shadow: TraversalCounters,
    reflection: TraversalCounters,
    refraction: TraversalCounters,
    indirect: TraversalCounters,
    glossy: TraversalCounters,
    /// Thread time of the tile's trace loops.
    trace: Duration,
    /// Thread time of the tile's shade loops.
    shade: Duration,
    /// Of `shade`, the time in point-light shadow ray searches.
    shadow_search: Duration,
}

/// The indices of a tile's `pixels` (in row order, the tile's corner at `x0, y0`, a multiple of
/// 8) in packet order: 8 x 8 blocks in row order, within a block 4 x 2 groups (two rows of
/// four) in row order, within a group row by row. Generated, not sorted.
fn block_order(pixels: &[(u32, u32)], x0: u32, y0: u32) -> Vec<usize> {
    let side = TILE as usize;
    let mut at = vec![usize::MAX; side * side];
    for (i, &(x, y)) in pixels.iter().enumerate() {
        at[(y - y0) as usize * side + (x - x0) as usize] = i;
    }
    let mut order = Vec::with_capacity(pixels.len());
    for block_y in (0..side).step_by(8) {
        for block_x in (0..side).step_by(8) {
            for group_y in (block_y..block_y + 8).step_by(2) {
                for group_x in (block_x..block_x + 8).step_by(4) {
                    for y in group_y..group_y + 2 {
                        for x in group_x..group_x + 4 {
                            let i = at[y * side + x];
                            if i != usize::MAX {
                                order.push(i);
                            }
                        }
                    }
                }
            }
        }
    }
    order
}

/// Which of the [`FRAMES`] a finite ray's axis frame is ([`frame_of`]); `None` for a non-finite
/// ray.
fn frame_index(ray: &Ray) -> Option<usize> {
    ray.is_finite().then(|| frame_of(ray.axes))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{Grid, GridOptions};
    use crate::scene::Light;

    /// The eight-lane point-light queries ([`PointLight::query`]) are the shade loop's own
    /// queries ([`CpuTracer::shadow_query`], through `incident_light`) bit for bit, and lights
    /// with a range window or a cone take the scalar path.
    #[test]
    fn point_light_queries_are_the_shade_loops_queries() {
        let mut scene = Scene::from_triangles(&[[Vec3::ZERO, Vec3::X, Vec3::Y]]);
        let point = |position: Vec3, intensity: f32, range: Option<f32>| Light {
            kind: LightKind::Point,
            position,
            direction: -Vec3::Z,
            color: Vec3::new(1.0, 0.5, 0.25),
            intensity,
            range,
        };
        scene.lights = vec![
            point(Vec3::new(0.3, 0.2, 5.0), 40.0, None),
            point(Vec3::new(-3.0, 1e4, 2.0), 1e-30, Some(0.0)),
            point(Vec3::new(0.1, 0.1, 1e-3), 7.0, Some(5.0)),
            Light { kind: LightKind::Spot { inner_cone: 0.1, outer_cone: 0.5 }, ..point(Vec3::Z, 3.0, None) },
        ];
        let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
        let tracer = CpuTracer::new(&scene, &grid);
        assert!(tracer.simple_point_light(0).is_some() && tracer.simple_point_light(1).is_some());
        assert!(tracer.simple_point_light(2).is_none() && tracer.simple_point_light(3).is_none());
        let mut state = 0x1234_5679u32;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            state as f32 / u32::MAX as f32 - 0.5
        };
        let mut compared = 0;
        for _ in 0..2000 {
            let ray = Ray::new(Vec3::new(next(), next(), 2.0), Vec3::new(next() * 0.2, next() * 0.2, -1.0).normalize());
            let Some(hit) = tracer.closest_hit(&ray, &mut TraversalCounters::default()) else { continue };
            let at = tracer.surface_point(&ray, &hit);
            for light in 0..2 {
                let scalar = tracer.shadow_query(light, &at);
                let made = tracer.simple_point_light(light).unwrap().query(&at);
                let bits = |q: Option<(Ray, f32, Vec3)>| {
                    q.map(|(r, t, e)| {
                        ([r.origin, r.dir, r.inv_dir, r.shear, e].map(|v| v.to_array().map(f32::to_bits)), t.to_bits())
                    })
                };
                assert_eq!(bits(made), bits(scalar));
                compared += usize::from(scalar.is_some());
            }
        }
        assert!(compared > 500, "{compared} queries compared");
    }
}
