//! `gesturegen generate` (and the `generate` bin): speech WAV (+ transcript) → BVH, for one file or
//! a batch of files in parallel.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use clap::Args;

use crate::cli::{UsageError, one_line};
use crate::cmd::features::StereoMixArg;
use crate::pipeline::{DEFAULT_MODEL_NAME, Options, Pipeline, Timings};
use output::{Overwrite, check_writable};

/// Arguments of `generate`.
#[derive(Debug, Args)]
pub struct GenerateArgs {
    /// Speech recording (WAV), or several WAVs and/or directories of WAVs for batch mode.
    #[arg(required = true, value_name = "INPUT.wav|DIR")]
    pub inputs: Vec<PathBuf>,
    /// Output BVH; in batch mode (several inputs or a directory) the output directory, which
    /// receives `<stem>.bvh` per input.
    #[arg(short, long, value_name = "OUT.bvh|OUT_DIR")]
    pub output: PathBuf,
    /// Model bundle (`.safetensors` made by `gesturegen convert` or `gesturegen train`); default:
    /// the built-in default model (`assets/default.safetensors`).
    #[arg(long, value_name = "BUNDLE")]
    pub model: Option<PathBuf>,
    /// Word-timed JSON transcript (GENEA / Google Speech-to-Text format), needed by the text models;
    /// in batch mode a directory holding `<stem>.json` per input.
    #[arg(long, value_name = "T.json|DIR")]
    pub transcript: Option<PathBuf>,
    /// Also write the final (N, 45) float64 exp-map features (smoothed, de-normalised, the
    /// original's column order) as .npy; in batch mode a directory receiving `<stem>.npy`.
    #[arg(long, value_name = "F.npy|DIR")]
    pub features_out: Option<PathBuf>,
    /// Skip the Savitzky–Golay (9, 3) smoothing the original applies before de-normalising.
    #[arg(long)]
    pub no_smooth: bool,
    /// Leave the model's motion as it comes in pauses: skip the pause hold of bundles that have
    /// one (the built-in model does: it damps the motion about its slow trend where nobody speaks).
    #[arg(long)]
    pub no_pause_hold: bool,
    /// Output skeleton: a BVH whose first frame gives the values of the channels the model does not
    /// drive (default: the bundle's skeleton, else the shipped Trinity template).
    #[arg(long, value_name = "T.bvh")]
    pub template: Option<PathBuf>,
    /// Stereo to mono mix; default: the one the model was trained with (converted original
    /// checkpoints: wrap; bundles gesturegen trains: average).
    #[arg(long, value_enum)]
    pub stereo_mix: Option<StereoMixArg>,
    /// Reproduce the original exactly: drop the last N mod 20 audio frames, which it never
    /// predicts, so the motion is up to 0.95 s shorter than the audio.
    #[arg(long)]
    pub original_length: bool,
    /// Replace existing output files.
    #[arg(long)]
    pub force: bool,
    /// Print the time each stage took.
    #[arg(short, long)]
    pub verbose: bool,
    /// Open the previewer on the result, with the audio (one input only).
    #[arg(long)]
    pub preview: bool,
}

/// One recording to process and where its results go.
#[derive(Debug, Clone)]
struct Job {
    input: PathBuf,
    output: PathBuf,
    transcript: Option<PathBuf>,
    features_out: Option<PathBuf>,
}

/// Generate motion for one recording or a batch.
pub fn run(args: GenerateArgs) -> Result<()> {
    // The blocks of samples and features a file passes through are served from the heap and
    // reused instead of being page-faulted in afresh (≈ 20 % fewer page faults on 60 s).
    model::train::keep_freed_memory();
    let batch = args.inputs.len() > 1 || args.inputs[0].is_dir();
    let jobs = if batch {
        batch_jobs(&args)?
    } else {
        vec![single_job(&args)?]
    };
    let options = Options {
        stereo_mix: args.stereo_mix.map(Into::into),
        smooth: !args.no_smooth,
        original_length: args.original_length,
        pause_hold: !args.no_pause_hold,
        ..Options::default()
    };
    let t = Instant::now();
    let pipeline = Pipeline::load(args.model.as_deref(), args.template.as_deref(), options)?;
    let load_time = t.elapsed();
    if args.verbose {
        eprintln!(
            "loaded {} ({} model) in {}",
            args.model
                .as_deref()
                .map_or(DEFAULT_MODEL_NAME.to_string(), |m| m.display().to_string()),
            pipeline.kind(),
            ms(load_time)
        );
    }
    let overwrite = Overwrite::from_force(args.force);
    if batch {
        run_batch(&pipeline, &jobs, &args, overwrite)
    } else {
        run_single(&pipeline, &jobs[0], &args, overwrite)
    }
}

fn usage(message: String) -> anyhow::Error {
    anyhow::Error::new(UsageError(message))
}

fn stem(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// One input: `-o` is the BVH, or a directory that receives `<stem>.bvh`. The input and the
/// transcript must exist (checked before the model is loaded).
fn single_job(args: &GenerateArgs) -> Result<Job> {
    let input = args.inputs[0].clone();
    if !input.is_file() {
        bail!("{}: no such file", input.display());
    }
    if let Some(t) = &args.transcript
        && !t.exists()
    {
        bail!("{}: no such transcript file", t.display());
    }
    if args.transcript.as_deref().is_some_and(Path::is_dir) {
        return Err(usage(format!(
            "--transcript {}: is a directory; with one input give the transcript file",
            args.transcript
                .as_deref()
                .unwrap_or(Path::new(""))
                .display()
        )));
    }
    let into_dir = |p: &Path, ext: &str| {
        if p.is_dir() {
            p.join(format!("{}.{ext}", stem(&input)))
        } else {
            p.to_path_buf()
        }
    };
    Ok(Job {
        output: into_dir(&args.output, "bvh"),
        transcript: args.transcript.clone(),
        features_out: args.features_out.as_deref().map(|p| into_dir(p, "npy")),
        input,
    })
}

/// Several inputs: WAV files and the `.wav` files of directories; `-o` (and `--features-out`) are
/// directories, `--transcript` a directory of `<stem>.json`.
fn batch_jobs(args: &GenerateArgs) -> Result<Vec<Job>> {
    if args.preview {
        return Err(usage("--preview takes one input, not a batch".into()));
    }
    let out_dir = batch_dir(&args.output, "-o")?;
    let features_dir = args
        .features_out
        .as_deref()
        .map(|d| batch_dir(d, "--features-out"))
        .transpose()?;
    if let Some(t) = &args.transcript
        && !t.is_dir()
    {
        return Err(usage(format!(
            "--transcript {}: in batch mode this must be a directory of <stem>.json transcripts",
            t.display()
        )));
    }
    let mut inputs = Vec::new();
    for input in &args.inputs {
        if input.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(input)
                .with_context(|| format!("{}: cannot list the directory", input.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.is_file() && p.extension().is_some_and(|e| e.eq_ignore_ascii_case("wav"))
                })
                .collect();
            if found.is_empty() {
                bail!("{}: no .wav files in this directory", input.display());
            }
            found.sort();
            inputs.extend(found);
        } else {
            inputs.push(input.clone());
        }
    }
    let mut jobs: Vec<Job> = Vec::with_capacity(inputs.len());
    for input in inputs {
        let name = stem(&input);
        if let Some(other) = jobs.iter().find(|j| stem(&j.input) == name) {
            return Err(usage(format!(
                "{} and {} would both write {name}.bvh; rename one or run them separately",
                other.input.display(),
                input.display()
            )));
        }
        jobs.push(Job {
            output: out_dir.join(format!("{name}.bvh")),
            transcript: args
                .transcript
                .as_ref()
                .map(|d| d.join(format!("{name}.json"))),
            features_out: features_dir.as_ref().map(|d| d.join(format!("{name}.npy"))),
            input,
        });
    }
    Ok(jobs)
}

/// An output directory of batch mode, created if missing.
fn batch_dir(dir: &Path, flag: &str) -> Result<PathBuf> {
    if dir.exists() && !dir.is_dir() {
        return Err(usage(format!(
            "{flag} {}: must be a directory in batch mode (several inputs or a directory of WAVs)",
            dir.display()
        )));
    }
    std::fs::create_dir_all(dir)
        .with_context(|| format!("{}: cannot create the directory", dir.display()))?;
    Ok(dir.to_path_buf())
}

/// What one job produced.
struct Done {
    frames: usize,
    duration_s: f64,
    notices: Vec<String>,
    /// Stage times (zero where the streaming path ran, which interleaves the stages).
    timings: Timings,
}

/// Generate and write one job's outputs. Without `--features-out` and `-v` (whose stage times
/// need the stages apart) the streaming path writes the BVH without holding the audio or the
/// motion in memory; it gives the same bytes.
fn process(pipeline: &Pipeline, job: &Job, overwrite: Overwrite, verbose: bool) -> Result<Done> {
    // Refuse before the work, not after.
    check_writable(&job.output, overwrite)?;
    if let Some(f) = &job.features_out {
        check_writable(f, overwrite)?;
    }
    if let Some(t) = &job.transcript
        && !t.exists()
    {
        bail!(
            "{}: no transcript {} (batch mode matches transcripts by file stem)",
            job.input.display(),
            t.display()
        );
    }
    let transcript = if pipeline.needs_transcript() {
        job.transcript.as_deref()
    } else {
        None
    };
    if job.features_out.is_none() && !verbose {
        crate::interrupt::check()?;
        if let Some(done) =
            pipeline.generate_streamed(&job.input, transcript, &job.output, overwrite)?
        {
            return Ok(Done {
                frames: done.frames,
                duration_s: done.duration_s,
                notices: done.notices,
                timings: Timings::default(),
            });
        }
    }
    let mut motion = pipeline.generate(&job.input, transcript)?;
    // After a SIGINT / SIGTERM nothing more is written (crate::interrupt).
    crate::interrupt::check()?;
    motion.write(&job.output, job.features_out.as_deref(), overwrite)?;
    Ok(Done {
        frames: motion.bvh.num_frames(),
        duration_s: motion.duration_s,
        notices: motion.notices,
        timings: motion.timings,
    })
}

fn run_single(
    pipeline: &Pipeline,
    job: &Job,
    args: &GenerateArgs,
    overwrite: Overwrite,
) -> Result<()> {
    if !pipeline.needs_transcript()
        && let Some(t) = &job.transcript
    {
        eprintln!(
            "note: {}: the {} model is audio-only; the transcript is ignored",
            t.display(),
            pipeline.kind()
        );
    }
    let motion = process(pipeline, job, overwrite, args.verbose)?;
    for n in &motion.notices {
        eprintln!("note: {n}");
    }
    eprintln!("{}", summary(job, &motion));
    if args.verbose {
        print_timings(&motion.timings, motion.duration_s);
    }
    if args.preview {
        let mut options = viewer::ViewerOptions::new(vec![job.output.clone()]);
        options.audio = Some(job.input.clone());
        options.view = viewer::View::Front;
        viewer::run(&options)?;
    }
    Ok(())
}

fn summary(job: &Job, motion: &Done) -> String {
    let features = job
        .features_out
        .as_ref()
        .map(|f| format!(" and {}", f.display()))
        .unwrap_or_default();
    format!(
        "wrote {}{features} ({} frames at 20 fps for {:.2} s of audio)",
        job.output.display(),
        motion.frames,
        motion.duration_s
    )
}

fn ms(d: Duration) -> String {
    format!("{:.1} ms", d.as_secs_f64() * 1e3)
}

fn print_timings(t: &Timings, audio_s: f64) {
    for (name, d) in t.stages() {
        eprintln!("  {name:<9}{:>10}", ms(d));
    }
    let total = t.total();
    eprintln!(
        "  {:<9}{:>10}  ({:.0}× real time)",
        "total",
        ms(total),
        audio_s / total.as_secs_f64().max(1e-9)
    );
}

/// What the batch has done so far.
#[derive(Default)]
struct Progress {
    done: usize,
    audio_s: f64,
    failures: Vec<(PathBuf, String)>,
    timings: Timings,
}

fn run_batch(
    pipeline: &Pipeline,
    jobs: &[Job],
    args: &GenerateArgs,
    overwrite: Overwrite,
) -> Result<()> {
    let n = jobs.len();
    let start = Instant::now();
    if args.transcript.is_some() && !pipeline.needs_transcript() {
        eprintln!(
            "note: the {} model is audio-only; the transcripts are ignored",
            pipeline.kind()
        );
    }
    let bar = std::io::stderr().is_terminal().then(|| {
        let bar = indicatif::ProgressBar::new(n as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:30} {pos}/{len} files, {msg} [{elapsed_precise}, ETA {eta}]",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar.set_message("0.0 s of audio");
        bar
    });
    // Lines go through the bar on a terminal so that they do not tear it.
    let say = |line: String| match &bar {
        Some(b) => b.println(line),
        None => eprintln!("{line}"),
    };
    let progress = Mutex::new(Progress::default());
    // One worker per compute thread takes the files in turn, so at most that many are in memory
    // at once, by construction; each file's own parallel work (features, encoders) runs on the
    // rayon threads. (In a rayon loop over the files, a thread that waits for the rest of a
    // file's parallel work may start another whole file meanwhile.)
    let workers = rayon::current_num_threads().clamp(1, n.max(1));
    let next = AtomicUsize::new(0);
    let (in_flight, most_in_flight) = (AtomicUsize::new(0), AtomicUsize::new(0));
    let finish = |job: &Job, result: Result<Done>| {
        if result
            .as_ref()
            .is_err_and(|e| e.downcast_ref::<crate::interrupt::Interrupted>().is_some())
        {
            return;
        }
        let mut p = progress.lock().unwrap_or_else(|e| e.into_inner());
        p.done += 1;
        let done = p.done;
        match result {
            Ok(motion) => {
                p.audio_s += motion.duration_s;
                p.timings += motion.timings;
                for notice in &motion.notices {
                    say(format!("note: {notice}"));
                }
                if bar.is_none() || args.verbose {
                    let time = if args.verbose {
                        format!(", {}", ms(motion.timings.total()))
                    } else {
                        String::new()
                    };
                    say(format!("[{done}/{n}] {}{time}", summary(job, &motion)));
                }
            }
            Err(err) => {
                let cause = with_file(&job.input, &err);
                if bar.is_none() {
                    say(format!("[{done}/{n}] failed: {cause}"));
                }
                p.failures.push((job.input.clone(), cause));
            }
        }
        if let Some(b) = &bar {
            b.set_message(format!("{:.1} s of audio", p.audio_s));
            b.set_position(done as u64);
        }
    };
    let work = || {
        while let Some(job) = jobs.get(next.fetch_add(1, Ordering::Relaxed)) {
            if crate::interrupt::received().is_some() {
                return;
            }
            let now = in_flight.fetch_add(1, Ordering::SeqCst) + 1;
            most_in_flight.fetch_max(now, Ordering::SeqCst);
            let result = process(pipeline, job, overwrite, args.verbose);
            in_flight.fetch_sub(1, Ordering::SeqCst);
            finish(job, result);
        }
    };
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(work);
        }
    });
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let p = progress.into_inner().unwrap_or_else(|e| e.into_inner());
    let ok = p.done - p.failures.len();
    eprintln!(
        "generated {ok} of {n} files ({:.1} s of audio) in {:.2} s",
        p.audio_s,
        start.elapsed().as_secs_f64()
    );
    if let Some(signal) = crate::interrupt::received() {
        for (_, cause) in &p.failures {
            eprintln!("error: {cause}");
        }
        eprintln!(
            "stopped early: the {ok} files written are complete; the other {} were not written",
            n - ok
        );
        return Err(signal.into());
    }
    if args.verbose && ok > 0 {
        eprintln!(
            "{workers} files at a time at most ({} at once here), on {} compute threads",
            most_in_flight.load(Ordering::SeqCst),
            rayon::current_num_threads()
        );
        eprintln!("stage times summed over the {ok} files:");
        print_timings(&p.timings, p.audio_s);
    }
    if p.failures.is_empty() {
        return Ok(());
    }
    let mut failures = p.failures;
    failures.sort();
    for (_, cause) in &failures {
        eprintln!("error: {cause}");
    }
    Err(anyhow!("{} of {n} files failed", failures.len()))
}

/// The error as one line that names the input file.
fn with_file(input: &Path, err: &anyhow::Error) -> String {
    let line = one_line(err);
    let name = input.display().to_string();
    if line.contains(&name) {
        line
    } else {
        format!("{name}: {line}")
    }
}
