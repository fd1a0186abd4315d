//! Small shared helpers: logging, atomic writes, seeded RNGs.

pub mod atomic;
pub mod progress;

/// Logs to stderr at `RUST_LOG` (default: warnings).
pub fn init_logging() {
    let _ = env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn"))
        .format_timestamp(None)
        .try_init();
}
