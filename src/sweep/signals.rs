//! SIGTERM, SIGINT and SIGHUP recorded for the runners' poll loops, which
//! pass them on to their children: Slurm (scancel, requeue, the time limit's
//! warning) and Ctrl-C reach finetune, which checkpoints and exits 143/130.
//! Children run in process groups of their own, so a terminal's Ctrl-C
//! reaches each of them once, through its parent, and they get SIGTERM when
//! their parent dies.

use std::io;
use std::process::Command;
use std::sync::atomic::{AtomicI32, Ordering};

static RECEIVED: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    RECEIVED.store(sig, Ordering::SeqCst);
}

/// Installs the handler for SIGTERM, SIGINT and SIGHUP.
pub fn install() {
    for sig in [libc::SIGTERM, libc::SIGINT, libc::SIGHUP] {
        // SAFETY: the handler only stores to an atomic (async-signal-safe).
        unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            sa.sa_flags = libc::SA_RESTART;
            libc::sigemptyset(&mut sa.sa_mask);
            libc::sigaction(sig, &sa, std::ptr::null_mut());
        }
    }
}

/// The last signal received, if any (stays set).
pub fn received() -> Option<i32> {
    match RECEIVED.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
    }
}

/// Sends `sig` to process `pid`.
pub fn send(pid: u32, sig: i32) {
    // SAFETY: kill(2) on a child's pid.
    unsafe {
        libc::kill(pid as libc::pid_t, sig);
    }
}

/// Makes `cmd` a child in its own process group that gets SIGTERM when this
/// process (the spawning thread) dies. Spawn from the main thread.
pub fn supervise(cmd: &mut Command) {
    use std::os::unix::process::CommandExt;
    let parent = std::process::id() as libc::pid_t;
    cmd.process_group(0);
    // SAFETY: prctl and getppid are async-signal-safe.
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(io::Error::last_os_error());
            }
            if libc::getppid() != parent {
                return Err(io::Error::other(
                    "the parent exited before the child started",
                ));
            }
            Ok(())
        });
    }
}

/// The shell's convention for an exit status: the code, or 128 + the signal.
pub fn exit_code(status: std::process::ExitStatus) -> i32 {
    use std::os::unix::process::ExitStatusExt;
    status
        .code()
        .or_else(|| status.signal().map(|s| 128 + s))
        .unwrap_or(1)
}
