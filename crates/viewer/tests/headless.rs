//! Headless tests of the whole viewer through the egui_kittest harness (wgpu on a software
//! adapter): where the figure's pixels are, snapshots, and interaction (play/pause, keys, scrub,
//! hover, layout, file reload).

use std::path::{Path, PathBuf};

use egui::{Color32, Pos2, Rect, pos2};
use egui_kittest::kittest::Queryable;
use egui_kittest::{Harness, SnapshotOptions};
use glam::DVec3;
use viewer::app::{BACKGROUND, BONE_WIDTH, JOINT_RADIUS, joint_colour, legend_rect};
use viewer::layout::motion_colour;
use viewer::{Layout, Motion, Viewer};

const TRINITY: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/trinity_like_20fps.bvh"
);
const MEREDITH: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/meredith_walk_120fps_240frames.bvh"
);
const SPEECH_WAV: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/english_8k_mono.wav"
);

fn load(paths: &[&str]) -> Viewer {
    let options = viewer::ViewerOptions::new(paths.iter().map(PathBuf::from).collect());
    options.load().unwrap()
}

fn harness(viewer: Viewer, size: (f32, f32)) -> Harness<'static, Viewer> {
    Harness::builder()
        .with_size(egui::vec2(size.0, size.1))
        .with_step_dt(0.05)
        .build_ui_state(|ui, v: &mut Viewer| v.ui(ui), viewer)
}

/// World positions of every FK point straight from the bvh crate, shifted like the viewer shifts
/// each figure: by the root's start position on the floor.
fn fk_display_points(path: &str, frame: usize) -> Vec<DVec3> {
    let bvh = bvh::Bvh::from_path(path).unwrap();
    let root0 = bvh.world_positions_at(0)[0];
    let anchor = DVec3::new(root0[0], 0.0, root0[2]);
    bvh.world_positions_at(frame)
        .iter()
        .map(|p| DVec3::from_array(*p) - anchor)
        .collect()
}

fn close(a: image::Rgba<u8>, b: Color32, tol: u8) -> bool {
    (0..3).all(|k| a[k].abs_diff([b.r(), b.g(), b.b()][k]) <= tol)
}

fn pixel(img: &image::RgbaImage, p: Pos2) -> Option<image::Rgba<u8>> {
    let (x, y) = (p.x.floor() as i64, p.y.floor() as i64);
    (x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height())
        .then(|| *img.get_pixel(x as u32, y as u32))
}

fn distance_to_segment(p: Pos2, a: Pos2, b: Pos2) -> f32 {
    let ab = b - a;
    let t = if ab.length_sq() > 0.0 {
        ((p - a).dot(ab) / ab.length_sq()).clamp(0.0, 1.0)
    } else {
        0.0
    };
    p.distance(a + ab * t)
}

/// Check one motion's figure in a rendered image against forward kinematics: every joint and end
/// site has a dot of the joint colour at its projected position, and every pixel of the bone
/// colour inside `viewport` lies on a projected bone. Returns the number of bone pixels seen.
fn assert_figure_matches_fk(
    img: &image::RgbaImage,
    viewer: &Viewer,
    motion: usize,
    fk: &[DVec3],
    viewport: Rect,
) -> usize {
    let m = &viewer.motions[motion];
    let proj = viewer.camera.projection(viewport);
    let colour = motion_colour(motion);
    let dot = joint_colour(colour);
    let screen: Vec<Pos2> = fk
        .iter()
        .map(|&p| proj.project(p).expect("in front of the camera").pos)
        .collect();
    for (i, &s) in screen.iter().enumerate() {
        assert!(
            viewport.contains(s),
            "{} projects outside the view: {s:?}",
            m.point_name(i)
        );
        let found = (-1..=1).any(|dx| {
            (-1..=1).any(|dy| {
                pixel(img, s + egui::vec2(dx as f32, dy as f32))
                    .is_some_and(|px| close(px, dot, 24))
            })
        });
        assert!(
            found,
            "no joint dot at {s:?} for {} (pixel {:?})",
            m.point_name(i),
            pixel(img, s)
        );
    }
    let bones: Vec<(Pos2, Pos2)> = (0..m.num_points())
        .filter_map(|i| m.point_parent(i).map(|p| (screen[p], screen[i])))
        .collect();
    let legend = legend_rect(viewport, viewer.motions.len());
    let mut bone_pixels = 0;
    for y in viewport.min.y as u32..viewport.max.y as u32 {
        for x in viewport.min.x as u32..viewport.max.x as u32 {
            // The legend's swatch and file name are drawn in the motion's colour too.
            if legend.contains(pos2(x as f32, y as f32)) || !close(*img.get_pixel(x, y), colour, 12)
            {
                continue;
            }
            bone_pixels += 1;
            let c = pos2(x as f32 + 0.5, y as f32 + 0.5);
            let d = bones
                .iter()
                .map(|&(a, b)| distance_to_segment(c, a, b))
                .fold(f32::INFINITY, f32::min);
            assert!(
                d <= BONE_WIDTH / 2.0 + 1.5,
                "bone-coloured pixel at {c:?} is {d:.1} px from every bone"
            );
        }
    }
    bone_pixels
}

#[test]
fn figure_pixels_sit_where_forward_kinematics_puts_the_joints() {
    let frame = 10;
    let mut h = harness(load(&[TRINITY]), (800.0, 600.0));
    h.state_mut().clock.set_frame(frame);
    h.run();
    let img = h.render().unwrap();
    let v = h.state();
    assert_eq!(v.frame_of(0), frame);
    let viewport = v.projection(0).unwrap().viewport();
    let fk = fk_display_points(TRINITY, frame);
    assert_eq!(fk.len(), 71, "57 joints + 14 end sites");
    let bone_pixels = assert_figure_matches_fk(&img, v, 0, &fk, viewport);
    assert!(bone_pixels > 500, "only {bone_pixels} bone pixels");
    // The corners of the view are background.
    let corner = viewport.max - egui::vec2(3.0, 3.0);
    assert!(close(pixel(&img, corner).unwrap(), BACKGROUND, 2));
}

#[test]
fn two_files_side_by_side_each_match_their_own_forward_kinematics() {
    // Meredith is 120 fps, the timeline runs at the first file's 20 fps: frame 6 = 0.3 s = her 36.
    let mut h = harness(load(&[TRINITY, MEREDITH]), (1000.0, 560.0));
    h.state_mut().clock.set_frame(6);
    h.run();
    let img = h.render().unwrap();
    let v = h.state();
    assert_eq!(v.layout, Layout::SideBySide);
    assert_eq!((v.frame_of(0), v.frame_of(1)), (6, 36));
    let left = v.projection(0).unwrap().viewport();
    let right = v.projection(1).unwrap().viewport();
    assert!(left.max.x < right.min.x, "{left:?} {right:?}");
    assert!(assert_figure_matches_fk(&img, v, 0, &fk_display_points(TRINITY, 6), left) > 300);
    assert!(assert_figure_matches_fk(&img, v, 1, &fk_display_points(MEREDITH, 36), right) > 100);
    // Neither colour strays into the other's column.
    let count = |rect: Rect, c: Color32| {
        let mut n = 0;
        for y in rect.min.y as u32..rect.max.y as u32 {
            for x in rect.min.x as u32..rect.max.x as u32 {
                n += usize::from(close(*img.get_pixel(x, y), c, 12));
            }
        }
        n
    };
    assert_eq!(count(right, motion_colour(0)), 0);
    assert_eq!(count(left, motion_colour(1)), 0);
}

#[test]
fn snapshot_single_trinity_frame() {
    let mut h = harness(load(&[TRINITY]), (800.0, 500.0));
    h.state_mut().clock.set_frame(10);
    h.run();
    h.snapshot_options("trinity_like_frame_10", &SnapshotOptions::default());
}

#[test]
fn snapshot_two_motions_side_by_side_with_audio() {
    let mut options = viewer::ViewerOptions::new(vec![MEREDITH.into(), TRINITY.into()]);
    options.audio = Some(SPEECH_WAV.into());
    let mut h = harness(options.load().unwrap(), (1100.0, 560.0));
    h.state_mut().clock.set_frame(60);
    h.run();
    h.snapshot("meredith_and_trinity_side_by_side");
}

#[test]
fn play_pause_button_and_space_key_drive_the_clock() {
    let mut h = harness(load(&[TRINITY]), (800.0, 500.0));
    h.run();
    assert!(!h.state().clock.is_playing());
    h.get_by_label("Play").click();
    h.run_steps(2);
    assert!(h.state().clock.is_playing());
    let t0 = h.state().clock.time();
    h.run_steps(6);
    let t1 = h.state().clock.time();
    // Six steps of 0.05 s of harness time at 1× speed.
    assert!((t1 - t0 - 0.3).abs() < 1e-6, "{t0} → {t1}");
    h.get_by_label("Pause");
    h.key_press(egui::Key::Space);
    h.run_steps(2);
    assert!(!h.state().clock.is_playing());
    let t2 = h.state().clock.time();
    h.run_steps(5);
    assert_eq!(h.state().clock.time(), t2);
    h.get_by_label("Play");
}

#[test]
fn arrow_keys_step_frames_and_the_counter_follows() {
    let mut h = harness(load(&[TRINITY]), (800.0, 500.0));
    h.run();
    for _ in 0..3 {
        h.key_press(egui::Key::ArrowRight);
    }
    h.key_press(egui::Key::ArrowLeft);
    h.run();
    assert_eq!(h.state().clock.frame(), 2);
    h.get_by_label("0.10 s / 2.00 s   frame 2 / 40");
}

#[test]
fn dragging_on_the_timeline_scrubs_with_frame_snapping() {
    let mut h = harness(load(&[TRINITY]), (800.0, 500.0));
    h.run();
    let bar = h.get_by_label("timeline").rect();
    let at = |f: f32| pos2(bar.min.x + f * bar.width(), bar.center().y);
    h.drag_at(at(0.2));
    h.run();
    h.hover_at(at(0.6113));
    h.run();
    h.drop_at(at(0.6113));
    h.run();
    // 0.6113 × 2 s = 1.2226 s, nearest frame start at 20 fps: 1.20 s = frame 24.
    let c = &h.state().clock;
    assert_eq!(c.frame(), 24);
    assert!((c.time() - 1.2).abs() < 1e-12);
}

#[test]
fn hovering_a_joint_names_it() {
    let mut h = harness(load(&[TRINITY]), (800.0, 600.0));
    h.run();
    let v = h.state();
    let head = v.motions[0].bvh.joint_index("Head").unwrap();
    let p = v
        .projection(0)
        .unwrap()
        .project(fk_display_points(TRINITY, 0)[head])
        .unwrap()
        .pos;
    h.hover_at(p + egui::vec2(2.0, 1.0));
    h.run();
    assert_eq!(
        h.state().hovered,
        Some(viewer::app::PointRef {
            motion: 0,
            point: head
        })
    );
}

#[test]
fn rotation_panel_lists_the_current_frames_channels() {
    let mut h = harness(load(&[TRINITY]), (900.0, 600.0));
    h.state_mut().clock.set_frame(10);
    h.run();
    // The fixture's RightArm Zrotation is 70 + 10·sin(2π·f/40): 80 at frame 10, X and Y 0.
    h.get_by_label("RightArm");
    h.get_by_label("Z  80.00 X   0.00 Y   0.00");
}

#[test]
fn overlay_toggle_puts_both_figures_in_one_view() {
    let mut h = harness(load(&[TRINITY, MEREDITH]), (1000.0, 500.0));
    h.run();
    assert_ne!(
        h.state().projection(0).unwrap().viewport(),
        h.state().projection(1).unwrap().viewport()
    );
    h.get_by_label("Overlay").click();
    h.run();
    let v = h.state();
    assert_eq!(v.layout, Layout::Overlay);
    assert_eq!(
        v.projection(0).unwrap().viewport(),
        v.projection(1).unwrap().viewport()
    );
}

#[test]
fn frame_upper_body_zooms_in_on_the_spine_and_arms() {
    let mut h = harness(load(&[TRINITY]), (800.0, 600.0));
    h.run();
    let full = h.state().camera.distance;
    h.get_by_label("Frame upper body").click();
    h.run();
    let v = h.state();
    assert!(
        v.camera.distance < full * 0.9,
        "{} vs {full}",
        v.camera.distance
    );
    let fk = fk_display_points(TRINITY, 0);
    let proj = v.projection(0).unwrap();
    for name in ["Head", "RightHand", "LeftHand", "Hips"] {
        let p = proj
            .project(fk[v.motions[0].bvh.joint_index(name).unwrap()])
            .unwrap()
            .pos;
        assert!(proj.viewport().contains(p), "{name} at {p:?}");
    }
    let foot = proj
        .project(fk[v.motions[0].bvh.joint_index("RightToeBase").unwrap()])
        .unwrap()
        .pos;
    assert!(
        !proj.viewport().shrink(JOINT_RADIUS).contains(foot),
        "feet are cropped: {foot:?}"
    );
    h.get_by_label("Reset view").click();
    h.run();
    assert!((h.state().camera.distance - full).abs() < 1e-9);
}

fn shifted_copy(src: &str, dst: &Path, dy: f64) {
    // Raise the root (Yposition, the 2nd channel) of every frame by `dy`.
    let text = std::fs::read_to_string(src).unwrap();
    let (head, motion) = text.split_once("Frame Time:").unwrap();
    let mut lines = motion.lines();
    let mut out = format!("{head}Frame Time:{}\n", lines.next().unwrap());
    for line in lines {
        let mut v: Vec<f64> = line
            .split_whitespace()
            .map(|x| x.parse().unwrap())
            .collect();
        v[1] += dy;
        out += &v
            .iter()
            .map(|x| format!("{x}"))
            .collect::<Vec<_>>()
            .join(" ");
        out.push('\n');
    }
    std::fs::write(dst, out).unwrap();
}

#[test]
fn changed_file_is_reloaded_keeping_the_time_and_a_broken_one_keeps_the_old() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("live.bvh");
    std::fs::copy(TRINITY, &path).unwrap();
    let motion = Motion::load(&path).unwrap();
    let mut h = harness(Viewer::new(vec![motion], None), (800.0, 500.0));
    h.state_mut().clock.set_frame(7);
    h.run();
    let before = h.state().motions[0].points(7)[0];

    shifted_copy(TRINITY, &path, 25.0);
    h.run_steps(12); // 0.6 s of harness time: past one poll interval
    let v = h.state();
    assert_eq!(v.clock.frame(), 7, "time kept");
    assert!(v.reload_error(0).is_none());
    let after = v.motions[0].points(7)[0];
    assert!(
        (after - before - DVec3::new(0.0, 25.0, 0.0)).length() < 1e-6,
        "{before} → {after}"
    );

    std::fs::write(&path, "HIERARCHY\nROOT Hips\n{\n").unwrap();
    h.run_steps(12);
    let err = h.state().reload_error(0).expect("reload error").to_owned();
    assert!(err.contains("live.bvh"), "{err}");
    assert_eq!(
        h.state().motions[0].points(7)[0],
        after,
        "the last good version stays"
    );
    h.get_by_label(&format!("reload of live.bvh failed: {err}"));
}

#[cfg(feature = "screenshot")]
#[test]
fn screenshot_renders_the_requested_frame_to_png() {
    let mut options = viewer::ViewerOptions::new(vec![TRINITY.into()]);
    options.size = [640, 400];
    let png = viewer::screenshot(&options, 10).unwrap();
    let img = image::load_from_memory(&png).unwrap().to_rgba8();
    assert_eq!(img.dimensions(), (640, 400));
    // The PNG holds the same pixels as rendering the state directly, and those match FK.
    let mut state = options.load().unwrap();
    state.clock.set_frame(10);
    let (direct, drawn) = viewer::render(state, options.size).unwrap();
    assert!(img == direct, "the PNG differs from the direct rendering");
    let viewport = drawn.projection(0).unwrap().viewport();
    assert!(
        assert_figure_matches_fk(&img, &drawn, 0, &fk_display_points(TRINITY, 10), viewport) > 300
    );

    let err = viewer::screenshot(&options, 40).unwrap_err().to_string();
    assert_eq!(
        err,
        "frame 40 is out of range: the timeline has 40 frames (0..=39)"
    );
}

#[test]
fn dragging_the_view_orbits_and_scrolling_zooms() {
    let mut h = harness(load(&[TRINITY]), (800.0, 600.0));
    h.run();
    let before = h.state().camera;
    let centre = h.get_by_label("3D view").rect().center();
    h.drag_at(centre);
    h.run();
    h.hover_at(centre + egui::vec2(50.0, 0.0));
    h.run();
    h.drop_at(centre + egui::vec2(50.0, 0.0));
    h.run();
    let orbited = h.state().camera;
    assert!(orbited.yaw != before.yaw, "yaw {} unchanged", before.yaw);
    assert_eq!(
        (orbited.distance, orbited.target),
        (before.distance, before.target)
    );

    h.hover_at(centre);
    h.event(egui::Event::MouseWheel {
        unit: egui::MouseWheelUnit::Point,
        delta: egui::vec2(0.0, 50.0),
        phase: egui::TouchPhase::Move,
        source: egui::MouseWheelSource::Wheel,
        modifiers: egui::Modifiers::NONE,
    });
    h.run_steps(20);
    assert!(
        h.state().camera.distance < orbited.distance,
        "scrolling up zooms in"
    );
}

#[test]
fn a_file_without_frames_draws_nothing_and_does_not_panic() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("empty.bvh");
    let text = std::fs::read_to_string(TRINITY).unwrap();
    let header = &text[..text.find("MOTION").unwrap()];
    std::fs::write(
        &path,
        format!("{header}MOTION\nFrames: 0\nFrame Time: 0.05\n"),
    )
    .unwrap();
    let mut h = harness(
        Viewer::new(vec![Motion::load(&path).unwrap()], None),
        (600.0, 400.0),
    );
    h.run();
    h.key_press(egui::Key::ArrowRight);
    h.get_by_label("Play").click();
    h.run_steps(3);
    let v = h.state();
    assert_eq!((v.clock.frame(), v.clock.num_frames()), (0, 1));
    assert!(v.motions[0].points(0).is_empty());
    h.get_by_label("empty.bvh: frame 0 of 0 (20 fps)");
}

/// A stand-in for ffmpeg: records its arguments and the number of bytes it was fed.
#[cfg(all(unix, feature = "screenshot"))]
fn fake_ffmpeg(dir: &Path, exit: &str) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let script = dir.join("ffmpeg");
    let log = dir.join("args.txt");
    std::fs::write(
        &script,
        format!(
            "#!/bin/sh\necho \"$@\" > '{}'\nfor a; do out=\"$a\"; done\nwc -c > \"$out\"\n{exit}\n",
            log.display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
    script
}

#[cfg(all(unix, feature = "screenshot"))]
#[test]
fn video_export_feeds_ffmpeg_one_raw_rgba_frame_per_video_frame() {
    let dir = tempfile::tempdir().unwrap();
    let mut options = viewer::ViewerOptions::new(vec![TRINITY.into(), MEREDITH.into()]);
    options.size = [321, 200]; // odd width: rounded down to even for the encoders
    options.audio = Some(SPEECH_WAV.into());
    let export = viewer::VideoExport {
        out: dir.path().join("clip.mp4"),
        format: viewer::VideoFormat::Mp4,
        from: 0.5,
        to: Some(0.75),
        ffmpeg: fake_ffmpeg(dir.path(), "exit 0"),
    };
    // 0.5 s to 0.75 s at the timeline's 20 fps: 6 frames.
    assert_eq!(viewer::export_video(&options, &export).unwrap(), 6);
    let bytes: usize = std::fs::read_to_string(&export.out)
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    assert_eq!(bytes, 6 * 320 * 200 * 4);
    let args = std::fs::read_to_string(dir.path().join("args.txt")).unwrap();
    for expected in [
        "-f rawvideo -pix_fmt rgba",
        "-video_size 320x200 -framerate 20 -i -",
        "-ss 0.5 -t 0.25 -i ",
        "-f mp4",
    ] {
        assert!(args.contains(expected), "{expected:?} not in {args}");
    }
    assert!(args.contains("english_8k_mono.wav"), "{args}");
}

#[cfg(all(unix, feature = "screenshot"))]
#[test]
fn video_export_errors_name_ffmpeg_and_the_range() {
    let dir = tempfile::tempdir().unwrap();
    let options = viewer::ViewerOptions::new(vec![TRINITY.into()]);
    let mut export = viewer::VideoExport {
        out: dir.path().join("clip.gif"),
        format: viewer::VideoFormat::Gif,
        from: 0.0,
        to: Some(0.1),
        ffmpeg: dir.path().join("no-such-ffmpeg"),
    };
    let err = viewer::export_video(&options, &export)
        .unwrap_err()
        .to_string();
    assert!(err.contains("no-such-ffmpeg: cannot run it"), "{err}");
    assert!(err.contains("apt-get install ffmpeg"), "{err}");

    export.ffmpeg = fake_ffmpeg(dir.path(), "echo 'Unknown encoder' >&2; exit 1");
    let err = viewer::export_video(&options, &export)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("encoding failed (exit status: 1): Unknown encoder"),
        "{err}"
    );

    export.from = 3.0;
    export.to = None;
    let err = viewer::export_video(&options, &export)
        .unwrap_err()
        .to_string();
    assert_eq!(
        err,
        "the time range 3 s to 2 s is empty or outside the timeline (0 to 2.000 s)"
    );
}

#[test]
fn snapshot_overlay_with_a_hovered_joint() {
    let mut viewer = load(&[TRINITY, MEREDITH]);
    viewer.layout = Layout::Overlay;
    viewer.show_rotations = false;
    let mut h = harness(viewer, (700.0, 500.0));
    h.state_mut().clock.set_frame(20);
    h.run();
    let v = h.state();
    let hand = v.motions[0].bvh.joint_index("RightHand").unwrap();
    let p = v
        .projection(0)
        .unwrap()
        .project(fk_display_points(TRINITY, 20)[hand])
        .unwrap()
        .pos;
    h.hover_at(p);
    h.run();
    assert_eq!(
        h.state().hovered,
        Some(viewer::app::PointRef {
            motion: 0,
            point: hand
        })
    );
    h.snapshot("overlay_hovering_right_hand");
}
