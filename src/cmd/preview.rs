//! `gesturegen preview …` (and the `preview` bin): the stick-figure viewer, or one frame of it
//! rendered to a PNG without a display.

use std::path::{Path, PathBuf};
use std::str::FromStr;

use anyhow::{Context, Result, bail};
use clap::Args;

use crate::output::{Overwrite, check_writable, write_bytes_atomic};

/// Arguments of `preview`.
#[derive(Debug, Args)]
pub struct PreviewArgs {
    /// BVH files to show, side by side (or overlaid with --overlay), played in sync by time.
    #[arg(required = true, value_name = "FILE.bvh")]
    pub files: Vec<PathBuf>,
    /// WAV to play along; drawn under the timeline as a waveform with speech marked.
    #[arg(long, value_name = "WAV")]
    pub audio: Option<PathBuf>,
    /// Render one frame to this PNG off-screen instead of opening a window (no display needed).
    #[arg(long, value_name = "OUT.png")]
    pub screenshot: Option<PathBuf>,
    /// The frame to render with --screenshot, counted at the first file's frame rate.
    #[arg(long, value_name = "N", requires = "screenshot", default_value_t = 0)]
    pub frame: usize,
    /// Render a time range to an animated GIF through ffmpeg (at most 30 fps).
    #[arg(long, value_name = "OUT.gif", conflicts_with_all = ["screenshot", "export_mp4"])]
    pub export_gif: Option<PathBuf>,
    /// Render a time range to an MP4 through ffmpeg, with the --audio track (at most 30 fps).
    #[arg(long, value_name = "OUT.mp4", conflicts_with = "screenshot")]
    pub export_mp4: Option<PathBuf>,
    /// Start of the exported range, seconds.
    #[arg(long, value_name = "SECONDS", default_value_t = 0.0)]
    pub from: f64,
    /// End of the exported range, seconds (default: the end of the timeline).
    #[arg(long, value_name = "SECONDS")]
    pub to: Option<f64>,
    /// Window size, or image size in pixels with --screenshot.
    #[arg(long, value_name = "WxH", default_value = "1280x720")]
    pub size: Size,
    /// Draw all motions in one view, on top of each other, instead of side by side.
    #[arg(long)]
    pub overlay: bool,
    /// Replace an existing --screenshot file.
    #[arg(long)]
    pub force: bool,
}

/// `WIDTHxHEIGHT` in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Size(pub [u32; 2]);

impl FromStr for Size {
    type Err = String;

    fn from_str(s: &str) -> Result<Size, String> {
        let bad = || format!("`{s}` is not a size like 1280x720 (each side 64 to 8192 pixels)");
        let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
        let side = |v: &str| {
            v.trim()
                .parse::<u32>()
                .ok()
                .filter(|v| (64..=8192).contains(v))
        };
        Ok(Size([side(w).ok_or_else(bad)?, side(h).ok_or_else(bad)?]))
    }
}

/// Open the viewer, or write the screenshot.
pub fn run(args: PreviewArgs) -> Result<()> {
    let options = viewer::ViewerOptions {
        files: args.files,
        audio: args.audio,
        layout: if args.overlay {
            viewer::Layout::Overlay
        } else {
            viewer::Layout::SideBySide
        },
        size: args.size.0,
    };
    let overwrite = Overwrite::from_force(args.force);
    let video = match (args.export_gif, args.export_mp4) {
        (Some(out), _) => Some((out, viewer::VideoFormat::Gif)),
        (None, Some(out)) => Some((out, viewer::VideoFormat::Mp4)),
        (None, None) => None,
    };
    if let Some((out, format)) = video {
        return export(&options, out, format, args.from, args.to, overwrite);
    }
    let Some(out) = args.screenshot else {
        return Ok(viewer::run(&options)?);
    };
    // Refuse before rendering, not after.
    check_writable(&out, overwrite)?;
    let png = viewer::screenshot(&options, args.frame)?;
    write_bytes_atomic(&out, overwrite, &png)?;
    eprintln!(
        "wrote {} (frame {}, {}x{})",
        out.display(),
        args.frame,
        args.size.0[0],
        args.size.0[1]
    );
    Ok(())
}

/// ffmpeg writes the video to a temporary file next to `out`, renamed into place on success.
fn export(
    options: &viewer::ViewerOptions,
    out: PathBuf,
    format: viewer::VideoFormat,
    from: f64,
    to: Option<f64>,
    overwrite: Overwrite,
) -> Result<()> {
    check_writable(&out, overwrite)?;
    let dir = out
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = tempfile::Builder::new()
        .prefix(&format!(".{name}."))
        .suffix(".tmp")
        .tempfile_in(dir)
        .with_context(|| {
            format!(
                "{}: cannot create a temporary file in {}",
                out.display(),
                dir.display()
            )
        })?;
    let ffmpeg = std::env::var_os("FFMPEG").map_or_else(|| PathBuf::from("ffmpeg"), PathBuf::from);
    let export = viewer::VideoExport {
        out: tmp.path().to_path_buf(),
        format,
        from,
        to,
        ffmpeg,
    };
    let frames = viewer::export_video(options, &export)?;
    if overwrite == Overwrite::Refuse && out.exists() {
        bail!(
            "{}: already exists (pass --force to overwrite)",
            out.display()
        );
    }
    tmp.persist(&out).with_context(|| {
        format!(
            "{}: cannot move the finished file into place",
            out.display()
        )
    })?;
    eprintln!("wrote {} ({frames} frames)", out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn size_parses_width_by_height_and_rejects_nonsense() {
        assert_eq!("1280x720".parse::<Size>(), Ok(Size([1280, 720])));
        assert_eq!("640X480".parse::<Size>(), Ok(Size([640, 480])));
        for bad in ["1280", "x720", "0x0", "12x720", "99999x720", "axb", ""] {
            let err = bad.parse::<Size>().unwrap_err();
            assert!(err.contains("is not a size like 1280x720"), "{bad}: {err}");
        }
    }
}
