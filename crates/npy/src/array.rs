//! Whole float arrays in `.npy` files, as the original pipeline reads and writes them (row-major,
//! little endian, float64; float32 is widened and Fortran order is reordered on reading).

use std::fs::File;
use std::io::{self, BufReader, Write};
use std::path::{Path, PathBuf};

use npyz::WriterBuilder;

/// A dense row-major float64 array with its shape.
#[derive(Debug, Clone, PartialEq)]
pub struct Array {
    /// Dimensions, outermost first.
    pub shape: Vec<usize>,
    /// `shape.iter().product()` values in C order.
    pub data: Vec<f64>,
}

/// Why [`read`] could not read an array; every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be opened.
    #[error("{}: cannot open", path.display())]
    Open { path: PathBuf, source: io::Error },
    /// The header is not a `.npy` header (or declares more than the file holds).
    #[error("{}: not a valid .npy file", path.display())]
    Header { path: PathBuf, source: io::Error },
    /// The values are not floats.
    #[error("{}: expected a float64 or float32 array, found dtype {dtype}", path.display())]
    Dtype { path: PathBuf, dtype: String },
    /// The values could not be read.
    #[error("{}: cannot read the array data", path.display())]
    Data { path: PathBuf, source: io::Error },
}

/// Why [`floats`] could not give an array's values.
#[derive(Debug, thiserror::Error)]
pub enum FloatsError {
    /// The values are not floats.
    #[error("expected a float64 or float32 array, found dtype {0}")]
    Dtype(String),
    /// The values could not be read.
    #[error("cannot read the array data: {0}")]
    Data(io::Error),
}

/// The values of an opened array (of [`crate::open`] or [`crate::npz_member`]) as float64, in
/// the order the file stores them: float64 as it is, float32 widened, any other dtype refused.
/// The one home of that dtype rule for every reader of float arrays.
pub fn floats<R: io::Read>(npy: npyz::NpyFile<R>) -> Result<Vec<f64>, FloatsError> {
    // npyz spells plain dtypes as Python literals ('<f8'); compare the bare type string.
    match npy.dtype().descr().trim_matches('\'') {
        "<f8" => npy.into_vec::<f64>(),
        "<f4" => npy
            .into_vec::<f32>()
            .map(|v| v.into_iter().map(f64::from).collect()),
        other => return Err(FloatsError::Dtype(other.to_string())),
    }
    .map_err(FloatsError::Data)
}

/// Read a `.npy` file holding float64 or float32 values (float32 is widened).
pub fn read(path: &Path) -> Result<Array, ReadError> {
    let file = File::open(path).map_err(|source| ReadError::Open {
        path: path.to_path_buf(),
        source,
    })?;
    let len = file.metadata().map(|m| m.len()).unwrap_or(u64::MAX);
    let npy = crate::open(BufReader::new(file), len).map_err(|source| ReadError::Header {
        path: path.to_path_buf(),
        source,
    })?;
    let fortran = npy.order() == npyz::Order::Fortran;
    let shape: Vec<usize> = npy.shape().iter().map(|&d| d as usize).collect();
    let data = floats(npy).map_err(|e| match e {
        FloatsError::Dtype(dtype) => ReadError::Dtype {
            path: path.to_path_buf(),
            dtype,
        },
        FloatsError::Data(source) => ReadError::Data {
            path: path.to_path_buf(),
            source,
        },
    })?;
    let data = if fortran {
        fortran_to_c(&shape, &data)
    } else {
        data
    };
    Ok(Array { shape, data })
}

/// Reorder a Fortran-ordered (column-major) array into C order (what `np.save` writes for a
/// transposed array).
fn fortran_to_c(shape: &[usize], data: &[f64]) -> Vec<f64> {
    let mut strides = vec![1usize; shape.len()];
    for k in 1..shape.len() {
        strides[k] = strides[k - 1] * shape[k - 1];
    }
    let mut index = vec![0usize; shape.len()];
    let mut out = Vec::with_capacity(data.len());
    for _ in 0..data.len() {
        out.push(
            data[index
                .iter()
                .zip(&strides)
                .map(|(i, s)| i * s)
                .sum::<usize>()],
        );
        for k in (0..shape.len()).rev() {
            index[k] += 1;
            if index[k] < shape[k] {
                break;
            }
            index[k] = 0;
        }
    }
    out
}

/// Serialise a float64 array in `.npy` format into any writer.
pub fn write_to<W: Write>(w: &mut W, shape: &[usize], data: &[f64]) -> io::Result<()> {
    write_pieces_to(w, shape, |put| put(data))
}

/// [`write_to`] for values that come in pieces (an array too large to hold): `fill` hands them,
/// in C order, to the function it is given; together they must make up `shape` exactly.
pub fn write_pieces_to<W: Write>(
    w: &mut W,
    shape: &[usize],
    fill: impl FnOnce(&mut dyn FnMut(&[f64]) -> io::Result<()>) -> io::Result<()>,
) -> io::Result<()> {
    let shape64: Vec<u64> = shape.iter().map(|&d| d as u64).collect();
    let mut writer = npyz::WriteOptions::new()
        .default_dtype()
        .shape(&shape64)
        .writer(w)
        .begin_nd()?;
    let want: usize = shape.iter().product();
    let mut count = 0usize;
    fill(&mut |piece| {
        count += piece.len();
        if count > want {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("shape {shape:?} holds {want} values, given more"),
            ));
        }
        writer.extend(piece.iter().copied())
    })?;
    if count != want {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("shape {shape:?} holds {want} values, given {count}"),
        ));
    }
    writer.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn float64_arrays_round_trip_bit_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.npy");
        let data = vec![0.1, -0.0, 1e-300, f64::MAX, 3.0, 4.5];
        let mut bytes = Vec::new();
        write_to(&mut bytes, &[2, 3], &data).unwrap();
        std::fs::write(&p, bytes).unwrap();
        let a = read(&p).unwrap();
        assert_eq!(a.shape, vec![2, 3]);
        assert_eq!(
            a.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            data.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
    }

    #[test]
    fn an_array_written_in_pieces_is_the_array_written_whole() {
        let data: Vec<f64> = (0..60).map(|i| f64::from(i) * 0.3 - 4.0).collect();
        let mut whole = Vec::new();
        write_to(&mut whole, &[4, 3, 5], &data).unwrap();
        let mut pieces = Vec::new();
        write_pieces_to(&mut pieces, &[4, 3, 5], |put| {
            data.chunks(7).try_for_each(put)
        })
        .unwrap();
        assert_eq!(pieces, whole);
        // too few and too many values are refused
        for n in [59, 61] {
            let values = vec![0.0; n];
            let e = write_pieces_to(&mut Vec::new(), &[4, 3, 5], |put| put(&values)).unwrap_err();
            assert_eq!(e.kind(), io::ErrorKind::InvalidInput, "{n}: {e}");
        }
    }

    #[test]
    fn fortran_ordered_arrays_are_read_in_c_order() {
        // np.save(p, np.arange(6.).reshape(2, 3).T) — F-contiguous, shape (3, 2), C order [0,3,1,4,2,5]
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.npy");
        let header = "{'descr': '<f8', 'fortran_order': True, 'shape': (3, 2), }";
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        let pad = 64 - (10 + header.len() + 1) % 64;
        let full = format!("{header}{}\n", " ".repeat(pad));
        bytes.extend_from_slice(&(full.len() as u16).to_le_bytes());
        bytes.extend_from_slice(full.as_bytes());
        for v in [0.0f64, 1.0, 2.0, 3.0, 4.0, 5.0] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        std::fs::write(&p, bytes).unwrap();
        let a = read(&p).unwrap();
        assert_eq!(a.shape, vec![3, 2]);
        assert_eq!(a.data, vec![0.0, 3.0, 1.0, 4.0, 2.0, 5.0]);
    }

    #[test]
    fn a_non_npy_file_is_rejected_with_its_name() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.npy");
        std::fs::write(&p, b"hello").unwrap();
        let err = read(&p).unwrap_err();
        assert!(err.to_string().contains("x.npy"), "{err}");
    }
}
