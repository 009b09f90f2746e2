//! Fréchet Gesture Distance, GENEA 2020 version (the GENEA 2020 `FGD/` scripts): a convolutional autoencoder
//! trained on ground-truth joint positions, and the Fréchet distance between the latent codes of
//! ground-truth and generated windows.
//!
//! **FGD values depend on the autoencoder's training data** (and on its z-score statistics, which
//! are computed from that data and stored in the file): numbers are comparable only between runs
//! that use the same `fgd.safetensors`. The reference's weights are not published, so its numbers
//! cannot be reproduced exactly either.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Module, ModuleT, Tensor, Var};
use candle_nn::{BatchNorm, Conv1d, Conv1dConfig, Linear, Optimizer, VarBuilder, VarMap};
use nalgebra::{DMatrix, DVector, SymmetricEigen};
use rng::SplitMix64;

use crate::error::{Error, Result};
use crate::motion::Motion;

/// Training and windowing settings; the defaults are the reference's (`train_AE.py`, n = 30).
#[derive(Debug, Clone, PartialEq)]
pub struct FgdConfig {
    /// Frames per window (30, 60 or 90 in the reference).
    pub n_frames: usize,
    /// Frame rate the motions are resampled to before windowing (20 fps in GENEA 2020).
    pub fps: f64,
    /// Window stride (n / 2).
    pub stride: usize,
    /// Passes over the training windows.
    pub epochs: usize,
    /// Windows per batch (incomplete last batches are dropped, `drop_last=True`).
    pub batch_size: usize,
    /// Adam learning rate (betas 0.5, 0.999).
    pub learning_rate: f64,
    /// Seed of the weight initialisation and the batch shuffling.
    pub seed: u64,
}

impl Default for FgdConfig {
    fn default() -> Self {
        FgdConfig {
            n_frames: 30,
            fps: 20.0,
            stride: 15,
            epochs: 10,
            batch_size: 64,
            learning_rate: 5e-4,
            seed: 0,
        }
    }
}

/// FGD between two sets of motions: on the autoencoder's latent codes and on the raw windows.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FgdScore {
    /// Fréchet distance of the 32-dimensional latent codes (the reported FGD).
    pub latent: f64,
    /// Fréchet distance of the flattened z-scored windows ("raw" FGD); `None` when both the window
    /// size and the smaller window count exceed [`RAW_FGD_MAX`], where the decompositions get too slow.
    pub raw: Option<f64>,
    /// Ground-truth windows.
    pub gt_windows: usize,
    /// Generated windows.
    pub pred_windows: usize,
}

/// Raw FGD is computed only when a window has at most this many values (Trinity's 14 joints × 3 ×
/// 30 frames = 1260 in the reference) or one of the two sets has at most this many windows
/// ([`frechet_distance`] then works in sample space).
pub const RAW_FGD_MAX: usize = 1500;

const LATENT: usize = 32;

/// A trained autoencoder with the joints, frame rate and z-score statistics it was trained with.
pub struct FgdModel {
    joints: Vec<String>,
    n_frames: usize,
    fps: f64,
    mean: Vec<f32>,
    std: Vec<f32>,
    training_data: String,
    tensors: HashMap<String, Tensor>,
    net: EmbeddingNet,
}

impl std::fmt::Debug for FgdModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FgdModel")
            .field("joints", &self.joints)
            .field("n_frames", &self.n_frames)
            .field("fps", &self.fps)
            .field("training_data", &self.training_data)
            .finish_non_exhaustive()
    }
}

impl FgdModel {
    /// Train on ground-truth `motions` (positions of `joints`, in that order), reporting the mean
    /// loss of every epoch to `progress`. `training_data` describes the data and is stored in the file.
    pub fn train(
        motions: &[Motion],
        joints: Vec<String>,
        training_data: String,
        config: &FgdConfig,
        mut progress: impl FnMut(usize, f64),
    ) -> Result<FgdModel> {
        let dim = joints.len() * 3;
        if let Some(m) = motions.iter().find(|m| m.num_joints() != joints.len()) {
            return Err(Error::Shape(format!(
                "FGD training: a motion has {} joints, expected {}",
                m.num_joints(),
                joints.len()
            )));
        }
        check_n_frames(config.n_frames)?;
        let resampled: Vec<Motion> = motions
            .iter()
            .map(|m| m.resampled(config.fps))
            .collect::<Result<_>>()?;
        let (mean, std) = zscore_stats(&resampled, dim);
        let mut windows = Vec::new();
        for m in &resampled {
            windows.extend(make_windows(m, config.n_frames, config.stride, &mean, &std));
        }
        let n = windows.len();
        if n < 2 {
            return Err(Error::TooShort {
                what: format!(
                    "FGD training data ({n} windows of {} frames at {} fps)",
                    config.n_frames, config.fps
                ),
                frames: resampled.iter().map(Motion::num_frames).max().unwrap_or(0),
                needed: config.n_frames + 1,
            });
        }
        let dev = Device::Cpu;
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
        let net = EmbeddingNet::new(dim, config.n_frames, vb)?;
        let mut rng = SplitMix64::new(config.seed);
        init_like_pytorch(&varmap, &mut rng)?;
        // Running statistics are buffers in PyTorch, not parameters: keep them out of Adam.
        let params: Vec<Var> = {
            let data = varmap
                .data()
                .lock()
                .map_err(|_| Error::Shape("FGD: variable store poisoned".into()))?;
            data.iter()
                .filter(|(k, _)| !k.ends_with("running_mean") && !k.ends_with("running_var"))
                .map(|(_, v)| v.clone())
                .collect()
        };
        let mut opt = candle_nn::AdamW::new(
            params,
            candle_nn::ParamsAdamW {
                lr: config.learning_rate,
                beta1: 0.5,
                beta2: 0.999,
                eps: 1e-8,
                weight_decay: 0.0,
            },
        )?;
        let flat: Vec<f32> = windows.concat();
        let all = Tensor::from_vec(flat, (n, config.n_frames, dim), &dev)?;
        // drop_last=True would leave no batch at all when there are fewer windows than a batch:
        // then train on one batch of all windows instead.
        let batch = config.batch_size.clamp(2, n);
        let mut order: Vec<u32> = (0..n as u32).collect();
        for epoch in 0..config.epochs {
            rng.shuffle(&mut order);
            let mut sum = 0.0;
            let mut count = 0usize;
            for chunk in order.chunks_exact(batch) {
                let idx = Tensor::from_slice(chunk, chunk.len(), &dev)?;
                let target = all.index_select(&idx, 0)?;
                let (_, recon) = net.forward_t(&target, true)?;
                let loss = reconstruction_loss(&recon, &target)?;
                opt.backward_step(&loss)?;
                sum += loss.to_scalar::<f32>()? as f64;
                count += chunk.len();
            }
            progress(epoch, sum / count.max(1) as f64);
        }
        let tensors: HashMap<String, Tensor> = {
            let data = varmap
                .data()
                .lock()
                .map_err(|_| Error::Shape("FGD: variable store poisoned".into()))?;
            data.iter()
                .map(|(k, v)| Ok((k.clone(), v.as_tensor().copy()?)))
                .collect::<candle_core::Result<_>>()?
        };
        FgdModel::from_parts(
            joints,
            config.n_frames,
            config.fps,
            mean,
            std,
            training_data,
            tensors,
        )
    }

    fn from_parts(
        joints: Vec<String>,
        n_frames: usize,
        fps: f64,
        mean: Vec<f32>,
        std: Vec<f32>,
        training_data: String,
        tensors: HashMap<String, Tensor>,
    ) -> Result<FgdModel> {
        let dev = Device::Cpu;
        let vb = VarBuilder::from_tensors(tensors.clone(), DType::F32, &dev);
        let net = EmbeddingNet::new(joints.len() * 3, n_frames, vb)?;
        Ok(FgdModel {
            joints,
            n_frames,
            fps,
            mean,
            std,
            training_data,
            tensors,
            net,
        })
    }

    /// Names of the joints whose positions the model reads, in order.
    pub fn joints(&self) -> &[String] {
        &self.joints
    }

    /// Frames per window.
    pub fn n_frames(&self) -> usize {
        self.n_frames
    }

    /// Frame rate of the windows.
    pub fn fps(&self) -> f64 {
        self.fps
    }

    /// The description of the training data stored with the model.
    pub fn training_data(&self) -> &str {
        &self.training_data
    }

    /// The model as a `.safetensors` file: the weights under their PyTorch names, the z-score
    /// statistics as `norm.mean` / `norm.std`, and joints, window and training data as metadata.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let dim = self.mean.len();
        let mut all: Vec<(String, Tensor)> = self
            .tensors
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        all.push((
            "norm.mean".into(),
            Tensor::from_vec(self.mean.clone(), dim, &Device::Cpu)?,
        ));
        all.push((
            "norm.std".into(),
            Tensor::from_vec(self.std.clone(), dim, &Device::Cpu)?,
        ));
        all.sort_by(|a, b| a.0.cmp(&b.0));
        let meta = HashMap::from([
            (
                "format".to_string(),
                "gesturegen-fgd-autoencoder".to_string(),
            ),
            ("joints".to_string(), self.joints.join(",")),
            ("n_frames".to_string(), self.n_frames.to_string()),
            ("fps".to_string(), self.fps.to_string()),
            ("training_data".to_string(), self.training_data.clone()),
        ]);
        safetensors::tensor::serialize(all.iter().map(|(k, v)| (k.as_str(), v)), Some(meta))
            .map_err(|e| Error::Shape(format!("FGD: cannot serialise the model: {e}")))
    }

    /// Read a model written by [`FgdModel::to_bytes`]; `path` only names the file in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<FgdModel> {
        let bad = |message: String| Error::FgdFile {
            path: path.to_path_buf(),
            message,
        };
        let (_, header) = safetensors::SafeTensors::read_metadata(bytes)
            .map_err(|e| bad(format!("not a safetensors file: {e}")))?;
        let meta = header.metadata().clone().unwrap_or_default();
        if meta.get("format").map(String::as_str) != Some("gesturegen-fgd-autoencoder") {
            return Err(bad(
                "not an FGD autoencoder written by `gesturegen evaluate fgd-train`".into(),
            ));
        }
        let field = |k: &str| {
            meta.get(k)
                .cloned()
                .ok_or_else(|| bad(format!("metadata field {k:?} missing")))
        };
        let joints: Vec<String> = field("joints")?.split(',').map(str::to_string).collect();
        let n_frames: usize = field("n_frames")?
            .parse()
            .map_err(|e| bad(format!("metadata n_frames: {e}")))?;
        let fps: f64 = field("fps")?
            .parse()
            .map_err(|e| bad(format!("metadata fps: {e}")))?;
        let training_data = field("training_data")?;
        check_n_frames(n_frames).map_err(|e| bad(e.to_string()))?;
        let mut tensors = candle_core::safetensors::load_buffer(bytes, &Device::Cpu)
            .map_err(|e| bad(e.to_string()))?;
        let mut take_vec = |name: &str| -> Result<Vec<f32>> {
            let t = tensors
                .remove(name)
                .ok_or_else(|| bad(format!("tensor {name:?} missing")))?;
            let v = t
                .to_dtype(DType::F32)
                .and_then(|t| t.to_vec1::<f32>())
                .map_err(|e| bad(format!("tensor {name:?}: {e}")))?;
            if v.len() != joints.len() * 3 {
                return Err(bad(format!(
                    "tensor {name:?} has {} values for {} joints",
                    v.len(),
                    joints.len()
                )));
            }
            Ok(v)
        };
        let mean = take_vec("norm.mean")?;
        let std = take_vec("norm.std")?;
        FgdModel::from_parts(joints, n_frames, fps, mean, std, training_data, tensors)
            .map_err(|e| bad(e.to_string()))
    }

    /// Read a model file.
    pub fn load(path: &Path) -> Result<FgdModel> {
        let bytes = std::fs::read(path).map_err(|e| Error::FgdFile {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        FgdModel::from_bytes(&bytes, path)
    }

    /// The z-scored windows of a motion of the model's joints (resampled to the model's fps).
    pub fn windows(&self, motion: &Motion) -> Result<Vec<Vec<f32>>> {
        if motion.num_joints() != self.joints.len() {
            return Err(Error::Shape(format!(
                "FGD: motion has {} joints, the model reads {}",
                motion.num_joints(),
                self.joints.len()
            )));
        }
        let m = motion.resampled(self.fps)?;
        Ok(make_windows(
            &m,
            self.n_frames,
            self.n_frames / 2,
            &self.mean,
            &self.std,
        ))
    }

    /// Latent codes (32 values) of windows from [`FgdModel::windows`], in inference mode.
    pub fn embed(&self, windows: &[Vec<f32>]) -> Result<Vec<Vec<f64>>> {
        let dim = self.mean.len();
        let mut out = Vec::with_capacity(windows.len());
        for chunk in windows.chunks(256) {
            let x = Tensor::from_vec(
                chunk.concat(),
                (chunk.len(), self.n_frames, dim),
                &Device::Cpu,
            )?;
            let z = self
                .net
                .encode(&x, false)?
                .to_dtype(DType::F64)?
                .to_vec2::<f64>()?;
            out.extend(z);
        }
        Ok(out)
    }

    /// FGD of `pred` against `gt` (all motions of the model's joints).
    pub fn score(&self, gt: &[Motion], pred: &[Motion]) -> Result<FgdScore> {
        let collect = |ms: &[Motion]| -> Result<Vec<Vec<f32>>> {
            let mut all = Vec::new();
            for m in ms {
                all.extend(self.windows(m)?);
            }
            Ok(all)
        };
        let wg = collect(gt)?;
        let wp = collect(pred)?;
        for (which, w) in [("ground truth", &wg), ("prediction", &wp)] {
            if w.len() < 2 {
                return Err(Error::TooShort {
                    what: format!(
                        "FGD {which} ({} windows of {} frames at {} fps)",
                        w.len(),
                        self.n_frames,
                        self.fps
                    ),
                    frames: w.len(),
                    needed: 2,
                });
            }
        }
        let latent = frechet_distance(&self.embed(&wg)?, &self.embed(&wp)?)?;
        let dims = self.n_frames * self.mean.len();
        let raw = if dims.min(wg.len()).min(wp.len()) <= RAW_FGD_MAX {
            let to64 = |w: &[Vec<f32>]| {
                w.iter()
                    .map(|r| r.iter().map(|&v| v as f64).collect())
                    .collect::<Vec<Vec<f64>>>()
            };
            Some(frechet_distance(&to64(&wg), &to64(&wp))?)
        } else {
            None
        };
        Ok(FgdScore {
            latent,
            raw,
            gt_windows: wg.len(),
            pred_windows: wp.len(),
        })
    }
}

fn check_n_frames(n: usize) -> Result<()> {
    // Encoder lengths: n − 2, n − 4, (n − 8) / 2 + 1, then − 2; the last must stay positive.
    if n < 14 {
        return Err(Error::Shape(format!(
            "FGD windows need at least 14 frames, got {n}"
        )));
    }
    Ok(())
}

/// Per-dimension mean and population std over all frames; a std below 1e-8 (a joint that never
/// moves) becomes 1 so that z-scoring leaves it at 0 instead of dividing by zero.
fn zscore_stats(motions: &[Motion], dim: usize) -> (Vec<f32>, Vec<f32>) {
    let mut sum = vec![0.0f64; dim];
    let mut sq = vec![0.0f64; dim];
    let mut n = 0usize;
    for m in motions {
        for row in m.flattened() {
            for (d, v) in row.iter().enumerate() {
                sum[d] += v;
                sq[d] += v * v;
            }
            n += 1;
        }
    }
    let n = n.max(1) as f64;
    let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
    let std: Vec<f32> = sq
        .iter()
        .zip(&mean)
        .map(|(q, m)| {
            let s = (q / n - m * m).max(0.0).sqrt();
            if s < 1e-8 { 1.0 } else { s as f32 }
        })
        .collect();
    (mean.iter().map(|&m| m as f32).collect(), std)
}

/// Windows of `n` frames every `stride` frames, z-scored, flattened frame-major.
/// As the GENEA 2020 `make_tensor`: `range(0, len − n, stride)`, so a sequence of exactly n frames gives none.
fn make_windows(m: &Motion, n: usize, stride: usize, mean: &[f32], std: &[f32]) -> Vec<Vec<f32>> {
    let rows: Vec<Vec<f64>> = m.flattened().collect();
    let mut out = Vec::new();
    let mut start = 0;
    while start + n < rows.len() {
        let w = rows[start..start + n]
            .iter()
            .flat_map(|r| {
                r.iter()
                    .enumerate()
                    .map(|(d, &v)| ((v as f32) - mean[d]) / std[d])
            })
            .collect();
        out.push(w);
        start += stride.max(1);
    }
    out
}

/// `Σ_batch [mean |r − x| + mean |Δr − Δx|]` (L1 on poses and on frame differences, `train_AE.py`).
fn reconstruction_loss(recon: &Tensor, target: &Tensor) -> candle_core::Result<Tensor> {
    let t = target.dim(1)?;
    let pose = (recon - target)?.abs()?.mean((1, 2))?;
    let diff = |x: &Tensor| -> candle_core::Result<Tensor> {
        x.narrow(1, 1, t - 1)? - x.narrow(1, 0, t - 1)?
    };
    let vel = (diff(recon)? - diff(target)?)?.abs()?.mean((1, 2))?;
    (pose + vel)?.sum_all()
}

/// PyTorch's default initialisation: conv / linear weights and biases U(−1/√fan_in, 1/√fan_in)
/// (kaiming_uniform with a = √5), batch-norm weight 1 and bias 0, running mean 0 and variance 1.
fn init_like_pytorch(varmap: &VarMap, rng: &mut SplitMix64) -> Result<()> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| Error::Shape("FGD: variable store poisoned".into()))?;
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        let var = &data[name];
        let dims = var.dims().to_vec();
        let prefix = name.rsplit_once('.').map(|(p, _)| p).unwrap_or("");
        let weight_dims = data
            .get(&format!("{prefix}.weight"))
            .map(|w| w.dims().to_vec())
            .unwrap_or_default();
        if weight_dims.len() < 2 {
            continue; // batch norm: candle's initial values already are PyTorch's
        }
        // fan_in = dim 1 × kernel: (out, in, k) for conv, (in, out, k) for transposed conv, (out, in) linear.
        let fan_in = weight_dims[1] * weight_dims.get(2).copied().unwrap_or(1);
        let bound = 1.0 / (fan_in as f64).sqrt();
        let count: usize = dims.iter().product();
        let values: Vec<f32> = (0..count)
            .map(|_| ((rng.next_f64() * 2.0 - 1.0) * bound) as f32)
            .collect();
        var.set(&Tensor::from_vec(values, dims, &Device::Cpu)?)?;
    }
    Ok(())
}

/// Conv1d + BatchNorm + LeakyReLU(0.2), `ConvNormRelu` of `embedding_net.py`.
struct ConvNormRelu {
    conv: Conv1d,
    norm: BatchNorm,
}

impl ConvNormRelu {
    fn new(cin: usize, cout: usize, downsample: bool, vb: VarBuilder) -> candle_core::Result<Self> {
        let (k, stride) = if downsample { (4, 2) } else { (3, 1) };
        let conv = candle_nn::conv1d(
            cin,
            cout,
            k,
            Conv1dConfig {
                stride,
                ..Default::default()
            },
            vb.pp("0"),
        )?;
        let norm = candle_nn::batch_norm(cout, candle_nn::BatchNormConfig::default(), vb.pp("1"))?;
        Ok(ConvNormRelu { conv, norm })
    }

    fn forward_t(&self, x: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        candle_nn::ops::leaky_relu(&self.norm.forward_t(&self.conv.forward(x)?, train)?, 0.2)
    }
}

/// `nn.ConvTranspose1d(cin, cout, k)` (stride 1, no padding), weight in PyTorch's `(cin, cout, k)`
/// layout. candle has no backward pass for its transposed convolution, so this computes the same
/// thing as a plain convolution of the input padded by k − 1 zeros on both sides with the kernel
/// flipped in time and its channel axes swapped.
struct ConvTranspose1d {
    weight: Tensor,
    bias: Tensor,
    flip: Tensor,
}

impl ConvTranspose1d {
    fn new(cin: usize, cout: usize, k: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        let bound = 1.0 / ((cout * k) as f64).sqrt();
        let init = candle_nn::Init::Uniform {
            lo: -bound,
            up: bound,
        };
        let weight = vb.get_with_hints((cin, cout, k), "weight", init)?;
        let bias = vb.get_with_hints(cout, "bias", init)?;
        let flip = Tensor::from_vec((0..k as u32).rev().collect::<Vec<u32>>(), k, vb.device())?;
        Ok(ConvTranspose1d { weight, bias, flip })
    }

    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let k = self.weight.dim(2)?;
        let w = self
            .weight
            .transpose(0, 1)?
            .contiguous()?
            .index_select(&self.flip, 2)?;
        let x = x.pad_with_zeros(2, k - 1, k - 1)?;
        x.conv1d(&w, 0, 1, 1, 1)?
            .broadcast_add(&self.bias.reshape((1, (), 1))?)
    }
}

/// The GENEA 2020 pose autoencoder (`embedding_net.py`: `PoseEncoderConv` + `PoseDecoderConv`),
/// tensor names as in its PyTorch state_dict.
struct EmbeddingNet {
    enc_convs: [ConvNormRelu; 3],
    enc_conv_out: Conv1d,
    enc_fc: [(Linear, BatchNorm); 2],
    enc_fc_out: Linear,
    dec_fc: (Linear, BatchNorm),
    dec_fc_out: Linear,
    dec_deconvs: [(ConvTranspose1d, BatchNorm); 2],
    dec_convs: [Conv1d; 2],
    n_frames: usize,
}

impl EmbeddingNet {
    fn new(dim: usize, n_frames: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        let e = vb.pp("pose_encoder");
        let net = e.pp("net");
        let enc_convs = [
            ConvNormRelu::new(dim, 32, false, net.pp("0"))?,
            ConvNormRelu::new(32, 64, false, net.pp("1"))?,
            ConvNormRelu::new(64, 64, true, net.pp("2"))?,
        ];
        let enc_conv_out = candle_nn::conv1d(64, 32, 3, Conv1dConfig::default(), net.pp("3"))?;
        let conv_len = (n_frames - 8) / 2 + 1 - 2;
        let bn = |n: usize, vb: VarBuilder| {
            candle_nn::batch_norm(n, candle_nn::BatchNormConfig::default(), vb)
        };
        let out = e.pp("out_net");
        let enc_fc = [
            (
                candle_nn::linear(32 * conv_len, 256, out.pp("0"))?,
                bn(256, out.pp("1"))?,
            ),
            (
                candle_nn::linear(256, 128, out.pp("3"))?,
                bn(128, out.pp("4"))?,
            ),
        ];
        let enc_fc_out = candle_nn::linear(128, LATENT, out.pp("6"))?;
        let d = vb.pp("decoder");
        let pre = d.pp("pre_net");
        let dec_fc = (
            candle_nn::linear(LATENT, 64, pre.pp("0"))?,
            bn(64, pre.pp("1"))?,
        );
        let dec_fc_out = candle_nn::linear(64, 4 * n_frames, pre.pp("3"))?;
        let dn = d.pp("net");
        let dec_deconvs = [
            (
                ConvTranspose1d::new(4, 32, 3, dn.pp("0"))?,
                bn(32, dn.pp("1"))?,
            ),
            (
                ConvTranspose1d::new(32, 32, 3, dn.pp("3"))?,
                bn(32, dn.pp("4"))?,
            ),
        ];
        let dec_convs = [
            candle_nn::conv1d(32, 32, 3, Conv1dConfig::default(), dn.pp("6"))?,
            candle_nn::conv1d(32, dim, 3, Conv1dConfig::default(), dn.pp("7"))?,
        ];
        Ok(EmbeddingNet {
            enc_convs,
            enc_conv_out,
            enc_fc,
            enc_fc_out,
            dec_fc,
            dec_fc_out,
            dec_deconvs,
            dec_convs,
            n_frames,
        })
    }

    /// (B, n, D) → (B, 32).
    fn encode(&self, poses: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let mut x = poses.transpose(1, 2)?.contiguous()?;
        for block in &self.enc_convs {
            x = block.forward_t(&x, train)?;
        }
        let mut x = self.enc_conv_out.forward(&x)?.flatten_from(1)?;
        for (fc, norm) in &self.enc_fc {
            // A quirk of the GENEA 2020 FGD code: `nn.LeakyReLU(True)` sets negative_slope = 1.0, the identity.
            x = norm.forward_t(&fc.forward(&x)?, train)?;
        }
        self.enc_fc_out.forward(&x)
    }

    /// (B, n, D) → (latent (B, 32), reconstruction (B, n, D)).
    fn forward_t(&self, poses: &Tensor, train: bool) -> candle_core::Result<(Tensor, Tensor)> {
        let z = self.encode(poses, train)?;
        let (fc, norm) = &self.dec_fc;
        // LeakyReLU(True) again: the identity.
        let x = self
            .dec_fc_out
            .forward(&norm.forward_t(&fc.forward(&z)?, train)?)?;
        let mut x = x.reshape((z.dim(0)?, 4, self.n_frames))?;
        for (deconv, norm) in &self.dec_deconvs {
            x = candle_nn::ops::leaky_relu(&norm.forward_t(&deconv.forward(&x)?, train)?, 0.2)?;
        }
        for conv in &self.dec_convs {
            x = conv.forward(&x)?;
        }
        Ok((z, x.transpose(1, 2)?.contiguous()?))
    }
}

/// Fréchet distance between Gaussians fitted to the rows of `a` and `b` (mean, `np.cov` with
/// ddof 1): `||μ_a − μ_b||² + Tr(Σ_a + Σ_b − 2 (Σ_a Σ_b)^{1/2})`.
///
/// `Tr (Σ_a Σ_b)^{1/2}` is computed as `Σ_i sqrt(λ_i)` over the eigenvalues of the symmetric PSD
/// matrix `Σ_a^{1/2} Σ_b Σ_a^{1/2}`, which is similar to `Σ_a Σ_b` and so has the same eigenvalues;
/// `Σ_a^{1/2}` comes from the symmetric eigen decomposition of `Σ_a` (negative rounding-noise
/// eigenvalues clipped to 0). This replaces scipy's general `sqrtm` (Schur) without its complex
/// round-off and its eps-on-the-diagonal retry.
///
/// With fewer samples than dimensions (raw windows) the covariances are rank-deficient and the
/// clipped near-zero eigenvalues add up; there the same trace is computed in sample space:
/// with centred data A (n_a × D), B (n_b × D), `Σ_a Σ_b = AᵀA BᵀB / k` has the non-zero eigenvalues
/// of `M Mᵀ / k`, `M = A Bᵀ`, `k = (n_a − 1)(n_b − 1)`, so the trace is the sum of M's singular
/// values over `√k`.
pub fn frechet_distance(a: &[Vec<f64>], b: &[Vec<f64>]) -> Result<f64> {
    let (mu_a, ca) = centred(a, "first set")?;
    let (mu_b, cb) = centred(b, "second set")?;
    if mu_a.len() != mu_b.len() {
        return Err(Error::Shape(format!(
            "Fréchet distance: {} vs {} dimensions",
            mu_a.len(),
            mu_b.len()
        )));
    }
    let ka = (a.len() - 1) as f64;
    let kb = (b.len() - 1) as f64;
    // Traces of the covariances without forming them: Σ of squared centred values / (n − 1).
    let tr_a = ca.norm_squared() / ka;
    let tr_b = cb.norm_squared() / kb;
    let dims = mu_a.len();
    let tr_sqrt = if dims > a.len().min(b.len()) {
        (&ca * cb.transpose()).singular_values().sum() / (ka * kb).sqrt()
    } else {
        let cov_a = ca.transpose() * &ca / ka;
        let cov_b = cb.transpose() * &cb / kb;
        let sqrt_a = psd_sqrt(&cov_a);
        let m = &sqrt_a * &cov_b * &sqrt_a;
        let m = (&m + m.transpose()) * 0.5;
        SymmetricEigen::new(m)
            .eigenvalues
            .iter()
            .map(|&l| l.max(0.0).sqrt())
            .sum()
    };
    let diff = mu_a - mu_b;
    Ok(diff.dot(&diff) + tr_a + tr_b - 2.0 * tr_sqrt)
}

/// Column means and the centred data matrix (n × D).
fn centred(rows: &[Vec<f64>], which: &str) -> Result<(DVector<f64>, DMatrix<f64>)> {
    let n = rows.len();
    if n < 2 {
        return Err(Error::TooShort {
            what: format!("Fréchet distance, {which}"),
            frames: n,
            needed: 2,
        });
    }
    let d = rows[0].len();
    if rows.iter().any(|r| r.len() != d) {
        return Err(Error::Shape(format!(
            "Fréchet distance, {which}: rows of different lengths"
        )));
    }
    let x = DMatrix::from_fn(n, d, |i, j| rows[i][j]);
    let mu = DVector::from_fn(d, |j, _| x.column(j).mean());
    Ok((mu.clone(), DMatrix::from_fn(n, d, |i, j| x[(i, j)] - mu[j])))
}

fn psd_sqrt(m: &DMatrix<f64>) -> DMatrix<f64> {
    let eig = SymmetricEigen::new(m.clone());
    let s = eig.eigenvalues.map(|l| l.max(0.0).sqrt());
    &eig.eigenvectors * DMatrix::from_diagonal(&s) * eig.eigenvectors.transpose()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(n: usize, d: usize, seed: u64) -> Vec<Vec<f64>> {
        let mut r = SplitMix64::new(seed);
        (0..n)
            .map(|_| (0..d).map(|_| r.next_f64() * 2.0 - 1.0).collect())
            .collect()
    }

    #[test]
    fn frechet_of_identical_sets_is_zero() {
        let a = cloud(50, 4, 1);
        assert!(frechet_distance(&a, &a).unwrap().abs() < 1e-10);
    }

    #[test]
    fn frechet_of_shifted_sets_is_the_squared_shift() {
        let a = cloud(40, 3, 2);
        let shift = [1.0, -2.0, 0.5];
        let b: Vec<Vec<f64>> = a
            .iter()
            .map(|r| r.iter().zip(shift).map(|(x, s)| x + s).collect())
            .collect();
        let fd = frechet_distance(&a, &b).unwrap();
        assert!((fd - 5.25).abs() < 1e-10, "{fd}");
    }

    #[test]
    fn sample_space_and_eigen_paths_agree() {
        // 6 and 7 samples in 5 dimensions use the eigen path; the same data padded with 4 constant
        // dimensions (9 > 6) takes the sample-space path and must give the same distance.
        let a = cloud(6, 5, 3);
        let b: Vec<Vec<f64>> = cloud(7, 5, 4)
            .into_iter()
            .map(|r| r.iter().map(|v| 2.0 * v + 0.3).collect())
            .collect();
        let pad = |s: &[Vec<f64>]| {
            s.iter()
                .map(|r| [r.clone(), vec![1.0; 4]].concat())
                .collect::<Vec<_>>()
        };
        let eigen = frechet_distance(&a, &b).unwrap();
        let sample = frechet_distance(&pad(&a), &pad(&b)).unwrap();
        assert!((eigen - sample).abs() < 1e-10, "{eigen} vs {sample}");
        assert!(frechet_distance(&pad(&a), &pad(&a)).unwrap().abs() < 1e-12);
    }

    #[test]
    fn frechet_of_one_dimensional_gaussians() {
        // d² = (μ1 − μ2)² + σ1² + σ2² − 2σ1σ2 = (μ1 − μ2)² + (σ1 − σ2)²
        let a = vec![vec![0.0], vec![2.0]]; // mean 1, var 2
        let b = vec![vec![0.0], vec![4.0], vec![8.0]]; // mean 4, var 16
        let fd = frechet_distance(&a, &b).unwrap();
        let want = 9.0 + (2f64.sqrt() - 4.0).powi(2);
        assert!((fd - want).abs() < 1e-12, "{fd} vs {want}");
    }

    #[test]
    fn windows_follow_the_reference_range() {
        let m = Motion::new(20.0, 1, (0..61).map(|t| [t as f64, 0.0, 0.0]).collect()).unwrap();
        // range(0, 61 − 30, 15) = 0, 15, 30
        let w = make_windows(&m, 30, 15, &[0.0; 3], &[1.0; 3]);
        assert_eq!(w.len(), 3);
        assert_eq!(w[2][0], 30.0);
        let exact = Motion::new(20.0, 1, vec![[0.0; 3]; 30]).unwrap();
        assert!(make_windows(&exact, 30, 15, &[0.0; 3], &[1.0; 3]).is_empty());
    }

    fn wavy(frames: usize, phase: f64) -> Motion {
        let data = (0..frames)
            .flat_map(|t| {
                let x = t as f64 * 0.2 + phase;
                [
                    [0.0, 100.0, 0.0],
                    [10.0 * x.sin(), 100.0 + 5.0 * x.cos(), 3.0 * (2.0 * x).sin()],
                ]
            })
            .collect();
        Motion::new(20.0, 2, data).unwrap()
    }

    #[test]
    fn training_runs_saves_loads_and_scores_identical_sets_near_zero() {
        let motions: Vec<Motion> = (0..3).map(|i| wavy(80, i as f64)).collect();
        let config = FgdConfig {
            epochs: 2,
            batch_size: 4,
            ..FgdConfig::default()
        };
        let mut losses = Vec::new();
        let model = FgdModel::train(
            &motions,
            vec!["Hips".into(), "Hand".into()],
            "3 synthetic".into(),
            &config,
            |_, l| losses.push(l),
        )
        .unwrap();
        assert_eq!(losses.len(), 2);
        assert!(
            losses.iter().all(|l| l.is_finite() && *l > 0.0),
            "{losses:?}"
        );
        let bytes = model.to_bytes().unwrap();
        let back = FgdModel::from_bytes(&bytes, Path::new("m.safetensors")).unwrap();
        assert_eq!(back.joints(), ["Hips", "Hand"]);
        assert_eq!(
            (back.n_frames(), back.fps(), back.training_data()),
            (30, 20.0, "3 synthetic")
        );
        let same = back.score(&motions, &motions).unwrap();
        assert!(same.latent.abs() < 1e-6, "{same:?}");
        assert!(same.raw.unwrap().abs() < 1e-6, "{same:?}");
        // The embedding is the same before and after the round trip.
        let w = model.windows(&motions[0]).unwrap();
        assert_eq!(model.embed(&w).unwrap(), back.embed(&w).unwrap());
        let still: Vec<Motion> = (0..3)
            .map(|_| Motion::new(20.0, 2, vec![[0.0, 100.0, 0.0]; 160]).unwrap())
            .collect();
        let other = back.score(&motions, &still).unwrap();
        assert!(other.latent > same.latent + 1e-3, "{other:?}");
    }

    #[test]
    fn a_file_that_is_not_a_model_is_refused_with_its_name() {
        let err = FgdModel::from_bytes(b"nonsense", Path::new("x.safetensors")).unwrap_err();
        assert!(
            err.to_string()
                .starts_with("x.safetensors: not a safetensors file"),
            "{err}"
        );
    }
}
