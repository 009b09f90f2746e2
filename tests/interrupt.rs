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
