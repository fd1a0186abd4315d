//! The CPU reference backend: pure Rust, multi-threaded, the oracle of every
//! kernel test and the `cpu` device.
