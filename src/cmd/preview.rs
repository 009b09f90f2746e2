//! `gesturegen preview …` (and the `preview` bin): the stick-figure viewer, or one frame of it
//! rendered to a PNG without a display.

use std::path::PathBuf;
use std::str::FromStr;

use anyhow::Result;
use clap::{Args, ValueEnum};

use output::{Overwrite, check_writable, persist, temp_file_beside, write_bytes_atomic};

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
    /// The first camera view: the upper bodies from the front or the side, or the whole figures.
    #[arg(long, value_enum, default_value_t = ViewArg::Front)]
    pub view: ViewArg,
    /// Bring the camera this many times closer than the view's framing (0.1 to 10).
    #[arg(long, value_name = "FACTOR", default_value_t = 1.0, value_parser = parse_zoom)]
    pub zoom: f64,
    /// Replace an existing --screenshot, --export-gif or --export-mp4 file.
    #[arg(long)]
    pub force: bool,
}

/// `--view`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ViewArg {
    /// The upper bodies from the front.
    Front,
    /// The upper bodies from the side.
    Side,
    /// The whole figures from the front.
    Fit,
}

impl From<ViewArg> for viewer::View {
    fn from(v: ViewArg) -> Self {
        match v {
            ViewArg::Front => viewer::View::Front,
            ViewArg::Side => viewer::View::Side,
            ViewArg::Fit => viewer::View::Fit,
        }
    }
}

fn parse_zoom(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(z) if (0.1..=10.0).contains(&z) => Ok(z),
        _ => Err(format!("`{s}` is not a zoom factor from 0.1 to 10")),
    }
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
        view: args.view.into(),
        zoom: args.zoom,
    };
    let overwrite = Overwrite::from_force(args.force);
    let video = match (args.export_gif, args.export_mp4) {
        (Some(out), _) => Some((out, viewer::VideoFormat::Gif)),
        (None, Some(out)) => Some((out, viewer::VideoFormat::Mp4)),
        (None, None) => None,
    };
    let headless = video.is_some() || args.screenshot.is_some();
    let _runtime_dir = if headless {
        quiet_headless_probes()?
    } else {
        None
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

/// Without `XDG_RUNTIME_DIR` (ssh, CI, containers) the GPU drivers' display probes print "error:
/// XDG_RUNTIME_DIR is invalid or not set in the environment" while the off-screen renderer starts,
/// which tells the user nothing. Give this process a private, empty one for as long as the
/// returned directory lives.
fn quiet_headless_probes() -> Result<Option<tempfile::TempDir>> {
    if std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| !d.is_empty()) {
        return Ok(None);
    }
    let dir = tempfile::Builder::new()
        .prefix("gesturegen-runtime-")
        .tempdir()?;
    // SAFETY: called from the preview command on the main thread before the renderer (or any
    // other thread of this process) starts, so nothing reads the environment concurrently.
    unsafe { std::env::set_var("XDG_RUNTIME_DIR", dir.path()) };
    Ok(Some(dir))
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
    let tmp = temp_file_beside(&out)?.into_temp_path();
    let ffmpeg = std::env::var_os("FFMPEG").map_or_else(|| PathBuf::from("ffmpeg"), PathBuf::from);
    let export = viewer::VideoExport {
        out: tmp.to_path_buf(),
        format,
        from,
        to,
        ffmpeg,
    };
    let frames = viewer::export_video(options, &export)?;
    persist(tmp, &out, overwrite)?;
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
