//! The model bundle: one `.safetensors` file holding the weights (original state_dict names), the
//! normalisation (`max_val`, `mean_pose`, float64) and, in the header's `__metadata__`, JSON that
//! says what the model is, how its input features are made and where it came from — so that
//! inference needs nothing else (not even the GloVe file: the vocabulary words are stored too).

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::decoder::POSE_DIM;
use crate::error::{ModelError, Result};
use crate::generator::{Generator, Hparams};
use crate::weights::Weights;
use bvh::Normalisation;

/// Identifies the bundle layout in `__metadata__["gesturegen_format"]`.
pub const BUNDLE_FORMAT: &str = "gesturegen-bundle/1";
const KEY_FORMAT: &str = "gesturegen_format";
const KEY_MODEL: &str = "model";
const KEY_VOCABULARY: &str = "vocabulary";
const KEY_SKELETON: &str = "skeleton_template";
const MAX_VAL: &str = "max_val";
const MEAN_POSE: &str = "mean_pose";

/// How the model's input features are computed (FineMotion's recipe, spec §1–§2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeatureRecipe {
    /// Recipe name (`finemotion-mfcc`).
    pub name: String,
    /// MFCC coefficients per frame (c0 replaced by the log frame energy).
    pub mfcc_coefficients: usize,
    /// Window and hop in seconds of the 100-fps MFCC.
    pub window_s: f64,
    /// Hop in seconds.
    pub hop_s: f64,
    /// FFT size.
    pub nfft: usize,
    /// 100-fps frames averaged into one model frame.
    pub average_frames: usize,
    /// Frames per context window (centre ± 30), padded with the silence vector.
    pub context_frames: usize,
    /// The padding frame: [ln(f64::EPSILON), 0 × 25].
    pub silence_vector_c0: f64,
    /// How 16-bit stereo was mixed to mono for training: the original's int16 `wrap` (spec §1.2;
    /// converted checkpoints, and bundles written before this field existed) or the true
    /// `average` (bundles gesturegen trains). Inference uses the same mix by default.
    #[serde(default)]
    pub stereo_mix: audio::StereoMix,
    /// How the MFCC frames are normalised before the model reads them: `none` (the original's raw
    /// MFCCs; converted checkpoints, and bundles written before this field existed) or
    /// `per-recording` cepstral mean and variance normalisation.
    #[serde(default)]
    pub cepstral_normalisation: audio::CepstralNormalisation,
}

impl Default for FeatureRecipe {
    fn default() -> Self {
        Self {
            name: "finemotion-mfcc".into(),
            mfcc_coefficients: 26,
            window_s: 0.02,
            hop_s: 0.01,
            nfft: 1024,
            average_frames: 5,
            context_frames: 61,
            silence_vector_c0: f64::EPSILON.ln(),
            stereo_mix: audio::StereoMix::Wrap,
            cepstral_normalisation: audio::CepstralNormalisation::None,
        }
    }
}

/// Where the weights came from.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Provenance {
    /// File name of the converted checkpoint.
    pub source: String,
    /// File name of the `mean_pose.npz`.
    pub mean_pose_source: String,
    /// The tool that wrote the bundle (`gesturegen x.y.z`).
    pub converted_by: String,
    /// Free-form notes (e.g. dropped discriminator tensors).
    pub notes: Vec<String>,
}

/// The `model` JSON of the bundle header.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BundleInfo {
    /// Model kind and hyper-parameters.
    pub hparams: Hparams,
    /// Sample rate (Hz) of the training audio, when known.
    pub training_sample_rate: Option<u32>,
    /// Motion frames per second (20).
    pub fps: u32,
    /// Input feature recipe.
    pub feature_recipe: FeatureRecipe,
    /// The previous poses of the first chunk, as the model was trained (`average` for converted
    /// checkpoints and bundles written before this field existed).
    #[serde(default)]
    pub prev_pose: crate::dataset::PrevPose,
    /// Motion held still in pauses after the smoothing ([`smooth::PauseHold`]), with the pauses
    /// from the audio crate's speech activity; none for converted checkpoints and bundles written
    /// before this field existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pause_hold: Option<PauseHoldRecipe>,
    /// Provenance.
    pub provenance: Provenance,
}

/// The parameters of the pause hold a bundle's motion is generated with (fractions per frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PauseHoldRecipe {
    /// How much of the motion about its slow trend passes in a pause.
    pub pause_gain: f64,
    /// How fast the trend follows the poses.
    pub trend_rate: f64,
    /// How fast the gain moves between speech and pause.
    pub ramp_rate: f64,
}

impl PauseHoldRecipe {
    /// The filter.
    pub fn filter(&self) -> smooth::PauseHold {
        smooth::PauseHold {
            pause_gain: self.pause_gain,
            trend_rate: self.trend_rate,
            ramp_rate: self.ramp_rate,
        }
    }
}

/// Weights + normalisation + metadata of one trained model.
#[derive(Debug, Clone)]
pub struct ModelBundle {
    /// Model description.
    pub info: BundleInfo,
    /// GloVe tokens in file order for the text models (the vocabulary convention follows from the
    /// kind: ContextSeq2Seq adds `<PAD>`, `<UNK>` in front).
    pub vocabulary: Option<Vec<String>>,
    /// A BVH file whose hierarchy is the output skeleton, when known.
    pub skeleton_template: Option<String>,
    /// `mean_pose.npz`.
    pub normalisation: Normalisation,
    /// The weights by state_dict name.
    pub weights: Weights,
}

fn bundle_err(path: &Path, message: impl Into<String>) -> ModelError {
    ModelError::Format {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

impl ModelBundle {
    /// The generator of this bundle (the tensor set is checked against the model).
    pub fn generator(&self, device: &Device) -> Result<Generator> {
        Generator::from_weights(&self.info.hparams, &self.weights, device)
    }

    /// Check that the parts agree: the weights fit the kind, the vocabulary fits the embedding.
    pub fn validate(&self) -> Result<()> {
        self.generator(&Device::Cpu)?;
        let hp = &self.info.hparams;
        let path = &self.weights.path;
        match (&self.vocabulary, hp.kind.uses_words()) {
            (Some(words), true) => {
                let extra = if hp.kind == crate::ModelKind::Context {
                    2
                } else {
                    0
                };
                if words.len() + extra != hp.vocab_size {
                    return Err(bundle_err(
                        path,
                        format!(
                            "the vocabulary has {} words{}, but the embedding table has {} rows",
                            words.len(),
                            if extra == 2 { " (+ <PAD>, <UNK>)" } else { "" },
                            hp.vocab_size
                        ),
                    ));
                }
            }
            (None, true) => {
                return Err(bundle_err(
                    path,
                    format!("a {} model needs its vocabulary word list", hp.kind),
                ));
            }
            (Some(_), false) => {
                return Err(bundle_err(
                    path,
                    format!("a {} model takes no vocabulary", hp.kind),
                ));
            }
            (None, false) => {}
        }
        Ok(())
    }

    /// Serialise to the bytes of a `.safetensors` file.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let path = &self.weights.path;
        let mut tensors: Vec<(String, Tensor)> = self
            .weights
            .tensors
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        for (name, values) in [
            (MAX_VAL, &self.normalisation.max_val),
            (MEAN_POSE, &self.normalisation.mean_pose),
        ] {
            if self.weights.tensors.contains_key(name) {
                return Err(bundle_err(
                    path,
                    format!("a weight is named `{name}`, which the bundle uses for normalisation"),
                ));
            }
            tensors.push((
                name.to_string(),
                Tensor::from_vec(values.clone(), values.len(), &Device::Cpu)?,
            ));
        }
        let mut meta = HashMap::new();
        meta.insert(KEY_FORMAT.to_string(), BUNDLE_FORMAT.to_string());
        meta.insert(KEY_MODEL.to_string(), to_json(path, &self.info)?);
        if let Some(v) = &self.vocabulary {
            meta.insert(KEY_VOCABULARY.to_string(), to_json(path, v)?);
        }
        if let Some(s) = &self.skeleton_template {
            meta.insert(KEY_SKELETON.to_string(), s.clone());
        }
        safetensors::serialize(tensors.iter().map(|(k, v)| (k.as_str(), v)), Some(meta))
            .map_err(|e| bundle_err(path, format!("cannot serialise the bundle: {e}")))
    }

    /// Write the bundle to `path` (plain write; the CLI writes [`ModelBundle::to_bytes`] atomically).
    pub fn save(&self, path: &Path) -> Result<()> {
        let bytes = self.to_bytes()?;
        std::fs::write(path, bytes).map_err(|source| ModelError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Read and validate a bundle written by [`ModelBundle::save`].
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|source| ModelError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(&bytes, path)
    }

    /// Read and validate a bundle held in memory (e.g. one built into the binary); `path` only
    /// names it in messages.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let (info, meta) = Self::read_metadata(bytes, path)?;
        let vocabulary = meta
            .get(KEY_VOCABULARY)
            .map(|v| serde_json::from_str::<Vec<String>>(v))
            .transpose()
            .map_err(|e| bundle_err(path, format!("invalid `vocabulary` metadata: {e}")))?;
        let mut tensors = candle_core::safetensors::load_buffer(bytes, &Device::Cpu)
            .map_err(|e| bundle_err(path, format!("cannot read the tensors: {e}")))?;
        let mut take = |name: &str| -> Result<Vec<f64>> {
            let t = tensors
                .remove(name)
                .ok_or_else(|| bundle_err(path, format!("no `{name}` tensor")))?;
            if t.dims() != [POSE_DIM] {
                return Err(bundle_err(
                    path,
                    format!("`{name}` has shape {:?}, expected [{POSE_DIM}]", t.dims()),
                ));
            }
            Ok(t.to_dtype(DType::F64)?.to_vec1()?)
        };
        let normalisation = Normalisation {
            max_val: take(MAX_VAL)?,
            mean_pose: take(MEAN_POSE)?,
        };
        let bundle = Self {
            info,
            vocabulary,
            skeleton_template: meta.get(KEY_SKELETON).cloned(),
            normalisation,
            weights: Weights {
                path: path.to_path_buf(),
                tensors,
            },
        };
        bundle.validate()?;
        Ok(bundle)
    }

    /// The [`BundleInfo`] of a bundle held in memory, from its metadata alone (its tensors are
    /// neither read nor checked): what describing a bundle needs.
    pub fn info_from_bytes(bytes: &[u8], path: &Path) -> Result<BundleInfo> {
        Ok(Self::read_metadata(bytes, path)?.0)
    }

    /// The safetensors metadata of a bundle, checked to be one, and its `model` entry parsed.
    fn read_metadata(bytes: &[u8], path: &Path) -> Result<(BundleInfo, HashMap<String, String>)> {
        let (_, header) = safetensors::SafeTensors::read_metadata(bytes)
            .map_err(|e| bundle_err(path, format!("not a safetensors file: {e}")))?;
        let meta = header.metadata().clone().unwrap_or_default();
        match meta.get(KEY_FORMAT) {
            Some(f) if f == BUNDLE_FORMAT => {}
            Some(f) => {
                return Err(bundle_err(
                    path,
                    format!("unknown bundle format `{f}` (expected {BUNDLE_FORMAT})"),
                ));
            }
            None => {
                return Err(bundle_err(
                    path,
                    "not a gesturegen model bundle (no `gesturegen_format` in the safetensors metadata); make one with `gesturegen convert`",
                ));
            }
        }
        let info: BundleInfo = serde_json::from_str(
            meta.get(KEY_MODEL)
                .ok_or_else(|| bundle_err(path, "no `model` metadata"))?,
        )
        .map_err(|e| bundle_err(path, format!("invalid `model` metadata: {e}")))?;
        Ok((info, meta))
    }
}

fn to_json<T: Serialize>(path: &Path, value: &T) -> Result<String> {
    serde_json::to_string(value)
        .map_err(|e| bundle_err(path, format!("cannot encode metadata: {e}")))
}

/// Read the original's `mean_pose.npz` (`max_val` and `mean_pose`, float64 or float32) and check
/// that it holds the 45 pose features the models predict.
pub fn read_mean_pose(path: &Path) -> Result<Normalisation> {
    let n = Normalisation::read_npz(path).map_err(|e| match e {
        bvh::Error::Npz { message, .. } => bundle_err(path, message),
        other => ModelError::Input(other.to_string()),
    })?;
    for (name, values) in [("max_val", &n.max_val), ("mean_pose", &n.mean_pose)] {
        if values.len() != POSE_DIM {
            return Err(bundle_err(
                path,
                format!("`{name}` has {} values, expected {POSE_DIM}", values.len()),
            ));
        }
    }
    Ok(n)
}

/// What `gesturegen convert` puts into a bundle.
#[derive(Debug, Clone)]
pub struct ConvertOptions<'a> {
    /// `.ckpt` / `.pth` / `.safetensors` with the original state_dict names.
    pub checkpoint: &'a Path,
    /// The `mean_pose.npz` the model was trained with.
    pub mean_pose: &'a Path,
    /// The model kind; inferred from the tensor names when `None`.
    pub kind: Option<crate::ModelKind>,
    /// GloVe tokens in file order (required for the text models).
    pub vocabulary: Option<Vec<String>>,
    /// Sample rate of the training audio, when known.
    pub training_sample_rate: Option<u32>,
    /// BVH text of the output skeleton, when known.
    pub skeleton_template: Option<String>,
    /// Name and version of the converting tool.
    pub converted_by: String,
}

impl ModelBundle {
    /// Build a bundle from an original checkpoint and its `mean_pose.npz`, checking every tensor.
    /// A GAN checkpoint's `discriminator.*` tensors are dropped (inference needs only the generator)
    /// and noted in the provenance.
    pub fn convert(options: ConvertOptions<'_>) -> Result<Self> {
        let mut weights = Weights::load(options.checkpoint)?;
        let mut notes = Vec::new();
        let dropped = weights.remove_prefix("discriminator.");
        if !dropped.is_empty() {
            notes.push(format!(
                "dropped {} GAN discriminator tensors (discriminator.*)",
                dropped.len()
            ));
        }
        let kind = match options.kind {
            Some(k) => k,
            None => crate::ModelKind::infer(&weights)?,
        };
        if kind.uses_words() && options.vocabulary.is_none() {
            return Err(bundle_err(
                options.checkpoint,
                format!(
                    "a {kind} model needs its vocabulary: pass the GloVe file it was trained with (--glove)"
                ),
            ));
        }
        let vocabulary = if kind.uses_words() {
            options.vocabulary
        } else {
            None
        };
        let name = |p: &Path| {
            p.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        };
        let bundle = Self {
            info: BundleInfo {
                hparams: Hparams::from_weights(kind, &weights),
                training_sample_rate: options.training_sample_rate,
                fps: 20,
                feature_recipe: FeatureRecipe::default(),
                prev_pose: crate::dataset::PrevPose::Average,
                pause_hold: None,
                provenance: Provenance {
                    source: name(options.checkpoint),
                    mean_pose_source: name(options.mean_pose),
                    converted_by: options.converted_by,
                    notes,
                },
            },
            vocabulary,
            skeleton_template: options.skeleton_template,
            normalisation: read_mean_pose(options.mean_pose)?,
            weights,
        };
        bundle.validate()?;
        Ok(bundle)
    }
}
