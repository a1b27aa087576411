//! Tiles of a large image as independent, idempotent jobs (`--tile i/n`): tile `i` of `n` is a
//! strip of the image's rows, `[i * h / n, (i + 1) * h / n)`, rendered with the whole image's
//! camera, rays and sample hashes, so its pixels are exactly the whole render's. Each tile's
//! file goes through a temporary name and a rename, like every output; [`stitch`] stacks the
//! strips back into the image (`gridtrace stitch`), byte for byte what one render writes.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::output::{self, Format};
use crate::render::Region;

/// Strip `index` (from 0) of `count` strips of rows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tile {
    /// Which strip, from 0.
    pub index: u32,
    /// How many strips the image is cut into.
    pub count: u32,
}

impl Tile {
    /// Parses `I/N`: strip I (from 0) of N.
    pub fn parse(text: &str) -> Result<Tile> {
        let bad = || Error::InvalidSetting(format!("--tile {text:?} must be I/N with whole numbers 0 <= I < N"));
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let (index, count) = (i.trim().parse::<u32>().map_err(|_| bad())?, n.trim().parse::<u32>().map_err(|_| bad())?);
        if index >= count {
            return Err(bad());
        }
        Ok(Tile { index, count })
    }

    /// The tile's rows of a `width` x `height` image; an error when there are more tiles than
    /// rows (a tile would be empty).
    pub fn region(&self, width: u32, height: u32) -> Result<Region> {
        if self.count > height {
            return Err(Error::InvalidSetting(format!(
                "--tile {}/{}: the image has only {height} rows, fewer than the tiles",
                self.index, self.count
            )));
        }
        let edge = |i: u32| (i as u64 * height as u64 / self.count as u64) as u32;
        Ok(Region::rows(width, edge(self.index), edge(self.index + 1)))
    }
}

/// One image file's pixels, as it is stored: 8-bit sRGB (PNG) or linear floats (PFM, 1 or 3
/// channels), top row first.
enum Pixels {
    Srgb8(Vec<u8>),
    Float { channels: usize, values: Vec<f32> },
}

/// Reads a tile written by `gridtrace render --tile`: its size and pixels.
fn read_tile(path: &Path) -> Result<(u32, u32, Pixels)> {
    let format = Format::from_path(path, &[Format::Png, Format::Pfm])?;
    if format == Format::Pfm {
        let (w, h, channels, values) = output::read_pfm(path)?;
        return Ok((w, h, Pixels::Float { channels, values }));
    }
    let image = image::open(path).map_err(|e| Error::InvalidSetting(format!("{}: {e}", path.display())))?;
    let rgb = match image {
        image::DynamicImage::ImageRgb8(rgb) => rgb,
        _ => {
            return Err(Error::InvalidSetting(format!("{}: not an 8-bit RGB PNG as gridtrace writes", path.display())))
        }
    };
    Ok((rgb.width(), rgb.height(), Pixels::Srgb8(rgb.into_raw())))
}

/// Stacks tiles (strips of rows, top strip first) into one image at `output`: all of one
/// format and width, written through a temporary file and a rename. PNG tiles are copied as
/// their 8-bit values, PFM tiles as their floats, so the result is what one render writes.
pub fn stitch(tiles: &[PathBuf], output: &Path) -> Result<()> {
    let first = tiles.first().ok_or_else(|| Error::InvalidSetting("stitch needs at least one tile".into()))?;
    let format = Format::from_path(first, &[Format::Png, Format::Pfm])?;
    if Format::from_path(output, &[Format::Png, Format::Pfm])? != format {
        return Err(Error::InvalidSetting(format!(
            "{}: the stitched image must have its tiles' format ({})",
            output.display(),
            first.display()
        )));
    }
    output::check_writable(output)?;
    let (mut width, mut height) = (0u32, 0u64);
    let (mut bytes, mut floats, mut channels) = (Vec::new(), Vec::new(), 0usize);
    for (i, path) in tiles.iter().enumerate() {
        if Format::from_path(path, &[Format::Png, Format::Pfm])? != format {
            return Err(Error::InvalidSetting(format!("{}: not the format of {}", path.display(), first.display())));
        }
        let (w, h, pixels) = read_tile(path)?;
        if i > 0 && w != width {
            return Err(Error::InvalidSetting(format!(
                "{} is {w} pixels wide, {} is {width}: tiles are strips of one image",
                path.display(),
                first.display()
            )));
        }
        width = w;
        height += h as u64;
        match pixels {
            Pixels::Srgb8(b) => bytes.extend_from_slice(&b),
            Pixels::Float { channels: c, values } => {
                if i > 0 && c != channels {
                    return Err(Error::InvalidSetting(format!(
                        "{} has {c} channel(s), {} has {channels}",
                        path.display(),
                        first.display()
                    )));
                }
                channels = c;
                floats.extend_from_slice(&values);
            }
        }
    }
    if width as u64 * height > crate::render::MAX_PIXELS {
        return Err(Error::InvalidSetting(format!(
            "the stitched image would be {width}x{height}, more than {} pixels",
            crate::render::MAX_PIXELS
        )));
    }
    let height = height as u32;
    match (format, channels) {
        (Format::Png, _) => output::write_srgb8(output, width, height, &bytes),
        (_, 3) => {
            let rgb: Vec<glam::Vec3> = floats.chunks_exact(3).map(glam::Vec3::from_slice).collect();
            output::write_rgb(output, width, height, &rgb)
        }
        _ => output::write_gray(output, width, height, &floats, "Y"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiles_cover_the_rows_once_in_order() {
        for (height, count) in [(7u32, 3u32), (768, 8), (5, 5), (1, 1), (1000, 7)] {
            let mut next = 0;
            for index in 0..count {
                let r = Tile { index, count }.region(64, height).unwrap();
                assert_eq!((r.x0, r.width, r.y0), (0, 64, next), "{index}/{count} of {height} rows");
                assert!(r.height >= height / count && r.height <= height.div_ceil(count));
                next += r.height;
            }
            assert_eq!(next, height);
        }
    }

    #[test]
    fn bad_tiles_are_one_line_errors() {
        for text in ["3/3", "1", "a/2", "-1/2", "1/0", "2/1"] {
            let e = Tile::parse(text).unwrap_err().to_string();
            assert!(e.contains("must be I/N") && !e.contains('\n'), "{text}: {e}");
        }
        assert_eq!(Tile::parse(" 2 / 5 ").unwrap(), Tile { index: 2, count: 5 });
        let e = Tile { index: 0, count: 9 }.region(10, 8).unwrap_err().to_string();
        assert!(e.contains("only 8 rows"), "{e}");
    }
}
