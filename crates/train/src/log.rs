//! `log.csv`: one row per completed epoch with its losses, validation error, time and step count.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::{Error, Result};
use output::{Overwrite, write_bytes_atomic};

/// The run's log file.
pub const LOG_CSV: &str = "log.csv";

/// One epoch's row.
pub(crate) struct LogRow {
    pub epoch: u64,
    pub train_loss: f64,
    pub val_loss: f64,
    pub val_loss_sum: f64,
    pub val_mae_deg: f64,
    pub epoch_seconds: f64,
    pub steps: u64,
    /// Adversarial runs: the generator's adversarial loss and the discriminator's loss.
    pub adversarial: Option<(f64, f64)>,
}

/// The log of a run folder.
pub(crate) struct RunLog {
    path: PathBuf,
}

impl RunLog {
    /// A new log with its header line (adversarial runs log two more columns).
    pub fn create(run_dir: &Path, adversarial: bool) -> Result<Self> {
        let path = run_dir.join(LOG_CSV);
        let header = format!(
            "epoch,train_loss,val_loss,val_loss_sum,val_mae_deg,epoch_seconds,steps{}\n",
            if adversarial {
                ",g_adv_loss,d_loss"
            } else {
                ""
            }
        );
        std::fs::File::create(&path)
            .and_then(|mut f| f.write_all(header.as_bytes()))
            .map_err(|e| Error::file(format!("{}: cannot create", path.display()), e))?;
        Ok(Self { path })
    }

    /// The log of a run resumed after `epochs_done` epochs, without the rows past that epoch
    /// (written by a run that was killed before it saved that epoch's state).
    pub fn resume(run_dir: &Path, epochs_done: u64) -> Result<Self> {
        let log = Self {
            path: run_dir.join(LOG_CSV),
        };
        let Ok(text) = std::fs::read_to_string(&log.path) else {
            return Ok(log);
        };
        let mut kept = String::new();
        let mut dropped = 0;
        for (i, line) in text.lines().enumerate() {
            let epoch = line.split(',').next().and_then(|e| e.parse::<u64>().ok());
            if i > 0 && epoch.is_some_and(|e| e > epochs_done) {
                dropped += 1;
                continue;
            }
            kept.push_str(line);
            kept.push('\n');
        }
        if dropped > 0 {
            write_bytes_atomic(&log.path, Overwrite::Allow, kept.as_bytes())?;
        }
        Ok(log)
    }

    /// Append one epoch's row.
    pub fn append(&self, row: &LogRow) -> Result<()> {
        let adversarial = row
            .adversarial
            .map_or(String::new(), |(g, d)| format!(",{g},{d}"));
        let line = format!(
            "{},{},{},{},{},{:.3},{}{adversarial}\n",
            row.epoch,
            row.train_loss,
            row.val_loss,
            row.val_loss_sum,
            row.val_mae_deg,
            row.epoch_seconds,
            row.steps
        );
        std::fs::OpenOptions::new()
            .append(true)
            .open(&self.path)
            .and_then(|mut f| f.write_all(line.as_bytes()))
            .map_err(|e| Error::file(format!("{}: cannot append", self.path.display()), e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(epoch: u64) -> LogRow {
        LogRow {
            epoch,
            train_loss: 0.5,
            val_loss: 0.25,
            val_loss_sum: 0.75,
            val_mae_deg: 2.0,
            epoch_seconds: 1.23456,
            steps: 10 * epoch,
            adversarial: None,
        }
    }

    #[test]
    fn rows_past_the_saved_epoch_are_dropped_on_resume() {
        let dir = tempfile::tempdir().unwrap();
        let log = RunLog::create(dir.path(), false).unwrap();
        for epoch in 1..=3 {
            log.append(&row(epoch)).unwrap();
        }
        RunLog::resume(dir.path(), 2).unwrap();
        let text = std::fs::read_to_string(dir.path().join(LOG_CSV)).unwrap();
        assert_eq!(
            text,
            "epoch,train_loss,val_loss,val_loss_sum,val_mae_deg,epoch_seconds,steps\n\
             1,0.5,0.25,0.75,2,1.235,10\n\
             2,0.5,0.25,0.75,2,1.235,20\n"
        );
    }

    #[test]
    fn adversarial_runs_log_both_losses() {
        let dir = tempfile::tempdir().unwrap();
        let log = RunLog::create(dir.path(), true).unwrap();
        log.append(&LogRow {
            adversarial: Some((0.7, 1.4)),
            ..row(1)
        })
        .unwrap();
        let text = std::fs::read_to_string(dir.path().join(LOG_CSV)).unwrap();
        assert!(text.starts_with("epoch,"), "{text}");
        assert!(text.contains(",steps,g_adv_loss,d_loss\n"), "{text}");
        assert!(
            text.ends_with("1,0.5,0.25,0.75,2,1.235,10,0.7,1.4\n"),
            "{text}"
        );
    }
}
