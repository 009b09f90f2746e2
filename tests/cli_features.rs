//! `gesturegen features` end to end: real WAVs in, .npy out, errors as one line with exit code 1.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use gesturegen::npy;

mod common;
use common::stderr;

fn audio_fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("crates/audio/tests/fixtures")
        .join(name)
}

fn gesturegen(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .arg("features")
        .args(args)
        .output()
        .unwrap()
}

fn features(input: &Path, output: &Path, extra: &[&str]) -> Output {
    let mut args = vec![input.as_os_str(), "-o".as_ref(), output.as_os_str()];
    args.extend(extra.iter().map(std::ffi::OsStr::new));
    gesturegen(&args)
}

#[test]
fn writes_the_golden_20fps_features_as_npy() {
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("english.npy");
    let out = features(&audio_fixture("english_8k_mono.wav"), &out_path, &[]);
    assert!(out.status.success(), "{}", stderr(&out));
    let array = npy::read(&out_path).unwrap();
    assert_eq!(array.shape, vec![85, 26]);
    let golden: Vec<f64> = std::fs::read_to_string(audio_fixture("english_8k_mono_mfcc20fps.csv"))
        .unwrap()
        .lines()
        .flat_map(|l| {
            l.split(',')
                .map(|v| v.parse::<f64>().unwrap())
                .collect::<Vec<_>>()
        })
        .collect();
    let max = array
        .data
        .iter()
        .zip(&golden)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(max <= 1e-6, "max abs diff {max}");
}

#[test]
fn context_writes_61_frame_windows() {
    let dir = tempfile::tempdir().unwrap();
    let plain = dir.path().join("plain.npy");
    let ctx = dir.path().join("ctx.npy");
    assert!(
        features(&audio_fixture("english_8k_mono.wav"), &plain, &[])
            .status
            .success()
    );
    let out = features(&audio_fixture("english_8k_mono.wav"), &ctx, &["--context"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let (plain, ctx) = (npy::read(&plain).unwrap(), npy::read(&ctx).unwrap());
    assert_eq!(ctx.shape, vec![85, 61, 26]);
    // Window 10's centre row is frame 10; window 0's first row is silence padding.
    assert_eq!(
        &ctx.data[(10 * 61 + 30) * 26..(10 * 61 + 31) * 26],
        &plain.data[10 * 26..11 * 26]
    );
    assert_eq!(ctx.data[0], f64::EPSILON.ln());
    // Written a window at a time as the features are read back: the windows of the library's
    // in-memory function, bit for bit.
    let windows = audio::context_windows(
        &audio::Features {
            frames: 85,
            data: plain.data.clone(),
        },
        audio::CONTEXT_HALF_WIDTH,
    );
    assert_eq!(windows.shape().to_vec(), ctx.shape);
    assert!(
        windows
            .data
            .iter()
            .zip(&ctx.data)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );
}

#[test]
fn stereo_mix_average_changes_only_the_overflowing_pair() {
    let dir = tempfile::tempdir().unwrap();
    let (wrap, avg) = (dir.path().join("wrap.npy"), dir.path().join("avg.npy"));
    let input = audio_fixture("pydub_test1_32k_stereo.wav");
    assert!(
        features(&input, &wrap, &["--stereo-mix", "wrap"])
            .status
            .success()
    );
    assert!(
        features(&input, &avg, &["--stereo-mix", "average"])
            .status
            .success()
    );
    let (wrap, avg) = (npy::read(&wrap).unwrap(), npy::read(&avg).unwrap());
    assert_eq!(wrap.shape, vec![200, 26]);
    assert_eq!(avg.shape, wrap.shape);
    let differing_frames: std::collections::BTreeSet<usize> = (0..wrap.data.len())
        .filter(|&i| wrap.data[i] != avg.data[i])
        .map(|i| i / 26)
        .collect();
    assert!(
        !differing_frames.is_empty() && differing_frames.len() <= 2,
        "{differing_frames:?}"
    );
}

#[test]
fn refuses_to_overwrite_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("f.npy");
    std::fs::write(&out_path, b"keep").unwrap();
    let out = features(&audio_fixture("english_8k_mono.wav"), &out_path, &[]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("already exists (pass --force to overwrite)"),
        "{}",
        stderr(&out)
    );
    assert_eq!(std::fs::read(&out_path).unwrap(), b"keep");
    let out = features(
        &audio_fixture("english_8k_mono.wav"),
        &out_path,
        &["--force"],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(npy::read(&out_path).unwrap().shape, vec![85, 26]);
}

#[test]
fn a_bad_input_is_one_line_naming_the_file_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("notes.wav");
    std::fs::write(&input, b"these are not samples").unwrap();
    let out_path = dir.path().join("f.npy");
    let out = features(&input, &out_path, &[]);
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(
        stderr(&out),
        format!(
            "error: {}: not a WAV file (it does not start with a RIFF/WAVE header)\n",
            input.display()
        )
    );
    assert!(!out_path.exists());
}

#[test]
fn an_unknown_stereo_mix_is_a_usage_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = features(
        &audio_fixture("english_8k_mono.wav"),
        &dir.path().join("f.npy"),
        &["--stereo-mix", "left"],
    );
    assert_eq!(out.status.code(), Some(2));
}

/// Nine minutes of features are more than a spill keeps in memory: they go through a temporary
/// file in `TMPDIR` and come out as the library computes them in memory; where `TMPDIR` cannot
/// hold a file, the error names the recording and the directory, and nothing is written.
#[test]
fn a_long_recording_goes_through_the_temporary_directory() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("nine_minutes.wav");
    let rate = 8_000;
    let mut state = 5u64;
    let samples: Vec<i16> = (0..9 * 60 * rate)
        .map(|i| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let envelope = 1.0 + (i as f64 / 4000.0).sin();
            (envelope * ((state >> 52) as f64 - 2048.0)) as i16
        })
        .collect();
    common::write_wav16(&input, rate as u32, 1, samples.iter().copied());
    let want = audio::MfccExtractor::new(rate as u32)
        .unwrap()
        .features_20fps(&samples.iter().map(|&s| f64::from(s)).collect::<Vec<_>>());
    assert!(want.data.len() > audio::SPILL_LIMIT_VALUES);

    let temp = dir.path().join("tmp");
    std::fs::create_dir(&temp).unwrap();
    let output = dir.path().join("features.npy");
    let run = |tmpdir: &Path| {
        Command::new(env!("CARGO_BIN_EXE_gesturegen"))
            .arg("features")
            .arg(&input)
            .arg("-o")
            .arg(&output)
            .env("TMPDIR", tmpdir)
            .output()
            .unwrap()
    };
    let out = run(&temp);
    assert!(out.status.success(), "{}", stderr(&out));
    let got = npy::read(&output).unwrap();
    assert_eq!(got.shape, vec![want.frames, audio::NUM_COEFFS]);
    assert!(
        got.data
            .iter()
            .zip(&want.data)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );
    // the anonymous temporary file is gone with the process
    assert_eq!(std::fs::read_dir(&temp).unwrap().count(), 0);

    std::fs::remove_file(&output).unwrap();
    let missing = dir.path().join("no such directory");
    let out = run(&missing);
    assert_eq!(out.status.code(), Some(1));
    let err = stderr(&out);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("nine_minutes.wav") && err.contains("no such directory"),
        "{err}"
    );
    assert!(!output.exists());
}
