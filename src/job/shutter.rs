//! Motion blur (`--shutter`): temporal samples as the seed lecture's cost model counts them.
//! The shutter opens at `--time` and stays open `--shutter` seconds; it is cut into
//! `--shutter-samples` strata with one instant in each, jittered by a hash of the seed and the
//! stratum (decided on the host, so the same on every backend). Each instant is a scene posed
//! at that time with its own acceleration structure (rebuilt per time sample: a grid builds in
//! tens of milliseconds, and a structure over the shutter's swept bounds would make every ray
//! pay for the motion), rendered with its share of the camera samples under its own seed; the
//! image is their average, weighted by those shares. The camera the scene lacks and the light
//! it lacks are decided once, at the first instant, so that only the scene moves.

use super::prepare::Checked;
use super::{Event, JobSettings, Prepared};
use crate::error::{Error, Result};
use crate::render::area_lights::{hash32, uniform};
use crate::render::RenderOutput;

/// Most time samples one render may take.
pub const MAX_SHUTTER_SAMPLES: u32 = 256;

/// The default count of time samples for `spp` camera samples: two camera samples per
/// instant (so each instant's pixels are still jittered), at most 16 instants.
pub fn default_samples(spp: u32) -> u32 {
    (spp / 2).clamp(1, 16)
}

/// The time samples `job` asks for at `spp` camera samples: `--shutter-samples`, or the
/// default.
pub fn sample_count(job: &JobSettings, spp: u32) -> u32 {
    job.shutter_samples.unwrap_or_else(|| default_samples(spp))
}

/// The instants of a shutter opening at `open` for `shutter` seconds, in `count` strata: one
/// instant per stratum, at a hashed offset within it.
pub fn times(open: f32, shutter: f32, count: u32, seed: u64) -> Vec<f32> {
    let key = hash32(seed as u32 ^ hash32((seed >> 32) as u32 ^ 0x5487_7e25));
    (0..count)
        .map(|k| {
            let u = uniform(key, k, 0);
            (f64::from(open) + f64::from(shutter) * ((f64::from(k) + f64::from(u)) / f64::from(count))) as f32
        })
        .collect()
}

/// Camera samples of time sample `k` of `count`: `spp` split as evenly as possible, the first
/// ones taking one more.
pub fn samples_of(spp: u32, count: u32, k: u32) -> u32 {
    spp / count + u32::from(k < spp % count)
}

/// The seed of time sample `k`: the job's own for the first, so that one time sample renders
/// what `--time` alone would at that instant.
pub fn seed_of(seed: u64, k: u32) -> u64 {
    if k == 0 {
        seed
    } else {
        seed ^ (u64::from(hash32(k ^ 0x9e37_79b9)) << 32 | u64::from(hash32(k)))
    }
}

/// Checks the shutter settings: a finite, non-negative shutter; a sample count from 1 to
/// [`MAX_SHUTTER_SAMPLES`] and at most the camera samples; no adaptive sampling with it.
pub(super) fn check(job: &JobSettings, spp: u32) -> Result<()> {
    if !(job.shutter >= 0.0 && job.shutter.is_finite()) {
        return Err(Error::InvalidSetting(format!(
            "--shutter {} must be a finite, non-negative number of seconds",
            job.shutter
        )));
    }
    if job.shutter == 0.0 {
        if job.shutter_samples.is_some() {
            return Err(Error::InvalidSetting("--shutter-samples needs --shutter".into()));
        }
        return Ok(());
    }
    let count = sample_count(job, spp);
    if count == 0 || count > MAX_SHUTTER_SAMPLES {
        return Err(Error::InvalidSetting(format!(
            "--shutter-samples {count} must be between 1 and {MAX_SHUTTER_SAMPLES}"
        )));
    }
    if count > spp {
        return Err(Error::InvalidSetting(format!(
            "--shutter-samples {count} needs at least as many camera samples (--spp {spp})"
        )));
    }
    if job.adaptive.is_some() {
        return Err(Error::InvalidSetting("--shutter does not combine with --adaptive".into()));
    }
    Ok(())
}

/// What the shutter's time samples took, for `--stats` (docs/stats.md, `temporal`).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct TemporalStats {
    /// Seconds the shutter stays open, from `opens_at`.
    pub shutter: f32,
    /// The shutter's opening (`--time`, 0 without it).
    pub opens_at: f32,
    /// The instant of each time sample, in order.
    pub times: Vec<f32>,
    /// Camera samples rendered at each instant.
    pub samples: Vec<u32>,
    /// Milliseconds spent reading and posing the scene for each instant.
    pub load_ms: Vec<f64>,
    /// Milliseconds spent building each instant's acceleration structure: the build is part of
    /// every moving frame.
    pub build_ms: Vec<f64>,
    /// Milliseconds rendering each instant.
    pub render_ms: Vec<f64>,
}

/// Runs `render` once per time sample of `job`'s shutter and averages the images. `prepare`
/// loads and builds the scene for one job (posed at its `load.time`); `render` traces one
/// prepared instant. Returns the first instant's preparation (its AOVs are the image's), the
/// averaged image and the temporal stats.
pub(super) fn render<T>(
    job: &JobSettings,
    checked: Checked,
    on_event: &(dyn Fn(Event<'_>) + Sync),
    prepare: impl Fn(&JobSettings, Checked, &(dyn Fn(Event<'_>) + Sync)) -> Result<Prepared>,
    mut render: impl FnMut(&Prepared, &JobSettings) -> Result<(RenderOutput, T)>,
) -> Result<(Prepared, RenderOutput, T, TemporalStats)> {
    let spp = checked.settings.spp;
    let count = sample_count(job, spp);
    let opens_at = job.load.time.unwrap_or(0.0);
    let instants = times(opens_at, job.shutter, count, job.seed);
    let mut stats = TemporalStats { shutter: job.shutter, opens_at, times: instants.clone(), ..Default::default() };
    // Warnings and notes of the first instant only: the others would repeat them.
    let quiet = |e: Event<'_>| {
        if !matches!(e, Event::Warning(_) | Event::Note(_)) {
            on_event(e)
        }
    };
    let mut first: Option<(Prepared, RenderOutput, T)> = None;
    for (k, &t) in instants.iter().enumerate() {
        let k = k as u32;
        let samples = samples_of(spp, count, k);
        let mut settings = job.clone();
        settings.load.time = Some(t);
        settings.spp = samples;
        settings.seed = seed_of(job.seed, k);
        let mut instant_checked = checked;
        instant_checked.settings.spp = samples;
        instant_checked.settings.seed = settings.seed;
        let listener: &(dyn Fn(Event<'_>) + Sync) = if k == 0 { on_event } else { &quiet };
        let mut p = prepare(&settings, instant_checked, listener)?;
        if let Some((p0, _, _)) = &first {
            p.hold_still_from(p0);
        }
        stats.samples.push(samples);
        stats.load_ms.push(p.load_ms);
        stats.build_ms.push(p.structure.as_accel().build_ms());
        let (image, extra) = render(&p, &settings)?;
        stats.render_ms.push(image.render_ms);
        let weight = samples as f32 / spp as f32;
        match &mut first {
            None => {
                let mut image = image;
                for c in &mut image.color {
                    *c *= weight;
                }
                first = Some((p, image, extra));
            }
            Some((_, sum, _)) => add_weighted(sum, &image, weight),
        }
    }
    let (p, image, extra) = first.expect("at least one time sample");
    Ok((p, image, extra, stats))
}

/// Adds `weight` times `image`'s color to `sum`, and its counters and times.
pub fn add_weighted(sum: &mut RenderOutput, image: &RenderOutput, weight: f32) {
    for (s, c) in sum.color.iter_mut().zip(&image.color) {
        *s += *c * weight;
    }
    sum.add_work(image);
}

impl Prepared {
    /// Keeps what the scene did not bring of its own as `first` decided it, moved into this
    /// instant's frame (a recentred scene's origin moves with it): the default camera and the
    /// default light.
    fn hold_still_from(&mut self, first: &Prepared) {
        let shift = (first.scene.origin - self.scene.origin).as_vec3();
        if first.default_camera {
            self.camera = first.camera;
            self.camera.eye += shift;
            self.camera.target += shift;
            // The lens too: its focus was found at the first instant.
            self.frame = first.frame;
            self.frame.eye += shift;
        }
        if first.default_light {
            if let (Some(mine), Some(theirs)) = (self.scene.lights.last_mut(), first.scene.lights.last()) {
                *mine = *theirs;
                mine.position += shift;
            }
        }
    }
}
