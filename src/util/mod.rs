//! Small shared helpers: logging, atomic writes, the run-directory lock,
//! stop signals, resident memory.

pub mod atomic;
pub mod memory;
pub mod progress;
pub mod run_lock;
pub mod signals;

/// Logs to stderr at `RUST_LOG` (default: warnings).
pub fn init_logging() {
    let _ = env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn"))
        .format_timestamp(None)
        .try_init();
}
