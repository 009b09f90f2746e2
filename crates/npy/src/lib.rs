//! Opening `.npy` arrays (alone or as `.npz` members) with npyz, after checking that the header
//! length they declare fits in the bytes they hold: npyz allocates the declared header length
//! before reading it, so a 1-kB file declaring a 3.6-GB header made it allocate 3.6 GB (found by
//! fuzzing). Every reader of the project's `.npy` / `.npz` files opens them here; [`floats`] reads
//! an opened array's values as float64, [`read`] and [`write_to`] handle whole float arrays.

use std::io::{self, Chain, Cursor, Read, Seek};

mod array;

pub use array::{Array, FloatsError, ReadError, floats, read, write_pieces_to, write_to};

/// An array opened by [`open`] or [`npz_member`].
pub type Npy<R> = npyz::NpyFile<Chain<Cursor<Vec<u8>>, R>>;

/// Open the `.npy` array that `reader` holds (`len` bytes).
pub fn open<R: Read>(mut reader: R, len: u64) -> io::Result<Npy<R>> {
    // Magic (6), version (2), header length (2 for version 1, 4 for versions 2 and 3).
    let mut head = Vec::with_capacity(12);
    (&mut reader).take(12).read_to_end(&mut head)?;
    if head.len() >= 10 && head.starts_with(b"\x93NUMPY") {
        let (prefix, declared) = if head[6] == 1 {
            (10u64, u64::from(u16::from_le_bytes([head[8], head[9]])))
        } else if head.len() >= 12 {
            (
                12,
                u64::from(u32::from_le_bytes([head[8], head[9], head[10], head[11]])),
            )
        } else {
            (12, u64::MAX)
        };
        if prefix.saturating_add(declared) > len {
            return Err(io::Error::new(
                io::ErrorKind::InvalidData,
                format!(
                    "the .npy header declares {declared} bytes, more than the {len} bytes of the array"
                ),
            ));
        }
    }
    npyz::NpyFile::new(Cursor::new(head).chain(reader))
}

/// The array `name` (without `.npy`) of an `.npz` archive, opened as [`open`]; `None` if absent.
pub fn npz_member<'a, R: Read + Seek>(
    npz: &'a mut npyz::npz::NpzArchive<R>,
    name: &str,
) -> io::Result<Option<Npy<npyz::zip::read::ZipFile<'a>>>> {
    let file = match npz.zip_archive().by_name(&format!("{name}.npy")) {
        Ok(f) => f,
        Err(npyz::zip::result::ZipError::FileNotFound) => return Ok(None),
        Err(e) => return Err(io::Error::new(io::ErrorKind::InvalidData, e.to_string())),
    };
    let len = file.size();
    open(file, len).map(Some)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn npy(header: &str, data: &[u8]) -> Vec<u8> {
        let mut h = header.to_string();
        while !(10 + h.len() + 1).is_multiple_of(64) {
            h.push(' ');
        }
        h.push('\n');
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        b.extend_from_slice(&(h.len() as u16).to_le_bytes());
        b.extend_from_slice(h.as_bytes());
        b.extend_from_slice(data);
        b
    }

    /// float64 as it is, float32 widened exactly, integers refused with their dtype.
    #[test]
    fn floats_reads_float64_and_float32_and_refuses_other_dtypes() {
        let f8: Vec<u8> = [0.1f64, -3.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let f4: Vec<u8> = [0.1f32, -3.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let i8: Vec<u8> = [1i64, 2].iter().flat_map(|v| v.to_le_bytes()).collect();
        let array = |descr: &str, data: &[u8]| {
            npy(
                &format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': (2,), }}"),
                data,
            )
        };
        let read = |b: Vec<u8>| floats(open(Cursor::new(&b), b.len() as u64).unwrap());
        assert_eq!(read(array("<f8", &f8)).unwrap(), vec![0.1, -3.0]);
        assert_eq!(
            read(array("<f4", &f4)).unwrap(),
            vec![f64::from(0.1f32), -3.0]
        );
        let err = read(array("<i8", &i8)).unwrap_err();
        assert!(matches!(&err, FloatsError::Dtype(d) if d == "<i8"), "{err}");
    }

    #[test]
    fn a_valid_array_reads_and_an_oversized_header_is_refused() {
        let data: Vec<u8> = [1.5f64, -2.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let b = npy(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (2,), }",
            &data,
        );
        let arr = open(Cursor::new(&b), b.len() as u64).unwrap();
        assert_eq!(arr.into_vec::<f64>().unwrap(), vec![1.5, -2.0]);
        // Version 2 with a header length of 3.6 GB in 40 bytes.
        let mut big = b"\x93NUMPY\x02\x00".to_vec();
        big.extend_from_slice(&0xd8c4_7a8au32.to_le_bytes());
        big.extend_from_slice(&[b' '; 28]);
        let Err(err) = open(Cursor::new(&big), big.len() as u64) else {
            panic!("an oversized header was accepted")
        };
        assert!(
            err.to_string().contains("declares 3636755082 bytes"),
            "{err}"
        );
    }
}
