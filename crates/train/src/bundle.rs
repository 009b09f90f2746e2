//! The model bundles a run writes after every epoch, and the bundle a run may start from.

use std::path::Path;

use model::train::Trainer;
use model::{BundleInfo, FeatureRecipe, ModelBundle, Provenance};

use crate::data::{PreparedSet, STEREO_MIX};
use crate::settings::RunSettings;
use crate::state::Progress;
use crate::{Error, Result};

/// The bundle of `--init`, checked against the run: the same model, the same feature recipe.
pub(crate) fn initial_bundle(path: &Path, settings: &RunSettings) -> Result<ModelBundle> {
    let bundle = ModelBundle::load(path)?;
    let refuse = |what: String| -> Result<ModelBundle> {
        Err(Error::Usage(format!("--init {}: {what}", path.display())))
    };
    let info = &bundle.info;
    if info.hparams.kind != settings.model {
        return refuse(format!(
            "a {} model, and this run trains --model {}",
            info.hparams.kind, settings.model
        ));
    }
    let recipe = &info.feature_recipe;
    if recipe.cepstral_normalisation != settings.cepstral {
        return refuse(format!(
            "its features have cepstral normalisation {}, this run {} (pass --cepstral-normalisation {})",
            recipe.cepstral_normalisation, settings.cepstral, recipe.cepstral_normalisation
        ));
    }
    let computed = FeatureRecipe {
        stereo_mix: STEREO_MIX,
        cepstral_normalisation: recipe.cepstral_normalisation,
        ..FeatureRecipe::default()
    };
    if *recipe != computed {
        return refuse(format!(
            "its feature recipe ({recipe:?}) is not the one training computes (the 26 MFCCs of spec §1 with the {STEREO_MIX:?} stereo mix)"
        ));
    }
    Ok(bundle)
}

/// What a bundle of the run records besides the trainer's weights.
pub(crate) struct BundleSource<'a> {
    /// The dataset folder.
    pub dataset: &'a Path,
    /// The prepared recordings.
    pub set: &'a PreparedSet,
    /// Indices of the training recordings in `set`.
    pub train_idx: &'a [usize],
    /// Indices of the validation recordings in `set`.
    pub val_idx: &'a [usize],
    /// The motion normalisation the run trains with.
    pub norm: &'a bvh::Normalisation,
    /// The GloVe tokens of a text model: the bundle's vocabulary.
    pub vocabulary: Option<&'a [String]>,
}

/// The bundle of the trainer's current weights, with the run's provenance.
pub(crate) fn make_bundle(
    trainer: &Trainer,
    settings: &RunSettings,
    progress: &Progress,
    source: &BundleSource<'_>,
) -> Result<ModelBundle> {
    let set = source.set;
    let stems = |idx: &[usize]| {
        idx.iter()
            .map(|&i| set.recordings[i].stem.clone())
            .collect::<Vec<_>>()
    };
    let train_frames: usize = source
        .train_idx
        .iter()
        .map(|&i| set.recordings[i].frames)
        .sum();
    let mut template = Vec::new();
    set.template
        .write_to(&mut template)
        .map_err(|e| Error::file("cannot write the skeleton template into the bundle", e))?;
    let c = &settings.config;
    let mut notes = vec![
        format!("trained with gesturegen train, model {}", settings.model),
        format!(
            "epochs {} (this file: after epoch {}); best epoch by validation loss so far: {}",
            progress.epochs_done,
            progress.epochs_done,
            progress.best_epoch.unwrap_or(progress.epochs_done)
        ),
        format!("seed {}", settings.seed),
        format!("date {}", utc_now()),
        format!(
            "stride {}, batch size {}, alpha {}, beta {}, lr {}, prev-pose {}, cepstral normalisation {}",
            settings.stride,
            settings.batch_size,
            c.alpha,
            c.beta,
            c.lr,
            settings.prev_pose_name(),
            settings.cepstral
        ),
        format!(
            "training recordings: {} ({:.1} min)",
            source.train_idx.len(),
            train_frames as f64 / 1200.0
        ),
        format!(
            "validation recordings: {}",
            stems(source.val_idx).join(", ")
        ),
    ];
    if settings.chunk != model::train::DEFAULT_CHUNK {
        notes.push(format!("chunk {} poses", settings.chunk));
    }
    if c.velocity_match != 0.0 {
        notes.push(format!("velocity-match weight {}", c.velocity_match));
    }
    if let Some(init) = &settings.init {
        notes.push(format!(
            "started from the weights and motion normalisation of {}",
            init.display()
        ));
    }
    if let Some(w) = c.adversarial {
        notes.push(format!(
            "adversarial training, weight {w}, both Adams with betas (0.5, 0.9); the discriminator is not part of this bundle"
        ));
    }
    Ok(ModelBundle {
        info: BundleInfo {
            hparams: trainer.hparams().clone(),
            training_sample_rate: Some(set.sample_rate),
            fps: 20,
            feature_recipe: FeatureRecipe {
                stereo_mix: STEREO_MIX,
                cepstral_normalisation: settings.cepstral,
                ..FeatureRecipe::default()
            },
            prev_pose: settings.prev_pose,
            // set on a bundle afterwards (examples/bundle_pause_hold.rs), measured on real speech
            pause_hold: None,
            provenance: Provenance {
                source: format!("dataset {}", source.dataset.display()),
                mean_pose_source: match &settings.init {
                    Some(init) => format!("max_val/mean_pose of {}", init.display()),
                    None => format!(
                        "max_val/mean_pose fitted on the {} training recordings",
                        source.train_idx.len()
                    ),
                },
                converted_by: format!("gesturegen {}", env!("CARGO_PKG_VERSION")),
                notes,
            },
        },
        vocabulary: source.vocabulary.map(<[String]>::to_vec),
        skeleton_template: Some(String::from_utf8_lossy(&template).into_owned()),
        normalisation: source.norm.clone(),
        weights: trainer.weights()?,
    })
}

/// The current UTC time as `YYYY-MM-DDTHH:MM:SSZ`.
fn utc_now() -> String {
    utc_stamp(time::OffsetDateTime::now_utc())
}

/// A time as `YYYY-MM-DDTHH:MM:SSZ` (whole seconds, in UTC).
fn utc_stamp(t: time::OffsetDateTime) -> String {
    const FORMAT: &[time::format_description::BorrowedFormatItem<'_>] =
        time::macros::format_description!("[year]-[month]-[day]T[hour]:[minute]:[second]Z");
    t.to_offset(time::UtcOffset::UTC)
        .format(FORMAT)
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_dates_are_the_calendar_dates_of_unix_times() {
        // Python's datetime.fromtimestamp(t, timezone.utc) for the same seconds.
        let date = |t| utc_stamp(time::OffsetDateTime::from_unix_timestamp(t).unwrap());
        assert_eq!(date(0), "1970-01-01T00:00:00Z");
        assert_eq!(date(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(date(1_798_243_199), "2026-12-25T23:59:59Z");
        assert_eq!(date(4_102_444_800), "2100-01-01T00:00:00Z");
        // sub-second parts are cut, not rounded
        let late = time::OffsetDateTime::from_unix_timestamp_nanos(1_798_243_199_999_999_999);
        assert_eq!(utc_stamp(late.unwrap()), "2026-12-25T23:59:59Z");
    }
}
