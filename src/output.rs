//! Image files: PNG (8-bit sRGB), EXR (linear float), PFM; single-channel AOVs as PFM or EXR.
//! Every file is written to a temporary name beside the target and renamed into place, so a
//! failed write never leaves a partial file.

use std::io::Write;
use std::path::{Path, PathBuf};

use glam::Vec3;

use crate::error::{Error, Result};

/// Output formats, chosen by file extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// 8-bit sRGB PNG.
    Png,
    /// OpenEXR, 32-bit float, linear.
    Exr,
    /// Portable float map, linear.
    Pfm,
}

impl Format {
    /// The format for `path`'s extension, or an error naming the accepted ones.
    pub fn from_path(path: &Path, allowed: &[Format]) -> Result<Format> {
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
        let format = match ext.as_str() {
            "png" => Some(Format::Png),
            "exr" => Some(Format::Exr),
            "pfm" => Some(Format::Pfm),
            _ => None,
        };
        match format {
            Some(f) if allowed.contains(&f) => Ok(f),
            _ => {
                let names: Vec<&str> = allowed.iter().map(|f| f.extension()).collect();
                Err(Error::InvalidSetting(format!(
                    "{}: unsupported output extension (use .{})",
                    path.display(),
                    names.join(", .")
                )))
            }
        }
    }

    fn extension(self) -> &'static str {
        match self {
            Format::Png => "png",
            Format::Exr => "exr",
            Format::Pfm => "pfm",
        }
    }
}

/// Linear to sRGB transfer function, input clamped to [0, 1].
pub fn linear_to_srgb(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    }
}

/// 8-bit sRGB bytes (RGB, row-major, top row first) of a linear image.
pub fn to_srgb8(pixels: &[Vec3]) -> Vec<u8> {
    pixels.iter().flat_map(|p| p.to_array().map(|c| (linear_to_srgb(c) * 255.0 + 0.5) as u8)).collect()
}

/// Checks that `path` can be created before any rendering starts: its directory exists, it is
/// not a directory, and a file can be created beside it (a probe, removed at once).
pub fn check_writable(path: &Path) -> Result<()> {
    let dir = parent_dir(path);
    if !dir.is_dir() {
        return Err(Error::Output {
            path: path.to_owned(),
            message: format!("directory {} does not exist", dir.display()),
        });
    }
    if path.is_dir() {
        return Err(Error::Output { path: path.to_owned(), message: "is a directory".into() });
    }
    let probe = temporary_path(path, "probe");
    match std::fs::OpenOptions::new().write(true).create_new(true).open(&probe) {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
            Ok(())
        }
        Err(e) => Err(Error::Output {
            path: path.to_owned(),
            message: format!("cannot create files in {}: {e}", dir.display()),
        }),
    }
}

/// Refuses a command that names one file twice (say `-o x.exr --aov depth=x.exr`): one output
/// would silently replace the other. Paths are compared by their directory's canonical form.
pub fn check_distinct<'a>(paths: impl IntoIterator<Item = &'a PathBuf>) -> Result<()> {
    let mut seen = std::collections::HashSet::new();
    for path in paths {
        let dir = parent_dir(path);
        let key = dir.canonicalize().unwrap_or(dir).join(path.file_name().unwrap_or_default());
        if !seen.insert(key) {
            return Err(Error::Output { path: path.clone(), message: "is named as more than one output".into() });
        }
    }
    Ok(())
}

/// A hidden name beside `path` for a file on its way there.
fn temporary_path(path: &Path, kind: &str) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    parent_dir(path).join(format!(".{name}.{}.{kind}", std::process::id()))
}

fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_owned(),
        _ => PathBuf::from("."),
    }
}

/// An output written in full under a temporary name beside its destination. [`Staged::commit`]
/// renames it into place; dropped uncommitted, it is removed. A command with several outputs
/// stages them all before committing any, so a failure leaves none of them half-done.
#[must_use = "a staged output is removed unless committed"]
pub struct Staged {
    tmp: PathBuf,
    path: PathBuf,
    committed: bool,
}

impl Staged {
    /// Moves the finished file to its destination.
    pub fn commit(mut self) -> Result<()> {
        std::fs::rename(&self.tmp, &self.path)
            .map_err(|e| Error::Output { path: self.path.clone(), message: e.to_string() })?;
        self.committed = true;
        Ok(())
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes `path`'s content to its temporary file.
fn stage(path: &Path, write: impl FnOnce(&Path) -> std::result::Result<(), String>) -> Result<Staged> {
    let staged = Staged { tmp: temporary_path(path, "tmp"), path: path.to_owned(), committed: false };
    write(&staged.tmp).map_err(|message| Error::Output { path: path.to_owned(), message })?;
    Ok(staged)
}

/// Writes through a temporary file in the same directory, renamed into place on success.
fn write_atomically(path: &Path, write: impl FnOnce(&Path) -> std::result::Result<(), String>) -> Result<()> {
    stage(path, write)?.commit()
}

fn check_size(path: &Path, width: u32, height: u32, len: usize) -> Result<()> {
    if width as usize * height as usize != len || len == 0 {
        return Err(Error::Output {
            path: path.to_owned(),
            message: format!("{len} pixels do not make a {width}x{height} image"),
        });
    }
    Ok(())
}

/// Writes a linear RGB image: PNG as 8-bit sRGB, EXR and PFM as linear floats.
pub fn write_rgb(path: &Path, width: u32, height: u32, pixels: &[Vec3]) -> Result<()> {
    stage_rgb(path, width, height, pixels)?.commit()
}

/// [`write_rgb`] up to the rename: the image, complete, under a temporary name.
pub fn stage_rgb(path: &Path, width: u32, height: u32, pixels: &[Vec3]) -> Result<Staged> {
    check_size(path, width, height, pixels.len())?;
    let format = Format::from_path(path, &[Format::Png, Format::Exr, Format::Pfm])?;
    stage(path, |tmp| match format {
        Format::Png => image::save_buffer_with_format(
            tmp,
            &to_srgb8(pixels),
            width,
            height,
            image::ColorType::Rgb8,
            image::ImageFormat::Png,
        )
        .map_err(|e| e.to_string()),
        Format::Exr => {
            let get = |x: usize, y: usize| {
                let p = pixels[y * width as usize + x];
                (p.x, p.y, p.z)
            };
            exr::prelude::write_rgb_file(tmp, width as usize, height as usize, get).map_err(|e| e.to_string())
        }
        Format::Pfm => write_pfm(tmp, width, height, 3, &|i, c| pixels[i][c]),
    })
}

/// Writes a text file (through a temporary file and a rename, like the images).
pub fn write_text(path: &Path, text: &str) -> Result<()> {
    write_atomically(path, |tmp| std::fs::write(tmp, text).map_err(|e| e.to_string()))
}

/// Writes 8-bit RGB bytes (already display-encoded) as a PNG.
pub fn write_srgb8(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<()> {
    check_size(path, width, height, rgb.len() / 3)?;
    Format::from_path(path, &[Format::Png])?;
    write_atomically(path, |tmp| {
        image::save_buffer_with_format(tmp, rgb, width, height, image::ColorType::Rgb8, image::ImageFormat::Png)
            .map_err(|e| e.to_string())
    })
}

/// Writes a one-channel float image (an AOV) as PFM or single-channel EXR named `channel`.
pub fn write_gray(path: &Path, width: u32, height: u32, values: &[f32], channel: &str) -> Result<()> {
    stage_gray(path, width, height, values, channel)?.commit()
}

/// [`write_gray`] up to the rename.
pub fn stage_gray(path: &Path, width: u32, height: u32, values: &[f32], channel: &str) -> Result<Staged> {
    check_size(path, width, height, values.len())?;
    let format = Format::from_path(path, &[Format::Pfm, Format::Exr])?;
    stage(path, |tmp| match format {
        Format::Pfm => write_pfm(tmp, width, height, 1, &|i, _| values[i]),
        _ => {
            use exr::prelude::*;
            let channel = AnyChannel::new(channel, FlatSamples::F32(values.to_vec()));
            let layer = Layer::new(
                (width as usize, height as usize),
                LayerAttributes::default(),
                Encoding::FAST_LOSSLESS,
                AnyChannels::sort(SmallVec::from_vec(vec![channel])),
            );
            Image::from_layer(layer).write().to_file(tmp).map_err(|e| e.to_string())
        }
    })
}

/// PFM: text header, then little-endian floats, bottom row first (the format's convention).
fn write_pfm(
    path: &Path,
    width: u32,
    height: u32,
    channels: usize,
    value: &dyn Fn(usize, usize) -> f32,
) -> std::result::Result<(), String> {
    let file = std::fs::File::create(path).map_err(|e| e.to_string())?;
    let mut out = std::io::BufWriter::new(file);
    let tag = if channels == 3 { "PF" } else { "Pf" };
    write!(out, "{tag}\n{width} {height}\n-1.0\n").map_err(|e| e.to_string())?;
    for y in (0..height as usize).rev() {
        for x in 0..width as usize {
            for c in 0..channels {
                out.write_all(&value(y * width as usize + x, c).to_le_bytes()).map_err(|e| e.to_string())?;
            }
        }
    }
    out.flush().map_err(|e| e.to_string())
}

/// Reads a PFM file back (for tests and comparisons): width, height, channels, values top row first.
pub fn read_pfm(path: &Path) -> Result<(u32, u32, usize, Vec<f32>)> {
    let bad = |m: &str| Error::InvalidSetting(format!("{}: {m}", path.display()));
    let bytes = std::fs::read(path).map_err(|e| bad(&e.to_string()))?;
    let mut fields = Vec::new();
    let mut pos = 0;
    while fields.len() < 4 {
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if start == pos {
            return Err(bad("truncated PFM header"));
        }
        fields.push(String::from_utf8_lossy(&bytes[start..pos]).into_owned());
    }
    pos += 1;
    let channels = match fields[0].as_str() {
        "PF" => 3,
        "Pf" => 1,
        _ => return Err(bad("not a PFM file")),
    };
    let w: u32 = fields[1].parse().map_err(|_| bad("bad width"))?;
    let h: u32 = fields[2].parse().map_err(|_| bad("bad height"))?;
    let n = w as usize * h as usize * channels;
    let data = bytes.get(pos..pos + 4 * n).ok_or_else(|| bad("truncated PFM data"))?;
    let raw: Vec<f32> = data.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    let row = w as usize * channels;
    let mut values = Vec::with_capacity(n);
    for y in (0..h as usize).rev() {
        values.extend_from_slice(&raw[y * row..(y + 1) * row]);
    }
    Ok((w, h, channels, values))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pfm_round_trips_with_top_row_first() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.pfm");
        let values = [1.0, 2.0, 3.0, f32::INFINITY, -1.0, 0.5];
        write_gray(&path, 3, 2, &values, "Z").unwrap();
        let (w, h, c, back) = read_pfm(&path).unwrap();
        assert_eq!((w, h, c), (3, 2, 1));
        assert_eq!(back, values);
    }

    #[test]
    fn srgb_endpoints_and_midtone() {
        assert_eq!(to_srgb8(&[Vec3::new(0.0, 1.0, 0.22)]), vec![0, 255, 129]);
    }

    #[test]
    fn failed_write_leaves_no_file() {
        let dir = tempfile::tempdir().unwrap();
        // The rename onto an existing directory fails after the temporary file was written.
        let path = dir.path().join("x.png");
        std::fs::create_dir(&path).unwrap();
        assert!(write_rgb(&path, 2, 2, &[Vec3::ZERO; 4]).is_err());
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, vec![std::ffi::OsString::from("x.png")]);
    }

    #[test]
    fn staged_outputs_appear_only_when_committed() {
        let dir = tempfile::tempdir().unwrap();
        let names = || {
            let mut n: Vec<String> =
                std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
            n.sort();
            n
        };
        let (a, b) = (dir.path().join("a.png"), dir.path().join("b.pfm"));
        let first = stage_rgb(&a, 2, 1, &[Vec3::ONE; 2]).unwrap();
        // The second output fails (wrong size): the first, staged but not committed, is removed.
        assert!(stage_gray(&b, 2, 1, &[0.0; 3], "Z").is_err());
        assert_eq!(names().len(), 1, "only the staged temporary file");
        drop(first);
        assert!(names().is_empty(), "{:?}", names());
        let (first, second) =
            (stage_rgb(&a, 2, 1, &[Vec3::ONE; 2]).unwrap(), stage_gray(&b, 2, 1, &[0.5; 2], "Z").unwrap());
        assert!(!a.exists() && !b.exists());
        first.commit().unwrap();
        second.commit().unwrap();
        assert_eq!(names(), ["a.png", "b.pfm"]);
        assert_eq!(read_pfm(&b).unwrap().3, [0.5, 0.5]);
    }

    #[test]
    fn one_path_named_twice_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a.exr");
        let same = dir.path().join(".").join("a.exr");
        assert!(check_distinct([&a, &dir.path().join("b.exr")]).is_ok());
        assert!(check_distinct([&a, &same]).is_err());
    }
}
