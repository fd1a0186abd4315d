//! One `sweep task` per run at a time: an exclusive `flock` on
//! `runs/<id>.lock`, released by the kernel when the holder exits, however it
//! exits. `status` and the pool probe it to tell a running run from an
//! interrupted one.

use anyhow::{Context, Result};
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::os::fd::AsRawFd;
use std::path::Path;
use std::time::{Duration, Instant};

/// Held while alive.
pub struct RunLock {
    _file: File,
}

fn flock(f: &File, op: libc::c_int) -> bool {
    // SAFETY: flock on a descriptor this process owns.
    unsafe { libc::flock(f.as_raw_fd(), op) == 0 }
}

/// The lock, or `None` when another process holds it. Retries for a moment,
/// since a probe (`is_held`) holds it briefly too.
pub fn try_lock(path: &Path) -> Result<Option<RunLock>> {
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let mut f = OpenOptions::new()
        .create(true)
        .truncate(false)
        .read(true)
        .write(true)
        .open(path)
        .with_context(|| format!("opening lock {}", path.display()))?;
    let t0 = Instant::now();
    while !flock(&f, libc::LOCK_EX | libc::LOCK_NB) {
        if t0.elapsed() > Duration::from_secs(1) {
            return Ok(None);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // who holds it, for people reading the file
    f.set_len(0).ok();
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default();
    writeln!(f, "pid {} host {}", std::process::id(), host.trim()).ok();
    Ok(Some(RunLock { _file: f }))
}

/// Whether a live process holds the lock at `path`.
pub fn is_held(path: &Path) -> bool {
    let Ok(f) = File::open(path) else {
        return false;
    };
    if flock(&f, libc::LOCK_SH | libc::LOCK_NB) {
        flock(&f, libc::LOCK_UN);
        false
    } else {
        true
    }
}
