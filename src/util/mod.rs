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

/// Runs `f` on a worker of rayon's global pool (`RAYON_NUM_THREADS`
/// threads, 8 MiB stacks like a main thread's), so that the many small
/// parallel loops of an iteration start on a worker and need no round trip
/// from the main thread to the pool: at one thread they run inline instead
/// of waking the pool's only worker for each loop. Nothing the commands run
/// blocks a worker on work that another worker must do (a sweep's child
/// processes and stderr readers are plain threads and processes), so this
/// cannot deadlock at any thread count.
pub fn in_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    // an error here means that the global pool already exists: use it
    let _ = rayon::ThreadPoolBuilder::new()
        .stack_size(8 << 20)
        .build_global();
    rayon::scope(|_| f())
}
