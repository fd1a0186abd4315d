//! Nothing half-written: every file is written to a temporary sibling, synced,
//! then renamed over its destination.

use anyhow::{Context, Result};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Writes `bytes` to `path` atomically (same directory, then rename). On any
/// failure the previous file at `path`, if there was one, is left as it was
/// and the temporary file is removed; a full disk (ENOSPC, EDQUOT) is said
/// in those words: "no space left on device writing PATH".
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = temp_beside(path)?;
    let result = write_synced(&tmp, bytes)
        .map_err(|e| io_error(e, "writing", path))
        .and_then(|()| {
            std::fs::rename(&tmp, path).map_err(|e| io_error(e, "renaming a new file to", path))
        });
    if result.is_err() {
        std::fs::remove_file(&tmp).ok();
    }
    result
}

/// A temporary sibling of `path` (a file or a directory), in the same
/// directory so that renaming it onto `path` is atomic; the directory is
/// created. Unique per process and call, so that two threads writing the
/// same path never share one (the last rename wins).
pub fn temp_beside(path: &Path) -> Result<PathBuf> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| io_error(e, "creating directory", dir))?;
    let name = path
        .file_name()
        .with_context(|| format!("{} has no file name", path.display()))?;
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    Ok(dir.join(format!(
        ".{}.tmp{}.{n}",
        name.to_string_lossy(),
        std::process::id()
    )))
}

fn write_synced(tmp: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut f = std::fs::File::create(tmp)?;
    f.write_all(bytes)?;
    // some file systems report a full disk only here
    match f.sync_all() {
        Err(e) if matches!(e.raw_os_error(), Some(libc::EINVAL) | Some(libc::ENOTSUP)) => Ok(()),
        r => r,
    }
}

/// `no space left on device writing PATH`, or `writing PATH: <error>`.
fn io_error(e: std::io::Error, doing: &str, path: &Path) -> anyhow::Error {
    let full = matches!(e.raw_os_error(), Some(libc::ENOSPC) | Some(libc::EDQUOT));
    if full {
        let kept = if path.is_file() {
            " (the previous file is kept)"
        } else {
            ""
        };
        let what = if e.raw_os_error() == Some(libc::EDQUOT) {
            "disk quota exceeded"
        } else {
            "no space left on device"
        };
        anyhow::anyhow!("{what} {doing} {}{kept}", path.display())
    } else {
        anyhow::Error::new(e).context(format!("{doing} {}", path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_and_replaces() {
        let dir = std::env::temp_dir().join(format!("morphadapt-atomic-{}", std::process::id()));
        let p = dir.join("a.txt");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        let leftovers: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains(".tmp"))
            .collect();
        assert!(leftovers.is_empty());
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn threads_writing_one_path_at_once_all_succeed() {
        // with one temporary name per process, a thread's rename found its
        // file already renamed away by another thread (ENOENT)
        let dir = std::env::temp_dir().join(format!("morphadapt-atomic-mt-{}", std::process::id()));
        let p = dir.join("same.xml");
        let handles: Vec<_> = (0..8)
            .map(|i| {
                let p = p.clone();
                std::thread::spawn(move || {
                    for _ in 0..50 {
                        write_atomic(&p, format!("writer {i}").as_bytes()).unwrap();
                    }
                })
            })
            .collect();
        for h in handles {
            h.join().unwrap();
        }
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.starts_with("writer "), "{text}");
        let leftovers = std::fs::read_dir(&dir)
            .unwrap()
            .filter(|e| e.as_ref().unwrap().file_name() != "same.xml")
            .count();
        assert_eq!(leftovers, 0);
        std::fs::remove_dir_all(&dir).ok();
    }
}
