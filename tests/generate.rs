//! `gesturegen generate` end to end against the original FineMotion pipeline's outputs
//! (`predict.py` + `create_bvh.py --smooth` on the parity models), plus batch mode, output safety
//! and the progress output.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use bvh::rotation::{EulerOrder, extrinsic_euler_to_quat, quat_to_matrix};
use gesturegen::pipeline::{Options, Pipeline};
use output::Overwrite;

mod common;
use common::stderr;

const CASES: [&str; 3] = ["context_seq2seq", "seq2seq_audio", "words_seq2seq"];

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The model crate's copies of the parity weights and statistics (not duplicated here).
fn model_fixture(case: &str, file: &str) -> PathBuf {
    root()
        .join("crates/model/tests/fixtures/parity")
        .join(case)
        .join(file)
}

/// The original pipeline's final outputs, copied into this package's fixtures.
fn golden(case: &str, file: &str) -> PathBuf {
    root().join("tests/fixtures/parity").join(case).join(file)
}

fn wav() -> PathBuf {
    root().join("crates/audio/tests/fixtures/english_8k_mono.wav")
}

fn transcript() -> PathBuf {
    root().join("tests/fixtures/parity/transcript.json")
}

fn uses_words(case: &str) -> bool {
    case != "seq2seq_audio"
}

/// Convert a parity case into a model bundle in `dir`, recording `sample_rate` as its training rate.
fn bundle(case: &str, dir: &Path, sample_rate: u32) -> PathBuf {
    let vocabulary = uses_words(case).then(|| {
        // Both text cases were made with the same glove_tiny.txt (identical files upstream).
        text::read_glove(model_fixture("context_seq2seq", "glove_tiny.txt"), false)
            .unwrap()
            .tokens
    });
    let checkpoint = model_fixture(case, "state_dict.safetensors");
    let mean_pose = model_fixture(case, "mean_pose.npz");
    let b = model::ModelBundle::convert(model::ConvertOptions {
        checkpoint: &checkpoint,
        mean_pose: &mean_pose,
        kind: None,
        vocabulary,
        training_sample_rate: Some(sample_rate),
        skeleton_template: None,
        converted_by: "tests/generate.rs".into(),
    })
    .unwrap();
    let path = dir.join(format!("{case}-{sample_rate}.safetensors"));
    b.save(&path).unwrap();
    path
}

fn run(bin: &str, args: &[&std::ffi::OsStr]) -> Output {
    let mut cmd = Command::new(bin);
    if bin == env!("CARGO_BIN_EXE_gesturegen") {
        cmd.arg("generate");
    }
    cmd.args(args).env("RUST_BACKTRACE", "0").output().unwrap()
}

fn generate(args: &[&dyn AsRef<std::ffi::OsStr>]) -> Output {
    let args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_ref()).collect();
    run(env!("CARGO_BIN_EXE_gesturegen"), &args)
}

/// A float64 `.npy` (C or Fortran order) as row-major values with its shape.
fn read_npy(path: &Path) -> (Vec<usize>, Vec<f64>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    let shape: Vec<usize> = npy.shape().iter().map(|&d| d as usize).collect();
    let fortran = npy.order() == npyz::Order::Fortran;
    let data: Vec<f64> = npy.into_vec::<f64>().unwrap();
    if fortran {
        let (r, c) = (shape[0], shape[1]);
        return (
            shape,
            (0..r * c).map(|k| data[(k % c) * r + k / c]).collect(),
        );
    }
    (shape, data)
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "lengths differ");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Largest element difference between the rotation matrices of our BVH's feature joints and those
/// of the original's Euler angles (`as_euler('zxy')`, columns Z X Y per joint), over `frames`.
/// Both are read as FineMotion reads them (extrinsic, spec §11.3), so equivalent triplets agree.
fn rotation_error(motion: &bvh::Bvh, euler: &[f64], frames: usize) -> f64 {
    let mut worst = 0.0f64;
    for (k, column) in bvh::features::FEATURE_COLUMNS.iter().step_by(3).enumerate() {
        let name = column.strip_suffix("_alpha").unwrap();
        let joint = &motion.joints()[motion.joint_index(name).unwrap()];
        let (order, cols) = EulerOrder::of_joint(joint).unwrap();
        assert_eq!(
            order,
            EulerOrder::ZXY,
            "{name}: the golden columns are Z X Y"
        );
        for f in 0..frames {
            let row = motion.frame(f);
            let ours = cols.map(|c| row[joint.first_channel + c]);
            let theirs = [
                euler[f * 45 + 3 * k],
                euler[f * 45 + 3 * k + 1],
                euler[f * 45 + 3 * k + 2],
            ];
            let a = quat_to_matrix(extrinsic_euler_to_quat(order, ours));
            let b = quat_to_matrix(extrinsic_euler_to_quat(order, theirs));
            for c in 0..3 {
                worst = worst.max((a.col(c) - b.col(c)).abs().max_element());
            }
        }
    }
    worst
}

#[test]
fn original_length_reproduces_the_original_features_and_rotations_for_all_three_models() {
    let dir = tempfile::tempdir().unwrap();
    for case in CASES {
        let model = bundle(case, dir.path(), 8000);
        let (out, npy) = (
            dir.path().join(format!("{case}.bvh")),
            dir.path().join(format!("{case}.npy")),
        );
        let (t, w) = (transcript(), wav());
        let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![
            &w,
            &"-o",
            &out,
            &"--model",
            &model,
            &"--original-length",
            &"--features-out",
            &npy,
        ];
        if uses_words(case) {
            args.extend([&"--transcript" as &dyn AsRef<std::ffi::OsStr>, &t]);
        }
        let run = generate(&args);
        assert!(run.status.success(), "{case}: {}", stderr(&run));

        let (shape, ours) = read_npy(&npy);
        let (gshape, expmap) = read_npy(&golden(case, "pred_final_expmap.npy"));
        assert_eq!(
            (shape.clone(), gshape),
            (vec![80, 45], vec![80, 45]),
            "{case}"
        );
        let err = max_abs_diff(&ours, &expmap);
        eprintln!("{case}: pred_final_expmap max abs error {err:e}");
        assert!(
            err <= 2e-4,
            "{case}: features differ from the original by {err:e}"
        );

        let motion = bvh::Bvh::from_path(&out).unwrap();
        assert_eq!(motion.num_frames(), 80, "{case}");
        assert_eq!(motion.frame_time(), 0.05, "{case}");
        assert_eq!(
            motion.num_channels(),
            174,
            "{case}: the full Trinity skeleton"
        );
        let hips = &motion.joints()[motion.joint_index("Hips").unwrap()];
        assert!(motion.frames().all(|r| {
            r[hips.first_channel..hips.first_channel + 6]
                .iter()
                .all(|&v| v == 0.0)
        }));
        let (_, euler) = read_npy(&golden(case, "pred_final_euler_zxy_deg.npy"));
        let rot = rotation_error(&motion, &euler, 80);
        eprintln!("{case}: rotation matrix max abs error {rot:e}");
        assert!(
            rot <= 5e-4,
            "{case}: BVH rotations differ from the original's by {rot:e}"
        );
    }
}

#[test]
fn by_default_the_motion_covers_the_whole_audio_and_keeps_the_original_frames() {
    let dir = tempfile::tempdir().unwrap();
    let model = bundle("context_seq2seq", dir.path(), 8000);
    let (out, npy) = (dir.path().join("full.bvh"), dir.path().join("full.npy"));
    let run = generate(&[
        &wav(),
        &"-o",
        &out,
        &"--model",
        &model,
        &"--transcript",
        &transcript(),
        &"--features-out",
        &npy,
    ]);
    assert!(run.status.success(), "{}", stderr(&run));
    assert!(
        stderr(&run).contains("85 frames at 20 fps for 4.27 s of audio"),
        "{}",
        stderr(&run)
    );
    let (shape, ours) = read_npy(&npy);
    assert_eq!(shape, vec![85, 45], "one frame per 20-fps audio frame");
    let motion = bvh::Bvh::from_path(&out).unwrap();
    assert_eq!(motion.num_frames(), 85);
    // Frames 76..80 differ: the original fits its smoothing edge to frames 72..80, we smooth on.
    let (_, expmap) = read_npy(&golden("context_seq2seq", "pred_final_expmap.npy"));
    let err = max_abs_diff(&ours[..76 * 45], &expmap[..76 * 45]);
    assert!(
        err <= 2e-4,
        "first 76 frames differ from the original by {err:e}"
    );
    let (_, euler) = read_npy(&golden("context_seq2seq", "pred_final_euler_zxy_deg.npy"));
    assert!(rotation_error(&motion, &euler, 76) <= 5e-4);
    assert!(max_abs_diff(&ours[76 * 45..80 * 45], &expmap[76 * 45..]) > 0.0);
}

#[test]
fn the_pipeline_functions_without_smoothing_give_the_denormalised_model_output() {
    let dir = tempfile::tempdir().unwrap();
    let model = bundle("seq2seq_audio", dir.path(), 8000);
    let options = Options {
        smooth: false,
        original_length: true,
        ..Options::default()
    };
    let pipeline = Pipeline::load(Some(&model), None, options).unwrap();
    let mut motion = pipeline.generate(&wav(), None).unwrap();
    assert_eq!(
        (motion.audio_frames, motion.features.num_frames()),
        (85, 80)
    );
    // predict.py's own output, denormalised with the case's mean_pose.npz (spec §5)
    let (_, normalised) = npyz_f32(&model_fixture("seq2seq_audio", "pred_normalised.npy"));
    let stats =
        bvh::Normalisation::read_npz(model_fixture("seq2seq_audio", "mean_pose.npz")).unwrap();
    let mut expected = normalised;
    stats.denormalise(&mut expected).unwrap();
    let err = max_abs_diff(motion.features.as_slice(), &expected);
    assert!(err <= 3e-4, "unsmoothed features differ by {err:e}");
    let out = dir.path().join("raw.bvh");
    motion.write(&out, None, Overwrite::Refuse).unwrap();
    assert_eq!(bvh::Bvh::from_path(&out).unwrap().num_frames(), 80);
    assert!(
        motion.timings.model > std::time::Duration::ZERO
            && motion.timings.write > std::time::Duration::ZERO
    );
}

fn npyz_f32(path: &Path) -> (Vec<usize>, Vec<f64>) {
    let bytes = std::fs::read(path).unwrap();
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    assert_eq!(npy.order(), npyz::Order::C);
    let shape = npy.shape().iter().map(|&d| d as usize).collect();
    (
        shape,
        npy.into_vec::<f32>()
            .unwrap()
            .into_iter()
            .map(f64::from)
            .collect(),
    )
}

#[test]
fn audio_at_another_rate_is_resampled_with_a_notice() {
    let dir = tempfile::tempdir().unwrap();
    let model = bundle("seq2seq_audio", dir.path(), 16000);
    let out = dir.path().join("r.bvh");
    let run = generate(&[&wav(), &"-o", &out, &"--model", &model, &"-v"]);
    let err = stderr(&run);
    assert!(run.status.success(), "{err}");
    assert!(
        err.contains(
            "english_8k_mono.wav: resampling 8000 Hz to the model's training rate of 16000 Hz"
        ),
        "{err}"
    );
    for stage in [
        "decode", "resample", "features", "model", "smooth", "bvh", "write", "total",
    ] {
        assert!(
            err.lines()
                .any(|l| l.trim_start().starts_with(stage) && l.contains(" ms")),
            "{stage}: {err}"
        );
    }
    assert_eq!(bvh::Bvh::from_path(&out).unwrap().num_frames(), 85);
}

#[test]
fn text_models_need_a_transcript_and_audio_models_ignore_one() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("t.bvh");
    let words = bundle("words_seq2seq", dir.path(), 8000);
    let run = generate(&[&wav(), &"-o", &out, &"--model", &words]);
    assert_eq!(run.status.code(), Some(1));
    let err = stderr(&run);
    assert!(
        err.contains("english_8k_mono.wav: the words-context model also reads the words: pass the word-timed JSON transcript with --transcript"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(!out.exists());

    let audio = bundle("seq2seq_audio", dir.path(), 8000);
    let run = generate(&[
        &wav(),
        &"-o",
        &out,
        &"--model",
        &audio,
        &"--transcript",
        &transcript(),
    ]);
    assert!(run.status.success(), "{}", stderr(&run));
    assert!(
        stderr(&run).contains(
            "transcript.json: the seq2seq model is audio-only; the transcript is ignored"
        ),
        "{}",
        stderr(&run)
    );
}

#[test]
fn an_existing_output_is_not_replaced_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let model = bundle("seq2seq_audio", dir.path(), 8000);
    let out = dir.path().join("o.bvh");
    std::fs::write(&out, "old").unwrap();
    let run = generate(&[&wav(), &"-o", &out, &"--model", &model]);
    assert_eq!(run.status.code(), Some(1));
    assert!(
        stderr(&run).contains("o.bvh: already exists (pass --force to overwrite)"),
        "{}",
        stderr(&run)
    );
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "old");
    let run = generate(&[&wav(), &"-o", &out, &"--model", &model, &"--force"]);
    assert!(run.status.success(), "{}", stderr(&run));
    assert_eq!(bvh::Bvh::from_path(&out).unwrap().num_frames(), 85);
    // only the renamed result is left, no temporary file
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
}

#[test]
fn batch_mode_goes_on_after_a_broken_file_and_reports_it_with_plain_progress_lines() {
    let dir = tempfile::tempdir().unwrap();
    let model = bundle("seq2seq_audio", dir.path(), 8000);
    let inputs = dir.path().join("in");
    std::fs::create_dir(&inputs).unwrap();
    std::fs::copy(wav(), inputs.join("a.wav")).unwrap();
    std::fs::copy(wav(), inputs.join("b.wav")).unwrap();
    std::fs::write(inputs.join("broken.wav"), b"this is not audio").unwrap();
    std::fs::write(inputs.join("notes.txt"), b"not a wav, not picked up").unwrap();
    let out = dir.path().join("out");
    let run = generate(&[&inputs, &"-o", &out, &"--model", &model]);
    let err = stderr(&run);
    assert_eq!(run.status.code(), Some(1), "{err}");
    for name in ["a", "b"] {
        assert_eq!(
            bvh::Bvh::from_path(out.join(format!("{name}.bvh")))
                .unwrap()
                .num_frames(),
            85,
            "{err}"
        );
    }
    assert!(!out.join("broken.bvh").exists());
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 2);
    // stderr is not a terminal here: plain lines, no bar
    assert!(!err.contains('\u{1b}') && !err.contains('\r'), "{err:?}");
    let progress: Vec<&str> = err.lines().filter(|l| l.starts_with('[')).collect();
    assert_eq!(progress.len(), 3, "{err}");
    for (i, line) in progress.iter().enumerate() {
        assert!(line.starts_with(&format!("[{}/3] ", i + 1)), "{err}");
    }
    assert_eq!(
        progress
            .iter()
            .filter(|l| l.contains("wrote") && l.contains("85 frames"))
            .count(),
        2,
        "{err}"
    );
    assert!(
        err.contains("generated 2 of 3 files (8.5 s of audio)"),
        "{err}"
    );
    let last: Vec<&str> = err.lines().rev().take(2).collect();
    assert_eq!(last[0], "error: 1 of 3 files failed", "{err}");
    assert!(
        last[1].starts_with("error: ")
            && last[1].contains("broken.wav")
            && last[1].contains("not a WAV"),
        "{err}"
    );
}

#[test]
fn batch_mode_keeps_at_most_one_file_a_thread_in_memory() {
    let dir = tempfile::tempdir().unwrap();
    let model = bundle("seq2seq_audio", dir.path(), 8000);
    let inputs = dir.path().join("in");
    std::fs::create_dir(&inputs).unwrap();
    for k in 0..6 {
        std::fs::copy(wav(), inputs.join(format!("{k}.wav"))).unwrap();
    }
    let out = dir.path().join("out");
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .args(["generate".as_ref(), inputs.as_os_str(), "-o".as_ref()])
        .arg(&out)
        .arg("--model")
        .arg(&model)
        .arg("-v")
        .env("RAYON_NUM_THREADS", "2")
        .output()
        .unwrap();
    let err = stderr(&run);
    assert!(run.status.success(), "{err}");
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 6);
    let line = err
        .lines()
        .find(|l| l.starts_with("2 files at a time at most ("))
        .unwrap_or_else(|| panic!("{err}"));
    let at_once: usize = line["2 files at a time at most (".len()..]
        .split(' ')
        .next()
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("{line}"));
    assert!((1..=2).contains(&at_once), "{line}");
}

#[test]
fn batch_mode_matches_transcripts_by_stem() {
    let dir = tempfile::tempdir().unwrap();
    let model = bundle("context_seq2seq", dir.path(), 8000);
    let transcripts = dir.path().join("transcripts");
    std::fs::create_dir(&transcripts).unwrap();
    std::fs::copy(transcript(), transcripts.join("a.json")).unwrap();
    let (a, b) = (dir.path().join("a.wav"), dir.path().join("b.wav"));
    std::fs::copy(wav(), &a).unwrap();
    std::fs::copy(wav(), &b).unwrap();
    let (out, feats) = (dir.path().join("out"), dir.path().join("features"));
    let run = generate(&[
        &a,
        &b,
        &"-o",
        &out,
        &"--model",
        &model,
        &"--transcript",
        &transcripts,
        &"--features-out",
        &feats,
    ]);
    let err = stderr(&run);
    assert_eq!(run.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!(
            "error: {}: no transcript {}",
            b.display(),
            transcripts.join("b.json").display()
        )),
        "{err}"
    );
    let (_, ours) = read_npy(&feats.join("a.npy"));
    let (_, expmap) = read_npy(&golden("context_seq2seq", "pred_final_expmap.npy"));
    assert!(
        max_abs_diff(&ours[..76 * 45], &expmap[..76 * 45]) <= 2e-4,
        "a.wav did not get a.json"
    );
    assert!(!out.join("b.bvh").exists() && !feats.join("b.npy").exists());
}

#[test]
fn usage_errors_exit_with_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let model = bundle("seq2seq_audio", dir.path(), 8000);
    let file = dir.path().join("exists.bvh");
    std::fs::write(&file, "x").unwrap();
    let run = generate(&[&wav(), &wav(), &"-o", &file, &"--model", &model]);
    assert_eq!(run.status.code(), Some(2), "{}", stderr(&run));
    assert!(
        stderr(&run).contains("exists.bvh: must be a directory in batch mode"),
        "{}",
        stderr(&run)
    );
    let run = generate(&[&wav(), &"--model", &model]);
    assert_eq!(run.status.code(), Some(2), "{}", stderr(&run));
    assert!(stderr(&run).contains("--output"), "{}", stderr(&run));
}

#[test]
fn the_generate_bin_is_the_same_command() {
    let dir = tempfile::tempdir().unwrap();
    let model = bundle("seq2seq_audio", dir.path(), 8000);
    let (a, b) = (dir.path().join("a.bvh"), dir.path().join("b.bvh"));
    let run_a = generate(&[&wav(), &"-o", &a, &"--model", &model]);
    let run_b = run(
        env!("CARGO_BIN_EXE_generate"),
        &[
            wav().as_os_str(),
            "-o".as_ref(),
            b.as_os_str(),
            "--model".as_ref(),
            model.as_os_str(),
        ],
    );
    assert!(
        run_a.status.success() && run_b.status.success(),
        "{}{}",
        stderr(&run_a),
        stderr(&run_b)
    );
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
}

#[test]
fn preview_writes_the_result_first_and_takes_one_input_only() {
    let dir = tempfile::tempdir().unwrap();
    let model = bundle("seq2seq_audio", dir.path(), 8000);
    let out = dir.path().join("p.bvh");
    // No display: the viewer refuses to open a window, after the BVH is written.
    let run = Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .arg("generate")
        .args([
            wav().as_os_str(),
            "-o".as_ref(),
            out.as_os_str(),
            "--model".as_ref(),
            model.as_os_str(),
        ])
        .arg("--preview")
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    assert_eq!(run.status.code(), Some(1), "{}", stderr(&run));
    assert!(
        stderr(&run).contains("error: no display to open the viewer window on"),
        "{}",
        stderr(&run)
    );
    assert_eq!(bvh::Bvh::from_path(&out).unwrap().num_frames(), 85);
    let run = generate(&[
        &wav(),
        &wav(),
        &"-o",
        &dir.path().join("batch"),
        &"--model",
        &model,
        &"--preview",
    ]);
    assert_eq!(run.status.code(), Some(2), "{}", stderr(&run));
    assert!(
        stderr(&run).contains("--preview takes one input, not a batch"),
        "{}",
        stderr(&run)
    );
}

#[test]
fn a_copied_binary_generates_with_its_built_in_model_from_any_directory() {
    // As after `cargo install --path .` and deleting the clone: nothing of the checkout is read.
    let dir = tempfile::tempdir().unwrap();
    let bin = dir.path().join("generate");
    std::fs::copy(env!("CARGO_BIN_EXE_generate"), &bin).unwrap();
    std::fs::copy(wav(), dir.path().join("speech.wav")).unwrap();
    let run = Command::new(&bin)
        .args(["speech.wav", "-o", "out.bvh"])
        .current_dir(dir.path())
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", stderr(&run));
    let motion = bvh::Bvh::from_path(dir.path().join("out.bvh")).unwrap();
    assert_eq!(motion.num_frames(), 85);
    let version = Command::new(&bin).arg("--version").output().unwrap();
    let text = String::from_utf8_lossy(&version.stdout);
    assert!(
        text.starts_with(&format!("generate {}", env!("CARGO_PKG_VERSION")))
            && text.contains("default model (built in): seq2seq model")
            && text.contains("pause hold"),
        "{text}"
    );
}

#[test]
fn a_missing_input_or_transcript_is_reported_before_the_model_is_loaded() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o.bvh");
    let missing_model = dir.path().join("none.safetensors");
    let run = generate(&[
        &dir.path().join("no.wav"),
        &"-o",
        &out,
        &"--model",
        &missing_model,
    ]);
    assert_eq!(run.status.code(), Some(1));
    assert!(
        stderr(&run).contains("no.wav: no such file"),
        "{}",
        stderr(&run)
    );
    // Every model, audio-only ones included, refuses a transcript that is not there, and the
    // single-file message says nothing of batch mode.
    let audio = bundle("seq2seq_audio", dir.path(), 8000);
    let gone = dir.path().join("gone.json");
    let run = generate(&[
        &wav(),
        &"-o",
        &out,
        &"--model",
        &audio,
        &"--transcript",
        &gone,
    ]);
    let err = stderr(&run);
    assert_eq!(run.status.code(), Some(1), "{err}");
    assert!(err.contains("gone.json: no such transcript file"), "{err}");
    assert!(!err.contains("batch"), "{err}");
    assert!(!out.exists());
}

#[test]
fn a_transcript_past_the_end_of_the_audio_or_without_words_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let model = bundle("context_seq2seq", dir.path(), 8000);
    // The whole 26-s Gesticulator transcript against the 4.3-s recording.
    let long = root().join("crates/text/tests/fixtures/gesticulator_jeremy_howard_transcript.json");
    let out = dir.path().join("long.bvh");
    let run = generate(&[
        &wav(),
        &"-o",
        &out,
        &"--model",
        &model,
        &"--transcript",
        &long,
    ]);
    let err = stderr(&run);
    assert!(run.status.success(), "{err}");
    assert!(
        err.contains("gesticulator_jeremy_howard_transcript.json: the words run to 26.00 s, past the end of the audio at 4.27 s"),
        "{err}"
    );
    let empty = dir.path().join("empty.json");
    std::fs::write(&empty, r#"{"results": []}"#).unwrap();
    let out = dir.path().join("empty.bvh");
    let run = generate(&[
        &wav(),
        &"-o",
        &out,
        &"--model",
        &model,
        &"--transcript",
        &empty,
    ]);
    let err = stderr(&run);
    assert!(run.status.success(), "{err}");
    assert!(
        err.contains("empty.json: the transcript has no words"),
        "{err}"
    );
    // The parity transcript fits its recording: no notice.
    let out = dir.path().join("fits.bvh");
    let run = generate(&[
        &wav(),
        &"-o",
        &out,
        &"--model",
        &model,
        &"--transcript",
        &transcript(),
    ]);
    assert!(run.status.success(), "{}", stderr(&run));
    assert!(!stderr(&run).contains("note:"), "{}", stderr(&run));
}

#[test]
fn the_stereo_mix_follows_the_bundle_and_wrapped_samples_are_counted_once() {
    let dir = tempfile::tempdir().unwrap();
    // 10 s of 32 kHz stereo with exactly one sample pair whose int16 sum overflows.
    let stereo = root().join("crates/audio/tests/fixtures/pydub_test1_32k_stereo.wav");
    let converted = bundle("seq2seq_audio", dir.path(), 32000);
    let notice = "pydub_test1_32k_stereo.wav: 1 stereo sample pair overflowed in the int16 mix";
    let out = dir.path().join("wrap.bvh");
    let run = generate(&[&stereo, &"-o", &out, &"--model", &converted]);
    let err = stderr(&run);
    assert!(run.status.success(), "{err}");
    assert_eq!(err.matches(notice).count(), 1, "{err}");
    assert!(
        err.contains("the original's mix, which this model was trained with"),
        "{err}"
    );
    let out = dir.path().join("average.bvh");
    let run = generate(&[
        &stereo,
        &"-o",
        &out,
        &"--model",
        &converted,
        &"--stereo-mix",
        &"average",
    ]);
    assert!(
        run.status.success() && !stderr(&run).contains(notice),
        "{}",
        stderr(&run)
    );
    // A bundle that records `average` (as `gesturegen train` writes them) mixes so by default.
    let mut b = model::ModelBundle::load(&converted).unwrap();
    b.info.feature_recipe.stereo_mix = audio::StereoMix::Average;
    let trained = dir.path().join("trained.safetensors");
    b.save(&trained).unwrap();
    let out = dir.path().join("trained.bvh");
    let run = generate(&[&stereo, &"-o", &out, &"--model", &trained]);
    assert!(
        run.status.success() && !stderr(&run).contains(notice),
        "{}",
        stderr(&run)
    );
    assert_eq!(
        std::fs::read(&out).unwrap(),
        std::fs::read(dir.path().join("average.bvh")).unwrap()
    );
}

/// `samples` (int16 scale) as a mono float32 WAV, so that no quantisation comes in between.
fn write_float_wav(path: &Path, samples: &[f64], rate: u32) {
    let spec = hound::WavSpec {
        channels: 1,
        sample_rate: rate,
        bits_per_sample: 32,
        sample_format: hound::SampleFormat::Float,
    };
    let mut w = hound::WavWriter::create(path, spec).unwrap();
    for &s in samples {
        w.write_sample((s / 32768.0) as f32).unwrap();
    }
    w.finalize().unwrap();
}

#[test]
fn with_cepstral_normalisation_the_motion_does_not_depend_on_the_recording_level() {
    let dir = tempfile::tempdir().unwrap();
    let raw = bundle("seq2seq_audio", dir.path(), 8000);
    let mut b = model::ModelBundle::load(&raw).unwrap();
    b.info.feature_recipe.cepstral_normalisation = audio::CepstralNormalisation::PerRecording;
    let normalised = dir.path().join("cmvn.safetensors");
    b.save(&normalised).unwrap();
    let speech = audio::Wav::read(wav()).unwrap();
    let (loud, quiet) = (dir.path().join("loud.wav"), dir.path().join("quiet.wav"));
    write_float_wav(&loud, &speech.samples, 8000);
    let twenty_db_down: Vec<f64> = speech.samples.iter().map(|s| 0.1 * s).collect();
    write_float_wav(&quiet, &twenty_db_down, 8000);
    let features = |model: &Path, input: &Path, name: &str| {
        let (out, feats) = (
            dir.path().join(format!("{name}.bvh")),
            dir.path().join(format!("{name}.npy")),
        );
        let run = generate(&[
            &input,
            &"-o",
            &out,
            &"--model",
            &model,
            &"--features-out",
            &feats,
        ]);
        assert!(run.status.success(), "{}", stderr(&run));
        read_npy(&feats).1
    };
    let (a, b) = (
        features(&normalised, &loud, "a"),
        features(&normalised, &quiet, "b"),
    );
    assert!(max_abs_diff(&a, &b) < 1e-4, "{}", max_abs_diff(&a, &b));
    // The raw MFCCs of the original move with the level.
    let (c, d) = (features(&raw, &loud, "c"), features(&raw, &quiet, "d"));
    assert!(max_abs_diff(&c, &d) > 1e-2, "{}", max_abs_diff(&c, &d));
}

#[test]
fn the_first_previous_poses_follow_the_bundle() {
    let dir = tempfile::tempdir().unwrap();
    let converted = bundle("seq2seq_audio", dir.path(), 16000);
    let b = model::ModelBundle::load(&converted).unwrap();
    // Converted checkpoints (and bundles without the field) start from the original's AVERAGE_POSE.
    assert_eq!(b.info.prev_pose, model::dataset::PrevPose::Average);
    let mut mean = b.clone();
    mean.info.prev_pose = model::dataset::PrevPose::NormalisedMean;
    let mean_path = dir.path().join("mean.safetensors");
    mean.save(&mean_path).unwrap();
    assert_eq!(
        model::ModelBundle::load(&mean_path).unwrap().info.prev_pose,
        model::dataset::PrevPose::NormalisedMean
    );
    let (a, m) = (dir.path().join("a.bvh"), dir.path().join("m.bvh"));
    let run_a = generate(&[&wav(), &"-o", &a, &"--model", &converted]);
    let run_m = generate(&[&wav(), &"-o", &m, &"--model", &mean_path]);
    assert!(run_a.status.success() && run_m.status.success());
    assert_ne!(std::fs::read(&a).unwrap(), std::fs::read(&m).unwrap());
}

/// `generate` streams a 16-bit file at the model's rate (neither the audio nor the motion is held
/// in memory) and writes the bytes of the in-memory path, which `-v` takes to time every stage.
#[test]
fn the_streaming_path_writes_the_bytes_of_the_in_memory_path() {
    let dir = tempfile::tempdir().unwrap();
    let x = real_speech_44k();
    let input = dir.path().join("stereo44k.wav");
    common::write_wav16(
        &input,
        44_100,
        2,
        x.iter().flat_map(|&v| {
            let l = v.round().clamp(-32768.0, 32767.0) as i16;
            [l, (f64::from(l) * 0.8) as i16]
        }),
    );
    let pipeline = Pipeline::load(None, None, Options::default()).unwrap();
    let streamed = dir.path().join("streamed.bvh");
    let done = pipeline
        .generate_streamed(&input, None, &streamed, Overwrite::Refuse)
        .unwrap()
        .expect("a 16-bit file at the model's rate streams");
    assert_eq!(done.frames, 605);
    let in_memory = dir.path().join("in_memory.bvh");
    assert_eq!(
        std::fs::read(&streamed).unwrap(),
        in_memory_bytes(&input, &in_memory)
    );
    // The command without -v takes the streaming path and writes the same.
    let cli = dir.path().join("cli.bvh");
    let out = Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .arg("generate")
        .arg(&input)
        .arg("-o")
        .arg(&cli)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(
        std::fs::read(&cli).unwrap(),
        std::fs::read(&in_memory).unwrap()
    );
}

/// The text models stream too (before, they always took the in-memory path), their word ids
/// given with each batch of chunks: 45 s of audio (more chunks than one batch) with 26 s of words
/// give the bytes of the in-memory path, for ContextSeq2Seq and WordsSeq2Seq.
#[test]
fn features_kept_in_a_temporary_file_give_the_bytes_of_the_in_memory_path() {
    // An hour's features go to a temporary file; here the limit is lowered so that the fixture's
    // 605 frames go there from the first (0) or from the 100th frame on.
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("speech.wav");
    common::write_wav16(
        &input,
        44_100,
        1,
        real_speech_44k()
            .iter()
            .map(|&v| v.round().clamp(-32768.0, 32767.0) as i16),
    );
    let in_memory = in_memory_bytes(&input, &dir.path().join("in_memory.bvh"));
    for spill_after in [0, 100 * audio::NUM_COEFFS] {
        let options = Options {
            spill_after,
            ..Options::default()
        };
        let pipeline = Pipeline::load(None, None, options).unwrap();
        let out = dir.path().join(format!("spilled{spill_after}.bvh"));
        let done = pipeline
            .generate_streamed(&input, None, &out, Overwrite::Refuse)
            .unwrap()
            .expect("a 16-bit file at the model's rate streams");
        assert_eq!(done.frames, 605);
        assert_eq!(
            std::fs::read(&out).unwrap(),
            in_memory,
            "limit {spill_after}"
        );
    }
}

#[test]
fn the_text_models_stream_and_write_the_bytes_of_the_in_memory_path() {
    let dir = tempfile::tempdir().unwrap();
    let real = audio::Wav::read(wav()).unwrap();
    let input = dir.path().join("long.wav");
    common::write_wav16(
        &input,
        real.sample_rate,
        1,
        (0..11).flat_map(|_| real.samples.iter().map(|&v| v as i16)),
    );
    let words =
        root().join("crates/text/tests/fixtures/gesticulator_jeremy_howard_transcript.json");
    for case in ["context_seq2seq", "words_seq2seq"] {
        let model = bundle(case, dir.path(), real.sample_rate);
        let pipeline = Pipeline::load(Some(&model), None, Options::default()).unwrap();
        let streamed = dir.path().join(format!("{case}-streamed.bvh"));
        let done = pipeline
            .generate_streamed(&input, Some(&words), &streamed, Overwrite::Refuse)
            .unwrap()
            .unwrap_or_else(|| panic!("{case} streams"));
        assert!(done.frames > 32 * 20, "{} frames", done.frames);
        let in_memory = dir.path().join(format!("{case}-in-memory.bvh"));
        let out = generate(&[
            &"-v",
            &input,
            &"-o",
            &in_memory,
            &"--model",
            &model,
            &"--transcript",
            &words,
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
        assert_eq!(
            std::fs::read(&streamed).unwrap(),
            std::fs::read(&in_memory).unwrap(),
            "{case}"
        );
        // Without the transcript: the error, before anything is written.
        let none = dir.path().join(format!("{case}-none.bvh"));
        let err = pipeline
            .generate_streamed(&input, None, &none, Overwrite::Refuse)
            .unwrap_err();
        assert!(
            format!("{err:#}").contains("also reads the words"),
            "{err:#}"
        );
        assert!(!none.exists());
    }
}

/// 24-bit and 32-bit float files stream too (before, only 16-bit did) and write the bytes of the
/// in-memory path.
#[test]
fn other_encodings_stream_and_write_the_bytes_of_the_in_memory_path() {
    let dir = tempfile::tempdir().unwrap();
    let x = real_speech_44k();
    let pipeline = Pipeline::load(None, None, Options::default()).unwrap();
    for (name, bits, format) in [
        ("pcm24", 24, hound::SampleFormat::Int),
        ("float32", 32, hound::SampleFormat::Float),
    ] {
        let input = dir.path().join(format!("{name}.wav"));
        let spec = hound::WavSpec {
            channels: 2,
            sample_rate: 44_100,
            bits_per_sample: bits,
            sample_format: format,
        };
        let mut w = hound::WavWriter::create(&input, spec).unwrap();
        for &v in &x {
            for side in [v, v * 0.8] {
                if format == hound::SampleFormat::Float {
                    w.write_sample((side / 32768.0) as f32).unwrap();
                } else {
                    w.write_sample((side * 256.0).round() as i32).unwrap();
                }
            }
        }
        w.finalize().unwrap();
        let streamed = dir.path().join(format!("{name}-streamed.bvh"));
        let done = pipeline
            .generate_streamed(&input, None, &streamed, Overwrite::Refuse)
            .unwrap()
            .unwrap_or_else(|| panic!("a {name} file streams"));
        assert_eq!(done.frames, 605);
        let in_memory = dir.path().join(format!("{name}-in-memory.bvh"));
        assert_eq!(
            std::fs::read(&streamed).unwrap(),
            in_memory_bytes(&input, &in_memory),
            "{name}"
        );
    }
}

/// A file at another rate than the model's streams too, resampled as it is read, and writes the
/// bytes of the in-memory path (which resamples the whole signal).
#[test]
fn a_file_at_another_rate_streams_and_writes_the_bytes_of_the_in_memory_path() {
    let dir = tempfile::tempdir().unwrap();
    let input = root().join("tests/fixtures/real-speech/allison_demo-congrats_female_8k.wav");
    let pipeline = Pipeline::load(None, None, Options::default()).unwrap();
    let streamed = dir.path().join("streamed.bvh");
    let done = pipeline
        .generate_streamed(&input, None, &streamed, Overwrite::Refuse)
        .unwrap()
        .expect("a 16-bit file at 8 kHz streams");
    assert_eq!(done.frames, 605);
    assert!(
        done.notices
            .iter()
            .any(|n| n.contains("resampling 8000 Hz to the model's training rate of 44100 Hz")),
        "{:?}",
        done.notices
    );
    assert_eq!(
        std::fs::read(&streamed).unwrap(),
        in_memory_bytes(&input, &dir.path().join("in_memory.bvh"))
    );
}

/// A real-speech fixture (30 s, 8 kHz) resampled to the default model's 44.1 kHz.
fn real_speech_44k() -> Vec<f64> {
    let real = audio::Wav::read(
        root().join("tests/fixtures/real-speech/allison_demo-congrats_female_8k.wav"),
    )
    .unwrap();
    audio::resample(&real.samples, real.sample_rate, 44_100).unwrap()
}

/// The bytes `generate -v` (which takes the in-memory path to time every stage) writes to `out`.
fn in_memory_bytes(input: &Path, out_path: &Path) -> Vec<u8> {
    let out = Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .args(["generate", "-v"])
        .arg(input)
        .arg("-o")
        .arg(out_path)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    std::fs::read(out_path).unwrap()
}

/// Mean wrist speed (both hands, cm per frame) over the frames `take` picks.
fn wrist_speed(bvh: &bvh::Bvh, take: impl Fn(usize) -> bool) -> f64 {
    let p = bvh.world_positions();
    let hands = [
        bvh.joint_index("LeftHand").unwrap(),
        bvh.joint_index("RightHand").unwrap(),
    ];
    let (mut sum, mut n) = (0.0, 0);
    for t in 1..bvh.num_frames() {
        if !take(t) {
            continue;
        }
        for &h in &hands {
            let (a, b) = (p.frame(t - 1)[h], p.frame(t)[h]);
            sum += ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
            n += 1;
        }
    }
    sum / f64::from(n.max(1))
}

/// The built-in model's pause hold: with it the hands move less in the pauses of a real
/// recording (pauses from its forced word alignment, not from the analysis the hold uses) and
/// as much in its speech; `--no-pause-hold` gives the model's motion as it comes.
#[test]
fn the_default_model_holds_still_in_pauses() {
    let dir = tempfile::tempdir().unwrap();
    let input = root().join("tests/fixtures/real-speech/allison_demo-congrats_female_8k.wav");
    let words = std::fs::read_to_string(input.with_extension("words.tsv")).unwrap();
    let spans: Vec<(f64, f64)> = words
        .lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.split('\t').collect();
            (f.len() == 3 && f[0] != "<sil>")
                .then(|| (f[1].parse().unwrap(), f[2].parse().unwrap()))
        })
        .collect();
    // speech: inside a word or a gap under 0.25 s between words
    let speech = |t: usize| {
        let s = t as f64 / 20.0;
        spans.iter().any(|&(a, b)| s >= a - 0.125 && s < b + 0.125)
    };
    let run = |name: &str, extra: &[&str]| {
        let out_path = dir.path().join(name);
        let out = Command::new(env!("CARGO_BIN_EXE_gesturegen"))
            .arg("generate")
            .arg(&input)
            .arg("-o")
            .arg(&out_path)
            .args(extra)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", stderr(&out));
        bvh::Bvh::from_path(&out_path).unwrap()
    };
    let held = run("held.bvh", &[]);
    let raw = run("raw.bvh", &["--no-pause-hold"]);
    assert_eq!(held.num_frames(), raw.num_frames());
    let (hp, rp) = (
        wrist_speed(&held, |t| !speech(t)),
        wrist_speed(&raw, |t| !speech(t)),
    );
    let (hs, rs) = (wrist_speed(&held, speech), wrist_speed(&raw, speech));
    assert!(hp < 0.6 * rp, "pauses: {hp} with the hold, {rp} without");
    assert!(hs > 0.8 * rs, "speech: {hs} with the hold, {rs} without");
}
