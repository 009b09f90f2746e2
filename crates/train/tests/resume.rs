//! Runs resumed from a saved state: the `state.json` that `gesturegen train` wrote before the
//! training run moved into this crate (`tests/fixtures/cli-run`, see SOURCES.md) reads as it is
//! and continues as an unbroken run, and a raised stop flag keeps the last saved epoch.

use std::path::{Path, PathBuf};

use train::{Error, Event, Options, Run, RunState};

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/cli-run")
}

fn fixture_state() -> (String, RunState) {
    let path = fixture().join("state.json");
    let text = std::fs::read_to_string(&path).unwrap();
    let state = RunState::from_json(&text, &path).unwrap();
    (text, state)
}

fn options(prepared: &Path, max_epochs: u64) -> Options {
    Options {
        dataset: fixture().join("dataset"),
        prepared: Some(prepared.to_path_buf()),
        max_epochs,
        time_limit: None,
    }
}

fn quiet(_: &Event<'_>) {}

/// log.csv rows without the timing column.
fn log_rows(text: &str) -> Vec<Vec<String>> {
    text.lines()
        .skip(1)
        .map(|l| {
            let cols: Vec<String> = l.split(',').map(str::to_string).collect();
            [&cols[..5], &cols[6..]].concat()
        })
        .collect()
}

fn run_log(run: &Path) -> Vec<Vec<String>> {
    log_rows(&std::fs::read_to_string(run.join(train::LOG_CSV)).unwrap())
}

/// The bundle's weights, value for value, sorted by name.
fn weights(path: &Path) -> Vec<(String, Vec<f32>)> {
    let bundle = model::ModelBundle::load(path).unwrap();
    bundle.weights.values_by_name().unwrap()
}

#[test]
fn the_cli_state_json_reads_and_writes_back_with_the_same_fields() {
    let (text, state) = fixture_state();
    assert_eq!(state.settings.model, model::ModelKind::Seq2Seq);
    assert_eq!(state.settings.seed, 7);
    assert_eq!((state.settings.batch_size, state.settings.stride), (2, 2));
    assert_eq!(state.tensors, "state-epoch1.safetensors");
    assert_eq!(state.rng_state, 12_339_984_059_894_132_978);
    assert_eq!((state.progress.epochs_done, state.steps), (1, 3));
    assert_eq!(state.progress.best_epoch, Some(1));
    let written = serde_json::to_value(&state).unwrap();
    let cli: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(written, cli);
}

#[test]
fn a_run_resumed_from_the_cli_state_json_continues_as_an_unbroken_run() {
    let dir = tempfile::tempdir().unwrap();
    let prepared = dir.path().join("prepared");
    let (cli_text, cli_state) = fixture_state();
    let settings = cli_state.settings.clone();

    // The fixture holds no tensors (6 MB): train epoch 1 again, then put the CLI's state.json
    // in place of the one this crate wrote.
    let resumed = dir.path().join("resumed");
    Run::new(&resumed, settings.clone())
        .unwrap()
        .train(&options(&prepared, 1), &mut quiet, &|| false)
        .unwrap();
    let ours = RunState::read(&resumed).unwrap();
    assert_eq!(ours.tensors, cli_state.tensors);
    assert_eq!(
        (ours.rng_state, ours.steps),
        (cli_state.rng_state, cli_state.steps)
    );
    std::fs::write(resumed.join(train::STATE_JSON), &cli_text).unwrap();
    let progress = Run::resume(&resumed)
        .unwrap()
        .train(&options(&prepared, 3), &mut quiet, &|| false)
        .unwrap();
    assert_eq!(progress.epochs_done, 3);

    let unbroken = dir.path().join("unbroken");
    Run::new(&unbroken, settings)
        .unwrap()
        .train(&options(&prepared, 3), &mut quiet, &|| false)
        .unwrap();
    assert_eq!(run_log(&resumed), run_log(&unbroken));
    assert_eq!(
        weights(&resumed.join(train::LAST)),
        weights(&unbroken.join(train::LAST))
    );

    // The CLI's own run of the same 3 epochs: the same numbers (bit for bit on the machine that
    // wrote the fixture; other instruction sets may round the kernels' sums differently).
    let cli_log = log_rows(&std::fs::read_to_string(fixture().join("log.csv")).unwrap());
    let ours = run_log(&resumed);
    assert_eq!(ours.len(), cli_log.len());
    for (row, cli_row) in ours.iter().zip(&cli_log) {
        assert_eq!(
            (&row[0], &row[5]),
            (&cli_row[0], &cli_row[5]),
            "epoch, steps"
        );
        for (a, b) in row[1..5].iter().zip(&cli_row[1..5]) {
            let (a, b): (f64, f64) = (a.parse().unwrap(), b.parse().unwrap());
            assert!(
                (a - b).abs() <= 1e-4 * b.abs(),
                "{row:?} against {cli_row:?}"
            );
        }
    }
}

#[test]
fn a_raised_stop_flag_drops_the_unfinished_epoch_and_keeps_the_saved_one() {
    let dir = tempfile::tempdir().unwrap();
    let prepared = dir.path().join("prepared");
    let run = dir.path().join("run");
    let settings = fixture_state().1.settings;
    Run::new(&run, settings)
        .unwrap()
        .train(&options(&prepared, 1), &mut quiet, &|| false)
        .unwrap();
    let state = std::fs::read(run.join(train::STATE_JSON)).unwrap();

    let batches = std::cell::Cell::new(0);
    let mut count = |event: &Event<'_>| {
        if let Event::Batch { .. } = event {
            batches.set(batches.get() + 1);
        }
    };
    let err = Run::resume(&run)
        .unwrap()
        .train(&options(&prepared, 5), &mut count, &|| batches.get() == 2)
        .unwrap_err();
    assert!(matches!(err, Error::Stopped { epoch: 2, kept: 1 }), "{err}");
    assert_eq!(batches.get(), 2);
    assert_eq!(std::fs::read(run.join(train::STATE_JSON)).unwrap(), state);
    assert_eq!(run_log(&run).len(), 1);
    assert!(run.join(train::state_tensors_name(1)).is_file());
}

#[test]
fn a_second_run_in_the_same_folder_is_a_usage_error() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join(train::STATE_JSON), "{}").unwrap();
    let err = Run::new(dir.path(), fixture_state().1.settings).unwrap_err();
    assert!(matches!(err, Error::Usage(_)), "{err}");
    assert!(
        err.to_string().contains("already holds a training run"),
        "{err}"
    );
}
