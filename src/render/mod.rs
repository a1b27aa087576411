//! Rendering settings and results shared by every backend, the sampling pattern and the
//! direct-lighting model. `cpu` is the reference backend.

pub mod adaptive;
pub mod area_lights;
mod cpu;
mod lighting;
pub mod ray_tree;
mod reference;

pub use cpu::CpuTracer;
pub use lighting::{incident_light, luminance, Incident};
pub use reference::{ReferenceTracer, REFERENCE_SPP};

use glam::Vec3;

use crate::error::{Error, Result};
use crate::grid::TraversalCounters;

/// Largest image gridtrace will allocate, in pixels (about 1.6 GiB of linear color).
pub const MAX_PIXELS: u64 = 1 << 27;

/// Most area-light shadow rays per shaded point (`--light-samples`): beyond this the estimate
/// gains nothing visible and the render would run for days.
pub const MAX_LIGHT_SAMPLES: u32 = 4096;
/// Most samples per pixel.
pub const MAX_SPP: u32 = 1 << 16;

/// Most rays one render may cast, camera and shadow rays over all samples: 2^40, about 30 hours
/// at 10 M rays/s. Each flag has its own cap, but their product could still ask for months; such a
/// render is refused before any work instead of found out days later.
pub const MAX_RAYS_PER_RENDER: u64 = 1 << 40;

/// Refuses a render whose `width x height x spp x rays_per_sample` (the camera ray and the shadow
/// rays of one sample) exceeds [`MAX_RAYS_PER_RENDER`].
pub fn check_work(width: u32, height: u32, spp: u32, rays_per_sample: u64) -> Result<()> {
    let rays = (width as u64 * height as u64 * spp as u64).saturating_mul(rays_per_sample);
    if rays > MAX_RAYS_PER_RENDER {
        return Err(Error::InvalidSetting(format!(
            "{width}x{height} pixels x {spp} spp x {rays_per_sample} rays a sample = {rays} rays, more than the \
             {MAX_RAYS_PER_RENDER} one render may cast: lower the resolution, --spp or --light-samples"
        )));
    }
    Ok(())
}

/// Which arbitrary output variables to produce besides color.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AovSet {
    /// Hit distance along the unit primary direction, +inf on a miss.
    pub depth: bool,
    /// Global primitive id as a float, -1 on a miss.
    pub prim: bool,
    /// Fraction of the unshadowed light contribution that reaches the first hit.
    pub visibility: bool,
}

impl AovSet {
    /// True when any AOV is requested.
    pub fn any(&self) -> bool {
        self.depth || self.prim || self.visibility
    }
}

/// A rectangle of an image's pixels, `width` x `height` from pixel (`x0`, `y0`): a tile
/// rendered on its own, its pixels exactly those of the whole image's render (rays and sample
/// hashes are keyed by the pixel's place in the whole image).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Region {
    /// First column.
    pub x0: u32,
    /// First row.
    pub y0: u32,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
}

impl Region {
    /// Rows `[y0, y1)` of an image `width` wide.
    pub fn rows(width: u32, y0: u32, y1: u32) -> Region {
        Region { x0: 0, y0, width, height: y1 - y0 }
    }

    /// Pixels in the region.
    pub fn pixels(&self) -> u64 {
        self.width as u64 * self.height as u64
    }

    /// Index of the whole image's pixel (`x`, `y`) in a row-major buffer of the region.
    #[inline]
    pub fn index(&self, x: u32, y: u32) -> usize {
        (y - self.y0) as usize * self.width as usize + (x - self.x0) as usize
    }
}

/// What to render.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderSettings {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Samples per pixel; 1 traces exactly the pixel centre.
    pub spp: u32,
    /// Seed of the stratified jitter (same seed, same image).
    pub seed: u64,
    /// AOVs to fill.
    pub aovs: AovSet,
    /// The part of the image to render (`None`: all of it); the output is its size.
    pub region: Option<Region>,
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings { width: 640, height: 480, spp: 1, seed: 0x5eed, aovs: AovSet::default(), region: None }
    }
}

impl RenderSettings {
    /// Rejects sizes and sample counts that are zero or would not fit in memory.
    pub fn validate(&self) -> Result<()> {
        let pixels = self.width as u64 * self.height as u64;
        if self.width == 0 || self.height == 0 {
            return Err(Error::InvalidSetting(format!("resolution {}x{} has a zero side", self.width, self.height)));
        }
        if pixels > MAX_PIXELS {
            return Err(Error::InvalidSetting(format!(
                "resolution {}x{} is too large: at most {MAX_PIXELS} pixels",
                self.width, self.height
            )));
        }
        if self.spp == 0 || self.spp > MAX_SPP {
            return Err(Error::InvalidSetting(format!("--spp {} must be between 1 and {MAX_SPP}", self.spp)));
        }
        if let Some(r) = self.region {
            let inside = r.x0 as u64 + r.width as u64 <= self.width as u64
                && r.y0 as u64 + r.height as u64 <= self.height as u64;
            if r.width == 0 || r.height == 0 || !inside {
                return Err(Error::InvalidSetting(format!(
                    "region {}x{} at ({}, {}) is empty or not inside the {}x{} image",
                    r.width, r.height, r.x0, r.y0, self.width, self.height
                )));
            }
        }
        let needed = self.memory_bytes();
        if let Some(available) = crate::memory::available_bytes().filter(|&a| needed > a) {
            return Err(Error::InvalidSetting(format!(
                "resolution {}x{} needs about {:.1} GiB for its image buffers, more than the {:.1} GiB of memory available",
                self.width,
                self.height,
                crate::memory::gib(needed),
                crate::memory::gib(available)
            )));
        }
        Ok(())
    }

    /// About how many bytes the image buffers of a render at these settings take at their peak
    /// (accumulated color, per-tile results, the 8-bit copy and the encoder's buffers: 59 bytes a
    /// pixel measured for a PNG of 134 M pixels, rounded up), plus each AOV's float and copy.
    pub fn memory_bytes(&self) -> u64 {
        let aovs = [self.aovs.depth, self.aovs.prim, self.aovs.visibility].iter().filter(|&&a| a).count() as u64;
        self.area().pixels() * (64 + 12 * aovs)
    }

    /// The pixels to render: the region, or the whole image.
    pub fn area(&self) -> Region {
        self.region.unwrap_or(Region { x0: 0, y0: 0, width: self.width, height: self.height })
    }
}

/// A rendered image with its AOVs and work counters. Pixels are row-major, top row first.
#[derive(Clone, Debug)]
pub struct RenderOutput {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Linear RGB radiance per pixel.
    pub color: Vec<Vec3>,
    /// Depth AOV, when requested.
    pub depth: Option<Vec<f32>>,
    /// Primitive-id AOV, when requested.
    pub prim: Option<Vec<f32>>,
    /// Visibility AOV, when requested.
    pub visibility: Option<Vec<f32>>,
    /// Counters of camera rays.
    pub primary: TraversalCounters,
    /// Counters of shadow rays.
    pub shadow: TraversalCounters,
    /// Counters of the ray tree's reflection rays (zero without mirrors or glass).
    pub reflection: TraversalCounters,
    /// Counters of the ray tree's refraction (transmission) rays.
    pub refraction: TraversalCounters,
    /// Counters of the diffuse bounces' rays (indirect light, `--bounces`).
    pub indirect: TraversalCounters,
    /// Counters of the glossy rays (`--glossy-samples`; zero without glossy materials).
    pub glossy: TraversalCounters,
    /// Wall time of the render in milliseconds.
    pub render_ms: f64,
    /// How `render_ms` divides between tracing primary rays and shading their hits; `None`
    /// where the backend does not measure it (the f64 reference, a GPU without timestamp
    /// queries).
    pub split: Option<TraceShadeSplit>,
}

/// A render's time divided into its two phases: **trace** (primary rays: camera rays and their
/// closest hit through the grid) and **shade** (everything after the hit: shadow rays through
/// the grid or the light buffer, area-light samples and the shading arithmetic).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct TraceShadeSplit {
    /// Milliseconds of tracing. CPU: the render's wall time in proportion to the thread time
    /// spent tracing, so that `trace_ms + shade_ms == render_ms`; GPU: the trace kernels'
    /// timestamps summed.
    pub trace_ms: f64,
    /// Milliseconds of shading, likewise.
    pub shade_ms: f64,
    /// CPU only: thread-milliseconds spent tracing, summed over the tiles (and so over the
    /// threads that ran them).
    pub trace_thread_ms: Option<f64>,
    /// CPU only: thread-milliseconds spent shading, summed over the tiles.
    pub shade_thread_ms: Option<f64>,
    /// CPU only: of `shade_ms`, the part spent in the point-light shadow ray searches
    /// themselves (the rays packed and traced to their answers; not the surface, the queries
    /// or the arithmetic around them), split from the wall time as `trace_ms` is. `None` where
    /// some shadow rays are not timed apart (light buffer, area lights).
    pub shadow_search_ms: Option<f64>,
    /// CPU only: thread-milliseconds in those searches, summed over the tiles.
    pub shadow_search_thread_ms: Option<f64>,
}

impl TraceShadeSplit {
    /// Splits a wall time `render_ms` in proportion to the thread times spent tracing and
    /// shading (both 0 when no thread time was measured at all, e.g. no pixel to trace).
    pub fn from_thread_times(render_ms: f64, trace_thread_ms: f64, shade_thread_ms: f64) -> TraceShadeSplit {
        let total = trace_thread_ms + shade_thread_ms;
        let (trace_ms, shade_ms) = if total > 0.0 {
            let trace = render_ms * (trace_thread_ms / total);
            (trace, render_ms - trace)
        } else {
            (0.0, 0.0)
        };
        TraceShadeSplit {
            trace_ms,
            shade_ms,
            trace_thread_ms: Some(trace_thread_ms),
            shade_thread_ms: Some(shade_thread_ms),
            shadow_search_ms: None,
            shadow_search_thread_ms: None,
        }
    }

    /// The split with `search_thread_ms` of its shade thread time spent in shadow ray searches:
    /// their share of the wall time, as [`TraceShadeSplit::from_thread_times`] splits it.
    pub fn with_shadow_search(self, render_ms: f64, search_thread_ms: f64) -> TraceShadeSplit {
        let total = self.trace_thread_ms.unwrap_or(0.0) + self.shade_thread_ms.unwrap_or(0.0);
        TraceShadeSplit {
            shadow_search_ms: Some(if total > 0.0 { render_ms * (search_thread_ms / total) } else { 0.0 }),
            shadow_search_thread_ms: Some(search_thread_ms),
            ..self
        }
    }

    /// Two renders' splits added (the two passes of adaptive supersampling); `None` when either
    /// is unmeasured.
    pub fn add(a: Option<TraceShadeSplit>, b: Option<TraceShadeSplit>) -> Option<TraceShadeSplit> {
        let (a, b) = (a?, b?);
        let sum = |x: Option<f64>, y: Option<f64>| Some(x? + y?);
        Some(TraceShadeSplit {
            trace_ms: a.trace_ms + b.trace_ms,
            shade_ms: a.shade_ms + b.shade_ms,
            trace_thread_ms: sum(a.trace_thread_ms, b.trace_thread_ms),
            shade_thread_ms: sum(a.shade_thread_ms, b.shade_thread_ms),
            shadow_search_ms: sum(a.shadow_search_ms, b.shadow_search_ms),
            shadow_search_thread_ms: sum(a.shadow_search_thread_ms, b.shadow_search_thread_ms),
        })
    }
}

impl RenderOutput {
    /// Adds `other`'s work to this render's: its counters of every ray kind and its times (a
    /// second pass over the same image, or another time sample of it).
    pub fn add_work(&mut self, other: &RenderOutput) {
        self.primary.add(&other.primary);
        self.shadow.add(&other.shadow);
        self.reflection.add(&other.reflection);
        self.refraction.add(&other.refraction);
        self.indirect.add(&other.indirect);
        self.glossy.add(&other.glossy);
        self.render_ms += other.render_ms;
        self.split = TraceShadeSplit::add(self.split, other.split);
    }

    /// An image of the size of `settings`' area (the region, or the whole image) with the
    /// requested AOVs at their miss values (black, depth +inf, prim -1, visibility 0) and zero
    /// counters: what every backend fills in.
    pub fn blank(settings: &RenderSettings) -> RenderOutput {
        let area = settings.area();
        let n = area.pixels() as usize;
        let aovs = settings.aovs;
        RenderOutput {
            width: area.width,
            height: area.height,
            color: vec![Vec3::ZERO; n],
            depth: aovs.depth.then(|| vec![f32::INFINITY; n]),
            prim: aovs.prim.then(|| vec![-1.0; n]),
            visibility: aovs.visibility.then(|| vec![0.0; n]),
            primary: TraversalCounters::default(),
            shadow: TraversalCounters::default(),
            reflection: TraversalCounters::default(),
            refraction: TraversalCounters::default(),
            indirect: TraversalCounters::default(),
            glossy: TraversalCounters::default(),
            render_ms: 0.0,
            split: None,
        }
    }
}

/// Sub-pixel position of sample `s` of `spp` in pixel (`x`, `y`): one sample is the exact
/// centre; more are stratified on a near-square grid of strata, jittered by a hash of
/// pixel, sample and seed (deterministic).
#[inline]
pub fn sample_offset(x: u32, y: u32, s: u32, spp: u32, seed: u64) -> (f32, f32) {
    SampleStrata::new(spp).offset(x, y, s, seed)
}

/// The strata of [`sample_offset`] for one sample count, worked out once per pass rather
/// than once per pixel (a square root and a rounding each time).
#[derive(Clone, Copy, Debug)]
pub struct SampleStrata {
    spp: u32,
    cols: u32,
    rows: u32,
}

impl SampleStrata {
    /// The strata grid of `spp` samples.
    pub fn new(spp: u32) -> SampleStrata {
        let cols = (spp as f32).sqrt().ceil() as u32;
        SampleStrata { spp, cols, rows: spp.div_ceil(cols.max(1)) }
    }

    /// [`sample_offset`] of sample `s` in pixel (`x`, `y`).
    #[inline]
    pub fn offset(&self, x: u32, y: u32, s: u32, seed: u64) -> (f32, f32) {
        if self.spp == 1 {
            return (0.5, 0.5);
        }
        self.jittered(s, hash64(seed ^ ((x as u64) << 40) ^ ((y as u64) << 20) ^ s as u64))
    }

    /// Position on the lens, in [0, 1)^2, of sample `s` in pixel (`x`, `y`), stratified with
    /// the pixel samples: the same strata, each pixel pairing its pixel stratum `k` with lens
    /// stratum `(k + r) mod spp` for a rotation `r` of its own, jittered by a hash of its own
    /// (salted with [`LENS_SALT`]). One sample is the lens centre.
    #[inline]
    pub fn lens_offset(&self, x: u32, y: u32, s: u32, seed: u64) -> (f32, f32) {
        if self.spp == 1 {
            return (0.5, 0.5);
        }
        let key = |s: u32| seed ^ LENS_SALT ^ ((x as u64) << 40) ^ ((y as u64) << 20) ^ s as u64;
        let rotation = (hash64(key(u32::MAX)) >> 32) as u32 % self.spp;
        self.jittered((s + rotation) % self.spp, hash64(key(s)))
    }

    /// Stratum `k` of the grid, jittered by the top 48 bits of `h`.
    #[inline]
    fn jittered(&self, k: u32, h: u64) -> (f32, f32) {
        let (cols, rows) = (self.cols, self.rows);
        let jx = (h >> 40) as f32 * (1.0 / (1u64 << 24) as f32);
        let jy = ((h >> 16) & 0xff_ffff) as f32 * (1.0 / (1u64 << 24) as f32);
        (((k % cols) as f32 + jx) / cols as f32, ((k / cols) as f32 + jy) / rows as f32)
    }
}

/// Salt of the lens samples' hashes ("lens" "salt"), so they are independent of the pixel
/// samples' (the GPU's camera uniform carries the seed already salted).
pub const LENS_SALT: u64 = 0x6c65_6e73_7361_6c74;

/// SplitMix64 finaliser: a cheap, well-mixed hash.
#[inline]
fn hash64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_are_stratified_and_deterministic() {
        let spp = 9;
        let mut strata = std::collections::HashSet::new();
        for s in 0..spp {
            let (u, v) = sample_offset(3, 4, s, spp, 1);
            assert!((0.0..1.0).contains(&u) && (0.0..1.0).contains(&v));
            strata.insert(((u * 3.0) as u32, (v * 3.0) as u32));
            assert_eq!(sample_offset(3, 4, s, spp, 1), (u, v));
        }
        assert_eq!(strata.len(), 9);
        assert_eq!(sample_offset(0, 0, 0, 1, 7), (0.5, 0.5));
        assert_ne!(sample_offset(3, 4, 0, spp, 1), sample_offset(3, 4, 0, spp, 2));
    }

    #[test]
    fn settings_refuse_zero_and_absurd_sizes() {
        let ok = RenderSettings::default();
        assert!(ok.validate().is_ok());
        assert!(RenderSettings { width: 0, ..ok }.validate().is_err());
        assert!(RenderSettings { width: 100_000, height: 100_000, ..ok }.validate().is_err());
        assert!(RenderSettings { spp: 0, ..ok }.validate().is_err());
    }

    #[test]
    fn thread_times_split_the_wall_time_in_proportion() {
        let s = TraceShadeSplit::from_thread_times(30.0, 10.0, 50.0);
        assert_eq!((s.trace_ms, s.shade_ms), (5.0, 25.0));
        assert_eq!((s.trace_thread_ms, s.shade_thread_ms), (Some(10.0), Some(50.0)));
        let none = TraceShadeSplit::from_thread_times(3.0, 0.0, 0.0);
        assert_eq!((none.trace_ms, none.shade_ms), (0.0, 0.0));
        let both = TraceShadeSplit::add(Some(s), Some(s)).unwrap();
        assert_eq!((both.trace_ms, both.trace_thread_ms), (10.0, Some(20.0)));
        assert_eq!(TraceShadeSplit::add(Some(s), None), None);
        let gpu = TraceShadeSplit { trace_ms: 1.0, shade_ms: 2.0, ..Default::default() };
        assert_eq!(TraceShadeSplit::add(Some(gpu), Some(gpu)).unwrap().trace_thread_ms, None);
    }
}
