//! `gesturegen preview …` and the `preview` bin end to end with the built binaries.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;
use common::stderr;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("crates/viewer/tests/fixtures")
        .join(name)
}

fn run(bin: &str, args: &[&std::ffi::OsStr]) -> Output {
    Command::new(bin)
        .args(args)
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap()
}

#[test]
fn screenshot_writes_a_png_of_the_asked_size_and_refuses_to_overwrite() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("shot.png");
    let trinity = fixture("trinity_like_20fps.bvh");
    let meredith = fixture("meredith_walk_120fps_240frames.bvh");
    let wav = fixture("english_8k_mono.wav");
    let args = [
        "preview".as_ref(),
        trinity.as_os_str(),
        meredith.as_os_str(),
        "--audio".as_ref(),
        wav.as_os_str(),
        "--screenshot".as_ref(),
        out.as_os_str(),
        "--frame".as_ref(),
        "12".as_ref(),
        "--size".as_ref(),
        "640x360".as_ref(),
    ];
    let o = run(env!("CARGO_BIN_EXE_gesturegen"), &args);
    assert!(o.status.success(), "{}", stderr(&o));
    let bytes = std::fs::read(&out).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    // IHDR: width and height, big-endian, at bytes 16..24.
    assert_eq!(u32::from_be_bytes(bytes[16..20].try_into().unwrap()), 640);
    assert_eq!(u32::from_be_bytes(bytes[20..24].try_into().unwrap()), 360);

    let o = run(env!("CARGO_BIN_EXE_gesturegen"), &args);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("shot.png: already exists (pass --force to overwrite)"),
        "{}",
        stderr(&o)
    );
    assert_eq!(std::fs::read(&out).unwrap(), bytes, "left alone");
}

#[test]
fn preview_bin_is_the_same_command() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("frame.png");
    let trinity = fixture("trinity_like_20fps.bvh");
    let o = run(
        env!("CARGO_BIN_EXE_preview"),
        &[
            trinity.as_os_str(),
            "--screenshot".as_ref(),
            out.as_os_str(),
            "--frame".as_ref(),
            "40".as_ref(),
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("error: frame 40 is out of range: the timeline has 40 frames (0..=39)"),
        "{}",
        stderr(&o)
    );
    assert!(!out.exists());
}

#[test]
fn without_a_display_the_error_explains_both_ways_out() {
    let trinity = fixture("trinity_like_20fps.bvh");
    let o = run(
        env!("CARGO_BIN_EXE_gesturegen"),
        &["preview".as_ref(), trinity.as_os_str()],
    );
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(
        err.contains("neither DISPLAY nor WAYLAND_DISPLAY is set"),
        "{err}"
    );
    assert!(err.contains("--screenshot OUT.png --frame N"), "{err}");
    assert!(err.contains("xvfb-run"), "{err}");
}

#[test]
fn bad_input_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("broken.bvh");
    std::fs::write(&bad, "HIERARCHY\nROOT Hips\n{\n").unwrap();
    let out = dir.path().join("x.png");
    let o = run(
        env!("CARGO_BIN_EXE_gesturegen"),
        &[
            "preview".as_ref(),
            bad.as_os_str(),
            "--screenshot".as_ref(),
            out.as_os_str(),
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("broken.bvh"), "{}", stderr(&o));
    let o = run(
        env!("CARGO_BIN_EXE_gesturegen"),
        &[
            "preview".as_ref(),
            "--size".as_ref(),
            "12".as_ref(),
            bad.as_os_str(),
        ],
    );
    assert_eq!(o.status.code(), Some(2), "usage error");
    assert!(
        stderr(&o).contains("is not a size like 1280x720"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn export_without_ffmpeg_fails_cleanly_and_leaves_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("clip.gif");
    let trinity = fixture("trinity_like_20fps.bvh");
    let o = Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .args([
            "preview".as_ref(),
            trinity.as_os_str(),
            "--export-gif".as_ref(),
            out.as_os_str(),
        ])
        .args(["--to", "0.2", "--size", "320x200"])
        .env("FFMPEG", dir.path().join("missing-ffmpeg"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("missing-ffmpeg: cannot run it"),
        "{}",
        stderr(&o)
    );
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        0,
        "no output, no temporary file"
    );

    let o = run(
        env!("CARGO_BIN_EXE_gesturegen"),
        &[
            "preview".as_ref(),
            trinity.as_os_str(),
            "--export-gif".as_ref(),
            out.as_os_str(),
            "--screenshot".as_ref(),
            "x.png".as_ref(),
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

/// Render `file` at frame 20 with `extra` arguments; the PNG and stderr.
fn shot(file: &Path, extra: &[&str], dir: &Path, name: &str) -> (Vec<u8>, String) {
    let out = dir.join(name);
    let o = Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .arg("preview")
        .arg(file)
        .arg("--screenshot")
        .arg(&out)
        .args(["--frame", "20", "--size", "480x320"])
        .args(extra)
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .env_remove("XDG_RUNTIME_DIR")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    (std::fs::read(&out).unwrap(), stderr(&o))
}

#[test]
fn screenshots_frame_the_upper_body_by_default_and_take_a_view_and_a_zoom() {
    let dir = tempfile::tempdir().unwrap();
    let trinity = fixture("trinity_like_20fps.bvh");
    let (default, err) = shot(&trinity, &[], dir.path(), "default.png");
    // Only the one line of the command: no driver noise about the missing XDG_RUNTIME_DIR.
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.starts_with("wrote "), "{err}");
    let (front, _) = shot(&trinity, &["--view", "front"], dir.path(), "front.png");
    assert_eq!(default, front);
    let (side, _) = shot(&trinity, &["--view", "side"], dir.path(), "side.png");
    let (fit, _) = shot(&trinity, &["--view", "fit"], dir.path(), "fit.png");
    let (zoomed, _) = shot(&trinity, &["--zoom", "2"], dir.path(), "zoomed.png");
    for (name, other) in [("side", &side), ("fit", &fit), ("zoom 2", &zoomed)] {
        assert_ne!(&default, other, "{name} looks like the default view");
    }
    let o = run(
        env!("CARGO_BIN_EXE_gesturegen"),
        &[
            "preview".as_ref(),
            trinity.as_os_str(),
            "--zoom".as_ref(),
            "0".as_ref(),
        ],
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("is not a zoom factor from 0.1 to 10"),
        "{}",
        stderr(&o)
    );
}

#[cfg(unix)]
#[test]
fn exported_videos_get_the_file_mode_of_every_other_output() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    // A stand-in for ffmpeg: swallows the frames and writes a GIF header to its last argument.
    let fake = dir.path().join("fake-ffmpeg");
    std::fs::write(
        &fake,
        "#!/bin/sh\nfor a in \"$@\"; do out=$a; done\ncat > /dev/null\nprintf GIF89a > \"$out\"\n",
    )
    .unwrap();
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let out = dir.path().join("clip.gif");
    let trinity = fixture("trinity_like_20fps.bvh");
    let o = Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .arg("preview")
        .arg(&trinity)
        .arg("--export-gif")
        .arg(&out)
        .args(["--to", "0.2", "--size", "320x200"])
        .env("FFMPEG", &fake)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read(&out).unwrap(), b"GIF89a");
    let bvh_out = dir.path().join("copy.bvh");
    let o = Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .args(["bvh", "resave"])
        .arg(&trinity)
        .arg("-o")
        .arg(&bvh_out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode(&out), mode(&bvh_out));
    assert_ne!(mode(&out) & 0o044, 0, "mode {:o}", mode(&out));
}
