//! Helpers shared by the command-line tests (`mod common;` in each test file).

// Each test binary uses only some of them.
#![allow(dead_code)]

use std::ffi::OsStr;
use std::path::Path;
use std::process::{Command, Output};

/// Run the `gesturegen` binary of this build with `args` and collect its output.
pub fn gesturegen<S: AsRef<OsStr>>(args: &[S]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .args(args)
        .output()
        .expect("run gesturegen")
}

/// A command's standard error as text.
pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A path as the `&str` a command line takes.
pub fn s(p: &Path) -> &str {
    p.to_str().expect("a UTF-8 path")
}

/// Start the `gesturegen` binary of this build with `args`, its standard error piped.
pub fn spawn_gesturegen<S: AsRef<OsStr>>(args: &[S]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .args(args)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start gesturegen")
}

/// Wait (up to 2 minutes) until `ready` holds; `what` names it in the failure.
pub fn wait_until(what: &str, mut ready: impl FnMut() -> bool) {
    let start = std::time::Instant::now();
    while !ready() {
        assert!(
            start.elapsed() < std::time::Duration::from_secs(120),
            "waited 2 minutes for {what}"
        );
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
}

/// Whether `dir` holds a file whose name ends with `suffix` (and, with `non_empty`, has bytes).
pub fn has_file_ending(dir: &Path, suffix: &str, non_empty: bool) -> bool {
    std::fs::read_dir(dir).is_ok_and(|entries| {
        entries.flatten().any(|e| {
            e.file_name().to_string_lossy().ends_with(suffix)
                && (!non_empty || e.metadata().is_ok_and(|m| m.len() > 0))
        })
    })
}

/// Write interleaved 16-bit samples as a WAV of `channels` at `rate` Hz.
pub fn write_wav16(path: &Path, rate: u32, channels: u16, samples: impl IntoIterator<Item = i16>) {
    let spec = hound::WavSpec {
        channels,
        sample_rate: rate,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let mut w = hound::WavWriter::create(path, spec).expect("create the WAV");
    for s in samples {
        w.write_sample(s).expect("write a sample");
    }
    w.finalize().expect("finish the WAV");
}
