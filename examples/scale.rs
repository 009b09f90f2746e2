//! Wall time and peak memory of whole commands on long recordings: `generate` (the default model, or
//! `--model`) and `gesturegen features`, each run as a child process of the release build, with its
//! peak resident set size as the kernel counts it for that child (`wait4`).
//!
//! ```text
//! cargo build --release --bins
//! cargo run --release --example scale -- [FILE.wav…] [--lengths 10m,1h,3h] [--dir DIR] \
//!     [--model BUNDLE] [--runs N] [--no-features]
//! ```
//! Without files, 44.1-kHz stereo 16-bit pink noise of each `--lengths` (`30s`, `10m`, `1h`, …) is
//! written to `--dir` (a temporary folder by default; kept there for the next run when `--dir` is
//! given) and timed. `RAYON_NUM_THREADS` and `GESTUREGEN_ISA` reach the commands as usual. Each
//! figure is the fastest of `--runs` runs and the largest peak of them.

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Parser;

const RATE: u32 = 44_100;

#[derive(Parser)]
#[command(about = "Wall time and peak RSS of generate and features on long recordings")]
struct Args {
    /// WAV files to time; without any, pink noise of each of --lengths.
    files: Vec<PathBuf>,
    /// Lengths of the generated recordings: a number with s, m or h.
    #[arg(long, value_delimiter = ',', default_value = "10m,1h,3h")]
    lengths: Vec<String>,
    /// Where the generated recordings (kept) and the outputs go; a temporary folder otherwise.
    #[arg(long)]
    dir: Option<PathBuf>,
    /// A model bundle for generate (the built-in default model otherwise).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Runs of each command (the fastest and the largest peak are reported).
    #[arg(long, default_value_t = 1)]
    runs: usize,
    /// Time generate alone.
    #[arg(long)]
    no_features: bool,
}

fn main() -> ExitCode {
    gesturegen::cli::report(run(Args::parse()))
}

fn run(args: Args) -> Result<()> {
    if args.runs == 0 {
        bail!("--runs must be at least 1");
    }
    let bins = release_bins()?;
    let temp;
    let dir = match &args.dir {
        Some(d) => {
            std::fs::create_dir_all(d).with_context(|| d.display().to_string())?;
            d.clone()
        }
        None => {
            temp = tempfile::tempdir()?;
            temp.path().to_path_buf()
        }
    };
    let inputs = if args.files.is_empty() {
        let mut made = Vec::new();
        for length in &args.lengths {
            let seconds = parse_length(length)?;
            let path = dir.join(format!("pink_{length}_44k_stereo.wav"));
            if !path.exists() {
                eprintln!("writing {} ({length} of pink noise)…", path.display());
                write_pink_noise(&path, seconds)?;
            }
            made.push(path);
        }
        made
    } else {
        args.files.clone()
    };
    println!(
        "| input | size | command | wall (fastest of {}) | peak RSS |",
        args.runs
    );
    println!("|---|---|---|---|---|");
    for input in &inputs {
        let size = std::fs::metadata(input)
            .with_context(|| input.display().to_string())?
            .len();
        let mut generate = Command::new(bins.join("generate"));
        generate
            .arg(input)
            .arg("-o")
            .arg(dir.join("scale-out.bvh"))
            .arg("--force");
        if let Some(m) = &args.model {
            generate.arg("--model").arg(m);
        }
        let mut commands = vec![("generate", generate)];
        if !args.no_features {
            let mut features = Command::new(bins.join("gesturegen"));
            features
                .arg("features")
                .arg(input)
                .arg("-o")
                .arg(dir.join("scale-out.npy"))
                .arg("--force");
            commands.push(("features", features));
        }
        for (name, mut command) in commands {
            let (mut wall, mut peak) = (Duration::MAX, 0u64);
            for _ in 0..args.runs {
                let (w, p) =
                    measure(&mut command).with_context(|| format!("{name} {}", input.display()))?;
                wall = wall.min(w);
                peak = peak.max(p);
            }
            println!(
                "| {} | {:.0} MB | {name} | {:.2} s | {:.1} MB |",
                input.file_name().unwrap_or_default().to_string_lossy(),
                size as f64 / 1e6,
                wall.as_secs_f64(),
                peak as f64 / 1e6,
            );
        }
    }
    Ok(())
}

/// The folder of the release binaries beside this example (target/release/examples/scale).
fn release_bins() -> Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let bins = exe
        .parent()
        .and_then(Path::parent)
        .context("cannot find the folder of the release binaries")?
        .to_path_buf();
    for name in ["generate", "gesturegen"] {
        if !bins.join(name).is_file() {
            bail!(
                "{} is missing: build the binaries first (cargo build --release --bins)",
                bins.join(name).display()
            );
        }
    }
    Ok(bins)
}

/// "90s", "10m", "1.5h" → seconds.
fn parse_length(s: &str) -> Result<u64> {
    let (at, unit) = s.char_indices().last().unwrap_or((0, ' '));
    let scale = match unit {
        's' => 1.0,
        'm' => 60.0,
        'h' => 3600.0,
        _ => bail!("length {s:?}: a number with s, m or h (30s, 10m, 1h)"),
    };
    let number = &s[..at];
    let value: f64 = number
        .parse()
        .ok()
        .filter(|v: &f64| v.is_finite() && *v > 0.0)
        .with_context(|| format!("length {s:?}: a positive number with s, m or h"))?;
    Ok((value * scale).round() as u64)
}

/// 16-bit stereo pink noise (Paul Kellet's economy filter over white noise, the two channels
/// independent), about −14 dBFS RMS, written through a temporary file renamed into place.
fn write_pink_noise(path: &Path, seconds: u64) -> Result<()> {
    let spec = hound::WavSpec {
        channels: 2,
        sample_rate: RATE,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    output::write_atomic(path, output::Overwrite::Refuse, |w| {
        let mut writer = hound::WavWriter::new(w, spec)?;
        let mut rng = rng::SplitMix64::new(20_201_218);
        let mut state = [[0f64; 3]; 2];
        for _ in 0..seconds * u64::from(RATE) {
            for s in &mut state {
                let white = rng.range(-1.0, 1.0);
                s[0] = 0.99765 * s[0] + white * 0.099_046;
                s[1] = 0.96300 * s[1] + white * 0.296_516_4;
                s[2] = 0.57000 * s[2] + white * 1.052_691_3;
                let pink = s[0] + s[1] + s[2] + white * 0.1848;
                writer.write_sample((pink * 2_500.0).clamp(-32_768.0, 32_767.0) as i16)?;
            }
        }
        writer.finalize()?;
        Ok(())
    })?;
    Ok(())
}

/// Run `command` to its end (its output discarded; its error output shown on failure) → its wall
/// time and peak RSS in bytes.
#[cfg(unix)]
fn measure(command: &mut Command) -> Result<(Duration, u64)> {
    let start = Instant::now();
    let child = command
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .context("cannot start")?;
    let pid = child.id() as libc::pid_t;
    let mut stderr = child.stderr.context("no error output")?;
    // read the error output while the child runs, so that it never blocks on a full pipe
    let errors = std::thread::spawn(move || {
        let mut text = String::new();
        std::io::Read::read_to_string(&mut stderr, &mut text).map(|_| text)
    });
    let mut status = 0;
    // SAFETY: an all-zero rusage is a valid value of the plain C struct.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: wait4 writes only the status and the struct it is given; the child is ours and not
    // waited for anywhere else (its `Child` is dropped without a wait).
    let waited = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
    let wall = start.elapsed();
    if waited != pid {
        bail!("wait4: {}", std::io::Error::last_os_error());
    }
    let errors = errors.join().ok().and_then(|r| r.ok()).unwrap_or_default();
    if !libc::WIFEXITED(status) || libc::WEXITSTATUS(status) != 0 {
        bail!("failed ({status:#x}): {}", errors.trim());
    }
    // ru_maxrss is in kilobytes on Linux
    Ok((wall, u64::try_from(usage.ru_maxrss).unwrap_or(0) * 1024))
}

#[cfg(not(unix))]
fn measure(_: &mut Command) -> Result<(Duration, u64)> {
    bail!("this benchmark reads a child's peak memory with wait4, which needs a Unix system")
}
