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
    OffscreenRenderer, VideoExport, VideoFormat, encode_png, export_video, render, screenshot,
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

/// What a live source sends the live window ([`run_live`]) as it goes.
#[derive(Debug, Clone, PartialEq)]
pub enum LiveUpdate {
    /// New motion: whole frames of BVH channel values, on the template's skeleton.
    Rows(Vec<f64>),
    /// New audio: mono samples (full scale ±1) at this rate.
    Samples(Vec<f32>, u32),
    /// The line to show (latency so far).
    Readout(String),
}

/// Seconds of the live source the live window shows: the last ones, scrolling as more arrives
/// (and all that is kept, so a long session does not grow).
pub const LIVE_WINDOW_S: f64 = 20.0;

/// The live source's recent state, as the live window shows it.
#[derive(Debug, Clone)]
pub struct LiveState {
    template: bvh::Bvh,
    /// Frames from `first_frame` on.
    rows: Vec<f64>,
    first_frame: usize,
    /// Mono samples from `first_sample` on.
    samples: Vec<f32>,
    first_sample: usize,
    rate: u32,
    readout: String,
    /// Whether `rows` still holds the rest pose shown before the first frame.
    resting: bool,
}

impl LiveState {
    /// Nothing received yet: the template's first frame (its rest pose) is shown.
    pub fn new(template: bvh::Bvh) -> LiveState {
        LiveState {
            rows: template.frame(0).to_vec(),
            first_frame: 0,
            template,
            samples: Vec::new(),
            first_sample: 0,
            rate: 0,
            readout: "waiting for audio".to_owned(),
            resting: true,
        }
    }

    /// Take one update; whether it changes what is shown.
    pub fn apply(&mut self, update: LiveUpdate) -> bool {
        match update {
            LiveUpdate::Rows(rows) if !rows.is_empty() => {
                if self.resting {
                    // the rest pose gives way to the first real frames
                    self.rows.clear();
                    self.resting = false;
                }
                self.rows.extend(rows);
            }
            LiveUpdate::Rows(_) => return false,
            LiveUpdate::Samples(samples, rate) => {
                self.rate = rate;
                self.samples.extend(samples);
            }
            LiveUpdate::Readout(line) => self.readout = line,
        }
        self.forget_old();
        true
    }

    /// Where the shown window starts (s): [`LIVE_WINDOW_S`] before the newest audio or motion,
    /// on a frame boundary.
    fn window_start(&self) -> f64 {
        let fps = self.template.fps();
        let channels = self.template.num_channels().max(1);
        let motion_end = (self.first_frame + self.rows.len() / channels) as f64 / fps;
        let audio_end = if self.rate > 0 {
            (self.first_sample + self.samples.len()) as f64 / f64::from(self.rate)
        } else {
            0.0
        };
        let start = (motion_end.max(audio_end) - LIVE_WINDOW_S).max(0.0);
        (start * fps).floor() / fps
    }

    /// Drop what is older than the shown window.
    fn forget_old(&mut self) {
        let start = self.window_start();
        let channels = self.template.num_channels().max(1);
        let frame = ((start * self.template.fps()).round() as usize).max(self.first_frame);
        let drop = ((frame - self.first_frame) * channels).min(self.rows.len());
        if !self.resting && drop > 0 {
            self.rows.drain(..drop);
            self.first_frame += drop / channels;
        }
        if self.rate > 0 {
            let sample = ((start * f64::from(self.rate)).round() as usize).max(self.first_sample);
            let drop = (sample - self.first_sample).min(self.samples.len());
            self.samples.drain(..drop);
            self.first_sample += drop;
        }
    }

    /// Show the state in `viewer` (see [`Viewer::show_live`]): the last [`LIVE_WINDOW_S`] seconds,
    /// their timeline starting at 0.
    pub fn show(&self, viewer: &mut Viewer) -> Result<(), Error> {
        let bvh = self
            .template
            .with_motion(self.template.frame_time(), self.rows.clone())?;
        let audio = (self.rate > 0 && !self.samples.is_empty())
            .then(|| AudioTrack::from_mono("live audio".into(), self.samples.clone(), self.rate));
        viewer.show_live(bvh, audio, self.readout.clone());
        Ok(())
    }

    /// A viewer showing the state (for a window or an off-screen render).
    pub fn viewer(&self) -> Result<Viewer, Error> {
        let rest = self
            .template
            .with_motion(self.template.frame_time(), self.template.frame(0).to_vec())?;
        let mut viewer = Viewer::new(vec![Motion::new("<live>".into(), rest)], None);
        self.show(&mut viewer)?;
        Ok(viewer)
    }
}

/// Open a window that shows a live source: the figure at the newest frame received over
/// `updates`, the audio received so far under the timeline, and the readout; blocks until the
/// window is closed, by the user or once `close_when` says so (e.g. after a Ctrl-C); the source
/// may end before.
pub fn run_live(
    template: bvh::Bvh,
    updates: std::sync::mpsc::Receiver<LiveUpdate>,
    size: [u32; 2],
    close_when: fn() -> bool,
) -> Result<(), Error> {
    check_display()?;
    let state = LiveState::new(template);
    let viewer = state.viewer()?;
    let native = eframe::NativeOptions {
        renderer: eframe::Renderer::Glow,
        viewport: egui::ViewportBuilder::default()
            .with_title("gesturegen live")
            .with_inner_size([size[0] as f32, size[1] as f32]),
        ..Default::default()
    };
    eframe::run_native(
        "gesturegen live",
        native,
        Box::new(|_cc| {
            Ok(Box::new(LiveWindow {
                viewer,
                state,
                updates,
                last_shown: f64::NEG_INFINITY,
                pending: false,
                close_when,
            }))
        }),
    )
    .map_err(|e| Error::Window(e.to_string()))
}

/// The eframe app of [`run_live`].
struct LiveWindow {
    viewer: Viewer,
    state: LiveState,
    updates: std::sync::mpsc::Receiver<LiveUpdate>,
    last_shown: f64,
    pending: bool,
    close_when: fn() -> bool,
}

/// Seconds between two rebuilds of the live figure (from the [`LIVE_WINDOW_S`] kept).
const LIVE_REFRESH_S: f64 = 0.05;

impl eframe::App for LiveWindow {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        if (self.close_when)() {
            ui.ctx().send_viewport_cmd(egui::ViewportCommand::Close);
        }
        while let Ok(update) = self.updates.try_recv() {
            self.pending |= self.state.apply(update);
        }
        let now = ui.input(|i| i.time);
        if self.pending && now - self.last_shown >= LIVE_REFRESH_S {
            if let Err(e) = self.state.show(&mut self.viewer) {
                self.viewer.notices = vec![e.to_string()];
            }
            self.pending = false;
            self.last_shown = now;
        }
        self.viewer.ui(ui);
        ui.ctx()
            .request_repaint_after(std::time::Duration::from_secs_f64(LIVE_REFRESH_S));
    }
}

/// The eframe app around the viewer.
struct Window(Viewer);

impl eframe::App for Window {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.0.ui(ui);
    }
}

/// This build opens windows through X11 only (eframe's `x11` feature), so it needs `DISPLAY`: the
/// error says why none can be opened.
pub fn check_display() -> Result<(), Error> {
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
    fn the_live_state_shows_the_rest_pose_then_the_newest_frame_and_the_readout() {
        let template = bvh::features::trinity_template();
        let channels = template.num_channels();
        let mut state = LiveState::new(template.clone());
        let viewer = state.viewer().unwrap();
        assert_eq!(viewer.motions[0].bvh.num_frames(), 1);
        assert_eq!(viewer.notices, vec!["waiting for audio".to_owned()]);
        // two frames, then a third: the rest pose is gone and the third is on screen
        let mut rows = template.frame(0).to_vec();
        rows[3] = 10.0;
        rows.extend(template.frame(0));
        assert!(state.apply(LiveUpdate::Rows(rows)));
        let mut third = template.frame(0).to_vec();
        third[3] = 20.0;
        assert!(state.apply(LiveUpdate::Rows(third)));
        assert!(!state.apply(LiveUpdate::Rows(Vec::new())));
        assert!(state.apply(LiveUpdate::Samples(vec![0.1; 16_000], 16_000)));
        assert!(state.apply(LiveUpdate::Readout("live: 0.2 s".into())));
        let viewer = state.viewer().unwrap();
        let motion = &viewer.motions[0];
        assert_eq!(motion.bvh.num_frames(), 3);
        assert_eq!(motion.bvh.motion().len(), 3 * channels);
        assert_eq!(viewer.frame_of(0), 2);
        assert_eq!(motion.bvh.frame(0)[3], 10.0);
        assert_eq!(viewer.audio.as_ref().unwrap().duration(), 1.0);
        assert_eq!(viewer.notices, vec!["live: 0.2 s".to_owned()]);

        // a long session: only the last LIVE_WINDOW_S seconds are kept and shown
        for _ in 0..30 {
            state.apply(LiveUpdate::Samples(vec![0.0; 16_000], 16_000));
            state.apply(LiveUpdate::Rows(template.frame(0).repeat(20)));
        }
        let viewer = state.viewer().unwrap();
        let shown = viewer.audio.as_ref().unwrap().duration();
        assert!((shown - LIVE_WINDOW_S).abs() < 1e-9, "{shown} s of audio");
        let frames = viewer.motions[0].bvh.num_frames();
        // 31 s of audio: the window starts at 11 s, frame 220 of the 3 + 600 frames of motion
        assert_eq!(frames, 603 - 220, "{frames} frames");
        assert_eq!(viewer.frame_of(0), frames - 1);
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
