//! The settings a run is made with, saved in `state.json` so that a resumed run continues with
//! exactly the same ones.

use std::path::PathBuf;

use model::ModelKind;
use model::dataset::PrevPose;
use model::train::TrainConfig;
use serde::{Deserialize, Serialize};

/// The settings of a run (`state.json`'s `settings`; the fields a run made before an option
/// existed lacks get the value that option's absence meant).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSettings {
    /// The generator trained.
    pub model: ModelKind,
    /// The GloVe file of the text models.
    #[serde(with = "display_path", default)]
    pub embedding: Option<PathBuf>,
    /// Validation recordings (stems or file names); empty: the first recording.
    pub val: Vec<String>,
    /// Poses per chunk (`--chunk`).
    #[serde(default = "default_chunk")]
    pub chunk: usize,
    /// Frames between the starts of two training windows.
    pub stride: usize,
    /// Windows per batch.
    pub batch_size: usize,
    /// Loss weights, learning rate and adversarial weight.
    #[serde(flatten, with = "TrainConfigFields")]
    pub config: TrainConfig,
    /// Seed of the initialisation, the dropout masks and the batch order.
    #[serde(with = "decimal")]
    pub seed: u64,
    /// Previous poses of the windows that start before frame 10.
    pub prev_pose: PrevPose,
    /// How the MFCC frames are normalised before the model reads them (absent in the states of
    /// runs made before the option existed: raw MFCCs).
    #[serde(rename = "cepstral_normalisation", default)]
    pub cepstral: audio::CepstralNormalisation,
    /// The bundle whose weights and motion normalisation the run started from.
    #[serde(with = "display_path", default)]
    pub init: Option<PathBuf>,
}

impl RunSettings {
    /// `average` or `normalised-mean`, as the command line spells it.
    pub fn prev_pose_name(&self) -> &'static str {
        match self.prev_pose {
            PrevPose::Average => "average",
            PrevPose::NormalisedMean => "normalised-mean",
        }
    }
}

/// Absent in the states of runs made before `--chunk` existed.
fn default_chunk() -> usize {
    model::train::DEFAULT_CHUNK
}

/// [`TrainConfig`]'s fields as they sit in `settings`.
#[derive(Serialize, Deserialize)]
#[serde(remote = "TrainConfig")]
struct TrainConfigFields {
    alpha: f64,
    beta: f64,
    /// Absent in the states of runs made before `--velocity-match` existed.
    #[serde(default)]
    velocity_match: f64,
    lr: f64,
    /// Absent in the states of runs made before `--adversarial` existed.
    #[serde(default)]
    adversarial: Option<f64>,
}

/// A `u64` as a decimal string: JSON numbers lose u64 precision in some readers.
pub(crate) mod decimal {
    use serde::{Deserialize, Deserializer, Serializer, de::Error};

    pub fn serialize<S: Serializer>(value: &u64, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(value)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<u64, D::Error> {
        let text = String::deserialize(d)?;
        text.parse()
            .map_err(|_| D::Error::custom(format!("`{text}` is not a u64 in decimal")))
    }
}

/// An optional path as the text it displays as (a path that is not UTF-8 is saved with its odd
/// bytes replaced rather than refused); absent or null is `None`.
mod display_path {
    use std::path::PathBuf;

    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(path: &Option<PathBuf>, s: S) -> Result<S::Ok, S::Error> {
        match path {
            Some(p) => s.collect_str(&p.display()),
            None => s.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<PathBuf>, D::Error> {
        Ok(Option::<String>::deserialize(d)?.map(PathBuf::from))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_of_runs_made_before_the_newer_options_get_their_old_meaning() {
        let v = serde_json::json!({
            "model": "seq2seq-context", "embedding": null, "val": ["Rec_03"], "stride": 20,
            "batch_size": 50, "alpha": 0.01, "beta": 1.0, "lr": 0.001, "seed": "18446744073709551615",
            "prev_pose": "normalised-mean", "init": null,
        });
        let s: RunSettings = serde_json::from_value(v).unwrap();
        assert_eq!(s.chunk, model::train::DEFAULT_CHUNK);
        assert_eq!(s.config.velocity_match, 0.0);
        assert_eq!(s.config.adversarial, None);
        assert_eq!(s.cepstral, audio::CepstralNormalisation::None);
        assert_eq!(s.seed, u64::MAX);
        assert_eq!(s.prev_pose, PrevPose::NormalisedMean);
        assert_eq!(s.val, ["Rec_03"]);
    }

    #[test]
    fn settings_round_trip_with_the_seed_as_a_string_and_paths_as_text() {
        let s = RunSettings {
            model: ModelKind::Words,
            embedding: Some(PathBuf::from("glove/glove.6B.100d.txt")),
            val: vec![],
            chunk: 4,
            stride: 1,
            batch_size: 512,
            config: TrainConfig {
                adversarial: Some(0.01),
                velocity_match: 0.5,
                ..TrainConfig::default()
            },
            seed: 12_345_678_901_234_567_890,
            prev_pose: PrevPose::Average,
            cepstral: audio::CepstralNormalisation::PerRecording,
            init: None,
        };
        let v = serde_json::to_value(&s).unwrap();
        assert_eq!(v["seed"], "12345678901234567890");
        assert_eq!(v["embedding"], "glove/glove.6B.100d.txt");
        assert_eq!(v["cepstral_normalisation"], "per-recording");
        assert_eq!(v["adversarial"], 0.01);
        assert!(v["init"].is_null());
        assert_eq!(serde_json::from_value::<RunSettings>(v).unwrap(), s);
    }

    #[test]
    fn a_seed_that_is_not_a_decimal_string_is_refused() {
        let mut v = serde_json::to_value(RunSettings {
            model: ModelKind::Seq2Seq,
            embedding: None,
            val: vec![],
            chunk: 20,
            stride: 20,
            batch_size: 50,
            config: TrainConfig::default(),
            seed: 0,
            prev_pose: PrevPose::Average,
            cepstral: audio::CepstralNormalisation::None,
            init: None,
        })
        .unwrap();
        v["seed"] = serde_json::json!(5);
        assert!(serde_json::from_value::<RunSettings>(v.clone()).is_err());
        v["seed"] = serde_json::json!("five");
        assert!(serde_json::from_value::<RunSettings>(v).is_err());
    }
}
