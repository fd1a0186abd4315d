//! The `morph`, `env` and `bench env` commands (argument types live beside
//! the code they drive).

pub use super::env_cli::{run_bench_env, run_env, BenchEnvArgs, EnvCmd};
pub use super::morph_cli::{run_morph, MorphCmd};
