//! The resumable training state of a run folder: `state.json` (settings, progress, the dropout
//! generator and the step count) and the tensors file it names (weights, BatchNorm statistics,
//! Adam moments).

use std::collections::HashMap;
use std::path::Path;

use candle_core::{Device, Tensor};
use model::train::Trainer;
use serde::{Deserialize, Serialize};

use crate::settings::{RunSettings, decimal};
use crate::{Error, Result};
use output::{Overwrite, write_bytes_atomic};

/// The run's state file.
pub const STATE_JSON: &str = "state.json";
/// The tensors file of runs made before the tensors were named after their epoch.
const LEGACY_STATE_TENSORS: &str = "state.safetensors";

/// Where a run stands after its last completed epoch.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Progress {
    /// Epochs completed and saved.
    #[serde(default)]
    pub epochs_done: u64,
    /// The lowest validation loss sum so far.
    pub best_val_loss: Option<f64>,
    /// The epoch that had it (the one `best.safetensors` holds).
    pub best_epoch: Option<u64>,
    /// Seconds spent in the completed epochs.
    #[serde(default)]
    pub train_seconds: f64,
}

/// `state.json`: everything a resumed run needs besides the tensors file it names.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunState {
    /// The tensors file of the same epoch (`state-epochN.safetensors`).
    #[serde(default = "legacy_tensors")]
    pub tensors: String,
    /// The settings the run was started with.
    pub settings: RunSettings,
    /// Epochs done, best epoch and time so far.
    #[serde(flatten)]
    pub progress: Progress,
    /// The state of the dropout masks' generator.
    #[serde(with = "decimal")]
    pub rng_state: u64,
    /// Optimiser steps taken.
    #[serde(default)]
    pub steps: u64,
}

fn legacy_tensors() -> String {
    LEGACY_STATE_TENSORS.to_string()
}

/// The training-state tensors after `epochs_done` epochs.
pub fn state_tensors_name(epochs_done: u64) -> String {
    format!("state-epoch{epochs_done}.safetensors")
}

impl RunState {
    /// Read `RUN_DIR/state.json`.
    pub fn read(run_dir: &Path) -> Result<Self> {
        let path = run_dir.join(STATE_JSON);
        let text = std::fs::read_to_string(&path).map_err(|e| {
            Error::file(
                format!(
                    "{}: cannot read the training state to resume (was this run started with gesturegen train?)",
                    path.display()
                ),
                e,
            )
        })?;
        Self::from_json(&text, &path)
    }

    /// Parse the text of a `state.json` (`path` names it in errors).
    pub fn from_json(text: &str, path: &Path) -> Result<Self> {
        let value: serde_json::Value = serde_json::from_str(text)
            .map_err(|e| Error::file(format!("{}: not valid JSON", path.display()), e))?;
        Self::deserialize(&value).map_err(|e| {
            let problem = if RunSettings::deserialize(&value["settings"]).is_err() {
                "incomplete `settings`"
            } else if value["rng_state"]
                .as_str()
                .is_none_or(|s| s.parse::<u64>().is_err())
            {
                "no `rng_state`"
            } else {
                "not a training state"
            };
            Error::file(format!("{}: {problem}", path.display()), e)
        })
    }

    /// The state tensors this state names, from `run_dir`.
    pub fn read_tensors(&self, run_dir: &Path) -> Result<HashMap<String, Tensor>> {
        let path = run_dir.join(&self.tensors);
        candle_core::safetensors::load(&path, &Device::Cpu).map_err(|e| {
            Error::file(
                format!("{}: cannot read the training state", path.display()),
                e,
            )
        })
    }
}

/// Save the trainer's state after `progress.epochs_done` epochs: its tensors to a file named
/// after the epoch, then `state.json` naming it; the tensors of earlier epochs are removed.
pub(crate) fn save(
    run_dir: &Path,
    trainer: &Trainer,
    settings: &RunSettings,
    progress: &Progress,
) -> Result<()> {
    // A run killed at any moment leaves a state.json whose tensors file is complete and of the
    // same epoch.
    let name = state_tensors_name(progress.epochs_done);
    let path = run_dir.join(&name);
    let tmp = run_dir.join(format!(".{name}.gesturegen.tmp"));
    let cannot_write = |p: &Path| format!("{}: cannot write the training state", p.display());
    candle_core::safetensors::save(&trainer.state_tensors()?, &tmp)
        .map_err(|e| Error::file(cannot_write(&tmp), e))?;
    std::fs::File::open(&tmp)
        .and_then(|f| f.sync_all())
        .map_err(|e| Error::file(cannot_write(&tmp), e))?;
    std::fs::rename(&tmp, &path).map_err(|e| Error::file(cannot_write(&path), e))?;
    let (rng_state, steps) = trainer.counters();
    let state = RunState {
        tensors: name.clone(),
        settings: settings.clone(),
        progress: progress.clone(),
        rng_state,
        steps,
    };
    let state_json = run_dir.join(STATE_JSON);
    let text = serde_json::to_string_pretty(&state)
        .map_err(|e| Error::file(cannot_write(&state_json), e))?;
    write_bytes_atomic(&state_json, Overwrite::Allow, text.as_bytes())?;
    // The tensors of earlier epochs (and of runs before this naming) are no longer referenced.
    let entries = std::fs::read_dir(run_dir)
        .map_err(|e| Error::file(format!("{}: cannot list", run_dir.display()), e))?;
    for entry in entries.flatten() {
        let file = entry.file_name().to_string_lossy().into_owned();
        let old_state = file == LEGACY_STATE_TENSORS
            || (file.starts_with("state-epoch") && file.ends_with(".safetensors"));
        if old_state && file != name {
            let _ = std::fs::remove_file(entry.path());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state_text(rng_state: &str) -> String {
        format!(
            r#"{{"settings": {{"model": "seq2seq", "embedding": null, "val": [], "stride": 10,
                "batch_size": 4, "alpha": 0.01, "beta": 1.0, "lr": 0.001, "seed": "5",
                "prev_pose": "average", "init": null}},
              "epochs_done": 3, "best_val_loss": 0.25, "best_epoch": 2, "train_seconds": 1.5,
              "rng_state": {rng_state}, "steps": 30}}"#
        )
    }

    #[test]
    fn a_state_from_before_named_tensors_names_state_safetensors() {
        let state = RunState::from_json(&state_text("\"42\""), Path::new("state.json")).unwrap();
        assert_eq!(state.tensors, "state.safetensors");
        assert_eq!(state.rng_state, 42);
        assert_eq!(state.steps, 30);
        assert_eq!(
            state.progress,
            Progress {
                epochs_done: 3,
                best_val_loss: Some(0.25),
                best_epoch: Some(2),
                train_seconds: 1.5,
            }
        );
    }

    #[test]
    fn a_broken_state_says_what_is_missing() {
        let path = Path::new("run/state.json");
        let message = |text: &str| RunState::from_json(text, path).unwrap_err().to_string();
        assert_eq!(message("{"), "run/state.json: not valid JSON");
        assert_eq!(
            message(r#"{"settings": {"model": "seq2seq"}, "rng_state": "1"}"#),
            "run/state.json: incomplete `settings`"
        );
        assert_eq!(message(&state_text("42")), "run/state.json: no `rng_state`");
        let wrong_steps = state_text("\"42\"").replace("\"steps\": 30", "\"steps\": \"many\"");
        assert_eq!(
            message(&wrong_steps),
            "run/state.json: not a training state"
        );
    }

    #[test]
    fn tensors_are_named_after_their_epoch() {
        assert_eq!(state_tensors_name(12), "state-epoch12.safetensors");
    }
}
