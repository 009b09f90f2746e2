//! GloVe text files: one token and its vector per line (spec §3.2).

use std::io::BufRead;
use std::path::Path;

use crate::{TextError, VocabKind};

/// The tokens of a GloVe file in line order, and optionally their vectors.
#[derive(Debug, Clone, PartialEq)]
pub struct Glove {
    /// Token of every line, in file order (line i → GloVe index i).
    pub tokens: Vec<String>,
    /// Vector length, taken from the first line.
    pub dim: usize,
    /// Row-major `(tokens.len(), dim)` vectors; empty when the file was read without vectors.
    pub vectors: Vec<f32>,
}

impl Glove {
    /// The initial embedding table of a model with this vocabulary convention, row-major
    /// `(rows, dim)`: for [`VocabKind::Context`] a zero `<PAD>` row and an all-ones `<UNK>` row
    /// come first (spec §3.2). `None` when the file was read without vectors.
    pub fn embedding_init(&self, kind: VocabKind) -> Option<Vec<f32>> {
        if self.vectors.len() != self.tokens.len() * self.dim {
            return None;
        }
        let mut table = Vec::with_capacity(self.vectors.len() + 2 * self.dim);
        if kind == VocabKind::Context {
            table.extend(std::iter::repeat_n(0.0, self.dim));
            table.extend(std::iter::repeat_n(1.0, self.dim));
        }
        table.extend_from_slice(&self.vectors);
        Some(table)
    }
}

/// Reads a GloVe text file; with `with_vectors` false only the tokens are kept (much faster).
pub fn read_glove(path: impl AsRef<Path>, with_vectors: bool) -> Result<Glove, TextError> {
    let path = path.as_ref();
    let file = std::fs::File::open(path).map_err(|source| TextError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let reader = std::io::BufReader::with_capacity(1 << 20, file);
    parse_glove(reader, &path.display().to_string(), with_vectors)
}

/// Parses GloVe text from a reader; `origin` names the source in errors.
///
/// Lines are split the way Python's text-mode file iteration and `str.strip().split()` split them
/// (`\n`, `\r\n` and `\r` end a line; fields are separated by Unicode whitespace), so token i here
/// is token i of the original `Vocab`.
pub fn parse_glove(
    mut reader: impl BufRead,
    origin: &str,
    with_vectors: bool,
) -> Result<Glove, TextError> {
    let mut glove = Glove {
        tokens: Vec::new(),
        dim: 0,
        vectors: Vec::new(),
    };
    let mut buf = Vec::new();
    let mut line_no = 0usize;
    loop {
        buf.clear();
        let n = reader
            .read_until(b'\n', &mut buf)
            .map_err(|e| glove_error(origin, line_no + 1, format!("read failed: {e}")))?;
        if n == 0 {
            break;
        }
        let mut physical: &[u8] = &buf;
        physical = physical.strip_suffix(b"\n").unwrap_or(physical);
        physical = physical.strip_suffix(b"\r").unwrap_or(physical);
        // A lone '\r' also ends a line in Python's universal-newline mode.
        for line in physical.split(|&b| b == b'\r') {
            line_no += 1;
            let line = std::str::from_utf8(line).map_err(|e| {
                glove_error(
                    origin,
                    line_no,
                    format!("not UTF-8 (byte {})", e.valid_up_to()),
                )
            })?;
            add_line(&mut glove, line, line_no, origin, with_vectors)?;
        }
    }
    Ok(glove)
}

fn add_line(
    glove: &mut Glove,
    line: &str,
    line_no: usize,
    origin: &str,
    with_vectors: bool,
) -> Result<(), TextError> {
    let mut fields = line.split(is_py_space).filter(|f| !f.is_empty());
    let Some(token) = fields.next() else {
        // spec §3.2: the original indexes arr[0] and would crash on a blank line.
        return Err(glove_error(
            origin,
            line_no,
            "blank line, expected a token and its vector".into(),
        ));
    };
    let first = glove.tokens.is_empty();
    glove.tokens.push(token.to_string());
    if !with_vectors {
        if first {
            glove.dim = fields.count();
        }
        return Ok(());
    }
    let before = glove.vectors.len();
    for field in fields {
        // Python parses each value as a double; torch then rounds it to f32.
        let value: f64 = fast_float2::parse(field).map_err(|_| {
            glove_error(
                origin,
                line_no,
                format!("{field:?} is not a number (token {token:?})"),
            )
        })?;
        glove.vectors.push(value as f32);
    }
    let dim = glove.vectors.len() - before;
    if first {
        glove.dim = dim;
    } else if dim != glove.dim {
        return Err(glove_error(
            origin,
            line_no,
            format!(
                "token {token:?} has {dim} values, the first line has {}",
                glove.dim
            ),
        ));
    }
    Ok(())
}

/// Python's `str.isspace`: Unicode White_Space plus the ASCII separators U+001C–U+001F.
fn is_py_space(c: char) -> bool {
    c.is_whitespace() || ('\u{1c}'..='\u{1f}').contains(&c)
}

fn glove_error(origin: &str, line: usize, what: String) -> TextError {
    TextError::Glove {
        origin: origin.to_string(),
        line,
        what,
    }
}
