//! `gesturegen train` end to end on a tiny generated dataset (hound WAVs, `synth` BVHs): the loss
//! falls, a seed makes a run reproducible, `--resume` continues bit for bit, the prepared data is
//! reused, and bad dataset layouts fail with messages that name the problem.

use std::path::Path;
use std::process::{Command, Output};

mod common;
use common::stderr;

/// A 16-bit mono WAV of `seconds` of syllable-like bursts with pauses (deterministic).
fn write_speechlike_wav(path: &Path, seconds: f64, rate: u32, seed: u32) -> Vec<f64> {
    let spec = hound::WavSpec {
        channels: 1,
        sample_rate: rate,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let mut w = hound::WavWriter::create(path, spec).unwrap();
    let n = (seconds * f64::from(rate)) as usize;
    let mut samples = Vec::with_capacity(n);
    for i in 0..n {
        let t = i as f64 / f64::from(rate);
        // 4 Hz syllables during the first 60 % of every 1.5 s, silence otherwise
        let phrase = (t + f64::from(seed) * 0.37) % 1.5 < 0.9;
        let env = if phrase {
            (std::f64::consts::PI * 4.0 * t).sin().abs()
        } else {
            0.0
        };
        let f0 = 140.0 + 20.0 * f64::from(seed % 3);
        let s = 0.5
            * env
            * ((2.0 * std::f64::consts::PI * f0 * t).sin()
                + 0.3 * (2.0 * std::f64::consts::PI * 3.1 * f0 * t).sin());
        let v = (s * 20_000.0) as i16;
        w.write_sample(v).unwrap();
        samples.push(f64::from(v));
    }
    w.finalize().unwrap();
    samples
}

/// Dataset of `n` recordings of `seconds` each: Audio/Rec_XX.wav and the synth motion.
fn make_dataset(dir: &Path, n: u32, seconds: f64) {
    std::fs::create_dir_all(dir.join("Audio")).unwrap();
    std::fs::create_dir_all(dir.join("Motion")).unwrap();
    let template = bvh::features::trinity_template();
    for k in 0..n {
        let rate = 16_000;
        let samples =
            write_speechlike_wav(&dir.join(format!("Audio/Rec_{k:02}.wav")), seconds, rate, k);
        let wav = audio::Wav::mono(samples, rate);
        let motion = synth::synthesize(
            &wav,
            &template,
            &synth::SynthOptions {
                seed: u64::from(k),
                fps: 60.0,
            },
        )
        .unwrap();
        let mut f = std::fs::File::create(dir.join(format!("Motion/Rec_{k:02}.bvh"))).unwrap();
        motion.write_to(&mut f).unwrap();
    }
}

fn train(dataset: &Path, run: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .arg("train")
        .arg(dataset)
        .arg("-o")
        .arg(run)
        .args(extra)
        .output()
        .unwrap()
}

/// log.csv rows without the timing column: (epoch, train, val, val_sum, mae, steps).
fn log_rows(run: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(run.join("log.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let cols: Vec<String> = l.split(',').map(str::to_string).collect();
            [&cols[..5], &cols[6..]].concat()
        })
        .collect()
}

/// The bundle's weights, value for value, sorted by name.
fn weights(path: &Path) -> Vec<(String, Vec<f32>)> {
    let bundle = model::ModelBundle::load(path).unwrap();
    bundle.weights.values_by_name().unwrap()
}

/// Train `run` with `args` (which stop at an earlier epoch), then `--resume` it to `total`
/// epochs; returns the stderr of the resumed run.
fn train_then_resume(data: &Path, run: &Path, args: &[&str], total: &str, prep: &str) -> String {
    let out = train(data, run, args);
    assert!(out.status.success(), "{}", stderr(&out));
    let out = train(
        data,
        run,
        &["--resume", "--max-epochs", total, "--prepared", prep],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    stderr(&out)
}

/// Two runs logged the same epochs and ended with the same weights.
fn assert_same_run(a: &Path, b: &Path) {
    assert_eq!(log_rows(b), log_rows(a));
    assert_eq!(
        weights(&b.join("last.safetensors")),
        weights(&a.join("last.safetensors"))
    );
}

const SMALL: [&str; 8] = [
    "--model",
    "seq2seq",
    "--batch-size",
    "4",
    "--stride",
    "10",
    "--seed",
    "5",
];

#[test]
fn training_reduces_the_loss_is_reproducible_and_resumes_identically() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    make_dataset(&data, 3, 3.0);
    let prepared = dir.path().join("prepared");
    let prep = prepared.to_str().unwrap();

    let a = dir.path().join("a");
    let mut args = SMALL.to_vec();
    args.extend(["--max-epochs", "4", "--prepared", prep]);
    let out = train(&data, &a, &args);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("prepared 3 recordings"),
        "{}",
        stderr(&out)
    );
    assert!(
        stderr(&out)
            .contains("validation loss of the mean pose (an all-zero normalised prediction): 0."),
        "{}",
        stderr(&out)
    );
    let rows = log_rows(&a);
    assert_eq!(rows.len(), 4);
    let loss = |r: &Vec<String>| r[1].parse::<f64>().unwrap();
    assert!(
        loss(&rows[3]) < loss(&rows[0]),
        "training loss did not fall: {rows:?}"
    );
    let bundle = model::ModelBundle::load(&a.join("best.safetensors")).unwrap();
    assert_eq!(bundle.info.hparams.kind, model::ModelKind::Seq2Seq);
    assert_eq!(bundle.info.training_sample_rate, Some(16_000));
    assert!(bundle.info.provenance.notes.iter().any(|n| n == "seed 5"));
    // The bundles we train record the true stereo average and per-recording normalisation.
    let recipe = &bundle.info.feature_recipe;
    assert_eq!(recipe.stereo_mix, audio::StereoMix::Average);
    assert_eq!(
        recipe.cepstral_normalisation,
        audio::CepstralNormalisation::PerRecording
    );

    // the same seed gives the same run; the prepared data is read back, not recomputed
    let b = dir.path().join("b");
    let out = train(&data, &b, &args);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("read 3 recordings"),
        "{}",
        stderr(&out)
    );
    assert_eq!(log_rows(&b), rows);
    assert_same_run(&a, &b);

    // 2 epochs, then --resume to 4: the same as 4 at once
    let c = dir.path().join("c");
    let mut two = SMALL.to_vec();
    two.extend(["--max-epochs", "2", "--prepared", prep]);
    let resumed = train_then_resume(&data, &c, &two, "4", prep);
    assert!(resumed.contains("resuming"), "{resumed}");
    assert_eq!(log_rows(&c), rows);
    assert_same_run(&a, &c);

    // a started run is not overwritten by accident
    let out = train(&data, &c, &two);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("already holds a training run"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn the_thread_count_does_not_change_the_result() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    make_dataset(&data, 2, 3.0);
    let run_with = |threads: &str| {
        let run = dir.path().join(format!("run{threads}"));
        let mut args = SMALL.to_vec();
        args.extend(["--max-epochs", "2", "--threads", threads]);
        let out = train(&data, &run, &args);
        assert!(out.status.success(), "{}", stderr(&out));
        (log_rows(&run), weights(&run.join("last.safetensors")))
    };
    assert_eq!(run_with("1"), run_with("2"));
    let out = train(&data, &dir.path().join("run0"), &["--threads", "0"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("--threads"), "{}", stderr(&out));
}

#[test]
fn the_context_model_trains_one_epoch() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    make_dataset(&data, 2, 2.0);
    let run = dir.path().join("run");
    let out = train(
        &data,
        &run,
        &[
            "--model",
            "seq2seq-context",
            "--batch-size",
            "2",
            "--max-epochs",
            "1",
            "--prev-pose",
            "normalised-mean",
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let bundle = model::ModelBundle::load(&run.join("last.safetensors")).unwrap();
    assert_eq!(bundle.info.hparams.kind, model::ModelKind::Seq2SeqContext);
    // BatchNorm running statistics moved away from their initial 0 / 1
    let rm = bundle.weights.tensors["encoder.batch_norm.running_mean"]
        .to_vec1::<f32>()
        .unwrap();
    assert!(rm.iter().any(|&v| v != 0.0));

    // live, which waits for each window's 1.5 s of look-ahead, records generate's bytes
    let wav = data.join("Audio/Rec_01.wav");
    live_records_generates_bytes(&run.join("last.safetensors"), &wav, dir.path());
}

/// `generate` (which streams), `generate -v` (in memory, to time every stage) and `live --record`
/// of `wav` with `bundle` (files in `dir`): the same bytes. Returns generate's BVH and live's
/// report.
fn live_records_generates_bytes(bundle: &Path, wav: &Path, dir: &Path) -> (bvh::Bvh, String) {
    let (generated, live) = (dir.join("generated.bvh"), dir.join("live.bvh"));
    let in_memory = dir.join("in_memory.bvh");
    for (flags, out_path) in [(&[][..], &generated), (&["-v"][..], &in_memory)] {
        let out = Command::new(env!("CARGO_BIN_EXE_gesturegen"))
            .arg("generate")
            .args(flags)
            .arg("--model")
            .args([bundle, wav])
            .arg("-o")
            .arg(out_path)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", stderr(&out));
    }
    assert_eq!(
        std::fs::read(&in_memory).unwrap(),
        std::fs::read(&generated).unwrap()
    );
    let out = Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .args(["live", "--headless", "--speed", "1000", "--model"])
        .arg(bundle)
        .arg("--input")
        .arg(wav)
        .arg("--record")
        .arg(&live)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(
        std::fs::read(&live).unwrap(),
        std::fs::read(&generated).unwrap()
    );
    (bvh::Bvh::from_path(&generated).unwrap(), stderr(&out))
}

#[test]
fn bad_dataset_layouts_fail_with_clear_messages() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");

    let empty = dir.path().join("empty");
    std::fs::create_dir_all(empty.join("Audio")).unwrap();
    std::fs::create_dir_all(empty.join("Motion")).unwrap();
    let out = train(&empty, &run, &[]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("Audio: no .wav files"),
        "{}",
        stderr(&out)
    );

    let flat = dir.path().join("flat");
    std::fs::create_dir_all(&flat).unwrap();
    let out = train(&flat, &run, &[]);
    assert!(
        stderr(&out)
            .contains("flat/Audio: no such folder (a training dataset has the GENEA layout"),
        "{}",
        stderr(&out)
    );

    let missing = dir.path().join("missing");
    make_dataset(&missing, 2, 1.5);
    std::fs::remove_file(missing.join("Motion/Rec_01.bvh")).unwrap();
    let out = train(&missing, &run, &[]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("Rec_01.wav: no motion for this recording (expected")
            && stderr(&out).contains("Motion/Rec_01.bvh"),
        "{}",
        stderr(&out)
    );

    let rates = dir.path().join("rates");
    make_dataset(&rates, 2, 1.5);
    write_speechlike_wav(&rates.join("Audio/Rec_01.wav"), 1.5, 22_050, 1);
    let out = train(&rates, &run, &[]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("Rec_01.wav: 22050 Hz, but")
            && stderr(&out).contains("all recordings must share one sample rate"),
        "{}",
        stderr(&out)
    );

    let one = dir.path().join("one");
    make_dataset(&one, 1, 1.5);
    let out = train(&one, &run, &[]);
    assert!(
        stderr(&out).contains("training needs at least one more"),
        "{}",
        stderr(&out)
    );

    let out = train(&one, &run, &["--val", "Nope.wav"]);
    assert!(
        stderr(&out).contains("--val Nope.wav: no recording `Nope`"),
        "{}",
        stderr(&out)
    );
}

/// A GloVe file of `tokens` with deterministic 100-d vectors.
fn write_glove(path: &Path, tokens: &[&str]) {
    let mut text = String::new();
    for (i, t) in tokens.iter().enumerate() {
        text.push_str(t);
        for d in 0..100 {
            text.push_str(&format!(" {:.3}", ((i * 100 + d) % 17) as f64 / 17.0 - 0.5));
        }
        text.push('\n');
    }
    std::fs::write(path, text).unwrap();
}

/// A GENEA-style transcript with one word every 0.4 s.
fn write_transcript(path: &Path, seconds: f64, words: &[&str]) {
    let mut items = Vec::new();
    let mut t = 0.1;
    let mut k = 0;
    while t + 0.3 < seconds {
        items.push(format!(
            r#"{{"word": "{}", "start_time": "{t:.1}s", "end_time": "{:.1}s"}}"#,
            words[k % words.len()],
            t + 0.3
        ));
        t += 0.4;
        k += 1;
    }
    let json = format!(
        r#"[{{"alternatives": [{{"words": [{}]}}]}}]"#,
        items.join(", ")
    );
    std::fs::write(path, json).unwrap();
}

#[test]
fn the_text_model_trains_on_transcripts_and_glove() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    make_dataset(&data, 2, 2.0);
    let glove = dir.path().join("glove.txt");
    write_glove(&glove, &["the", "hello", "world", "gesture"]);
    let run = dir.path().join("run");
    let base = [
        "--model",
        "context",
        "--batch-size",
        "2",
        "--max-epochs",
        "1",
    ];

    let out = train(&data, &run, &base);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("pass the GloVe file with --embedding"),
        "{}",
        stderr(&out)
    );

    let mut args = base.to_vec();
    args.extend(["--embedding", glove.to_str().unwrap()]);
    let out = train(&data, &run, &args);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("Rec_01.wav: no transcript for this recording")
            && stderr(&out).contains("Transcripts/Rec_01.json"),
        "{}",
        stderr(&out)
    );

    std::fs::create_dir_all(data.join("Transcripts")).unwrap();
    for k in 0..2 {
        write_transcript(
            &data.join(format!("Transcripts/Rec_{k:02}.json")),
            2.0,
            &["Hello", "world.", "unknown", "gesture"],
        );
    }
    let out = train(&data, &run, &args);
    assert!(out.status.success(), "{}", stderr(&out));
    let bundle = model::ModelBundle::load(&run.join("last.safetensors")).unwrap();
    assert_eq!(bundle.info.hparams.kind, model::ModelKind::Context);
    assert_eq!(bundle.info.hparams.vocab_size, 6);
    assert_eq!(bundle.vocabulary.as_deref().unwrap()[1], "hello");
    // the embedding is trained: the <UNK> row (all ones at the start) has moved
    let table = bundle.weights.tensors["embedder.weight"]
        .to_vec2::<f32>()
        .unwrap();
    assert!(table[1].iter().any(|&v| v != 1.0));
}

/// A transcript for each of the `n` recordings of a `make_dataset` folder (one word every 0.4 s).
fn write_transcripts(dir: &Path, n: u32, seconds: f64) {
    std::fs::create_dir_all(dir.join("Transcripts")).unwrap();
    for k in 0..n {
        write_transcript(
            &dir.join(format!("Transcripts/Rec_{k:02}.json")),
            seconds,
            &["Hello", "world", "THE", "gesture."],
        );
    }
}

#[test]
fn the_words_model_trains_resumes_identically_and_generates_from_a_transcript() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    make_dataset(&data, 3, 3.0);
    let glove = dir.path().join("glove.txt");
    write_glove(&glove, &["the", "hello", "world", "gesture"]);
    let prepared = dir.path().join("prepared");
    let prep = prepared.to_str().unwrap();
    let base = [
        "--model",
        "words",
        "--batch-size",
        "4",
        "--stride",
        "10",
        "--seed",
        "3",
        "--lr",
        "0.003",
        "--prepared",
        prep,
    ];

    let a = dir.path().join("a");
    let mut args = base.to_vec();
    args.extend(["--max-epochs", "2"]);
    let out = train(&data, &a, &args);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out)
            .contains("--model words reads the words: pass the GloVe file with --embedding"),
        "{}",
        stderr(&out)
    );
    args.extend(["--embedding", glove.to_str().unwrap()]);
    let out = train(&data, &a, &args);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains(
            "Rec_01.wav: no transcript for this recording (the words model reads the words"
        ) && stderr(&out).contains("Transcripts/Rec_01.json"),
        "{}",
        stderr(&out)
    );

    write_transcripts(&data, 3, 3.0);
    let out = train(&data, &a, &args);
    assert!(out.status.success(), "{}", stderr(&out));
    let rows = log_rows(&a);
    assert_eq!(rows.len(), 2);
    let loss = |r: &Vec<String>| r[1].parse::<f64>().unwrap();
    assert!(
        loss(&rows[1]) < loss(&rows[0]),
        "training loss did not fall: {rows:?}"
    );
    let bundle = model::ModelBundle::load(&a.join("last.safetensors")).unwrap();
    assert_eq!(bundle.info.hparams.kind, model::ModelKind::Words);
    // the Words convention: the GloVe lines alone, no <PAD>/<UNK> rows
    assert_eq!(bundle.info.hparams.vocab_size, 4);
    assert_eq!(bundle.vocabulary.as_deref().unwrap()[0], "the");
    assert!(
        bundle
            .weights
            .tensors
            .contains_key("decoder.word_attention.enc_to_dec.weight")
    );

    // 1 epoch, then --resume to 2: the same as 2 at once (so the first epoch is seeded too)
    let b = dir.path().join("b");
    let mut one = base.to_vec();
    one.extend(["--max-epochs", "1", "--embedding", glove.to_str().unwrap()]);
    train_then_resume(&data, &b, &one, "2", prep);
    assert_eq!(log_rows(&b), rows);
    assert_same_run(&a, &b);

    // generate reads the trained bundle with a transcript
    let bvh = dir.path().join("out.bvh");
    let out = Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .arg("generate")
        .arg(data.join("Audio/Rec_01.wav"))
        .arg("-o")
        .arg(&bvh)
        .arg("--model")
        .arg(a.join("best.safetensors"))
        .arg("--transcript")
        .arg(data.join("Transcripts/Rec_01.json"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    // 3 s of audio at 20 fps (the MFCC framing may drop the last frame)
    let frames = bvh::Bvh::from_path(&bvh).unwrap().num_frames();
    assert!((59..=60).contains(&frames), "{frames} frames");
}

#[test]
fn adversarial_training_logs_the_discriminator_and_resumes_identically() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    make_dataset(&data, 3, 3.0);
    let prepared = dir.path().join("prepared");
    let prep = prepared.to_str().unwrap();
    let mut base = SMALL.to_vec();
    base.extend(["--adversarial", "0.01", "--prepared", prep]);

    let a = dir.path().join("a");
    let mut args = base.clone();
    args.extend(["--max-epochs", "2"]);
    let out = train(&data, &a, &args);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("discriminator 0."),
        "{}",
        stderr(&out)
    );
    let header = std::fs::read_to_string(a.join("log.csv")).unwrap();
    assert!(
        header.starts_with(
            "epoch,train_loss,val_loss,val_loss_sum,val_mae_deg,epoch_seconds,steps,g_adv_loss,d_loss\n"
        ),
        "{header}"
    );
    let rows = log_rows(&a);
    assert_eq!(rows.len(), 2);
    for r in &rows {
        // BCE losses of a discriminator near chance: around ln 2
        let d: f64 = r[7].parse().unwrap();
        assert!(d > 0.1 && d < 2.0, "{rows:?}");
    }
    // the bundle is a plain generator; the discriminator lives in the training state only
    let bundle = model::ModelBundle::load(&a.join("last.safetensors")).unwrap();
    assert_eq!(bundle.info.hparams.kind, model::ModelKind::Seq2Seq);
    assert!(bundle.weights.tensors.keys().all(|k| !k.contains("net.")));
    let state = candle_core::safetensors::load(
        a.join("state-epoch2.safetensors"),
        &candle_core::Device::Cpu,
    )
    .unwrap();
    assert!(state.contains_key("discriminator.param.flat.0.weight"));
    assert!(state.contains_key("discriminator.adam.exp_avg.net.3.weight"));

    let b = dir.path().join("b");
    let mut one = base.clone();
    one.extend(["--max-epochs", "1"]);
    train_then_resume(&data, &b, &one, "2", prep);
    assert_eq!(log_rows(&b), rows);
    assert_same_run(&a, &b);

    // the plain run differs: the discriminator's gradient and the (0.5, 0.9) betas changed it
    let plain = dir.path().join("plain");
    let mut plain_args = SMALL.to_vec();
    plain_args.extend(["--max-epochs", "1", "--prepared", prep]);
    let out = train(&data, &plain, &plain_args);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_ne!(log_rows(&plain)[0][..2], rows[0][..2]);

    for model in ["context", "words", "words-context"] {
        let out = train(
            &data,
            &dir.path().join(format!("bad-{model}")),
            &["--model", model, "--adversarial", "0.01"],
        );
        assert_eq!(out.status.code(), Some(2));
        assert!(
            stderr(&out).contains(&format!(
                "--adversarial trains the audio-only generators (--model seq2seq or seq2seq-context), as the original's seq2seq_gan branch; --model {model} is not supported"
            )),
            "{}",
            stderr(&out)
        );
    }
}

/// Spawn a training run with stderr to a file; wait until its first epoch is saved.
fn spawn_until_first_epoch(data: &Path, run: &Path, args: &[&str]) -> std::process::Child {
    let log = std::fs::File::create(run.with_extension("stderr")).unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .arg("train")
        .arg(data)
        .arg("-o")
        .arg(run)
        .args(args)
        .stderr(log)
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    while !run.join("state.json").exists() {
        assert!(start.elapsed().as_secs() < 120, "no epoch finished");
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    child
}

fn epochs_done(run: &Path) -> u64 {
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("state.json")).unwrap()).unwrap();
    state["epochs_done"].as_u64().unwrap()
}

#[cfg(unix)]
#[test]
fn a_signal_stops_training_cleanly_and_resuming_after_a_kill_matches_an_unbroken_run() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    make_dataset(&data, 3, 3.0);
    let prep = dir.path().join("prepared");
    let prep = prep.to_str().unwrap();
    let mut args = SMALL.to_vec();
    args.extend(["--max-epochs", "100000", "--prepared", prep]);

    // SIGTERM: exit 143 with a line saying what the run keeps, no temporary file left.
    let a = dir.path().join("a");
    let child = spawn_until_first_epoch(&data, &a, &args);
    std::thread::sleep(std::time::Duration::from_millis(150));
    // SAFETY: kill only sends a signal to the child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(143));
    let said = std::fs::read_to_string(a.with_extension("stderr")).unwrap();
    assert!(said.contains("interrupted by SIGTERM"), "{said}");
    assert!(said.contains("--resume"), "{said}");
    let leftovers: Vec<String> = std::fs::read_dir(&a)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    let done = epochs_done(&a);
    assert_eq!(log_rows(&a).len() as u64, done);

    // SIGKILL at an arbitrary moment, then --resume: the same as an unbroken run.
    let b = dir.path().join("b");
    let mut child = spawn_until_first_epoch(&data, &b, &args);
    std::thread::sleep(std::time::Duration::from_millis(230));
    child.kill().unwrap();
    child.wait().unwrap();
    let total = (epochs_done(&b).max(done) + 2).to_string();
    for run in [&a, &b] {
        let out = train(
            &data,
            run,
            &["--resume", "--max-epochs", &total, "--prepared", prep],
        );
        assert!(out.status.success(), "{}", stderr(&out));
    }
    let unbroken = dir.path().join("c");
    let mut once = SMALL.to_vec();
    once.extend(["--max-epochs", &total, "--prepared", prep]);
    let out = train(&data, &unbroken, &once);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_same_run(&unbroken, &a);
    assert_same_run(&unbroken, &b);
}

#[test]
fn a_run_starts_from_a_bundle_with_init_and_refuses_another_model_or_recipe() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    make_dataset(&data, 3, 3.0);
    let prep = dir.path().join("prepared");
    let prep = prep.to_str().unwrap();
    let first = dir.path().join("first");
    let mut args = SMALL.to_vec();
    args.extend(["--max-epochs", "1", "--prepared", prep]);
    let out = train(&data, &first, &args);
    assert!(out.status.success(), "{}", stderr(&out));
    let bundle = first.join("last.safetensors");
    let bundle_arg = bundle.to_str().unwrap();

    // fine-tuning: the bundle's weights and motion normalisation, the settings recorded
    let tuned = dir.path().join("tuned");
    let mut tune_args = args.clone();
    tune_args.extend(["--init", bundle_arg, "--velocity-match", "0.5"]);
    let out = train(&data, &tuned, &tune_args);
    assert!(out.status.success(), "{}", stderr(&out));
    let info = model::ModelBundle::load(&tuned.join("last.safetensors"))
        .unwrap()
        .info;
    let notes = info.provenance.notes.join("\n");
    assert!(notes.contains("started from the weights"), "{notes}");
    assert!(notes.contains("velocity-match weight 0.5"), "{notes}");
    let first_bundle = model::ModelBundle::load(&bundle).unwrap();
    assert_eq!(
        model::ModelBundle::load(&tuned.join("last.safetensors"))
            .unwrap()
            .normalisation,
        first_bundle.normalisation
    );
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tuned.join("state.json")).unwrap()).unwrap();
    assert_eq!(state["settings"]["init"], bundle_arg);
    assert_eq!(state["settings"]["velocity_match"], 0.5);

    // another model, another feature recipe: refused before any training, naming the bundle
    let mut other = args.clone();
    other[1] = "seq2seq-context";
    other.extend(["--init", bundle_arg]);
    let out = train(&data, &dir.path().join("other"), &other);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let e = stderr(&out);
    assert!(
        e.contains(bundle_arg) && e.contains("a seq2seq model") && e.contains("seq2seq-context"),
        "{e}"
    );
    let mut raw = args.clone();
    raw.extend(["--init", bundle_arg, "--cepstral-normalisation", "none"]);
    let out = train(&data, &dir.path().join("raw"), &raw);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("cepstral normalisation"),
        "{}",
        stderr(&out)
    );
    let out = train(
        &data,
        &dir.path().join("missing"),
        &[&args[..], &["--init", "/nonexistent/x.safetensors"]].concat(),
    );
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("/nonexistent/x.safetensors"),
        "{}",
        stderr(&out)
    );
}

/// `--chunk N`: a decoder that generates N poses per chunk is trained, recorded in the bundle, and
/// runs in `generate` and in `live` (whose recording equals `generate`'s file byte for byte).
#[test]
fn a_short_chunk_trains_generates_and_plays_live_as_generate() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    make_dataset(&data, 3, 3.0);
    let run = dir.path().join("run");
    let mut args = SMALL.to_vec();
    args[5] = "4"; // --stride 4
    args.extend(["--max-epochs", "1", "--chunk", "4"]);
    let out = train(&data, &run, &args);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("chunk 4, stride 4"),
        "{}",
        stderr(&out)
    );
    let bundle = run.join("last.safetensors");
    let info = model::ModelBundle::load(&bundle).unwrap().info;
    assert_eq!(info.hparams.predicted_poses, 4);
    assert!(
        info.provenance.notes.iter().any(|n| n == "chunk 4 poses"),
        "{:?}",
        info.provenance.notes
    );
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("state.json")).unwrap()).unwrap();
    assert_eq!(state["settings"]["chunk"], 4);

    // 3 s: 59 feature frames at 20 fps (the last 25-ms window ends before 3 s), 15 chunks of 4
    let wav = data.join("Audio/Rec_01.wav");
    let (generated, said) = live_records_generates_bytes(&bundle, &wav, dir.path());
    assert_eq!(generated.num_frames(), 59);
    assert!(said.contains("15 chunks"), "{said}");

    // a chunk of one pose is refused by the flag's range
    let mut one = SMALL.to_vec();
    one.extend(["--chunk", "1"]);
    let out = train(&data, &dir.path().join("one"), &one);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
}
