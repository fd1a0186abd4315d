//! SIGTERM and SIGINT as requests to stop: the handler only records the
//! signal number (an atomic store, which is async-signal-safe); the training
//! loop polls [`pending`] between iterations, writes a checkpoint and exits
//! with [`exit_code`] (143 for SIGTERM, 130 for SIGINT, the shell's 128 + n).
//!
//! The handler is installed with SA_RESETHAND: a second signal of the same
//! kind finds the default action again and ends the process at once (a
//! second Ctrl-C is not ignored). Files stay whole even then, because every
//! write is atomic. The first signal received is the one reported.

use anyhow::{bail, Result};
use std::sync::atomic::{AtomicI32, Ordering};

/// The first stop signal received since [`install`] (0: none).
static PENDING: AtomicI32 = AtomicI32::new(0);

extern "C" fn record(sig: libc::c_int) {
    // async-signal-safe: a lock-free atomic and nothing else
    let _ = PENDING.compare_exchange(0, sig, Ordering::SeqCst, Ordering::SeqCst);
}

/// Installs the handler for SIGTERM and SIGINT (again after a signal, which
/// resets it) and forgets any signal recorded before.
pub fn install() -> Result<()> {
    PENDING.store(0, Ordering::SeqCst);
    for sig in [libc::SIGTERM, libc::SIGINT] {
        // SAFETY: a zeroed sigaction is valid; the handler is an extern "C"
        // fn that only touches an atomic.
        unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = record as extern "C" fn(libc::c_int) as libc::sighandler_t;
            sa.sa_flags = libc::SA_RESTART | libc::SA_RESETHAND;
            libc::sigemptyset(&mut sa.sa_mask);
            if libc::sigaction(sig, &sa, std::ptr::null_mut()) != 0 {
                bail!(
                    "installing the handler for signal {sig}: {}",
                    std::io::Error::last_os_error()
                );
            }
        }
    }
    Ok(())
}

/// The stop signal received since [`install`], if any.
pub fn pending() -> Option<i32> {
    match PENDING.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
    }
}

/// The exit status of a process that stopped for `sig`: 128 + sig.
pub fn exit_code(sig: i32) -> i32 {
    128 + sig
}

/// `SIGTERM` / `SIGINT` / `signal N`, for messages.
pub fn name(sig: i32) -> String {
    match sig {
        libc::SIGTERM => "SIGTERM".into(),
        libc::SIGINT => "SIGINT".into(),
        n => format!("signal {n}"),
    }
}

/// The error a command returns when it stopped for a signal after saving
/// its state: `main` prints it (not as an `error:`) and exits with
/// [`Stopped::exit_code`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Stopped {
    pub signal: i32,
    /// What was written last (the checkpoint `--resume` continues from).
    pub checkpoint: Option<std::path::PathBuf>,
}

impl Stopped {
    pub fn exit_code(&self) -> i32 {
        exit_code(self.signal)
    }
}

impl std::fmt::Display for Stopped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "stopped by {}", name(self.signal))?;
        match &self.checkpoint {
            Some(p) => write!(f, "; saved {} (continue with --resume)", p.display()),
            None => Ok(()),
        }
    }
}

impl std::error::Error for Stopped {}

/// The exit status for a command's error: [`Stopped::exit_code`] for a
/// stop, else 1.
pub fn exit_status(e: &anyhow::Error) -> i32 {
    e.downcast_ref::<Stopped>().map_or(1, Stopped::exit_code)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exit_codes_and_names() {
        assert_eq!(exit_code(libc::SIGTERM), 143);
        assert_eq!(exit_code(libc::SIGINT), 130);
        assert_eq!(name(libc::SIGTERM), "SIGTERM");
    }

    #[test]
    fn a_stop_is_told_apart_from_an_error() {
        let s = Stopped {
            signal: libc::SIGTERM,
            checkpoint: Some("RUN/checkpoints/iter_000007.safetensors".into()),
        };
        assert_eq!(
            s.to_string(),
            "stopped by SIGTERM; saved RUN/checkpoints/iter_000007.safetensors (continue with --resume)"
        );
        assert_eq!(exit_status(&anyhow::Error::new(s.clone())), 143);
        // still found under context added on the way up
        let wrapped = anyhow::Error::new(Stopped {
            signal: libc::SIGINT,
            checkpoint: None,
        })
        .context("pretrain");
        assert_eq!(exit_status(&wrapped), 130);
        assert_eq!(exit_status(&anyhow::anyhow!("bad config")), 1);
    }
}
