//! Motion normalisation (spec §5): max-abs and mean statistics over the training frames,
//! Y_norm = (Y − mean_pose) / (max_val + 1e-8), stored as `.npz` with keys `max_val`, `mean_pose`.

use std::io::{Read, Seek, Write};
use std::path::Path;

use crate::error::Error;

/// The epsilon added to `max_val` in both directions.
pub const NORM_EPS: f64 = 1e-8;

/// Per-feature statistics of FineMotion's `mean_pose.npz`.
#[derive(Debug, Clone, PartialEq)]
pub struct Normalisation {
    /// max |Y| over all frames (of the raw values, not of the centred ones).
    pub max_val: Vec<f64>,
    /// mean(Y) over all frames.
    pub mean_pose: Vec<f64>,
}

impl Normalisation {
    /// Statistics over all frames of several row-major arrays of `dim` columns, concatenated in
    /// the given order (the mean sums frame by frame, as numpy's `mean(axis=0)`).
    pub fn fit(arrays: &[&[f64]], dim: usize) -> Result<Normalisation, Error> {
        if dim == 0 {
            return Err(Error::Shape(
                "normalisation needs at least one column".into(),
            ));
        }
        let mut max_val = vec![0.0f64; dim];
        let mut sum = vec![0.0f64; dim];
        let mut n = 0usize;
        for (k, a) in arrays.iter().enumerate() {
            if !a.len().is_multiple_of(dim) {
                return Err(Error::Shape(format!(
                    "array {k}: {} values are not rows of {dim} columns",
                    a.len()
                )));
            }
            if let Some(i) = a.iter().position(|v| !v.is_finite()) {
                return Err(Error::Shape(format!(
                    "array {k}: frame {} column {} is not finite",
                    i / dim,
                    i % dim
                )));
            }
            for row in a.chunks_exact(dim) {
                for c in 0..dim {
                    max_val[c] = max_val[c].max(row[c].abs());
                    sum[c] += row[c];
                }
                n += 1;
            }
        }
        if n == 0 {
            return Err(Error::Shape(
                "normalisation needs at least one frame".into(),
            ));
        }
        let mean_pose = sum.iter().map(|s| s / n as f64).collect();
        Ok(Normalisation { max_val, mean_pose })
    }

    /// Number of columns.
    pub fn dim(&self) -> usize {
        self.mean_pose.len()
    }

    fn check(&self, data: &[f64]) -> Result<(), Error> {
        if self.max_val.len() != self.mean_pose.len() {
            return Err(Error::Shape(format!(
                "max_val has {} values but mean_pose {}",
                self.max_val.len(),
                self.mean_pose.len()
            )));
        }
        if self.dim() == 0 || !data.len().is_multiple_of(self.dim()) {
            return Err(Error::Shape(format!(
                "{} values are not rows of the {} columns of the statistics",
                data.len(),
                self.dim()
            )));
        }
        Ok(())
    }

    /// (Y − mean_pose) / (max_val + 1e-8), row by row, in place.
    pub fn normalise(&self, data: &mut [f64]) -> Result<(), Error> {
        self.check(data)?;
        for row in data.chunks_exact_mut(self.dim()) {
            for (c, v) in row.iter_mut().enumerate() {
                *v = (*v - self.mean_pose[c]) / (self.max_val[c] + NORM_EPS);
            }
        }
        Ok(())
    }

    /// Y_norm · (max_val + 1e-8) + mean_pose, row by row, in place (spec §5 `denormalize`).
    pub fn denormalise(&self, data: &mut [f64]) -> Result<(), Error> {
        self.check(data)?;
        for row in data.chunks_exact_mut(self.dim()) {
            for (c, v) in row.iter_mut().enumerate() {
                *v = *v * (self.max_val[c] + NORM_EPS) + self.mean_pose[c];
            }
        }
        Ok(())
    }

    /// Read `max_val` and `mean_pose` from an `.npz` file (as numpy's `savez` writes it).
    pub fn read_npz(path: impl AsRef<Path>) -> Result<Normalisation, Error> {
        let path = path.as_ref();
        let file = std::fs::File::open(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Normalisation::from_npz_reader(std::io::BufReader::new(file)).map_err(|message| {
            Error::Npz {
                path: path.to_path_buf(),
                message,
            }
        })
    }

    /// Read from any seekable stream; the error says which key is missing or malformed.
    pub fn from_npz_reader<R: Read + Seek>(reader: R) -> Result<Normalisation, String> {
        let mut npz =
            npyz::npz::NpzArchive::new(reader).map_err(|e| format!("not an .npz archive: {e}"))?;
        let mut get = |key: &str| -> Result<Vec<f64>, String> {
            let arr = npy::npz_member(&mut npz, key)
                .map_err(|e| format!("cannot read {key}: {e}"))?
                .ok_or_else(|| format!("missing key {key} (expected max_val and mean_pose)"))?;
            let shape = arr.shape().to_vec();
            if shape.len() != 1 {
                return Err(format!("{key} has shape {shape:?}, expected a vector"));
            }
            npy::floats(arr).map_err(|e| format!("{key}: {e}"))
        };
        let max_val = get("max_val")?;
        let mean_pose = get("mean_pose")?;
        if max_val.len() != mean_pose.len() {
            return Err(format!(
                "max_val has {} values but mean_pose {}",
                max_val.len(),
                mean_pose.len()
            ));
        }
        Ok(Normalisation { max_val, mean_pose })
    }

    /// Write an uncompressed `.npz` with `max_val` and `mean_pose` (float64 vectors), as numpy's
    /// `savez`.
    pub fn write_npz<W: Write + Seek>(&self, writer: W) -> std::io::Result<()> {
        use npyz::WriterBuilder;
        let mut npz = npyz::npz::NpzWriter::new(writer);
        let options = npyz::zip::write::FileOptions::default()
            .compression_method(npyz::zip::CompressionMethod::Stored);
        for (key, values) in [("max_val", &self.max_val), ("mean_pose", &self.mean_pose)] {
            let mut w = npz
                .array::<f64>(key, options)?
                .default_dtype()
                .shape(&[values.len() as u64])
                .begin_nd()?;
            w.extend(values.iter().copied())?;
            w.finish()?;
        }
        npz.zip_writer().finish()?;
        Ok(())
    }

    /// The `.npz` file as bytes.
    pub fn to_npz_bytes(&self) -> std::io::Result<Vec<u8>> {
        let mut cursor = std::io::Cursor::new(Vec::new());
        self.write_npz(&mut cursor)?;
        Ok(cursor.into_inner())
    }
}
