//! The egui stick-figure previewer for BVH motion.
//!
//! Opens one or more BVH files side by side or overlaid, plays them in sync by time at their own
//! frame rates (with `--audio` sound and a waveform strip), reloads them when they change on disk,
//! and renders any frame to a PNG without a display.
//!
//! ```no_run
//! let options = viewer::ViewerOptions::new(vec!["out.bvh".into()]);
//! viewer::run(&options)?; // a window; `viewer::screenshot(&options, 0)` renders off-screen instead
//! # Ok::<(), viewer::Error>(())
//! ```
//!
//! The maths (camera, projection, playback clock, layout, waveform, file watching) lives in its
//! own modules and is tested without a window; [`app`] only lays out and paints.

use std::path::PathBuf;

pub mod app;
pub mod camera;
pub mod clock;
pub mod layout;
pub mod motion;
#[cfg(feature = "screenshot")]
pub mod offscreen;
pub mod playback;
pub mod watch;
pub mod waveform;

pub use app::{View, Viewer};
pub use layout::Layout;
pub use motion::Motion;
#[cfg(feature = "screenshot")]
pub use offscreen::{
    OffscreenRenderer, VideoExport, VideoFormat, export_video, render, screenshot,
};
pub use waveform::AudioTrack;

/// Everything that can go wrong opening the viewer.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A BVH file could not be read or parsed (the message names the file and the place).
    #[error(transparent)]
    Bvh(#[from] bvh::Error),
    /// The `--audio` file could not be read as a WAV.
    #[error("{}: cannot read the WAV: {source}", path.display())]
    Wav {
        /// The WAV file.
        path: PathBuf,
        /// What hound said.
        source: hound::Error,
    },
    /// The `--audio` file was read but its speech could not be analysed.
    #[error("{}: cannot analyse the audio: {source}", path.display())]
    Analysis {
        /// The WAV file.
        path: PathBuf,
        /// What the audio crate said.
        source: audio::AudioError,
    },
    /// Nothing to show.
    #[error("no BVH files given")]
    NoFiles,
    /// There is no display to open a window on.
    #[error(
        "no display to open the viewer window on ({reason}); either render a frame to a PNG without \
         a display with `--screenshot OUT.png --frame N`, or run the window on a virtual X display: \
         `xvfb-run -a gesturegen preview …`"
    )]
    NoDisplay {
        /// What is missing.
        reason: String,
    },
    /// The window could not be opened or failed while running.
    #[error("the viewer window failed: {0}")]
    Window(String),
    /// `--frame` lies past the end of the timeline.
    #[error("frame {frame} is out of range: the timeline has {num_frames} frames (0..={})", num_frames - 1)]
    FrameOutOfRange {
        /// The frame asked for.
        frame: usize,
        /// Frames on the timeline.
        num_frames: usize,
    },
    /// The off-screen renderer failed (no usable GPU or software adapter).
    #[error("off-screen rendering failed: {0}")]
    Render(String),
    /// ffmpeg, needed for video export, could not be run or failed.
    #[error("{}: {reason}", program.display())]
    Ffmpeg {
        /// The ffmpeg program tried.
        program: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// The export's time range is empty or outside the timeline.
    #[error(
        "the time range {from} s to {to} s is empty or outside the timeline (0 to {duration:.3} s)"
    )]
    BadRange {
        /// Start, seconds.
        from: f64,
        /// End, seconds.
        to: f64,
        /// Length of the timeline, seconds.
        duration: f64,
    },
}

/// What to open and how.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewerOptions {
    /// BVH files, drawn in this order and colours.
    pub files: Vec<PathBuf>,
    /// A WAV to play along and draw under the timeline.
    pub audio: Option<PathBuf>,
    /// Side by side (default) or overlaid.
    pub layout: Layout,
    /// Window or image size in points (= pixels for screenshots).
    pub size: [u32; 2],
    /// The first camera view.
    pub view: View,
    /// How much closer than the view's framing the camera starts (1: as framed).
    pub zoom: f64,
}

impl ViewerOptions {
    /// Default size (1280×720), side by side, the whole figures in view, no audio.
    pub fn new(files: Vec<PathBuf>) -> ViewerOptions {
        ViewerOptions {
            files,
            audio: None,
            layout: Layout::SideBySide,
            size: [1280, 720],
            view: View::Fit,
            zoom: 1.0,
        }
    }

    /// Read the files and build the viewer state (no window, no sound device yet).
    pub fn load(&self) -> Result<Viewer, Error> {
        if self.files.is_empty() {
            return Err(Error::NoFiles);
        }
        let motions = self
            .files
            .iter()
            .map(Motion::load)
            .collect::<Result<Vec<_>, _>>()?;
        let audio = self.audio.as_ref().map(AudioTrack::from_path).transpose()?;
        let mut viewer = Viewer::new(motions, audio);
        viewer.layout = self.layout;
        viewer.request_view_zoomed(self.view, self.zoom);
        Ok(viewer)
    }
}

/// Open the viewer window and block until it is closed.
pub fn run(options: &ViewerOptions) -> Result<(), Error> {
    check_display()?;
    let mut viewer = options.load()?;
    viewer.enable_sound();
    let native = eframe::NativeOptions {
        renderer: eframe::Renderer::Glow,
        viewport: egui::ViewportBuilder::default()
            .with_title("gesturegen preview")
            .with_inner_size([options.size[0] as f32, options.size[1] as f32]),
        ..Default::default()
    };
    eframe::run_native(
        "gesturegen preview",
        native,
        Box::new(|_cc| Ok(Box::new(Window(viewer)))),
    )
    .map_err(|e| Error::Window(e.to_string()))
}

/// The eframe app around the viewer.
struct Window(Viewer);

impl eframe::App for Window {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.0.ui(ui);
    }
}

/// This build opens windows through X11 only (eframe's `x11` feature), so it needs `DISPLAY`.
fn check_display() -> Result<(), Error> {
    match display_problem(|v| std::env::var_os(v)) {
        None => Ok(()),
        Some(reason) => Err(Error::NoDisplay { reason }),
    }
}

/// Why no window can be opened given the environment `var`, or `None` when one can.
fn display_problem(var: impl Fn(&str) -> Option<std::ffi::OsString>) -> Option<String> {
    let set = |v: &str| var(v).is_some_and(|s| !s.is_empty());
    if set("DISPLAY") {
        None
    } else if set("WAYLAND_DISPLAY") {
        Some(
            "WAYLAND_DISPLAY is set but DISPLAY is not, and this build talks X11 (start Xwayland)"
                .to_owned(),
        )
    } else {
        Some("neither DISPLAY nor WAYLAND_DISPLAY is set".to_owned())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_display_error_names_both_ways_out() {
        let none = |_: &str| None;
        let reason = display_problem(none).unwrap();
        let msg = Error::NoDisplay { reason }.to_string();
        assert!(
            msg.contains("neither DISPLAY nor WAYLAND_DISPLAY is set"),
            "{msg}"
        );
        assert!(msg.contains("--screenshot OUT.png --frame N"), "{msg}");
        assert!(msg.contains("xvfb-run -a gesturegen preview"), "{msg}");
        let wayland = |v: &str| (v == "WAYLAND_DISPLAY").then(|| "wayland-0".into());
        assert!(display_problem(wayland).unwrap().contains("DISPLAY is not"));
        let empty = |v: &str| (v == "DISPLAY").then(|| "".into());
        assert!(display_problem(empty).is_some());
        let x11 = |v: &str| (v == "DISPLAY").then(|| ":0".into());
        assert_eq!(display_problem(x11), None);
    }

    #[test]
    fn load_reports_missing_files_by_name() {
        let err = ViewerOptions::new(vec!["/nonexistent/x.bvh".into()])
            .load()
            .unwrap_err()
            .to_string();
        assert!(err.contains("/nonexistent/x.bvh"), "{err}");
        let mut options = ViewerOptions::new(vec![
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/tests/fixtures/trinity_like_20fps.bvh"
            )
            .into(),
        ]);
        options.audio = Some("/nonexistent/a.wav".into());
        let err = options.load().unwrap_err().to_string();
        assert!(
            err.starts_with("/nonexistent/a.wav: cannot read the WAV"),
            "{err}"
        );
        assert_eq!(
            ViewerOptions::new(vec![]).load().unwrap_err().to_string(),
            "no BVH files given"
        );
    }
}
