//! SIGINT during a `generate` batch: the files already written are complete, nothing else is
//! written, no temporary file is left, a summary says so, and the exit code is 130.

#![cfg(unix)]

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn sigint_stops_a_generate_batch_between_files() {
    let dir = tempfile::tempdir().unwrap();
    let inputs = dir.path().join("in");
    let out = dir.path().join("out");
    std::fs::create_dir_all(&inputs).unwrap();
    let wav = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/real-speech/allison_demo-congrats_female_8k.wav");
    let n = 300;
    for i in 0..n {
        std::os::unix::fs::symlink(&wav, inputs.join(format!("take_{i:03}.wav"))).unwrap();
    }
    let child = Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .args([
            "generate",
            inputs.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    let written = |d: &Path| {
        std::fs::read_dir(d)
            .map(|r| {
                r.flatten()
                    .filter(|e| e.file_name().to_string_lossy().ends_with(".bvh"))
                    .count()
            })
            .unwrap_or(0)
    };
    while written(&out) == 0 {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "no file written"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    // SAFETY: kill only sends a signal to the child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    let result = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert_eq!(result.status.code(), Some(130), "{stderr}");
    assert!(stderr.contains("interrupted by SIGINT"), "{stderr}");
    assert!(stderr.contains("stopped early"), "{stderr}");
    let names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| n.ends_with(".bvh")), "{names:?}");
    assert!(names.len() < n, "the whole batch ran before the signal");
    for name in &names {
        let b = bvh::Bvh::from_path(out.join(name)).unwrap();
        assert!(b.num_frames() > 500, "{name}: {} frames", b.num_frames());
    }
    assert!(
        stderr.contains(&format!("generated {} of {n} files", names.len())),
        "{stderr}"
    );
}

#[test]
fn sigint_during_a_single_generate_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    // 5 minutes of 44.1 kHz 16-bit stereo (the streaming path), long enough to be interrupted.
    let input = dir.path().join("long.wav");
    let spec = hound::WavSpec {
        channels: 2,
        sample_rate: 44_100,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let mut w = hound::WavWriter::create(&input, spec).unwrap();
    let mut rng = rng::SplitMix64::new(1);
    for i in 0..44_100 * 300 {
        let t = i as f64 / 44_100.0;
        let v = (8000.0 * (t * 2.0 * std::f64::consts::PI * 180.0).sin() * (t * 3.0).sin().abs()
            + 500.0 * (rng.next_f64() - 0.5)) as i16;
        w.write_sample(v).unwrap();
        w.write_sample(v).unwrap();
    }
    w.finalize().unwrap();
    let out = dir.path().join("out.bvh");
    let child = Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .args([
            "generate",
            input.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Once its temporary output exists, the work is under way.
    let start = Instant::now();
    let started = || {
        std::fs::read_dir(dir.path())
            .unwrap()
            .flatten()
            .any(|e| e.file_name().to_string_lossy().ends_with(".gesturegen.tmp"))
    };
    while !started() {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "generate never started"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    // SAFETY: kill only sends a signal to the child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    let result = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&result.stderr);
    if result.status.success() {
        // It finished before the signal arrived: then the output is complete.
        assert!(bvh::Bvh::from_path(&out).is_ok(), "{stderr}");
        return;
    }
    assert_eq!(result.status.code(), Some(130), "{stderr}");
    assert!(stderr.contains("interrupted by SIGINT"), "{stderr}");
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        vec!["long.wav".to_string()],
        "outputs or temporary files left"
    );
}
