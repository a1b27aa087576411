//! Image error metrics for speed-against-error reports: RMSE and PSNR in linear color, and
//! NVIDIA's FLIP (the perceptual metric wgpu's own image tests use) on the sRGB images.

use std::path::Path;

use glam::Vec3;
use serde::Serialize;

use gridtrace::error::{Error, Result};
use gridtrace::output::{read_pfm, to_srgb8};

/// How far a test image is from a reference.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Comparison {
    /// Root mean square error over all channels, linear color.
    pub rmse: f64,
    /// Peak signal-to-noise ratio in dB for a peak of 1.0 (linear); infinite for equal images.
    pub psnr_db: f64,
    /// Mean FLIP error (0 = identical, 1 = maximal), on the 8-bit sRGB images.
    pub flip: f64,
    /// Largest absolute channel difference, linear.
    pub max_abs: f64,
}

/// Reads an image as linear RGB: PNG is decoded from sRGB, EXR and PFM are linear already
/// (one-channel PFM files are replicated to gray).
pub fn read_linear(path: &Path) -> Result<(u32, u32, Vec<Vec3>)> {
    let bad = |m: String| Error::InvalidSetting(format!("{}: {m}", path.display()));
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    match ext.as_str() {
        "pfm" => {
            let (w, h, c, v) = read_pfm(path)?;
            let px = v.chunks_exact(c).map(|p| if c == 3 { Vec3::new(p[0], p[1], p[2]) } else { Vec3::splat(p[0]) });
            Ok((w, h, px.collect()))
        }
        "png" | "exr" => {
            let img = image::open(path).map_err(|e| bad(e.to_string()))?;
            let (w, h) = (img.width(), img.height());
            let px: Vec<Vec3> = if ext == "png" {
                img.to_rgb8().pixels().map(|p| Vec3::from(p.0.map(|c| srgb_to_linear(c as f32 / 255.0)))).collect()
            } else {
                img.to_rgb32f().pixels().map(|p| Vec3::from(p.0)).collect()
            };
            Ok((w, h, px))
        }
        _ => Err(bad("unsupported image type (use .png, .exr or .pfm)".into())),
    }
}

/// sRGB transfer function inverse.
pub fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.040_45 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Compares `test` against `reference` (same size, linear RGB, row-major).
pub fn compare(width: u32, height: u32, reference: &[Vec3], test: &[Vec3]) -> Result<Comparison> {
    let n = width as usize * height as usize;
    if reference.len() != n || test.len() != n || n == 0 {
        return Err(Error::InvalidSetting("images to compare must be non-empty and the same size".into()));
    }
    let (mut sq, mut max_abs) = (0.0f64, 0.0f64);
    for (a, b) in reference.iter().zip(test) {
        for c in 0..3 {
            let d = (a[c] - b[c]) as f64;
            sq += d * d;
            max_abs = max_abs.max(d.abs());
        }
    }
    let rmse = (sq / (3 * n) as f64).sqrt();
    let psnr_db = if rmse == 0.0 { f64::INFINITY } else { 20.0 * (1.0 / rmse).log10() };
    let flip_map = flip_errors(width, height, reference, test);
    let flip = flip_map.iter().map(|&e| e as f64).sum::<f64>() / n as f64;
    Ok(Comparison { rmse, psnr_db, flip, max_abs })
}

/// Per-pixel FLIP errors in [0, 1].
pub fn flip_errors(width: u32, height: u32, reference: &[Vec3], test: &[Vec3]) -> Vec<f32> {
    let a = nv_flip::FlipImageRgb8::with_data(width, height, &to_srgb8(reference));
    let b = nv_flip::FlipImageRgb8::with_data(width, height, &to_srgb8(test));
    nv_flip::flip(a, b, nv_flip::DEFAULT_PIXELS_PER_DEGREE).to_vec()
}

/// The FLIP error map colored with the magma palette (8-bit RGB), for a difference image.
pub fn flip_error_image(width: u32, height: u32, reference: &[Vec3], test: &[Vec3]) -> Vec<u8> {
    let errors = flip_errors(width, height, reference, test);
    let map = nv_flip::FlipImageFloat::with_data(width, height, &errors);
    map.apply_color_lut(&nv_flip::magma_lut()).to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_images_have_zero_error_and_noise_has_some() {
        let a: Vec<Vec3> = (0..64 * 64).map(|i| Vec3::splat((i % 64) as f32 / 64.0)).collect();
        let same = compare(64, 64, &a, &a).unwrap();
        assert_eq!((same.rmse, same.flip, same.max_abs), (0.0, 0.0, 0.0));
        assert!(same.psnr_db.is_infinite());
        let b: Vec<Vec3> =
            a.iter().enumerate().map(|(i, p)| *p + Vec3::splat(if i % 7 == 0 { 0.2 } else { 0.0 })).collect();
        let c = compare(64, 64, &a, &b).unwrap();
        assert!(c.rmse > 0.01 && c.psnr_db < 40.0 && c.flip > 0.0 && (c.max_abs - 0.2).abs() < 1e-6, "{c:?}");
        assert!(compare(64, 32, &a, &b).is_err());
    }
}
