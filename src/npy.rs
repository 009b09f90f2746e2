//! `.npy` arrays of float64 as the original pipeline reads and writes them: the `npy` crate's
//! reader and serialiser, written atomically here.

use std::path::Path;

use anyhow::{Result, bail};

pub use ::npy::{Array, read};
use ::npy::{write_pieces_to, write_to};

use output::{Overwrite, write_atomic};

/// Write float64 values with the given shape to a `.npy` file (atomically, see [`write_atomic`]).
pub fn write(path: &Path, shape: &[usize], data: &[f64], overwrite: Overwrite) -> Result<()> {
    let n: usize = shape.iter().product();
    if n != data.len() {
        bail!(
            "{}: shape {shape:?} needs {n} values, got {}",
            path.display(),
            data.len()
        );
    }
    Ok(write_atomic(path, overwrite, |w| {
        write_to(w, shape, data)?;
        Ok(())
    })?)
}

/// [`write`] for values that come in pieces ([`write_pieces_to`]): `fill` hands them in C order
/// to the function it is given; they must make up `shape` exactly, or nothing is written.
pub fn write_pieces(
    path: &Path,
    shape: &[usize],
    overwrite: Overwrite,
    fill: impl FnOnce(&mut dyn FnMut(&[f64]) -> std::io::Result<()>) -> std::io::Result<()>,
) -> Result<()> {
    Ok(write_atomic(path, overwrite, |w| {
        write_pieces_to(w, shape, fill)?;
        Ok(())
    })?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn float64_arrays_written_atomically_read_back_bit_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.npy");
        let data = vec![0.1, -0.0, 1e-300, f64::MAX, 3.0, 4.5];
        write(&p, &[2, 3], &data, Overwrite::Refuse).unwrap();
        let a = read(&p).unwrap();
        assert_eq!(a.shape, vec![2, 3]);
        assert_eq!(
            a.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            data.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        assert!(write(&p, &[2, 2], &data, Overwrite::Allow).is_err());
    }
}
