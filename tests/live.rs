//! `gesturegen live`: a file played as if live gives `generate`'s motion byte for byte, and a
//! Ctrl-C leaves a complete recording of what was produced.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{gesturegen, has_file_ending, s, spawn_gesturegen, stderr, wait_until};

fn speech(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/real-speech")
        .join(name)
}

#[test]
fn a_file_played_live_records_the_motion_generate_writes() {
    let dir = tempfile::tempdir().unwrap();
    // 8 kHz (resampled to the model's rate), per-recording normalisation, a short last chunk.
    let wav = speech("allison_demo-congrats_female_8k.wav");
    let live = dir.path().join("live.bvh");
    let json = dir.path().join("stats.json");
    let batch = dir.path().join("batch.bvh");
    let out = gesturegen(&[
        "live",
        "--input",
        s(&wav),
        "--speed",
        "1000",
        "--headless",
        "--record",
        s(&live),
        "--stats-json",
        s(&json),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let out = gesturegen(&["generate", s(&wav), "-o", s(&batch)]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(
        std::fs::read(&live).unwrap(),
        std::fs::read(&batch).unwrap()
    );
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(stats["frames"], 605);
    assert_eq!(stats["chunks"], 31);
    assert_eq!(stats["interrupted"], false);
    assert!(
        stats["latency_ms"]["p95"].as_f64().unwrap()
            >= stats["latency_ms"]["p50"].as_f64().unwrap()
    );
    // Existing outputs are kept without --force; a bad speed is refused.
    let again = gesturegen(&["live", "--input", s(&wav), "--record", s(&live)]);
    assert_eq!(again.status.code(), Some(1));
    assert!(
        stderr(&again).contains("already exists"),
        "{}",
        stderr(&again)
    );
    let bad = gesturegen(&["live", "--input", s(&wav), "--speed", "0", "--headless"]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(stderr(&bad).contains("--speed 0"), "{}", stderr(&bad));
}

#[cfg(unix)]
#[test]
fn ctrl_c_leaves_a_complete_recording_of_what_was_produced() {
    let dir = tempfile::tempdir().unwrap();
    let wav = speech("allison_demo-instruct_female_8k.wav");
    let record = dir.path().join("live.bvh");
    let child = spawn_gesturegen(&[
        "live",
        "--input",
        s(&wav),
        "--speed",
        "10",
        "--headless",
        "--record",
        s(&record),
    ]);
    // Once motion is being recorded (its lines go to a temporary file beside the output), Ctrl-C.
    wait_until("motion recorded", || {
        has_file_ending(dir.path(), ".gesturegen.tmp", true)
    });
    let signalled = Instant::now();
    // SAFETY: kill only sends a signal to the child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    let out = child.wait_with_output().unwrap();
    let said = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{said}");
    assert!(
        signalled.elapsed() < Duration::from_secs(5),
        "the run did not stop at once"
    );
    assert!(said.contains("stopped after"), "{said}");
    // A complete BVH: its header's frame count is the number of motion lines (the parser checks).
    let b = bvh::Bvh::from_path(&record).unwrap();
    assert!(
        b.num_frames() > 0 && b.num_frames() < 1466,
        "{} frames",
        b.num_frames()
    );
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, vec!["live.bvh".to_string()], "temporary files left");
}

#[test]
fn raw_pcm_on_stdin_is_read_as_it_arrives() {
    let dir = tempfile::tempdir().unwrap();
    let wav = audio::Wav::read(speech("allison_demo-congrats_female_8k.wav")).unwrap();
    // At the default model's rate, as a pipe from ffmpeg or sox would give it.
    let samples = audio::resample(&wav.samples, wav.sample_rate, 44_100).unwrap();
    let pcm: Vec<u8> = samples
        .iter()
        .flat_map(|&v| (v.round().clamp(-32768.0, 32767.0) as i16).to_le_bytes())
        .collect();
    let record = dir.path().join("stdin.bvh");
    // In pieces, as a pipe delivers them.
    let said = pipe_to_live("s16le:44100:1", &pcm, 4410 * 2 + 3, &record);
    // As many frames as generate makes of the same audio (the normalisation is a running one, so
    // the poses differ from generate's).
    let b = bvh::Bvh::from_path(&record).unwrap();
    assert_eq!(b.num_frames(), 605, "{said}");
    assert!(said.contains("605 frames"), "{said}");

    // Another rate than the model's is resampled as it arrives: the file's own 8 kHz samples give
    // the same frames and nearly the same motion (the pipe above carries the resampled signal
    // rounded to 16 bits, this one the exact one).
    let pcm8: Vec<u8> = wav
        .samples
        .iter()
        .flat_map(|&v| (v as i16).to_le_bytes())
        .collect();
    let record8 = dir.path().join("stdin8k.bvh");
    let said = pipe_to_live("s16le:8000:1", &pcm8, 801 * 2 + 1, &record8);
    assert!(
        said.contains("resampling 8000 Hz to the model's training rate of 44100 Hz"),
        "{said}"
    );
    let b8 = bvh::Bvh::from_path(&record8).unwrap();
    assert_eq!(b8.num_frames(), 605, "{said}");
    let (x, y) = (b.motion(), b8.motion());
    assert_eq!(x.len(), y.len());
    let mean_diff = x.iter().zip(y).map(|(p, q)| (p - q).abs()).sum::<f64>() / x.len() as f64;
    let mean = x.iter().sum::<f64>() / x.len() as f64;
    let spread = x.iter().map(|p| (p - mean).abs()).sum::<f64>() / x.len() as f64;
    // measured: 0.17° against the motion's own mean deviation of 8.2°
    assert!(
        mean_diff < 0.05 * spread,
        "the 8 kHz pipe's motion differs by {mean_diff}° on average (spread {spread}°)"
    );
}

/// `live --stdin FORMAT --headless --record RECORD` fed `pcm` in pieces of `piece` bytes; its
/// report (the run must succeed).
fn pipe_to_live(format: &str, pcm: &[u8], piece: usize, record: &Path) -> String {
    let mut child = Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .args([
            "live",
            "--stdin",
            format,
            "--headless",
            "--record",
            s(record),
        ])
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    {
        use std::io::Write;
        let mut stdin = child.stdin.take().unwrap();
        for part in pcm.chunks(piece) {
            stdin.write_all(part).unwrap();
        }
    }
    let out = child.wait_with_output().unwrap();
    let said = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{said}");
    said
}

/// Without a window: the live viewer as it is after 5 s of the recording (`--until`), rendered
/// off-screen — the figure at its newest frame, the audio so far, the latency readout.
#[test]
fn the_live_viewer_renders_off_screen_at_a_given_time() {
    let dir = tempfile::tempdir().unwrap();
    let wav = speech("allison_demo-congrats_female_8k.wav");
    let png = dir.path().join("live.png");
    let record = dir.path().join("live.bvh");
    let out = gesturegen(&[
        "live",
        "--input",
        s(&wav),
        "--speed",
        "50",
        "--until",
        "5",
        "--screenshot",
        s(&png),
        "--record",
        s(&record),
    ]);
    let said = stderr(&out);
    assert!(out.status.success(), "{said}");
    assert!(said.contains("stopped after 5.00 s"), "{said}");
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    // IHDR: 1280 × 720
    assert_eq!(&bytes[16..24], &[0, 0, 5, 0, 0, 0, 2, 208]);
    // what was played by then was recorded: the frames whose audio had arrived
    let frames = bvh::Bvh::from_path(&record).unwrap().num_frames();
    assert!((80..=100).contains(&frames), "{frames} frames");

    // a window needs a display: the error says what to do instead, before anything is played
    let out = Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .args(["live", "--input", s(&wav)])
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let e = stderr(&out);
    assert!(
        e.contains("no display for the live window")
            && e.contains("--headless")
            && e.contains("--screenshot"),
        "{e}"
    );
}

/// Without --input or --stdin, live records from the microphone; a build without one (the default
/// features) says so and names the ways that need none. (Not with `sound`: on a machine with a
/// microphone the run would record until stopped.)
#[cfg(not(feature = "sound"))]
#[test]
fn no_microphone_gives_an_error_naming_input_and_stdin() {
    for args in [&["live", "--headless"][..], &["live", "--list-devices"][..]] {
        let out = gesturegen(args);
        let e = stderr(&out);
        assert!(!out.status.success(), "{args:?}: {e}");
        assert!(
            e.contains("--input FILE.wav") && e.contains("--stdin s16le:RATE:CHANNELS"),
            "{args:?}: {e}"
        );
        assert!(!e.contains("panicked"), "{e}");
    }
}
