//! Small shared helpers: logging, atomic writes, the run-directory lock,
//! stop signals, resident memory, relative paths.

pub mod atomic;
pub mod memory;
pub mod paths;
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
    // matrixmultiply (the cpu backend's products that our own GEMM does not
    // take) otherwise starts one thread per CPU whatever RAYON_NUM_THREADS
    // says, and its idle threads spin in sched_yield beside a one-thread run
    // (~8 % of its time). It reads the variable once, at its first product,
    // after this; the sweep's runs set both variables themselves.
    if std::env::var_os("MATMUL_NUM_THREADS").is_none() {
        // SAFETY: no other thread reads or writes the environment yet
        // (rayon's workers run nothing until the scope below).
        unsafe {
            std::env::set_var(
                "MATMUL_NUM_THREADS",
                rayon::current_num_threads().to_string(),
            )
        };
    }
    rayon::scope(|_| f())
}
