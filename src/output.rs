//! Output safety: refuse to clobber files unless asked, write to a temporary file in the target's
//! directory and rename it into place only when everything was written.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

/// Whether an existing output may be replaced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Overwrite {
    /// Refuse to replace an existing file (the default for user-facing commands).
    Refuse,
    /// Replace it (`--force`).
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

/// Check that `path` may be written: its directory exists and, unless allowed, it does not exist yet.
pub fn check_writable(path: &Path, overwrite: Overwrite) -> Result<()> {
    if overwrite == Overwrite::Refuse && path.exists() {
        bail!(
            "{}: already exists (pass --force to overwrite)",
            path.display()
        );
    }
    let dir = parent_dir(path);
    if !dir.is_dir() {
        bail!(
            "{}: directory {} does not exist",
            path.display(),
            dir.display()
        );
    }
    Ok(())
}

/// A temporary file next to `path` (`.NAME.XXXXXX.gesturegen.tmp` in the same directory, so the
/// rename is atomic; a process killed by SIGKILL leaves at most such files, which no command
/// reads) with the mode `path` will have: 0666 & !umask like any new file, or the mode of the
/// file it replaces (tempfile itself creates 0600 files).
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
    builder
        .prefix(&format!(
            ".{}.",
            path.file_name()
                .map(|n| n.to_string_lossy())
                .unwrap_or_default()
        ))
        .suffix(".gesturegen.tmp")
        .tempfile_in(&dir)
        .with_context(|| {
            format!(
                "{}: cannot create a temporary file in {}",
                path.display(),
                dir.display()
            )
        })
}

/// Move a finished temporary file onto `path`; unless allowed, refuse a `path` that appeared
/// while the work ran (the temporary file is then removed).
pub fn persist(tmp: tempfile::TempPath, path: &Path, overwrite: Overwrite) -> Result<()> {
    if overwrite == Overwrite::Refuse && path.exists() {
        bail!(
            "{}: already exists (pass --force to overwrite)",
            path.display()
        );
    }
    tmp.persist(path).with_context(|| {
        format!(
            "{}: cannot move the finished file into place",
            path.display()
        )
    })?;
    Ok(())
}

/// Write a file atomically: `write` fills a buffered temporary file next to `path`, which is then
/// flushed, synced and renamed over `path`. On any error the temporary file is removed and `path`
/// is left as it was.
pub fn write_atomic<F>(path: &Path, overwrite: Overwrite, write: F) -> Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> Result<()>,
{
    check_writable(path, overwrite)?;
    let (file, tmp_path) = temp_file_beside(path)?.into_parts();
    let mut w = BufWriter::new(file);
    write(&mut w).with_context(|| format!("{}: writing failed", path.display()))?;
    let file = w
        .into_inner()
        .map_err(|e| e.into_error())
        .with_context(|| format!("{}: writing failed", path.display()))?;
    file.sync_all()
        .with_context(|| format!("{}: writing failed", path.display()))?;
    persist(tmp_path, path, overwrite)
}

/// Like [`write_atomic`] for data that is already in memory.
pub fn write_bytes_atomic(path: &Path, overwrite: Overwrite, bytes: &[u8]) -> Result<()> {
    write_atomic(path, overwrite, |w| {
        w.write_all(bytes)?;
        Ok(())
    })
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
        assert!(err.to_string().contains("already exists"), "{err}");
        assert_eq!(fs::read_to_string(&p).unwrap(), "old");
        write_bytes_atomic(&p, Overwrite::Allow, b"new").unwrap();
        assert_eq!(fs::read_to_string(&p).unwrap(), "new");
    }

    #[test]
    fn a_failed_write_leaves_no_file_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.bvh");
        let err = write_atomic(&p, Overwrite::Refuse, |w| {
            w.write_all(b"half")?;
            bail!("interrupted")
        })
        .unwrap_err();
        assert!(format!("{err:#}").contains("interrupted"));
        assert!(!p.exists());
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 0);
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
        assert!(err.to_string().contains("does not exist"), "{err}");
    }
}
