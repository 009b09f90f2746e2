//! SIGINT during `generate`: a batch stops between files (the files already written are complete,
//! nothing else is written, no temporary file is left, a summary says so, exit code 130), and a
//! single file interrupted while it is written leaves nothing.

#![cfg(unix)]

use std::path::Path;

mod common;
use common::{has_file_ending, s, spawn_gesturegen, wait_until, write_wav16};

/// Send SIGINT to `child` and collect what it says.
fn interrupt(child: std::process::Child) -> (Option<i32>, String) {
    // SAFETY: kill only sends a signal to the child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    let result = child.wait_with_output().unwrap();
    (
        result.status.code(),
        String::from_utf8_lossy(&result.stderr).into_owned(),
    )
}

fn names(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect()
}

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
    let child = spawn_gesturegen(&["generate", s(&inputs), "-o", s(&out)]);
    wait_until("a file written", || has_file_ending(&out, ".bvh", false));
    let (code, stderr) = interrupt(child);
    assert_eq!(code, Some(130), "{stderr}");
    assert!(stderr.contains("interrupted by SIGINT"), "{stderr}");
    assert!(stderr.contains("stopped early"), "{stderr}");
    let names = names(&out);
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
    let mut rng = rng::SplitMix64::new(1);
    write_wav16(
        &input,
        44_100,
        2,
        (0..44_100 * 300).flat_map(|i| {
            let t = i as f64 / 44_100.0;
            let v =
                (8000.0 * (t * 2.0 * std::f64::consts::PI * 180.0).sin() * (t * 3.0).sin().abs()
                    + 500.0 * (rng.next_f64() - 0.5)) as i16;
            [v, v]
        }),
    );
    let out = dir.path().join("out.bvh");
    let child = spawn_gesturegen(&["generate", s(&input), "-o", s(&out)]);
    // Once its temporary output exists, the work is under way.
    wait_until("generate to start", || {
        has_file_ending(dir.path(), ".gesturegen.tmp", false)
    });
    let (code, stderr) = interrupt(child);
    if code == Some(0) {
        // It finished before the signal arrived: then the output is complete.
        assert!(bvh::Bvh::from_path(&out).is_ok(), "{stderr}");
        return;
    }
    assert_eq!(code, Some(130), "{stderr}");
    assert!(stderr.contains("interrupted by SIGINT"), "{stderr}");
    assert_eq!(
        names(dir.path()),
        vec!["long.wav".to_string()],
        "outputs or temporary files left"
    );
}
