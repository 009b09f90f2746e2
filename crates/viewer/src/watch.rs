//! Live reload: notice when the shown files change on disk by polling their modification time and
//! size (cheap for a handful of files, and works on every file system, network mounts included).

use std::path::{Path, PathBuf};
use std::time::SystemTime;

/// How often the files are looked at, in seconds.
pub const POLL_INTERVAL: f64 = 0.5;

/// What identifies one version of a file: its modification time and length.
type Stamp = Option<(SystemTime, u64)>;

/// Watches a list of files.
#[derive(Debug, Clone)]
pub struct FileWatcher {
    paths: Vec<PathBuf>,
    stamps: Vec<Stamp>,
    last_poll: Option<f64>,
}

impl FileWatcher {
    /// Start watching `paths`, taking their current state as the baseline.
    pub fn new(paths: Vec<PathBuf>) -> FileWatcher {
        let stamps = paths.iter().map(|p| stamp(p)).collect();
        FileWatcher {
            paths,
            stamps,
            last_poll: None,
        }
    }

    /// The watched files.
    pub fn paths(&self) -> &[PathBuf] {
        &self.paths
    }

    /// At most every [`POLL_INTERVAL`] seconds of `now` (a monotonic clock in seconds), the indices
    /// of files that changed since they were last seen; empty otherwise.
    pub fn poll(&mut self, now: f64) -> Vec<usize> {
        if self
            .last_poll
            .is_some_and(|last| now - last < POLL_INTERVAL && now >= last)
        {
            return Vec::new();
        }
        self.last_poll = Some(now);
        self.changed()
    }

    /// Indices of files whose stamp differs from the last one seen (a file that disappears, e.g.
    /// while being replaced, is reported when it comes back).
    pub fn changed(&mut self) -> Vec<usize> {
        let mut out = Vec::new();
        for (i, path) in self.paths.iter().enumerate() {
            let now = stamp(path);
            if now.is_some() && now != self.stamps[i] {
                out.push(i);
            }
            if now.is_some() {
                self.stamps[i] = now;
            }
        }
        out
    }
}

fn stamp(path: &Path) -> Stamp {
    let meta = std::fs::metadata(path).ok()?;
    Some((meta.modified().ok()?, meta.len()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reports_a_rewritten_file_once() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a.bvh");
        let b = dir.path().join("b.bvh");
        std::fs::write(&a, "one").unwrap();
        std::fs::write(&b, "one").unwrap();
        let mut w = FileWatcher::new(vec![a.clone(), b.clone()]);
        assert!(w.changed().is_empty());
        std::fs::write(&b, "two, longer").unwrap();
        assert_eq!(w.changed(), vec![1]);
        assert!(w.changed().is_empty());
    }

    #[test]
    fn a_file_replaced_by_rename_is_reported_when_it_is_back() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a.bvh");
        std::fs::write(&a, "one").unwrap();
        let mut w = FileWatcher::new(vec![a.clone()]);
        std::fs::remove_file(&a).unwrap();
        assert!(w.changed().is_empty());
        let tmp = dir.path().join(".a.tmp");
        std::fs::write(&tmp, "second version").unwrap();
        std::fs::rename(&tmp, &a).unwrap();
        assert_eq!(w.changed(), vec![0]);
    }

    #[test]
    fn poll_looks_at_most_every_interval() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a.bvh");
        std::fs::write(&a, "one").unwrap();
        let mut w = FileWatcher::new(vec![a.clone()]);
        assert!(w.poll(10.0).is_empty());
        std::fs::write(&a, "two, longer").unwrap();
        assert!(w.poll(10.2).is_empty(), "too soon");
        assert_eq!(w.poll(10.5), vec![0]);
    }
}
