//! Print the audio onset times (s) that beat consistency uses, one per line.
//! Run: `cargo run --release -p gesturegen-eval --example onsets -- speech.wav`.

use std::path::PathBuf;
use std::process::ExitCode;

fn main() -> ExitCode {
    let Some(path) = std::env::args_os().nth(1).map(PathBuf::from) else {
        eprintln!("usage: onsets IN.wav");
        return ExitCode::from(2);
    };
    match eval::beat::read_wav(&path) {
        Ok((samples, sr)) => {
            for t in eval::beat::onset_times(&samples, sr) {
                println!("{t:.4}");
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}
