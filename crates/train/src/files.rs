//! Files of the run folder and the prepared data, each written to a temporary file beside it and
//! renamed into place once complete, so that a run killed at any moment leaves every file either
//! as it was or whole (the command line's outputs are written the same way).

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// Write `path` through `write` into `.NAME.XXXXXX.gesturegen.tmp` in the same folder, then sync
/// it and rename it over `path`; on any error the temporary file is removed and `path` is left as
/// it was. The file gets the mode any new file gets (0666 & !umask), or the mode of the file it
/// replaces.
pub(crate) fn write_atomic<F>(path: &Path, write: F) -> Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> io::Result<()>,
{
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let mut builder = tempfile::Builder::new();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(path)
            .map(|m| m.permissions().mode() & 0o7777)
            .unwrap_or(0o666);
        builder.permissions(std::fs::Permissions::from_mode(mode));
    }
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy())
        .unwrap_or_default();
    let tmp = builder
        .prefix(&format!(".{name}."))
        .suffix(".gesturegen.tmp")
        .tempfile_in(&dir)
        .map_err(|e| {
            Error::file(
                format!(
                    "{}: cannot create a temporary file in {}",
                    path.display(),
                    dir.display()
                ),
                e,
            )
        })?;
    let (file, tmp) = tmp.into_parts();
    let failed = |e: io::Error| Error::file(format!("{}: writing failed", path.display()), e);
    let mut w = BufWriter::new(file);
    write(&mut w).map_err(failed)?;
    let file = w.into_inner().map_err(|e| failed(e.into_error()))?;
    file.sync_all().map_err(failed)?;
    tmp.persist(path).map_err(|e| {
        Error::file(
            format!(
                "{}: cannot move the finished file into place",
                path.display()
            ),
            e,
        )
    })
}

/// [`write_atomic`] for bytes already in memory.
pub(crate) fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic(path, |w| w.write_all(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_is_replaced_whole_and_a_failed_write_leaves_the_old_one() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("state.json");
        write_bytes_atomic(&p, b"old").unwrap();
        let err = write_atomic(&p, |w| {
            w.write_all(b"half")?;
            Err(io::Error::other("disk full"))
        })
        .unwrap_err();
        assert_eq!(err.to_string(), format!("{}: writing failed", p.display()));
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        write_bytes_atomic(&p, b"new").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new");
    }

    #[cfg(unix)]
    #[test]
    fn new_files_are_not_private_to_the_owner() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("last.safetensors");
        write_bytes_atomic(&p, b"x").unwrap();
        let mode = std::fs::metadata(&p).unwrap().permissions().mode() & 0o777;
        assert_ne!(mode & 0o044, 0, "mode {mode:o}: group/other cannot read");
    }
}
