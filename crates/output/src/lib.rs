//! Output safety, for the command line and the libraries that write files (the training run's
//! folder and prepared data): refuse to replace a file unless asked, write into a temporary file
//! beside the target (`.NAME.XXXXXX.gesturegen.tmp`, in the same directory so that the rename is
//! atomic) and rename it into place only once it is complete and synced. A process killed at any
//! moment leaves every file either as it was or whole, plus at most such temporary files, which
//! nothing reads. Every error names the file.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Whether an existing output may be replaced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Overwrite {
    /// Refuse to replace an existing file (the default for user-facing commands).
    Refuse,
    /// Replace it (`--force`, and the files a training run keeps up to date).
    Allow,
}

impl Overwrite {
    /// `--force` → `Allow`, otherwise `Refuse`.
    pub fn from_force(force: bool) -> Self {
        if force {
            Overwrite::Allow
        } else {
            Overwrite::Refuse
        }
    }
}

/// A cause of a failed write, as the writer gives it.
pub type Cause = Box<dyn std::error::Error + Send + Sync>;

/// Writing a file failed: the message names the file and what failed, the source (if any) says why.
#[derive(Debug)]
pub struct Error {
    what: String,
    source: Option<Cause>,
}

impl Error {
    fn new(what: String, source: impl Into<Cause>) -> Self {
        Error {
            what,
            source: Some(source.into()),
        }
    }

    fn plain(what: String) -> Self {
        Error { what, source: None }
    }
}

impl std::fmt::Display for Error {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.what)
    }
}

impl std::error::Error for Error {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.source
            .as_deref()
            .map(|e| e as &(dyn std::error::Error + 'static))
    }
}

/// Result of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Check that `path` may be written: its directory exists and, unless allowed, it does not exist yet.
pub fn check_writable(path: &Path, overwrite: Overwrite) -> Result<()> {
    refuse_existing(path, overwrite)?;
    let dir = parent_dir(path);
    if !dir.is_dir() {
        return Err(Error::plain(format!(
            "{}: directory {} does not exist",
            path.display(),
            dir.display()
        )));
    }
    Ok(())
}

/// A temporary file next to `path` with the mode `path` will have: 0666 & !umask like any new
/// file, or the mode of the file it replaces (tempfile itself creates 0600 files).
pub fn temp_file_beside(path: &Path) -> Result<tempfile::NamedTempFile> {
    let dir = parent_dir(path);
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
    builder
        .prefix(&format!(".{name}."))
        .suffix(".gesturegen.tmp")
        .tempfile_in(&dir)
        .map_err(|e| {
            Error::new(
                format!(
                    "{}: cannot create a temporary file in {}",
                    path.display(),
                    dir.display()
                ),
                e,
            )
        })
}

/// Move a finished temporary file onto `path`; unless allowed, refuse a `path` that appeared
/// while the work ran (the temporary file is then removed).
pub fn persist(tmp: tempfile::TempPath, path: &Path, overwrite: Overwrite) -> Result<()> {
    refuse_existing(path, overwrite)?;
    tmp.persist(path).map_err(|e| {
        Error::new(
            format!(
                "{}: cannot move the finished file into place",
                path.display()
            ),
            e.error,
        )
    })
}

/// Write a file atomically: `write` fills a buffered temporary file next to `path`, which is then
/// flushed, synced and renamed over `path`. On any error the temporary file is removed and `path`
/// is left as it was.
pub fn write_atomic<F>(path: &Path, overwrite: Overwrite, write: F) -> Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> Result<(), Cause>,
{
    check_writable(path, overwrite)?;
    let (file, tmp_path) = temp_file_beside(path)?.into_parts();
    let failed = |e: Cause| Error::new(format!("{}: writing failed", path.display()), e);
    let mut w = BufWriter::new(file);
    write(&mut w).map_err(failed)?;
    let file = w.into_inner().map_err(|e| failed(e.into_error().into()))?;
    file.sync_all().map_err(|e| failed(e.into()))?;
    persist(tmp_path, path, overwrite)
}

/// Like [`write_atomic`] for data that is already in memory.
pub fn write_bytes_atomic(path: &Path, overwrite: Overwrite, bytes: &[u8]) -> Result<()> {
    write_atomic(path, overwrite, |w| Ok(w.write_all(bytes)?))
}

/// Unless allowed, refuse a `path` that exists.
fn refuse_existing(path: &Path, overwrite: Overwrite) -> Result<()> {
    if overwrite == Overwrite::Refuse && path.exists() {
        return Err(Error::plain(format!(
            "{}: already exists (pass --force to overwrite)",
            path.display()
        )));
    }
    Ok(())
}

fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs;

    #[test]
    fn refuses_to_overwrite_without_force_and_keeps_the_old_content() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.txt");
        fs::write(&p, "old").unwrap();
        let err = write_bytes_atomic(&p, Overwrite::Refuse, b"new").unwrap_err();
        assert_eq!(
            err.to_string(),
            format!(
                "{}: already exists (pass --force to overwrite)",
                p.display()
            )
        );
        assert_eq!(fs::read_to_string(&p).unwrap(), "old");
        write_bytes_atomic(&p, Overwrite::Allow, b"new").unwrap();
        assert_eq!(fs::read_to_string(&p).unwrap(), "new");
    }

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("state.json");
        fs::write(&p, "old").unwrap();
        let err = write_atomic(&p, Overwrite::Allow, |w| {
            w.write_all(b"half")?;
            Err(std::io::Error::other("disk full").into())
        })
        .unwrap_err();
        assert_eq!(err.to_string(), format!("{}: writing failed", p.display()));
        let source = std::error::Error::source(&err).map(|s| s.to_string());
        assert_eq!(source.as_deref(), Some("disk full"));
        assert_eq!(fs::read_to_string(&p).unwrap(), "old");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
        // and none at all where there was no file
        let q = dir.path().join("out.bvh");
        write_atomic(&q, Overwrite::Refuse, |_| Err("interrupted".into())).unwrap_err();
        assert!(!q.exists());
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[cfg(unix)]
    #[test]
    fn outputs_are_not_private_to_the_owner() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.bvh");
        write_bytes_atomic(&p, Overwrite::Refuse, b"x").unwrap();
        let mode = fs::metadata(&p).unwrap().permissions().mode() & 0o777;
        assert_ne!(mode & 0o044, 0, "mode {mode:o}: group/other cannot read");
    }

    #[test]
    fn a_missing_directory_is_reported() {
        let err = check_writable(Path::new("/nonexistent-dir-xyz/out.bvh"), Overwrite::Allow)
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "/nonexistent-dir-xyz/out.bvh: directory /nonexistent-dir-xyz does not exist"
        );
    }
}
