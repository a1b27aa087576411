//! Adaptive supersampling (`--adaptive THRESHOLD`), after Whitted: a few stratified samples in
//! every pixel first, then many more only where neighbouring pixels disagree. Both tracers
//! implement the two passes ([`SampleRenderer`]), so the CPU and the GPU refine the same way.

use glam::Vec3;

use super::{CpuTracer, RenderOutput, RenderSettings};
use crate::camera::CameraFrame;
use crate::error::{Error, Result};

/// The two passes a tracer provides for adaptive supersampling.
pub trait SampleRenderer {
    /// A whole image at `settings` (AOVs from the centre ray, as a plain render).
    /// `on_tile(pixels)` is called as each tile finishes.
    fn render_all(
        &mut self,
        frame: &CameraFrame,
        settings: &RenderSettings,
        on_tile: &(dyn Fn(u64) + Sync),
    ) -> Result<RenderOutput>;
    /// `settings.spp` samples in the pixels where `mask` is true, color only, others black.
    fn render_masked(
        &mut self,
        frame: &CameraFrame,
        settings: &RenderSettings,
        mask: &[bool],
        on_tile: &(dyn Fn(u64) + Sync),
    ) -> Result<RenderOutput>;
}

impl SampleRenderer for &CpuTracer<'_> {
    fn render_all(
        &mut self,
        frame: &CameraFrame,
        settings: &RenderSettings,
        on_tile: &(dyn Fn(u64) + Sync),
    ) -> Result<RenderOutput> {
        Ok(CpuTracer::render(self, frame, settings, on_tile))
    }

    fn render_masked(
        &mut self,
        frame: &CameraFrame,
        settings: &RenderSettings,
        mask: &[bool],
        on_tile: &(dyn Fn(u64) + Sync),
    ) -> Result<RenderOutput> {
        Ok(CpuTracer::render_masked(self, frame, settings, mask, on_tile))
    }
}

/// What the adaptive render did.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct AdaptiveReport {
    /// The threshold on neighbouring pixels' difference.
    pub threshold: f32,
    /// Samples every pixel got first.
    pub first_spp: u32,
    /// Samples added to each refined pixel.
    pub refine_spp: u32,
    /// Pixels refined.
    pub refined_pixels: u64,
    /// Samples taken in all (both passes), against `pixels x (first_spp + refine_spp)` uniform.
    pub samples: u64,
}

/// The pixels of work [`render_with_progress`] reports in all: both passes cover the image.
pub fn progress_total(width: u32, height: u32) -> u64 {
    2 * width as u64 * height as u64
}

/// Samples of the first pass for a budget of `spp`: a quarter, at least 2.
pub fn first_pass_spp(spp: u32) -> u32 {
    (spp / 4).max(2)
}

/// Seed of the refinement samples: another stratified pattern than the first pass's.
fn refine_seed(seed: u64) -> u64 {
    seed ^ 0xada9_7ada_9700_0001
}

/// The pixels to refine: those whose color differs from a 4-neighbour's by more than
/// `threshold` in some channel of the Reinhard-mapped color `c / (1 + c)` (so the bright edge
/// of an emitter, 8 against 17 in linear terms, still counts, while the mapped range stays
/// [0, 1)). Both pixels of a disagreeing pair are marked.
pub fn refine_mask(color: &[Vec3], width: u32, height: u32, threshold: f32) -> Vec<bool> {
    let (w, h) = (width as usize, height as usize);
    let c = |i: usize| {
        let v = color[i].max(Vec3::ZERO);
        v / (Vec3::ONE + v)
    };
    let mut mask = vec![false; w * h];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            for j in [(x + 1 < w).then(|| i + 1), (y + 1 < h).then(|| i + w)].into_iter().flatten() {
                if (c(i) - c(j)).abs().max_element() > threshold {
                    mask[i] = true;
                    mask[j] = true;
                }
            }
        }
    }
    mask
}

/// Checks an adaptive request before any work: a budget of at least 4 samples, a threshold
/// that is a number >= 0.
pub fn validate(spp: u32, threshold: f32) -> Result<()> {
    if spp < 4 {
        return Err(Error::InvalidSetting(format!(
            "--adaptive needs --spp 4 or more (the most samples a pixel gets), not {spp}"
        )));
    }
    if !(threshold >= 0.0 && threshold.is_finite()) {
        return Err(Error::InvalidSetting(format!("--adaptive threshold must be a number >= 0, not {threshold}")));
    }
    Ok(())
}

/// Renders `settings` adaptively: `first_pass_spp(spp)` samples everywhere, then `spp` more
/// (another stratified pattern) in every pixel [`refine_mask`] marks, averaged with the first.
pub fn render(
    tracer: &mut impl SampleRenderer,
    frame: &CameraFrame,
    settings: &RenderSettings,
    threshold: f32,
) -> Result<(RenderOutput, AdaptiveReport)> {
    render_with_progress(tracer, frame, settings, threshold, &|_| {})
}

/// [`render`] reporting progress: `on_tile(pixels)` adds up to [`progress_total`] pixels, the
/// first pass's as its tiles finish, then the refinement pass's (the pixels it had nothing to
/// refine in counted when it ends).
pub fn render_with_progress(
    tracer: &mut impl SampleRenderer,
    frame: &CameraFrame,
    settings: &RenderSettings,
    threshold: f32,
    on_tile: &(dyn Fn(u64) + Sync),
) -> Result<(RenderOutput, AdaptiveReport)> {
    validate(settings.spp, threshold)?;
    let pixels = settings.area().pixels();
    let first_spp = first_pass_spp(settings.spp);
    let mut out = tracer.render_all(frame, &RenderSettings { spp: first_spp, ..*settings }, on_tile)?;
    let mask = refine_mask(&out.color, out.width, out.height, threshold);
    let refined = mask.iter().filter(|&&m| m).count() as u64;
    let refine = RenderSettings { seed: refine_seed(settings.seed), ..*settings };
    let reported = std::sync::atomic::AtomicU64::new(0);
    let second_pass = |done: u64| {
        let before = reported.fetch_add(done, std::sync::atomic::Ordering::Relaxed);
        on_tile(done.min(pixels.saturating_sub(before)));
    };
    if refined > 0 {
        let more = tracer.render_masked(frame, &refine, &mask, &second_pass)?;
        let (a, b) = (first_spp as f32, settings.spp as f32);
        for ((c, m), extra) in out.color.iter_mut().zip(&mask).zip(&more.color) {
            if *m {
                *c = (*c * a + *extra * b) / (a + b);
            }
        }
        out.add_work(&more);
    }
    on_tile(pixels.saturating_sub(reported.load(std::sync::atomic::Ordering::Relaxed)));
    let report = AdaptiveReport {
        threshold,
        first_spp,
        refine_spp: settings.spp,
        refined_pixels: refined,
        samples: pixels * first_spp as u64 + refined * settings.spp as u64,
    };
    Ok((out, report))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_edge_marks_the_pixels_on_both_sides_only() {
        // 4x3: left half black, right half white (0.5 once mapped).
        let color: Vec<Vec3> = (0..12).map(|i| if i % 4 < 2 { Vec3::ZERO } else { Vec3::ONE }).collect();
        let mask = refine_mask(&color, 4, 3, 0.1);
        let marked: Vec<usize> = (0..12).filter(|&i| mask[i]).map(|i| i % 4).collect();
        assert_eq!(marked, vec![1, 2, 1, 2, 1, 2]);
        assert!(refine_mask(&color, 4, 3, 0.5).iter().all(|&m| !m), "a threshold of 0.5 refines nothing");
    }

    #[test]
    fn bright_differences_count_in_mapped_terms() {
        // 8 against 17: 0.889 against 0.944 once mapped.
        let color = vec![Vec3::splat(8.0), Vec3::splat(17.0)];
        assert_eq!(refine_mask(&color, 2, 1, 0.05), vec![true, true]);
        assert_eq!(refine_mask(&color, 2, 1, 0.06), vec![false, false]);
    }
}
