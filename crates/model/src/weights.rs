//! Reading weights: safetensors with the original state_dict names, PyTorch-Lightning `.ckpt`
//! files (zip pickle, tensors under `state_dict`), `mean_pose.npz`; and checking a tensor set
//! against exactly the tensors a model asks for.

use std::collections::{HashMap, HashSet};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use candle_core::{DType, Device, Shape, Tensor};
use candle_nn::VarBuilder;
use candle_nn::var_builder::SimpleBackend;

use crate::error::{ModelError, Result, TensorProblem};

/// A named set of tensors read from one file.
#[derive(Debug, Clone)]
pub struct Weights {
    /// Where they were read from (for error messages).
    pub path: PathBuf,
    /// Tensors by state_dict name.
    pub tensors: HashMap<String, Tensor>,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ModelError + '_ {
    move |source| ModelError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn format_err(path: &Path, message: impl Into<String>) -> ModelError {
    ModelError::Format {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// What the first bytes of a weights file say it is.
enum FileFormat {
    SafeTensors,
    ZipPickle,
    LegacyPickle,
}

fn sniff(path: &Path) -> Result<FileFormat> {
    let mut head = [0u8; 9];
    let mut f = std::fs::File::open(path).map_err(io_err(path))?;
    let n = f.read(&mut head).map_err(io_err(path))?;
    if n >= 4 && &head[..4] == b"PK\x03\x04" {
        return Ok(FileFormat::ZipPickle);
    }
    // torch < 1.6 wrote a bare pickle stream (protocol 2 opcode 0x80 0x02 …)
    if n >= 2 && head[0] == 0x80 && head[1] <= 5 {
        return Ok(FileFormat::LegacyPickle);
    }
    if n == 9 && head[8] == b'{' {
        return Ok(FileFormat::SafeTensors);
    }
    Err(format_err(
        path,
        "not a safetensors file nor a PyTorch (zip) checkpoint",
    ))
}

impl Weights {
    /// Read a `.safetensors` file or a PyTorch checkpoint (the `state_dict` entry of a Lightning
    /// checkpoint, or a bare state dict), telling the formats apart by their first bytes.
    pub fn load(path: &Path) -> Result<Self> {
        let tensors = match sniff(path)? {
            FileFormat::SafeTensors => candle_core::safetensors::load(path, &Device::Cpu)
                .map_err(|e| format_err(path, format!("cannot read safetensors: {e}")))?,
            FileFormat::ZipPickle => {
                // Globals, declared lengths and tensor sizes are checked before candle reads
                // anything (crate::torch_zip).
                let file_len = std::fs::metadata(path).map_err(io_err(path))?.len();
                crate::torch_zip::check(path, file_len)?;
                // The pickle is parsed once: the tensor list, checked, then each tensor read.
                let read = |e: candle_core::Error| {
                    format_err(path, format!("cannot read the PyTorch checkpoint: {e}"))
                };
                let pth = candle_core::pickle::PthTensors::new(path, Some("state_dict"))
                    .or_else(|_| candle_core::pickle::PthTensors::new(path, None))
                    .map_err(read)?;
                crate::torch_zip::check_tensor_sizes(path, pth.tensor_infos().values())?;
                let mut tensors = HashMap::new();
                for name in pth.tensor_infos().keys() {
                    if let Some(t) = pth.get(name).map_err(read)? {
                        tensors.insert(name.clone(), t);
                    }
                }
                tensors
            }
            FileFormat::LegacyPickle => {
                return Err(ModelError::LegacyCheckpoint {
                    path: path.to_path_buf(),
                });
            }
        };
        if tensors.is_empty() {
            return Err(format_err(path, "the file holds no tensors"));
        }
        Ok(Self {
            path: path.to_path_buf(),
            tensors,
        })
    }

    /// Every tensor's values in f32 (row-major), sorted by name: what two sets of weights are
    /// compared by, value for value.
    pub fn values_by_name(&self) -> Result<Vec<(String, Vec<f32>)>> {
        let mut values = self
            .tensors
            .iter()
            .map(|(name, t)| {
                let v = t
                    .to_dtype(candle_core::DType::F32)
                    .and_then(|t| t.flatten_all()?.to_vec1::<f32>())
                    .map_err(|e| format_err(&self.path, format!("tensor {name}: {e}")))?;
                Ok((name.clone(), v))
            })
            .collect::<Result<Vec<_>>>()?;
        values.sort_by(|a, b| a.0.cmp(&b.0));
        Ok(values)
    }

    /// Whether any tensor name starts with `prefix`.
    pub fn has_prefix(&self, prefix: &str) -> bool {
        self.tensors.keys().any(|k| k.starts_with(prefix))
    }

    /// Remove (and return the names of) every tensor whose name starts with `prefix`.
    pub fn remove_prefix(&mut self, prefix: &str) -> Vec<String> {
        let names: Vec<String> = self
            .tensors
            .keys()
            .filter(|k| k.starts_with(prefix))
            .cloned()
            .collect();
        for n in &names {
            self.tensors.remove(n);
        }
        names
    }
}

/// What a [`CheckedBackend`] saw while a model was built.
#[derive(Default)]
struct Records {
    requested: Mutex<HashSet<String>>,
    problems: Mutex<Vec<TensorProblem>>,
}

/// A [`SimpleBackend`] that serves tensors by name and records every request and every problem
/// (missing or mis-shaped tensors get zeros so that construction can go on and report them all).
struct CheckedBackend {
    tensors: HashMap<String, Tensor>,
    records: Arc<Records>,
}

impl SimpleBackend for CheckedBackend {
    fn get(
        &self,
        s: Shape,
        name: &str,
        _h: candle_nn::Init,
        dtype: DType,
        dev: &Device,
    ) -> candle_core::Result<Tensor> {
        lock(&self.records.requested).insert(name.to_string());
        let expected = s.dims().to_vec();
        match self.tensors.get(name) {
            Some(t) if t.dims() == expected.as_slice() => t.to_dtype(dtype)?.to_device(dev),
            found => {
                let problem = match found {
                    Some(t) => TensorProblem::Shape {
                        name: name.to_string(),
                        expected,
                        found: t.dims().to_vec(),
                    },
                    None => TensorProblem::Missing {
                        name: name.to_string(),
                        expected,
                    },
                };
                lock(&self.records.problems).push(problem);
                Tensor::zeros(s, dtype, dev)
            }
        }
    }

    fn get_unchecked(&self, name: &str, dtype: DType, dev: &Device) -> candle_core::Result<Tensor> {
        lock(&self.records.requested).insert(name.to_string());
        match self.tensors.get(name) {
            Some(t) => t.to_dtype(dtype)?.to_device(dev),
            None => candle_core::bail!("missing tensor `{name}`"),
        }
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.tensors.contains_key(name)
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Build a model with `build` from `weights` (as f32 on `device`), then check that it asked for
/// every tensor of the set (PyTorch's `num_batches_tracked` counters excepted) and that none was
/// missing or mis-shaped. All problems are reported together, sorted by tensor name.
pub fn build_checked<M>(
    weights: &Weights,
    kind: &str,
    device: &Device,
    build: impl FnOnce(VarBuilder) -> candle_core::Result<M>,
) -> Result<M> {
    let records = Arc::new(Records::default());
    let backend = CheckedBackend {
        tensors: weights.tensors.clone(),
        records: records.clone(),
    };
    let vb = VarBuilder::from_backend(Box::new(backend), DType::F32, device.clone());
    let model = build(vb)?;
    let requested = lock(&records.requested);
    let mut problems = lock(&records.problems).clone();
    for (name, t) in &weights.tensors {
        if !requested.contains(name) && !name.ends_with(".num_batches_tracked") {
            problems.push(TensorProblem::Unexpected {
                name: name.clone(),
                found: t.dims().to_vec(),
            });
        }
    }
    if problems.is_empty() {
        return Ok(model);
    }
    problems.sort_by(|a, b| problem_name(a).cmp(problem_name(b)));
    Err(ModelError::Weights {
        path: weights.path.clone(),
        kind: kind.to_string(),
        problems,
    })
}

fn problem_name(p: &TensorProblem) -> &str {
    match p {
        TensorProblem::Missing { name, .. }
        | TensorProblem::Unexpected { name, .. }
        | TensorProblem::Shape { name, .. } => name,
    }
}
