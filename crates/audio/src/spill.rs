//! Rows of numbers that a long recording makes too many of to hold: kept in memory while they
//! are few, moved to an anonymous temporary file once they pass a limit, and read back in order
//! as often as needed. What `generate` and `features` keep of an hour of audio (its 20-fps
//! features, the speech analysis's levels) so goes to the disk, and their memory stays the same
//! for any length.
//!
//! ```
//! let mut rows = audio::Spill::with_limit(2, 0); // every row to the file
//! rows.push(&[1.0, 2.0])?;
//! rows.push(&[3.0, 4.0])?;
//! let mut sum = 0.0;
//! rows.read_rows(|row| sum += row[0] * row[1])?;
//! assert_eq!((rows.rows(), sum), (2, 14.0));
//! # Ok::<(), std::io::Error>(())
//! ```

use std::fs::File;
use std::io::{self, BufWriter, Read, Seek, SeekFrom, Write};

/// Values held in memory before the rows go to a temporary file: 2 MB (ten minutes of 20-fps
/// features, a quarter of an hour of the speech analysis).
pub const SPILL_LIMIT_VALUES: usize = 1 << 18;

/// Rows read back at a time from the file.
const READ_ROWS: usize = 4096;

/// Rows of `width` `f64`s, in memory up to a limit and in an anonymous temporary file beyond it
/// (removed by the system when the spill is dropped, whatever happens to the process). Values
/// come back with the bits they went in with.
#[derive(Debug)]
pub struct Spill {
    width: usize,
    rows: usize,
    limit: usize,
    memory: Vec<f64>,
    file: Option<BufWriter<File>>,
}

impl Spill {
    /// Rows of `width` values, to a temporary file beyond [`SPILL_LIMIT_VALUES`] values.
    pub fn new(width: usize) -> Spill {
        Spill::with_limit(width, SPILL_LIMIT_VALUES)
    }

    /// Rows of `width` values, to a temporary file beyond `limit` values (0: every row).
    pub fn with_limit(width: usize, limit: usize) -> Spill {
        assert!(width > 0, "a spill's rows hold at least one value");
        Spill {
            width,
            rows: 0,
            limit,
            memory: Vec::new(),
            file: None,
        }
    }

    /// Values per row.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Rows pushed so far.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Values kept in memory before the rows go to a temporary file.
    pub fn limit(&self) -> usize {
        self.limit
    }

    /// Whether the rows have gone to a temporary file.
    pub fn on_disk(&self) -> bool {
        self.file.is_some()
    }

    /// Append whole rows (`values.len()` a multiple of the width). The error of a full or
    /// unwritable temporary directory names it.
    pub fn push(&mut self, values: &[f64]) -> io::Result<()> {
        assert_eq!(values.len() % self.width, 0, "whole rows");
        if self.file.is_none() && self.memory.len() + values.len() > self.limit {
            let file = tempfile::tempfile().map_err(in_temp_dir)?;
            let mut file = BufWriter::with_capacity(1 << 16, file);
            file.write_all(bytemuck::cast_slice(&self.memory))
                .map_err(in_temp_dir)?;
            self.memory = Vec::new();
            self.file = Some(file);
        }
        match &mut self.file {
            Some(file) => file
                .write_all(bytemuck::cast_slice(values))
                .map_err(in_temp_dir)?,
            None => self.memory.extend_from_slice(values),
        }
        self.rows += values.len() / self.width;
        Ok(())
    }

    /// Every row in order, in blocks of whole rows (`f` sees each block as one slice); as many
    /// passes as wanted.
    pub fn for_each_block<E: From<io::Error>>(
        &mut self,
        mut f: impl FnMut(&[f64]) -> Result<(), E>,
    ) -> Result<(), E> {
        let Some(file) = &mut self.file else {
            for block in self.memory.chunks(READ_ROWS * self.width) {
                f(block)?;
            }
            return Ok(());
        };
        file.flush().map_err(in_temp_dir)?;
        let file = file.get_mut();
        file.seek(SeekFrom::Start(0)).map_err(in_temp_dir)?;
        let mut buf = vec![0.0f64; READ_ROWS * self.width];
        let mut left = self.rows;
        while left > 0 {
            let n = left.min(READ_ROWS) * self.width;
            file.read_exact(bytemuck::cast_slice_mut(&mut buf[..n]))
                .map_err(in_temp_dir)?;
            f(&buf[..n])?;
            left -= n / self.width;
        }
        // the next rows are appended after the last
        file.seek(SeekFrom::End(0)).map_err(in_temp_dir)?;
        Ok(())
    }

    /// Every row in order, one at a time.
    pub fn for_each_row<E: From<io::Error>>(
        &mut self,
        mut f: impl FnMut(&[f64]) -> Result<(), E>,
    ) -> Result<(), E> {
        let width = self.width;
        self.for_each_block(|block| block.chunks_exact(width).try_for_each(&mut f))
    }

    /// Every row in order, one at a time, to a function that cannot fail.
    pub fn read_rows(&mut self, mut f: impl FnMut(&[f64])) -> io::Result<()> {
        self.for_each_row(|row| {
            f(row);
            Ok::<(), io::Error>(())
        })
    }

    /// Every row in a vector (for the few that are wanted whole).
    pub fn to_vec(&mut self) -> io::Result<Vec<f64>> {
        let mut out = Vec::with_capacity(self.rows * self.width);
        self.for_each_block(|block| {
            out.extend_from_slice(block);
            Ok::<(), io::Error>(())
        })?;
        Ok(out)
    }
}

/// An I/O error of the temporary file, with the directory it is in.
fn in_temp_dir(e: io::Error) -> io::Error {
    io::Error::new(
        e.kind(),
        format!(
            "a temporary file in {} (set TMPDIR to use another directory): {e}",
            std::env::temp_dir().display()
        ),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows_of(spill: &mut Spill) -> Vec<u64> {
        let mut out = Vec::new();
        spill
            .for_each_row(|row| {
                out.extend(row.iter().map(|v| v.to_bits()));
                Ok::<(), io::Error>(())
            })
            .unwrap();
        out
    }

    #[test]
    fn rows_come_back_bit_exactly_in_memory_and_from_the_file() {
        let values: Vec<f64> = (0..30_000)
            .map(|i| match i % 5 {
                0 => -0.0,
                1 => f64::MIN_POSITIVE / 3.0,
                2 => f64::NAN,
                _ => (i as f64).sin() * 1e10,
            })
            .collect();
        let want: Vec<u64> = values.iter().map(|v| v.to_bits()).collect();
        // all in memory, moved to the file in the middle, all to the file
        for limit in [usize::MAX, 9_999, 0] {
            let mut spill = Spill::with_limit(3, limit);
            for piece in values.chunks(3 * 7) {
                spill.push(piece).unwrap();
            }
            assert_eq!(spill.rows(), 10_000);
            assert_eq!(spill.on_disk(), limit < values.len());
            assert_eq!(rows_of(&mut spill), want, "limit {limit}");
            // a second pass reads the same, and rows pushed after a pass follow the others
            assert_eq!(rows_of(&mut spill), want, "limit {limit}, second pass");
            spill.push(&[1.0, 2.0, 3.0]).unwrap();
            let got = spill.to_vec().unwrap();
            assert_eq!(got.len(), values.len() + 3);
            assert_eq!(got[values.len()..], [1.0, 2.0, 3.0]);
        }
    }

    #[test]
    fn a_pass_stops_at_the_first_error() {
        let mut spill = Spill::with_limit(1, 0);
        spill.push(&vec![1.0; 3 * READ_ROWS]).unwrap();
        let mut blocks = 0;
        let r = spill.for_each_block(|_| {
            blocks += 1;
            Err(io::Error::other("stop"))
        });
        assert_eq!((r.unwrap_err().to_string(), blocks), ("stop".into(), 1));
    }
}
