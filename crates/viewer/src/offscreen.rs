//! Rendering the viewer without a display: one frame to PNG (`--screenshot`), or a time range to
//! GIF/MP4 through ffmpeg (`--export-gif`, `--export-mp4`). egui_kittest drives the same UI as the
//! window and wgpu draws it; a software adapter (lavapipe, llvmpipe) is enough.

use std::io::{Read, Write};
use std::path::PathBuf;
use std::process::{Command, Stdio};

use egui_kittest::Harness;

use crate::{Error, Viewer, ViewerOptions};

/// Highest frame rate of an exported video; faster timelines (120 fps captures) are sampled down.
const MAX_VIDEO_FPS: f64 = 30.0;

/// The viewer drawn off-screen at a fixed size, frame after frame.
pub struct OffscreenRenderer<'a> {
    harness: Harness<'a, Viewer>,
}

impl OffscreenRenderer<'_> {
    /// Set up rendering of `viewer` into images of `size` pixels.
    pub fn new(viewer: Viewer, size: [u32; 2]) -> Result<Self, Error> {
        let harness = Harness::builder()
            .with_size(egui::vec2(size[0] as f32, size[1] as f32))
            .with_accessibility_check(false)
            .allow_missing_glyphs()
            .with_max_steps(32)
            .renderer(headless_renderer()?)
            .build_ui_state(|ui, v: &mut Viewer| v.ui(ui), viewer);
        Ok(OffscreenRenderer { harness })
    }

    /// The state as last drawn.
    pub fn viewer(&self) -> &Viewer {
        self.harness.state()
    }

    /// The state, to change before the next [`render`](Self::render).
    pub fn viewer_mut(&mut self) -> &mut Viewer {
        self.harness.state_mut()
    }

    /// Draw the current state once the layout and the camera framing have settled.
    pub fn render(&mut self) -> Result<image::RgbaImage, Error> {
        self.harness
            .run_ok()
            .ok_or_else(|| Error::Render("the layout did not settle".to_owned()))?;
        self.harness.render().map_err(Error::Render)
    }

    /// Give the state back.
    pub fn into_viewer(self) -> Viewer {
        self.harness.into_state()
    }
}

/// Draw `viewer` once into an image of `size` pixels; also gives back the state as drawn.
pub fn render(viewer: Viewer, size: [u32; 2]) -> Result<(image::RgbaImage, Viewer), Error> {
    let mut r = OffscreenRenderer::new(viewer, size)?;
    let image = r.render()?;
    Ok((image, r.into_viewer()))
}

/// Render timeline frame `frame` of the viewer off-screen and encode it as PNG.
pub fn screenshot(options: &ViewerOptions, frame: usize) -> Result<Vec<u8>, Error> {
    let mut viewer = options.load()?;
    let num_frames = viewer.clock.num_frames();
    if frame >= num_frames {
        return Err(Error::FrameOutOfRange { frame, num_frames });
    }
    viewer.clock.set_frame(frame);
    let (image, _) = render(viewer, options.size)?;
    encode_png(&image)
}

/// `image` as PNG bytes.
pub fn encode_png(image: &image::RgbaImage) -> Result<Vec<u8>, Error> {
    let mut png = Vec::new();
    image
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| Error::Render(format!("PNG encoding: {e}")))?;
    Ok(png)
}

/// Container of an exported video.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VideoFormat {
    /// Animated GIF with a palette made for the clip, looping.
    Gif,
    /// H.264 (or ffmpeg's default MP4 codec) with the `--audio` track as AAC.
    Mp4,
}

/// What to export and where.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoExport {
    /// The file ffmpeg writes (replaced if it exists: callers write to a temporary name).
    pub out: PathBuf,
    /// GIF or MP4.
    pub format: VideoFormat,
    /// Start of the range, seconds.
    pub from: f64,
    /// End of the range, seconds; `None` for the end of the timeline.
    pub to: Option<f64>,
    /// The ffmpeg program (`ffmpeg` to look it up on `PATH`).
    pub ffmpeg: PathBuf,
}

/// The times of the exported frames: from `from` to `to` at the timeline's rate, at most
/// [`MAX_VIDEO_FPS`]; returns them with the video's frame rate.
pub fn video_times(from: f64, to: f64, timeline_fps: f64) -> (Vec<f64>, f64) {
    let fps = if timeline_fps > 0.0 {
        timeline_fps.min(MAX_VIDEO_FPS)
    } else {
        MAX_VIDEO_FPS
    };
    let n = ((to - from) * fps + 1e-6).floor().max(0.0) as usize + 1;
    ((0..n).map(|k| from + k as f64 / fps).collect(), fps)
}

/// Render a time range of the viewer and encode it with ffmpeg; returns the number of frames.
pub fn export_video(options: &ViewerOptions, export: &VideoExport) -> Result<usize, Error> {
    let viewer = options.load()?;
    let duration = viewer.clock.duration();
    let to = export.to.unwrap_or(duration);
    if !(export.from >= 0.0 && to > export.from && export.from < duration) {
        return Err(Error::BadRange {
            from: export.from,
            to,
            duration,
        });
    }
    let to = to.min(duration);
    let (times, fps) = video_times(export.from, to, viewer.clock.fps());
    // yuv420p and GIF encoders want even sides.
    let size = [options.size[0] & !1, options.size[1] & !1];
    let audio = viewer.audio.as_ref().map(|a| a.path.clone());
    let mut renderer = OffscreenRenderer::new(viewer, size)?;

    let ffmpeg_err = |reason: String| Error::Ffmpeg {
        program: export.ffmpeg.clone(),
        reason,
    };
    let mut cmd = Command::new(&export.ffmpeg);
    cmd.args([
        "-hide_banner",
        "-loglevel",
        "error",
        "-nostats",
        "-y",
        "-f",
        "rawvideo",
        "-pix_fmt",
        "rgba",
    ])
    .args([
        "-video_size",
        &format!("{}x{}", size[0], size[1]),
        "-framerate",
        &format!("{fps}"),
        "-i",
        "-",
    ]);
    match (export.format, &audio) {
        (VideoFormat::Gif, _) => {
            cmd.args([
                "-vf",
                "split[a][b];[a]palettegen[p];[b][p]paletteuse",
                "-loop",
                "0",
                "-f",
                "gif",
            ]);
        }
        (VideoFormat::Mp4, Some(wav)) => {
            cmd.args([
                "-ss",
                &format!("{}", export.from),
                "-t",
                &format!("{}", to - export.from),
                "-i",
            ])
            .arg(wav)
            .args(["-map", "0:v", "-map", "1:a", "-c:a", "aac", "-shortest"])
            .args([
                "-pix_fmt",
                "yuv420p",
                "-movflags",
                "+faststart",
                "-f",
                "mp4",
            ]);
        }
        (VideoFormat::Mp4, None) => {
            cmd.args([
                "-pix_fmt",
                "yuv420p",
                "-movflags",
                "+faststart",
                "-f",
                "mp4",
            ]);
        }
    }
    cmd.arg(&export.out)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let mut child = cmd.spawn().map_err(|e| {
        ffmpeg_err(format!("cannot run it ({e}); video export needs ffmpeg (e.g. `apt-get install ffmpeg`), single frames do not (--screenshot)"))
    })?;
    let mut stdin = child
        .stdin
        .take()
        .ok_or_else(|| ffmpeg_err("no stdin pipe".to_owned()))?;
    let mut write_result = Ok(());
    for &t in &times {
        renderer.viewer_mut().clock.seek(t);
        let image = renderer.render()?;
        if let Err(e) = stdin.write_all(image.as_raw()) {
            write_result = Err(e);
            break;
        }
    }
    drop(stdin);
    let mut stderr = String::new();
    if let Some(mut pipe) = child.stderr.take() {
        let _ = pipe.read_to_string(&mut stderr);
    }
    let status = child
        .wait()
        .map_err(|e| ffmpeg_err(format!("waiting for it failed: {e}")))?;
    if !status.success() || write_result.is_err() {
        let detail = stderr
            .trim()
            .lines()
            .last()
            .unwrap_or("no message")
            .to_owned();
        return Err(ffmpeg_err(format!("encoding failed ({status}): {detail}")));
    }
    Ok(times.len())
}

/// kittest's own renderer panics when there is no adapter; creating the render state here turns
/// that into an error.
fn headless_renderer() -> Result<egui_kittest::wgpu::WgpuTestRenderer, Error> {
    let setup = egui_kittest::wgpu::default_wgpu_setup();
    let instance = pollster::block_on(setup.new_instance());
    let config = egui_wgpu::WgpuConfiguration {
        wgpu_setup: setup,
        ..Default::default()
    };
    let state = pollster::block_on(egui_wgpu::RenderState::create(
        &config,
        &instance,
        None,
        egui_wgpu::RendererOptions::PREDICTABLE,
    ))
    .map_err(|e| {
        Error::Render(format!(
            "no GPU or software (lavapipe/llvmpipe) adapter: {e}"
        ))
    })?;
    Ok(egui_kittest::wgpu::WgpuTestRenderer::from_render_state(
        state,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn video_times_follow_the_timeline_rate_up_to_30_fps() {
        let (t, fps) = video_times(0.0, 0.5, 20.0);
        assert_eq!(fps, 20.0);
        assert_eq!(t.len(), 11);
        assert!((t[10] - 0.5).abs() < 1e-12);
        let (t, fps) = video_times(1.0, 2.0, 120.0);
        assert_eq!(fps, 30.0);
        assert_eq!(t.len(), 31);
        assert_eq!(t[0], 1.0);
        assert!((t[1] - (1.0 + 1.0 / 30.0)).abs() < 1e-12);
    }
}
