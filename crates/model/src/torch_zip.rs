//! What a PyTorch zip checkpoint may hold, checked before its tensors are read.
//!
//! A checkpoint's `data.pkl` is a Python pickle: a small program for a stack machine whose GLOBAL
//! opcodes name Python callables (`module name`) that a Python unpickler imports and calls. The
//! reader here (candle's) never imports or calls anything, but a file that names anything beyond
//! what `torch.save` writes for tensors is not a checkpoint this tool should accept, and its sizes
//! must not make the reader allocate what the file does not hold. So before candle reads it:
//!
//! - every opcode of `data.pkl` is walked (without building any object); every length it declares
//!   must fit in the bytes that follow;
//! - every global it names (GLOBAL, INST, STACK_GLOBAL) must be on [`ALLOWED_GLOBALS`]: the tensor
//!   rebuild functions, the typed storages, `collections.OrderedDict`, and the two plain containers
//!   that PyTorch Lightning stores hyper-parameters in; anything else is an error naming it;
//!   extension-registry opcodes (EXT1/2/4) and computed STACK_GLOBAL names are errors too;
//! - every tensor's bytes (offset + elements × element size) must lie inside its storage entry,
//!   and no entry may be larger than the file (entries are stored uncompressed by `torch.save`;
//!   a compressed entry could expand without bound).

use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

use crate::error::{ModelError, Result};

/// The globals a checkpoint may name, as `(module, name)`.
pub const ALLOWED_GLOBALS: &[(&str, &str)] = &[
    ("collections", "OrderedDict"),
    ("torch._utils", "_rebuild_tensor"),
    ("torch._utils", "_rebuild_tensor_v2"),
    ("torch._utils", "_rebuild_parameter"),
    ("torch._utils", "_rebuild_parameter_with_state"),
    ("torch", "FloatStorage"),
    ("torch", "DoubleStorage"),
    ("torch", "HalfStorage"),
    ("torch", "BFloat16Storage"),
    ("torch", "LongStorage"),
    ("torch", "IntStorage"),
    ("torch", "ShortStorage"),
    ("torch", "CharStorage"),
    ("torch", "ByteStorage"),
    ("torch", "BoolStorage"),
    // Plain attribute containers PyTorch Lightning keeps `hyper_parameters` in.
    ("argparse", "Namespace"),
    ("pytorch_lightning.utilities.parsing", "AttributeDict"),
    ("lightning_fabric.utilities.data", "AttributeDict"),
];

fn err(path: &Path, message: impl Into<String>) -> ModelError {
    ModelError::Format {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

fn open(path: &Path) -> Result<zip::ZipArchive<std::io::BufReader<std::fs::File>>> {
    let file = std::fs::File::open(path).map_err(|source| ModelError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    zip::ZipArchive::new(std::io::BufReader::new(file))
        .map_err(|e| err(path, format!("not a readable zip archive: {e}")))
}

/// Check the zip checkpoint at `path` (see the module documentation). `file_len` is its size.
pub fn check(path: &Path, file_len: u64) -> Result<()> {
    let mut zip = open(path)?;
    let mut sizes: HashMap<String, u64> = HashMap::new();
    let mut pickles = Vec::new();
    for i in 0..zip.len() {
        let entry = zip
            .by_index_raw(i)
            .map_err(|e| err(path, format!("zip entry {i}: {e}")))?;
        let name = entry
            .name()
            .map_err(|e| err(path, format!("zip entry {i}: {e}")))?
            .into_owned();
        if entry.size() > file_len {
            return Err(err(
                path,
                format!(
                    "zip entry `{name}` expands to {} bytes, more than the whole file ({file_len}): not a checkpoint torch.save wrote",
                    entry.size()
                ),
            ));
        }
        if name.ends_with("data.pkl") {
            pickles.push(i);
        }
        sizes.insert(name, entry.size());
    }
    if pickles.is_empty() {
        return Err(err(path, "no data.pkl in the zip archive"));
    }
    for i in pickles {
        let mut entry = zip
            .by_index(i)
            .map_err(|e| err(path, format!("cannot read data.pkl: {e}")))?;
        let name = entry
            .name()
            .map_err(|e| err(path, format!("zip entry {i}: {e}")))?
            .into_owned();
        let mut bytes = Vec::new();
        entry
            .by_ref()
            .take(file_len)
            .read_to_end(&mut bytes)
            .map_err(|e| err(path, format!("cannot read {name}: {e}")))?;
        scan(&bytes).map_err(|m| err(path, format!("{name}: {m}")))?;
    }
    Ok(())
}

/// Every tensor's bytes must lie inside its storage entry of the archive.
pub fn check_tensor_sizes<'a>(
    path: &Path,
    infos: impl IntoIterator<Item = &'a candle_core::pickle::TensorInfo>,
) -> Result<()> {
    let mut zip = open(path)?;
    for info in infos {
        let size = zip
            .by_name(&info.path)
            .map_err(|_| {
                err(
                    path,
                    format!("tensor `{}`: no storage entry `{}`", info.name, info.path),
                )
            })?
            .size();
        let needed = (info.layout.start_offset() as u64)
            .checked_add(info.layout.shape().elem_count() as u64)
            .and_then(|n| n.checked_mul(info.dtype.size_in_bytes() as u64));
        if needed.is_none_or(|n| n > size) {
            return Err(err(
                path,
                format!(
                    "tensor `{}` of shape {:?} needs more bytes than its storage `{}` holds ({size})",
                    info.name,
                    info.layout.dims(),
                    info.path
                ),
            ));
        }
    }
    Ok(())
}

/// How an opcode's argument is laid out.
enum Arg {
    None,
    Fixed(usize),
    /// A little-endian length of this many bytes, then that many bytes.
    Counted(usize),
    /// Newline-terminated text lines.
    Lines(usize),
}

fn arg_of(op: u8) -> Option<Arg> {
    use Arg::*;
    Some(match op {
        b'(' | b'.' | b'0' | b'1' | b'2' | b'N' | b'a' | b'b' | b'd' | b'}' | b'e' | b'l'
        | b']' | b'o' | b's' | b't' | b')' | b'u' | b'R' | b'Q' => None,
        0x81 | 0x85..=0x89 | 0x8f..=0x94 | 0x97 | 0x98 => None,
        b'K' | b'h' | b'q' | 0x80 | 0x82 => Fixed(1),
        b'M' | 0x83 => Fixed(2),
        b'J' | b'j' | b'r' | 0x84 => Fixed(4),
        b'G' | 0x95 => Fixed(8),
        b'U' | b'C' | 0x8c | 0x8a => Counted(1),
        b'T' | b'X' | b'B' | 0x8b => Counted(4),
        0x8d | 0x8e | 0x96 => Counted(8),
        b'I' | b'L' | b'F' | b'S' | b'V' | b'P' | b'g' | b'p' => Lines(1),
        b'c' | b'i' => Lines(2),
        _ => return Option::None,
    })
}

fn allowed(module: &str, name: &str) -> bool {
    ALLOWED_GLOBALS
        .iter()
        .any(|&(m, n)| m == module && n == name)
}

fn check_global(module: &str, name: &str, at: usize) -> std::result::Result<(), String> {
    if allowed(module, name) {
        Ok(())
    } else {
        Err(format!(
            "names the Python global `{module}.{name}` (at byte {at}), which a PyTorch checkpoint of tensors does not need; refusing it (only torch's tensor-rebuild functions and storages, collections.OrderedDict and Lightning's hyper-parameter containers are accepted)"
        ))
    }
}

/// Walk the opcodes of a pickle, checking lengths and globals. Builds nothing.
pub fn scan(data: &[u8]) -> std::result::Result<(), String> {
    let mut pos = 0;
    // For STACK_GLOBAL: the strings pushed by the last opcodes, and memoised strings.
    let mut recent: Vec<Option<String>> = Vec::new();
    let mut memo: HashMap<u64, Option<String>> = HashMap::new();
    let mut memo_len = 0u64;
    loop {
        let Some(&op) = data.get(pos) else {
            return Err("ends without a STOP opcode".into());
        };
        let at = pos;
        pos += 1;
        let arg =
            arg_of(op).ok_or_else(|| format!("unknown pickle opcode 0x{op:02x} at byte {at}"))?;
        let rest = &data[pos..];
        let (payload, len): (&[u8], usize) = match arg {
            Arg::None => (&[], 0),
            Arg::Fixed(n) => {
                if rest.len() < n {
                    return Err(format!("truncated opcode at byte {at}"));
                }
                (&rest[..n], n)
            }
            Arg::Counted(w) => {
                if rest.len() < w {
                    return Err(format!("truncated length at byte {at}"));
                }
                let mut le = [0u8; 8];
                le[..w].copy_from_slice(&rest[..w]);
                let n = u64::from_le_bytes(le);
                // BINSTRING and LONG4 lengths are signed.
                let negative = matches!(op, b'T' | 0x8b) && n & 0x8000_0000 != 0;
                if negative || n > (rest.len() - w) as u64 {
                    return Err(format!(
                        "a length of {n} bytes at byte {at} runs past the end of the pickle ({} bytes left)",
                        rest.len() - w
                    ));
                }
                let n = n as usize;
                (&rest[w..w + n], w + n)
            }
            Arg::Lines(k) => {
                let mut end = 0;
                for _ in 0..k {
                    let nl = rest[end..]
                        .iter()
                        .position(|&b| b == b'\n')
                        .ok_or_else(|| format!("unterminated text argument at byte {at}"))?;
                    end += nl + 1;
                }
                (&rest[..end], end)
            }
        };
        pos += len;
        let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
        match op {
            b'.' => return Ok(()),
            b'c' | b'i' => {
                let mut lines = payload.split(|&b| b == b'\n');
                let module = text(lines.next().unwrap_or_default());
                let name = text(lines.next().unwrap_or_default());
                check_global(&module, &name, at)?;
                recent.push(None);
            }
            0x93 => {
                let n = recent.len();
                match (n >= 2).then(|| (&recent[n - 2], &recent[n - 1])) {
                    Some((Some(module), Some(name))) => check_global(module, name, at)?,
                    _ => {
                        return Err(format!(
                            "STACK_GLOBAL at byte {at} with a module or name that is not a plain string; refusing it"
                        ));
                    }
                }
                recent.push(None);
            }
            0x82..=0x84 => {
                return Err(format!(
                    "uses the pickle extension registry (EXT opcode at byte {at}), which a PyTorch checkpoint does not need; refusing it"
                ));
            }
            // Strings: SHORT_BINUNICODE, BINUNICODE, BINUNICODE8, UNICODE, SHORT_BINSTRING,
            // BINSTRING, STRING.
            0x8c | b'X' | 0x8d | b'U' | b'T' => recent.push(Some(text(payload))),
            b'V' | b'S' => {
                let line = &payload[..payload.len() - 1];
                recent.push(Some(text(line).trim_matches(['\'', '"']).to_string()));
            }
            // Memo writes leave the stack as it is.
            b'q' | b'r' | b'p' | 0x94 => {
                let index = match op {
                    b'q' => u64::from(payload[0]),
                    b'r' => u64::from(u32::from_le_bytes([
                        payload[0], payload[1], payload[2], payload[3],
                    ])),
                    b'p' => text(&payload[..payload.len() - 1])
                        .trim()
                        .parse()
                        .map_err(|_| format!("bad PUT index at byte {at}"))?,
                    _ => memo_len,
                };
                memo.insert(index, recent.last().cloned().flatten());
                memo_len = memo_len.max(index + 1);
            }
            b'h' | b'j' | b'g' => {
                let index = match op {
                    b'h' => u64::from(payload[0]),
                    b'j' => u64::from(u32::from_le_bytes([
                        payload[0], payload[1], payload[2], payload[3],
                    ])),
                    _ => text(&payload[..payload.len() - 1])
                        .trim()
                        .parse()
                        .map_err(|_| format!("bad GET index at byte {at}"))?,
                };
                recent.push(memo.get(&index).cloned().flatten());
            }
            // FRAME only announces the length of what follows; PROTO, MARK and POP_MARK change
            // nothing a global is named by.
            0x95 | 0x80 => {}
            _ => recent.push(None),
        }
        if recent.len() > 2 {
            recent.drain(..recent.len() - 2);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn global(module: &str, name: &str) -> Vec<u8> {
        let mut p = vec![0x80, 2, b'c'];
        p.extend_from_slice(format!("{module}\n{name}\n").as_bytes());
        p.extend_from_slice(b")R.");
        p
    }

    #[test]
    fn torch_globals_pass_and_others_are_named() {
        assert_eq!(scan(&global("torch._utils", "_rebuild_tensor_v2")), Ok(()));
        assert_eq!(scan(&global("collections", "OrderedDict")), Ok(()));
        let e = scan(&global("os", "system")).unwrap_err();
        assert!(e.contains("`os.system`"), "{e}");
        let e = scan(&global("builtins", "eval")).unwrap_err();
        assert!(e.contains("`builtins.eval`"), "{e}");
    }

    #[test]
    fn stack_global_is_checked_through_strings_and_the_memo() {
        // protocol 4: SHORT_BINUNICODE "os", MEMOIZE, SHORT_BINUNICODE "system", MEMOIZE,
        // STACK_GLOBAL
        let mut p = vec![0x80, 4, 0x8c, 2];
        p.extend_from_slice(b"os");
        p.extend_from_slice(&[0x94, 0x8c, 6]);
        p.extend_from_slice(b"system");
        p.extend_from_slice(&[0x94, 0x93, b'.']);
        let e = scan(&p).unwrap_err();
        assert!(e.contains("`os.system`"), "{e}");
        // The same names fetched back from the memo (BINGET 0, BINGET 1).
        let mut q = vec![0x80, 4, 0x8c, 2];
        q.extend_from_slice(b"os");
        q.extend_from_slice(&[0x94, b'0', 0x8c, 6]);
        q.extend_from_slice(b"system");
        q.extend_from_slice(&[0x94, b'0', b'h', 0, b'h', 1, 0x93, b'.']);
        let e = scan(&q).unwrap_err();
        assert!(e.contains("`os.system`"), "{e}");
        // A computed name (the result of a call) is refused.
        let r = [0x80, 4, b'N', b'N', 0x93, b'.'];
        assert!(scan(&r).unwrap_err().contains("not a plain string"));
    }

    #[test]
    fn lengths_past_the_end_are_errors_before_any_allocation() {
        // BINUNICODE declaring 4 GB.
        let p = [0x80, 2, b'X', 0xff, 0xff, 0xff, 0xff, b'a', b'.'];
        assert!(scan(&p).unwrap_err().contains("runs past the end"));
        let p = [0x80, 2, 0x8e, 0, 0, 0, 0, 0, 0, 0, 1, b'.'];
        assert!(scan(&p).unwrap_err().contains("runs past the end"));
        assert!(
            scan(&[0x80, 2, b'N'])
                .unwrap_err()
                .contains("without a STOP")
        );
        assert!(
            scan(&[0x80, 2, 0xff])
                .unwrap_err()
                .contains("unknown pickle opcode")
        );
        assert!(
            scan(&[0x80, 2, 0x82, 1, b'.'])
                .unwrap_err()
                .contains("extension registry")
        );
    }
}
