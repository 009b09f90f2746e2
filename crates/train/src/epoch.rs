//! One epoch: a pass over the shuffled training windows, and the validation after it.

use std::sync::mpsc::sync_channel;
use std::time::Instant;

use candle_core::{Device, Tensor};
use model::dataset::{BatchShape, Recording, Window};
use model::train::{Trainer, evaluate};
use rng::SplitMix64;

use crate::run::{Event, Observer};
use crate::settings::RunSettings;
use crate::{Error, Result};

/// Mean training losses of one epoch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpochLosses {
    /// The generator's custom_loss.
    pub loss: f64,
    /// Adversarial runs: the generator's adversarial BCE and the discriminator's loss.
    pub adversarial: Option<(f64, f64)>,
}

/// Validation results of one epoch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Validation {
    /// Mean batch loss.
    pub loss_mean: f64,
    /// Sum over the validation batches (the original's `val_loss`, spec §7.2).
    pub loss_sum: f64,
    /// Mean absolute joint-angle difference in degrees.
    pub mae_deg: f64,
}

/// What every epoch of a run trains and validates on.
pub(crate) struct EpochContext<'a> {
    pub settings: &'a RunSettings,
    pub shape: BatchShape,
    pub train_recs: &'a [Recording],
    pub train_windows: &'a [Window],
    pub val_recs: &'a [Recording],
    pub val_windows: &'a [Window],
    pub norm: &'a bvh::Normalisation,
    pub template: &'a bvh::Bvh,
}

impl EpochContext<'_> {
    /// One pass over the shuffled training windows; batches are assembled on a second thread.
    /// Between two steps, a raised `stop` drops the unfinished epoch ([`Error::Stopped`]).
    pub fn train_epoch(
        &self,
        trainer: &mut Trainer,
        epoch: u64,
        max_epochs: u64,
        observer: &mut dyn Observer,
        stop: &dyn Fn() -> bool,
    ) -> Result<EpochLosses> {
        let mut order = self.train_windows.to_vec();
        // The batch order depends only on the seed and the epoch, so a resumed run sees the same.
        SplitMix64::new(
            self.settings
                .seed
                .wrapping_add(0xD1B5_4A32_D192_ED03u64.wrapping_mul(epoch)),
        )
        .shuffle(&mut order);
        let batches = order.len().div_ceil(self.settings.batch_size);
        observer.event(&Event::EpochStarted {
            epoch,
            max_epochs,
            batches,
        });
        let (tx, rx) = sync_channel(4);
        let started = Instant::now();
        let mut sum = 0.0;
        let mut adversarial_sum: Option<(f64, f64)> = None;
        let mut count = 0usize;
        std::thread::scope(|s| -> Result<()> {
            let order = &order;
            s.spawn(move || {
                for chunk in order.chunks(self.settings.batch_size) {
                    let batch = self.shape.assemble(self.train_recs, chunk, &Device::Cpu);
                    if tx.send(batch).is_err() {
                        break;
                    }
                }
            });
            for batch in rx {
                if stop() {
                    return Err(Error::Stopped {
                        epoch,
                        kept: epoch - 1,
                    });
                }
                let step = trainer.train_step(&batch?)?;
                let loss = step.loss;
                if !loss.is_finite() {
                    return Err(Error::Diverged { epoch, loss });
                }
                sum += f64::from(loss);
                if let Some((g, d)) = step.adversarial {
                    let (gs, ds) = adversarial_sum.get_or_insert((0.0, 0.0));
                    *gs += f64::from(g);
                    *ds += f64::from(d);
                }
                count += 1;
                observer.event(&Event::Batch {
                    epoch,
                    done: count,
                    batches,
                    running_loss: sum / count as f64,
                    steps_per_second: count as f64 / started.elapsed().as_secs_f64(),
                });
            }
            Ok(())
        })?;
        let n = count.max(1) as f64;
        Ok(EpochLosses {
            loss: sum / n,
            adversarial: adversarial_sum.map(|(g, d)| (g / n, d / n)),
        })
    }

    /// The validation loss (mean over batches) of always predicting the training mean pose, the
    /// baseline a model has to beat.
    pub fn mean_pose_loss(&self) -> Result<f64> {
        let c = &self.settings.config;
        let mut sum = 0.0;
        let mut batches = 0usize;
        for chunk in self.val_windows.chunks(self.settings.batch_size) {
            let batch = self.shape.assemble(self.val_recs, chunk, &Device::Cpu)?;
            let zeros = batch.y.zeros_like()?;
            sum += f64::from(
                model::loss::custom_loss(&zeros, &batch.y, c.alpha, c.beta)?.to_scalar::<f32>()?,
            );
            batches += 1;
        }
        Ok(sum / batches.max(1) as f64)
    }

    /// Eval-mode loss over the validation windows (in order, not shuffled: the result does not
    /// depend on it) and the joint-angle MAE of the de-normalised predictions.
    pub fn validate(&self, trainer: &Trainer) -> Result<Validation> {
        let generator = trainer.eval_generator()?;
        let mut loss_sum = 0.0;
        let mut batches = 0usize;
        let mut pred_rows: Vec<f64> = Vec::new();
        let mut target_rows: Vec<f64> = Vec::new();
        for chunk in self.val_windows.chunks(self.settings.batch_size) {
            let batch = self.shape.assemble(self.val_recs, chunk, &Device::Cpu)?;
            let (loss, pred) = evaluate(&generator, &batch, &self.settings.config)?;
            loss_sum += f64::from(loss);
            batches += 1;
            // time-major (T, B, 45) → rows in (B, T) order for both
            let to_rows = |t: &Tensor| -> Result<Vec<f64>> {
                Ok(t.transpose(0, 1)?
                    .contiguous()?
                    .flatten_all()?
                    .to_vec1::<f32>()?
                    .into_iter()
                    .map(f64::from)
                    .collect())
            };
            pred_rows.extend(to_rows(&pred)?);
            target_rows.extend(to_rows(&batch.y)?);
        }
        Ok(Validation {
            loss_mean: loss_sum / batches as f64,
            loss_sum,
            mae_deg: eval::joint_angles::joint_angle_mae(
                &pred_rows,
                &target_rows,
                self.norm,
                self.template,
            )?,
        })
    }
}
