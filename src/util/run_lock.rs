//! One process per run directory: `DIR/.lock` holds the owner's PID while a
//! run uses DIR, so two trainings (or a training and a `--resume` of it) never
//! write the same files.
//!
//! The lock file appears with its PID already in it: the PID is written to a
//! uniquely named sibling created with O_EXCL, which is then hard-linked to
//! `.lock`; the link fails if `.lock` exists, so exactly one process gets it,
//! and a reader never sees an empty lock. A lock whose PID is no longer a
//! process (`kill(pid, 0)` fails with ESRCH, or /proc shows a zombie) is
//! stale: it is taken over, with a warning on stderr. Takeovers are serialised by an exclusive `flock` on
//! DIR itself, so two processes cannot both take over the same stale lock.
//! The lock is removed when the `RunLock` is dropped (a process that is
//! killed leaves a stale lock, which the next run takes over).
//!
//! PIDs are only meaningful on one machine: a run directory on a file
//! system shared between machines is not protected against another machine.

use anyhow::{bail, Context, Result};
use std::io::Write;
use std::os::unix::io::AsRawFd;
use std::path::{Path, PathBuf};

/// The lock file's name inside the run directory.
pub const LOCK_FILE: &str = ".lock";

/// Holds `DIR/.lock` until dropped.
#[derive(Debug)]
pub struct RunLock {
    path: PathBuf,
    pid: u32,
}

/// Whether process `pid` exists (a process of another user counts). A
/// zombie does not: it has exited and waits for its parent to collect it,
/// which may take a while where PID 1 is slow to reap orphans (containers).
pub fn process_alive(pid: u32) -> bool {
    let Ok(p) = libc::pid_t::try_from(pid) else {
        return false;
    };
    if p <= 0 {
        return false;
    }
    // SAFETY: signal 0 only checks that the process exists; nothing is sent.
    let r = unsafe { libc::kill(p, 0) };
    let exists = r == 0 || std::io::Error::last_os_error().raw_os_error() != Some(libc::ESRCH);
    exists && !is_zombie(pid)
}

/// Whether /proc says `pid` has exited (state Z, zombie, or X, dead).
fn is_zombie(pid: u32) -> bool {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return false;
    };
    // "pid (comm) state ...": comm may hold spaces and parentheses
    stat.rfind(')')
        .and_then(|i| stat[i + 1..].split_whitespace().next())
        .is_some_and(|state| state == "Z" || state == "X")
}

/// An exclusive `flock` on a directory, released when dropped.
struct DirFlock(std::fs::File);

impl DirFlock {
    fn new(dir: &Path) -> Result<Self> {
        let f = std::fs::File::open(dir)
            .with_context(|| format!("run directory {}: cannot open", dir.display()))?;
        // SAFETY: a valid open descriptor; flock has no other preconditions.
        if unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX) } != 0 {
            let e = std::io::Error::last_os_error();
            bail!("run directory {}: cannot flock it: {e}", dir.display());
        }
        Ok(DirFlock(f))
    }
}

impl Drop for DirFlock {
    fn drop(&mut self) {
        // SAFETY: as above; closing the file would release it too.
        unsafe { libc::flock(self.0.as_raw_fd(), libc::LOCK_UN) };
    }
}

/// The PID a lock file names, or an error naming the file.
fn read_owner(path: &Path) -> Result<Option<u32>> {
    match std::fs::read_to_string(path) {
        Ok(s) => s.trim().parse::<u32>().map(Some).map_err(|_| {
            anyhow::anyhow!(
                "lock file {} does not hold a PID ({:?}); remove it if no process uses the run",
                path.display(),
                s.chars().take(40).collect::<String>()
            )
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e).with_context(|| format!("lock file {}: cannot read", path.display())),
    }
}

impl RunLock {
    /// Takes `dir/.lock` for this process. `dir` must exist. Fails, naming
    /// the PID, while another live process holds it.
    pub fn acquire(dir: &Path) -> Result<RunLock> {
        if !dir.is_dir() {
            bail!("run directory {} does not exist", dir.display());
        }
        let path = dir.join(LOCK_FILE);
        let pid = std::process::id();
        let staged = dir.join(format!("{LOCK_FILE}.{pid}.new"));
        let _guard = DirFlock::new(dir)?;
        // left by a killed process that had our PID before
        std::fs::remove_file(&staged).ok();
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&staged)
            .with_context(|| format!("creating {}", staged.display()))?;
        let written = writeln!(f, "{pid}")
            .and_then(|()| f.sync_all())
            .with_context(|| format!("writing {}", staged.display()));
        drop(f);
        let result = written.and_then(|()| Self::link(&staged, &path, pid));
        std::fs::remove_file(&staged).ok();
        result?;
        Ok(RunLock { path, pid })
    }

    /// Links the staged file to `.lock`, taking over a stale lock once.
    fn link(staged: &Path, path: &Path, pid: u32) -> Result<()> {
        for _ in 0..2 {
            match std::fs::hard_link(staged, path) {
                Ok(()) => return Ok(()),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
                Err(e) => return Err(e).with_context(|| format!("creating {}", path.display())),
            }
            let Some(owner) = read_owner(path)? else {
                continue; // released in between
            };
            if owner == pid {
                bail!(
                    "{} is already locked by this process (PID {pid})",
                    path.display()
                );
            }
            if process_alive(owner) {
                bail!(
                    "run directory {} is in use: {} is held by PID {owner}",
                    path.parent().unwrap_or(path).display(),
                    path.display()
                );
            }
            eprintln!(
                "warning: taking over the stale lock {} of PID {owner} (no such process)",
                path.display()
            );
            std::fs::remove_file(path)
                .with_context(|| format!("removing the stale lock {}", path.display()))?;
        }
        bail!("{}: could not be created", path.display())
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        // only our own lock: never one another process has since taken
        if let Ok(Some(owner)) = read_owner(&self.path) {
            if owner == self.pid {
                std::fs::remove_file(&self.path).ok();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("morphadapt-lock-{name}-{}", std::process::id()));
        std::fs::remove_dir_all(&d).ok();
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn acquire_twice_in_one_process_fails_and_drop_releases() {
        let d = scratch("twice");
        let l = RunLock::acquire(&d).unwrap();
        let held = std::fs::read_to_string(d.join(LOCK_FILE)).unwrap();
        assert_eq!(held.trim(), std::process::id().to_string());
        let e = format!("{:#}", RunLock::acquire(&d).unwrap_err());
        assert!(e.contains(&std::process::id().to_string()), "{e}");
        drop(l);
        assert!(!d.join(LOCK_FILE).exists());
        let names: Vec<_> = std::fs::read_dir(&d).unwrap().flatten().collect();
        assert!(names.is_empty(), "no staged files left: {names:?}");
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn a_lock_without_a_pid_is_an_error_not_taken() {
        let d = scratch("garbage");
        std::fs::write(d.join(LOCK_FILE), "hello").unwrap();
        let e = format!("{:#}", RunLock::acquire(&d).unwrap_err());
        assert!(e.contains("does not hold a PID"), "{e}");
        assert_eq!(std::fs::read_to_string(d.join(LOCK_FILE)).unwrap(), "hello");
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn missing_directory() {
        let e = RunLock::acquire(Path::new("/nonexistent/run")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/run"), "{e}");
    }

    #[test]
    fn alive_and_dead_processes() {
        assert!(process_alive(std::process::id()));
        let mut c = std::process::Command::new("true").spawn().unwrap();
        let pid = c.id();
        c.wait().unwrap();
        assert!(!process_alive(pid));
        assert!(!process_alive(0));
    }

    #[test]
    fn an_exited_process_not_yet_collected_is_dead() {
        let mut c = std::process::Command::new("true").spawn().unwrap();
        let pid = c.id();
        // a zombie until waited for
        let t0 = std::time::Instant::now();
        while !is_zombie(pid) {
            assert!(t0.elapsed().as_secs() < 10, "`true` did not exit");
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        // SAFETY: signal 0 on our own child: it still exists for kill(2)
        assert_eq!(unsafe { libc::kill(pid as libc::pid_t, 0) }, 0);
        assert!(!process_alive(pid));
        c.wait().unwrap();
    }
}
