//! The viewer's state and its panels: a toolbar, the 3D view, the transport with timeline and
//! waveform, and the joint rotations table. Logic lives in the other modules; this one lays out
//! and paints.

use std::path::PathBuf;

use egui::{
    Align2, Color32, FontId, Key, Modifiers, PointerButton, Pos2, Rect, RichText, Sense, Stroke,
    StrokeKind, Ui, WidgetInfo, pos2, vec2,
};

use crate::camera::{Bounds, OrbitCamera, Projection};
use crate::clock::PlaybackClock;
use crate::layout::{self, Layout};
use crate::motion::Motion;
use crate::watch::{FileWatcher, POLL_INTERVAL};
use crate::waveform::AudioTrack;

/// Background of the 3D view.
pub const BACKGROUND: Color32 = Color32::from_rgb(22, 24, 28);
/// Ground grid lines.
pub const GRID: Color32 = Color32::from_rgb(58, 62, 70);
/// Width of a bone in points.
pub const BONE_WIDTH: f32 = 3.0;
/// Radius of a joint dot in points.
pub const JOINT_RADIUS: f32 = 4.0;
/// Radius of an end-site dot in points.
pub const END_SITE_RADIUS: f32 = 2.5;
/// How close (points) the pointer must be to a joint to name it.
const HOVER_RADIUS: f32 = 8.0;
/// Height of the timeline bar and of the waveform strip, in points.
const TIMELINE_HEIGHT: f32 = 18.0;
const WAVEFORM_HEIGHT: f32 = 40.0;

/// The colour joint dots of a motion drawn in `colour` get: a lighter tint of it.
pub fn joint_colour(colour: Color32) -> Color32 {
    colour.lerp_to_gamma(Color32::WHITE, 0.45)
}

/// A point of one motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PointRef {
    /// Index of the motion.
    pub motion: usize,
    /// Index of the point (joints, then end sites).
    pub point: usize,
}

/// A camera framing to apply once the view's size is known.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewRequest {
    /// Front view of the whole figures.
    Reset,
    /// Keep the direction, fit the upper bodies.
    UpperBody,
    /// Front view of the upper bodies.
    FrontUpperBody,
    /// Side view of the upper bodies.
    SideUpperBody,
}

/// The first view of the viewer (`--view`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum View {
    /// The upper bodies from the front, where gestures are seen best.
    Front,
    /// The upper bodies from the side.
    Side,
    /// The whole figures from the front.
    #[default]
    Fit,
}

impl View {
    /// The framing that gives this view.
    pub fn request(self) -> ViewRequest {
        match self {
            View::Front => ViewRequest::FrontUpperBody,
            View::Side => ViewRequest::SideUpperBody,
            View::Fit => ViewRequest::Reset,
        }
    }
}

/// Everything the viewer shows and how.
#[derive(Debug)]
pub struct Viewer {
    /// The motions, in command-line order.
    pub motions: Vec<Motion>,
    /// The shared playback time.
    pub clock: PlaybackClock,
    /// The camera of every viewport.
    pub camera: OrbitCamera,
    /// Side by side or overlaid.
    pub layout: Layout,
    /// The `--audio` track, drawn as a waveform under the timeline.
    pub audio: Option<AudioTrack>,
    /// The point under the pointer, if any.
    pub hovered: Option<PointRef>,
    /// The motion whose rotations the side panel lists.
    pub inspected: usize,
    /// Messages for the user (no sound device, …).
    pub notices: Vec<String>,
    /// Whether the joint rotations panel is shown.
    pub show_rotations: bool,
    reload_errors: Vec<Option<String>>,
    watcher: FileWatcher,
    view_request: Option<ViewRequest>,
    /// Zoom factor applied on top of the pending framing (> 1: closer).
    view_zoom: f64,
    /// The 3D view's rectangle in the previous pass.
    last_area: Option<Rect>,
    projections: Vec<Projection>,
    #[cfg(feature = "audio")]
    player: Option<crate::playback::AudioPlayer>,
}

impl Viewer {
    /// A paused viewer at time 0 over `motions` (at least one), framing the figures on first draw.
    pub fn new(motions: Vec<Motion>, audio: Option<AudioTrack>) -> Viewer {
        let watcher = FileWatcher::new(motions.iter().map(|m| m.path.clone()).collect());
        let mut viewer = Viewer {
            reload_errors: vec![None; motions.len()],
            motions,
            clock: PlaybackClock::new(0.0, 0.0),
            camera: OrbitCamera::default(),
            layout: Layout::default(),
            audio,
            hovered: None,
            inspected: 0,
            notices: Vec::new(),
            show_rotations: true,
            watcher,
            view_request: Some(ViewRequest::Reset),
            view_zoom: 1.0,
            last_area: None,
            projections: Vec::new(),
            #[cfg(feature = "audio")]
            player: None,
        };
        viewer.update_timeline();
        viewer
    }

    /// Open the sound device for the audio track; without one, add a notice and stay silent.
    pub fn enable_sound(&mut self) {
        let Some(track) = &self.audio else { return };
        #[cfg(feature = "audio")]
        match crate::playback::AudioPlayer::open(track) {
            Ok(player) => self.player = Some(player),
            Err(e) => self
                .notices
                .push(format!("no sound ({e}): playing silently")),
        }
        #[cfg(not(feature = "audio"))]
        self.notices.push(format!(
            "{}: playing silently: this build has no sound (rebuild with `--features sound`, \
             which needs libasound2-dev)",
            track.path.display()
        ));
    }

    /// Ask for a framing on the next draw.
    pub fn request_view(&mut self, request: ViewRequest) {
        self.view_request = Some(request);
        self.view_zoom = 1.0;
    }

    /// Ask for `view` on the next draw, `zoom` times closer than the framing (1: as framed).
    pub fn request_view_zoomed(&mut self, view: View, zoom: f64) {
        self.view_request = Some(view.request());
        self.view_zoom = if zoom.is_finite() && zoom > 0.0 {
            zoom
        } else {
            1.0
        };
    }

    /// The projection motion `i` was drawn with in the last frame.
    pub fn projection(&self, motion: usize) -> Option<&Projection> {
        self.projections.get(motion)
    }

    /// The last reload error of motion `i` (the previous version stays on screen).
    pub fn reload_error(&self, motion: usize) -> Option<&str> {
        self.reload_errors.get(motion)?.as_deref()
    }

    /// Re-read motion `i` from disk, keeping the current time; on failure keep the old one.
    pub fn reload(&mut self, i: usize) {
        let Some(path) = self.motions.get(i).map(|m| m.path.clone()) else {
            return;
        };
        match Motion::load(&path) {
            Ok(m) => {
                self.motions[i] = m;
                self.reload_errors[i] = None;
                self.update_timeline();
            }
            Err(e) => self.reload_errors[i] = Some(e.to_string()),
        }
    }

    /// Check the files (at most every half second) and reload those that changed.
    pub fn reload_changed(&mut self, now: f64) {
        for i in self.watcher.poll(now) {
            self.reload(i);
        }
    }

    /// Show what a live source has produced so far: its motion (`bvh`, drawn at its newest frame)
    /// and audio, with `readout` (latency) among the notices; the camera and layout stay as they
    /// are. The motion keeps the first motion's label.
    pub fn show_live(&mut self, bvh: bvh::Bvh, audio: Option<AudioTrack>, readout: String) {
        let label = self
            .motions
            .first()
            .map_or_else(|| PathBuf::from("<live>"), |m| m.path.clone());
        self.motions = vec![Motion::new(label, bvh)];
        self.reload_errors = vec![None];
        self.audio = audio;
        self.update_timeline();
        let frames = self.motions[0].bvh.num_frames();
        self.clock.pause();
        self.clock.set_frame(frames.saturating_sub(1));
        self.notices = vec![readout];
    }

    /// The frame of motion `i` shown now.
    pub fn frame_of(&self, i: usize) -> usize {
        self.motions[i].frame_at(self.clock.time())
    }

    /// Timeline: the first motion's frame rate, long enough for every motion and the audio.
    fn update_timeline(&mut self) {
        let fps = self.motions.first().map_or(0.0, |m| m.bvh.fps());
        let duration = self
            .motions
            .iter()
            .map(|m| m.bvh.duration())
            .chain(self.audio.as_ref().map(AudioTrack::duration))
            .fold(0.0, f64::max);
        self.clock.set_timeline(duration, fps);
    }

    /// One frame of the whole viewer.
    pub fn ui(&mut self, ui: &mut Ui) {
        let now = ui.input(|i| i.time);
        self.handle_keys(ui);
        self.reload_changed(now);
        self.clock.tick(now);
        #[cfg(feature = "audio")]
        if let Some(player) = &mut self.player {
            player.sync(&self.clock);
        }

        egui::Panel::top("toolbar").show(ui, |ui| self.toolbar_ui(ui));
        egui::Panel::bottom("transport").show(ui, |ui| self.transport_ui(ui));
        if self.show_rotations {
            // A third of a small window at most, so the figures keep most of it.
            let width = (ui.available_width() * 0.3).clamp(140.0, 340.0);
            egui::Panel::right("rotations")
                .resizable(true)
                .default_size(width)
                .size_range(140.0..=520.0)
                .show(ui, |ui| self.rotations_ui(ui));
        }
        egui::CentralPanel::no_frame().show(ui, |ui| self.view_ui(ui));

        if self.clock.is_playing() {
            ui.ctx().request_repaint();
        } else {
            ui.ctx()
                .request_repaint_after(std::time::Duration::from_secs_f64(POLL_INTERVAL));
        }
    }

    /// Space plays/pauses, the arrows step a frame, Home goes to the start. Consumed before any
    /// widget sees them, so a focused button or slider does not act on them as well.
    fn handle_keys(&mut self, ui: &mut Ui) {
        let (space, left, right, home) = ui.input_mut(|i| {
            (
                i.consume_key(Modifiers::NONE, Key::Space),
                i.consume_key(Modifiers::NONE, Key::ArrowLeft),
                i.consume_key(Modifiers::NONE, Key::ArrowRight),
                i.consume_key(Modifiers::NONE, Key::Home),
            )
        });
        if space {
            self.clock.toggle();
        }
        if left {
            self.clock.step(-1);
        }
        if right {
            self.clock.step(1);
        }
        if home {
            self.clock.set_frame(0);
        }
    }

    fn toolbar_ui(&mut self, ui: &mut Ui) {
        ui.horizontal_wrapped(|ui| {
            if ui.button("Frame upper body").clicked() {
                self.request_view(ViewRequest::UpperBody);
            }
            if ui.button("Reset view").clicked() {
                self.request_view(ViewRequest::Reset);
            }
            if ui.button("Front").clicked() {
                self.camera.set_front();
            }
            if ui.button("Side").clicked() {
                self.camera.set_side();
            }
            ui.separator();
            ui.toggle_value(&mut self.show_rotations, "Rotations");
            if self.motions.len() > 1 {
                ui.separator();
                ui.selectable_value(&mut self.layout, Layout::SideBySide, "Side by side");
                ui.selectable_value(&mut self.layout, Layout::Overlay, "Overlay");
            }
            for notice in &self.notices {
                ui.separator();
                ui.label(RichText::new(notice).color(ui.visuals().warn_fg_color));
            }
            for (m, err) in self.motions.iter().zip(&self.reload_errors) {
                if let Some(err) = err {
                    ui.separator();
                    ui.label(
                        RichText::new(format!("reload of {} failed: {err}", m.label()))
                            .color(ui.visuals().error_fg_color),
                    );
                }
            }
        });
    }

    fn transport_ui(&mut self, ui: &mut Ui) {
        ui.add_space(4.0);
        ui.horizontal(|ui| {
            let label = if self.clock.is_playing() {
                "Pause"
            } else {
                "Play"
            };
            if ui.button(label).clicked() {
                self.clock.toggle();
            }
            if ui.button("< Frame").clicked() {
                self.clock.step(-1);
            }
            if ui.button("Frame >").clicked() {
                self.clock.step(1);
            }
            let mut looping = self.clock.is_looping();
            if ui.checkbox(&mut looping, "Loop").changed() {
                self.clock.set_looping(looping);
            }
            let mut speed = self.clock.speed();
            let range = crate::clock::SPEED_RANGE.0..=crate::clock::SPEED_RANGE.1;
            let slider = egui::Slider::new(&mut speed, range)
                .logarithmic(true)
                .suffix("×")
                .text("speed");
            if ui.add(slider).changed() {
                self.clock.set_speed(speed);
            }
            ui.separator();
            ui.label(RichText::new(self.counter_text()).monospace());
        });
        self.timeline_ui(ui);
        ui.add_space(4.0);
    }

    /// `time / duration  frame n / N` for the transport.
    pub fn counter_text(&self) -> String {
        format!(
            "{:.2} s / {:.2} s   frame {} / {}",
            self.clock.time(),
            self.clock.duration(),
            self.clock.frame(),
            self.clock.num_frames()
        )
    }

    /// The timeline bar (click or drag to scrub; snaps to frames) with the waveform strip under it.
    fn timeline_ui(&mut self, ui: &mut Ui) {
        let height = TIMELINE_HEIGHT
            + if self.audio.is_some() {
                WAVEFORM_HEIGHT
            } else {
                0.0
            };
        let (response, painter) =
            ui.allocate_painter(vec2(ui.available_width(), height), Sense::click_and_drag());
        let rect = response.rect;
        let duration = self.clock.duration();
        response.widget_info(|| WidgetInfo::slider(true, self.clock.time(), "timeline"));
        if (response.dragged() || response.clicked())
            && let Some(p) = response.interact_pointer_pos()
        {
            let t = ((p.x - rect.min.x) / rect.width()).clamp(0.0, 1.0) as f64 * duration;
            self.clock.seek(t);
        }
        let x_of = |t: f64| rect.min.x + (t / duration.max(1e-9)) as f32 * rect.width();
        let bar = Rect::from_min_size(rect.min, vec2(rect.width(), TIMELINE_HEIGHT));
        let visuals = ui.visuals();
        painter.rect_filled(bar.shrink2(vec2(0.0, 5.0)), 3.0, visuals.extreme_bg_color);
        let played = Rect::from_min_max(bar.min, pos2(x_of(self.clock.time()), bar.max.y));
        painter.rect_filled(
            played.shrink2(vec2(0.0, 5.0)),
            3.0,
            visuals.selection.bg_fill,
        );
        if let Some(track) = &self.audio {
            let strip = Rect::from_min_max(pos2(rect.min.x, bar.max.y), rect.max);
            painter.rect_filled(strip, 0.0, visuals.extreme_bg_color);
            let mid = strip.center().y;
            let half = strip.height() * 0.45;
            let n = strip.width().max(1.0) as usize;
            for (k, col) in track.waveform.columns(0.0, duration, n).iter().enumerate() {
                let x = strip.min.x + k as f32 + 0.5;
                let colour = if col.speech { SPEECH } else { NON_SPEECH };
                if col.speech {
                    painter.line_segment(
                        [pos2(x, strip.min.y), pos2(x, strip.max.y)],
                        Stroke::new(1.0, SPEECH_BAND),
                    );
                }
                let (y0, y1) = (
                    mid - col.max.clamp(-1.0, 1.0) * half,
                    mid - col.min.clamp(-1.0, 1.0) * half,
                );
                painter.line_segment(
                    [pos2(x, y0), pos2(x, y1.max(y0 + 1.0))],
                    Stroke::new(1.0, colour),
                );
            }
        }
        let x = x_of(self.clock.time());
        painter.line_segment(
            [pos2(x, rect.min.y), pos2(x, rect.max.y)],
            Stroke::new(2.0, visuals.strong_text_color()),
        );
    }

    fn rotations_ui(&mut self, ui: &mut Ui) {
        ui.heading("Joint rotations");
        if self.motions.len() > 1 {
            self.inspected = self.inspected.min(self.motions.len() - 1);
            for (i, m) in self.motions.iter().enumerate() {
                let text = RichText::new(m.label()).color(layout::motion_colour(i));
                ui.selectable_value(&mut self.inspected, i, text);
            }
            ui.separator();
        }
        let Some(m) = self.motions.get(self.inspected) else {
            return;
        };
        let frame = m.frame_at(self.clock.time());
        ui.label(format!(
            "{}: frame {frame} of {} ({:.0} fps)",
            m.label(),
            m.bvh.num_frames(),
            m.bvh.fps()
        ));
        let hovered = self
            .hovered
            .filter(|h| h.motion == self.inspected)
            .map(|h| h.point);
        egui::ScrollArea::both()
            .auto_shrink([false, false])
            .show(ui, |ui| {
                egui::Grid::new("rotation_grid")
                    .striped(true)
                    .num_columns(2)
                    .show(ui, |ui| {
                        for (j, joint) in m.bvh.joints().iter().enumerate() {
                            let name = RichText::new(&joint.name).monospace().size(12.0);
                            ui.label(if hovered == Some(j) {
                                name.strong().color(ui.visuals().warn_fg_color)
                            } else {
                                name
                            });
                            let values: Vec<String> = m
                                .rotations(j, frame)
                                .iter()
                                .map(|(c, v)| format!("{}{:7.2}", &c[..1], v))
                                .collect();
                            ui.label(RichText::new(values.join(" ")).monospace().size(12.0));
                            ui.end_row();
                        }
                    });
            });
    }

    /// The 3D view: grid, figures, legend, hover label; drag to orbit, right/middle-drag or
    /// shift-drag to pan, scroll to zoom, double-click to frame the upper body.
    fn view_ui(&mut self, ui: &mut Ui) {
        let (response, painter) = ui.allocate_painter(ui.available_size(), Sense::click_and_drag());
        response.widget_info(|| WidgetInfo::labeled(egui::Role::Image, true, "3D view"));
        let area = response.rect;
        painter.rect_filled(area, 0.0, BACKGROUND);
        let n = self.motions.len();
        let viewports = layout::viewports(area, n, self.layout);
        if let (Some(request), Some(first)) = (self.view_request, viewports.first()) {
            self.apply_view(request, first.aspect_ratio() as f64);
            // The first passes lay out the panels and may give the view another size: keep
            // framing until the size holds still.
            if self.last_area == Some(area) && !ui.ctx().will_discard() {
                self.view_request = None;
            } else {
                ui.ctx().request_repaint();
            }
        }
        self.last_area = Some(area);

        let delta = response.drag_delta();
        let shift = ui.input(|i| i.modifiers.shift);
        if response.dragged_by(PointerButton::Primary) && !shift {
            self.camera.orbit(delta.x as f64, delta.y as f64);
        } else if response.dragged_by(PointerButton::Secondary)
            || response.dragged_by(PointerButton::Middle)
            || (response.dragged_by(PointerButton::Primary) && shift)
        {
            let h = viewports.first().map_or(area.height(), |r| r.height());
            self.camera.pan(delta.x as f64, delta.y as f64, h as f64);
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                self.camera.zoom(scroll as f64 / 50.0);
            }
        }
        if response.double_clicked() {
            self.request_view(ViewRequest::UpperBody);
        }

        self.projections = viewports
            .iter()
            .map(|r| self.camera.projection(*r))
            .collect();
        let frames: Vec<usize> = (0..n).map(|i| self.frame_of(i)).collect();
        let points: Vec<Vec<glam::DVec3>> =
            (0..n).map(|i| self.motions[i].points(frames[i])).collect();

        // Grid: once per distinct viewport (all overlaid motions share one).
        let mut grid_drawn: Vec<Rect> = Vec::new();
        for (i, proj) in self.projections.iter().enumerate() {
            let rect = proj.viewport();
            if grid_drawn.contains(&rect) {
                continue;
            }
            grid_drawn.push(rect);
            let clipped = painter.with_clip_rect(rect);
            let ground = self
                .motions
                .iter()
                .map(Motion::ground)
                .fold(f64::INFINITY, f64::min);
            let size = self.motions[i].bounds(0).map_or(1.0, |b| b.max.y - b.min.y);
            let spacing = layout::grid_spacing(size);
            for (a, b) in layout::ground_grid(self.camera.target, ground, spacing, 10) {
                if let Some((a, b)) = proj.project_segment(a, b) {
                    clipped.line_segment([a.pos, b.pos], Stroke::new(1.0, GRID));
                }
            }
        }

        for (i, proj) in self.projections.iter().enumerate() {
            let clipped = painter.with_clip_rect(proj.viewport());
            draw_figure(
                &clipped,
                proj,
                &self.motions[i],
                &points[i],
                layout::motion_colour(i),
            );
        }

        self.hovered = response
            .hover_pos()
            .and_then(|p| self.point_near(p, &points));
        if let Some(h) = self.hovered {
            let proj = &self.projections[h.motion];
            if let Some(sp) = proj.project(points[h.motion][h.point]) {
                let m = &self.motions[h.motion];
                painter.circle_stroke(sp.pos, JOINT_RADIUS + 3.0, Stroke::new(1.5, Color32::WHITE));
                let kind = if m.is_end_site(h.point) {
                    " (end site)"
                } else {
                    ""
                };
                label(
                    &painter,
                    sp.pos + vec2(10.0, -10.0),
                    &format!("{}{kind}", m.point_name(h.point)),
                );
            }
        }
        self.legend_ui(&painter, &viewports);
    }

    /// Legend: in overlay, every motion's colour and file at the top left; side by side, each
    /// column's own at its top left (clipped to its column).
    fn legend_ui(&self, painter: &egui::Painter, viewports: &[Rect]) {
        for (i, m) in self.motions.iter().enumerate() {
            let clip = viewports[i];
            let row = if self.layout == Layout::Overlay { i } else { 0 };
            let painter = painter.with_clip_rect(legend_rect(clip, row + 1));
            let corner = clip.min + vec2(LEGEND_MARGIN, LEGEND_MARGIN + LEGEND_ROW * row as f32);
            let colour = layout::motion_colour(i);
            painter.circle_filled(corner + vec2(5.0, 8.0), 5.0, colour);
            painter.text(
                corner + vec2(16.0, 0.0),
                Align2::LEFT_TOP,
                m.label(),
                FontId::proportional(14.0),
                colour,
            );
            let info = format!(
                "{:.0} fps, {} frames, {:.2} s",
                m.bvh.fps(),
                m.bvh.num_frames(),
                m.bvh.duration()
            );
            painter.text(
                corner + vec2(16.0, 17.0),
                Align2::LEFT_TOP,
                info,
                FontId::proportional(12.0),
                LEGEND_INFO,
            );
        }
    }

    /// The nearest point to screen position `p` within the hover radius, over all viewports.
    fn point_near(&self, p: Pos2, points: &[Vec<glam::DVec3>]) -> Option<PointRef> {
        let mut best: Option<(f32, PointRef)> = None;
        for (motion, proj) in self.projections.iter().enumerate() {
            if !proj.viewport().contains(p) {
                continue;
            }
            for (point, &w) in points[motion].iter().enumerate() {
                let Some(sp) = proj.project(w) else { continue };
                let d = sp.pos.distance(p);
                if d <= HOVER_RADIUS && best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, PointRef { motion, point }));
                }
            }
        }
        best.map(|(_, r)| r)
    }

    /// Frame all figures (reset: from the front) or their upper bodies (keeping the direction, or
    /// from the front or side), then apply the requested zoom.
    fn apply_view(&mut self, request: ViewRequest, aspect: f64) {
        let whole = request == ViewRequest::Reset;
        let bounds = self.motions.iter().enumerate().filter_map(|(i, m)| {
            let f = self.frame_of(i);
            if whole {
                m.bounds(f)
            } else {
                m.upper_body_bounds(f)
            }
        });
        let Some(bounds) = bounds.reduce(Bounds::union) else {
            return;
        };
        match request {
            ViewRequest::Reset | ViewRequest::FrontUpperBody => {
                self.camera = OrbitCamera::default()
            }
            ViewRequest::SideUpperBody => {
                self.camera = OrbitCamera::default();
                self.camera.set_side();
            }
            ViewRequest::UpperBody => {}
        }
        self.camera.frame(bounds, aspect);
        if self.view_zoom != 1.0 {
            // OrbitCamera::zoom: one step brings the eye 10 % closer.
            self.camera.zoom(-self.view_zoom.ln() / 0.9_f64.ln());
        }
    }
}

/// Legend geometry: margin from the view's corner and height of one entry, in points.
const LEGEND_MARGIN: f32 = 8.0;
const LEGEND_ROW: f32 = 36.0;
/// Second legend line (frame rate, length).
const LEGEND_INFO: Color32 = Color32::from_rgb(150, 154, 162);

/// Where the legend of `entries` motions sits in a view: its top-left corner, over at most the
/// view's width.
pub fn legend_rect(viewport: Rect, entries: usize) -> Rect {
    let height = 2.0 * LEGEND_MARGIN + LEGEND_ROW * entries as f32;
    Rect::from_min_max(
        viewport.min,
        pos2(
            viewport.max.x,
            (viewport.min.y + height).min(viewport.max.y),
        ),
    )
}

/// Waveform colour where there is speech, and elsewhere.
const SPEECH: Color32 = Color32::from_rgb(110, 200, 120);
const NON_SPEECH: Color32 = Color32::from_rgb(110, 110, 120);
/// Background of the strip where there is speech.
const SPEECH_BAND: Color32 = Color32::from_rgb(30, 52, 36);

/// Bones as lines, then joints and end sites as dots on top.
fn draw_figure(
    painter: &egui::Painter,
    proj: &Projection,
    m: &Motion,
    points: &[glam::DVec3],
    colour: Color32,
) {
    for (i, &p) in points.iter().enumerate() {
        let Some(parent) = m.point_parent(i) else {
            continue;
        };
        if let Some((a, b)) = proj.project_segment(points[parent], p) {
            painter.line_segment([a.pos, b.pos], Stroke::new(BONE_WIDTH, colour));
        }
    }
    let dot = joint_colour(colour);
    for (i, &p) in points.iter().enumerate() {
        if let Some(sp) = proj.project(p) {
            let r = if m.is_end_site(i) {
                END_SITE_RADIUS
            } else {
                JOINT_RADIUS
            };
            painter.circle_filled(sp.pos, r, dot);
        }
    }
}

/// A text label on a dark box.
fn label(painter: &egui::Painter, at: Pos2, text: &str) {
    let galley =
        painter.layout_no_wrap(text.to_owned(), FontId::proportional(13.0), Color32::WHITE);
    let rect = Rect::from_min_size(at, galley.size()).expand(3.0);
    painter.rect(
        rect,
        3.0,
        Color32::from_black_alpha(200),
        Stroke::NONE,
        StrokeKind::Inside,
    );
    painter.galley(at, galley, Color32::WHITE);
}
