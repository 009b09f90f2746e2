//! `gesturegen synth` end to end: a real speech WAV in, Trinity-skeleton BVH out; errors as one line
//! with exit code 1.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;
use common::stderr;

fn audio_fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("crates/audio/tests/fixtures")
        .join(name)
}

fn synth(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .arg("synth")
        .args(args)
        .output()
        .unwrap()
}

fn run(input: &Path, output: &Path, extra: &[&str]) -> Output {
    let mut args = vec![input.as_os_str(), "-o".as_ref(), output.as_os_str()];
    args.extend(extra.iter().map(std::ffi::OsStr::new));
    synth(&args)
}

#[test]
fn real_speech_gives_60fps_trinity_motion_of_the_audio_length() {
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("english.bvh");
    let out = run(
        &audio_fixture("english_8k_mono.wav"),
        &out_path,
        &["--seed", "3"],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stderr(&out).contains("256 frames"), "{}", stderr(&out));
    let motion = bvh::Bvh::from_path(&out_path).unwrap();
    let template: bvh::Bvh = include_str!("../assets/trinity_template.bvh")
        .parse()
        .unwrap();
    assert_eq!(motion.joints(), template.joints());
    // 34 122 samples at 8 kHz = 4.265 s → 256 frames at 60 fps.
    assert_eq!(motion.num_frames(), 256);
    assert!((motion.fps() - 60.0).abs() < 1e-6);
}

#[test]
fn a_seed_fixes_the_output_and_another_seed_changes_it() {
    let dir = tempfile::tempdir().unwrap();
    let wav = audio_fixture("english_8k_mono.wav");
    let paths: Vec<PathBuf> = ["a", "b", "c"]
        .iter()
        .map(|n| dir.path().join(format!("{n}.bvh")))
        .collect();
    for (p, seed) in paths.iter().zip(["7", "7", "8"]) {
        let out = run(&wav, p, &["--seed", seed, "--fps", "30"]);
        assert!(out.status.success(), "{}", stderr(&out));
    }
    let read = |p: &PathBuf| std::fs::read(p).unwrap();
    assert_eq!(read(&paths[0]), read(&paths[1]));
    assert_ne!(read(&paths[0]), read(&paths[2]));
    assert_eq!(bvh::Bvh::from_path(&paths[0]).unwrap().num_frames(), 128);
}

#[test]
fn stereo_digital_silence_keeps_the_wrists_still() {
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("silence.bvh");
    let out = run(&audio_fixture("silence_44k_stereo.wav"), &out_path, &[]);
    assert!(out.status.success(), "{}", stderr(&out));
    let motion = bvh::Bvh::from_path(&out_path).unwrap();
    let names = motion.point_names();
    let hand = names.iter().position(|n| *n == "RightHand").unwrap();
    let pos = motion.world_positions();
    let path: f64 = (1..pos.num_frames)
        .map(|t| {
            let (p, q) = (pos.frame(t)[hand], pos.frame(t - 1)[hand]);
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
        })
        .sum();
    let speed = path / motion.duration();
    assert!(speed < 3.0, "wrist speed in silence {speed} cm/s");
}

#[test]
fn an_existing_output_is_kept_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("out.bvh");
    std::fs::write(&out_path, "old").unwrap();
    let wav = audio_fixture("english_8k_mono.wav");
    let out = run(&wav, &out_path, &[]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("already exists (pass --force to overwrite)"),
        "{}",
        stderr(&out)
    );
    assert_eq!(std::fs::read_to_string(&out_path).unwrap(), "old");
    assert!(run(&wav, &out_path, &["--force"]).status.success());
    assert!(bvh::Bvh::from_path(&out_path).is_ok());
}

#[test]
fn bad_inputs_fail_with_one_line_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("out.bvh");
    let missing = dir.path().join("missing.wav");
    let out = run(&missing, &out_path, &[]);
    assert_eq!(out.status.code(), Some(1));
    let err = stderr(&out);
    assert!(
        err.starts_with("error: ") && err.contains("missing.wav") && err.lines().count() == 1,
        "{err}"
    );

    let not_wav = dir.path().join("notes.wav");
    std::fs::write(&not_wav, "just text").unwrap();
    let err = stderr(&run(&not_wav, &out_path, &[]));
    assert!(err.contains("notes.wav: not a WAV file"), "{err}");

    let bad_template = dir.path().join("t.bvh");
    std::fs::write(&bad_template, "HIERARCHY\nROOT Hips\n{\n").unwrap();
    let t = bad_template.to_str().unwrap();
    let out = run(
        &audio_fixture("english_8k_mono.wav"),
        &out_path,
        &["--template", t],
    );
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("t.bvh: cannot read the template"),
        "{}",
        stderr(&out)
    );

    let err = stderr(&run(
        &audio_fixture("english_8k_mono.wav"),
        &out_path,
        &["--fps", "0"],
    ));
    assert!(err.contains("frame rate 0 is out of range"), "{err}");
    assert!(!out_path.exists());
}

#[test]
fn usage_errors_exit_with_2() {
    let out = synth(&["only-input.wav".as_ref()]);
    assert_eq!(out.status.code(), Some(2));
}
