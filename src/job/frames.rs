//! Frames of an animation as independent, idempotent jobs (`--frames A..B`): frame `f` is the
//! scene posed at `f / fps` seconds (the shutter, if any, opening there), written to the output
//! pattern with its number in place of the `#` run. Every file goes through a temporary name
//! and a rename (`output::Staged`), so a frame is on disk complete or not at all: a task killed
//! mid-frame and run again loses nothing and duplicates nothing.

use std::path::{Path, PathBuf};

use super::{Outputs, RenderJob};
use crate::error::{Error, Result};

/// Most frames one range may hold.
pub const MAX_FRAMES: u32 = 1_000_000;

/// An inclusive range of frame numbers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameRange {
    /// The first frame.
    pub first: u32,
    /// The last frame (included).
    pub last: u32,
}

impl FrameRange {
    /// Parses `A..B` (both included, A at most B).
    pub fn parse(text: &str) -> Result<FrameRange> {
        let bad = || Error::InvalidSetting(format!("--frames {text:?} must be A..B with whole numbers A <= B"));
        let (a, b) = text.split_once("..").ok_or_else(bad)?;
        let (first, last) = (a.trim().parse::<u32>().map_err(|_| bad())?, b.trim().parse::<u32>().map_err(|_| bad())?);
        if first > last {
            return Err(bad());
        }
        if last - first >= MAX_FRAMES {
            return Err(Error::InvalidSetting(format!("--frames {text} holds more than {MAX_FRAMES} frames")));
        }
        Ok(FrameRange { first, last })
    }

    /// The frame numbers, in order.
    pub fn iter(&self) -> impl Iterator<Item = u32> {
        self.first..=self.last
    }
}

/// `pattern` with its last run of `#` replaced by `frame`, zero-padded to the run's length
/// (`out_####.png`, frame 7: `out_0007.png`); an error when the file name has no `#`.
pub fn frame_path(pattern: &Path, frame: u32) -> Result<PathBuf> {
    let name = pattern.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let end = name.rfind('#').ok_or_else(|| {
        Error::InvalidSetting(format!(
            "with --frames, output {} needs a run of '#' in its file name for the frame number (e.g. frame_####.png)",
            pattern.display()
        ))
    })? + 1;
    let start = name[..end].trim_end_matches('#').len();
    let numbered = format!("{}{:0width$}{}", &name[..start], frame, &name[end..], width = end - start);
    Ok(pattern.with_file_name(numbered))
}

/// The job of frame `frame` of `base` at `fps` frames per second: posed at `frame / fps`
/// seconds, its outputs numbered. `base` must not set a time of its own.
pub fn frame_job(base: &RenderJob, frame: u32, fps: f32) -> Result<RenderJob> {
    if !(fps > 0.0 && fps.is_finite()) {
        return Err(Error::InvalidSetting(format!("--fps {fps} must be a positive number")));
    }
    if base.settings.load.time.is_some() {
        return Err(Error::InvalidSetting("--frames sets each frame's time: leave out --time".into()));
    }
    let mut job = base.clone();
    job.settings.load.time = Some((f64::from(frame) / f64::from(fps)) as f32);
    job.outputs = match &base.outputs {
        Some(o) => Some(Outputs {
            image: frame_path(&o.image, frame)?,
            aovs: o.aovs.iter().map(|(kind, p)| Ok((*kind, frame_path(p, frame)?))).collect::<Result<_>>()?,
            exposure: o.exposure,
        }),
        None => None,
    };
    Ok(job)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_parse_inclusive_and_refuse_the_rest() {
        assert_eq!(FrameRange::parse("3..5").unwrap().iter().collect::<Vec<_>>(), vec![3, 4, 5]);
        assert_eq!(FrameRange::parse("7..7").unwrap().iter().count(), 1);
        for bad in ["5..3", "a..b", "3", "-1..2", "1...2", ""] {
            assert!(FrameRange::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn the_last_run_of_hashes_takes_the_padded_frame_number() {
        let p = |s: &str, f| frame_path(Path::new(s), f).unwrap().to_string_lossy().into_owned();
        assert_eq!(p("out/frame_####.png", 7), "out/frame_0007.png");
        assert_eq!(p("a#b_##.exr", 123), "a#b_123.exr");
        assert_eq!(p("f#.png", 12), "f12.png");
        assert!(frame_path(Path::new("dir#/frame.png"), 1).is_err(), "the number goes in the file name");
    }
}
