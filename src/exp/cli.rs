//! `policy`, `pretrain`, `finetune`, `eval`, `bench train` (argument types live
//! beside the code they drive; `demo`'s are in `demo::cli`).

pub use super::bench_train::{run_bench_train, BenchTrainArgs};
pub use super::policy_cli::{run_policy, PolicyCmd};
pub use super::run_cli::{
    run_eval, run_finetune, run_pretrain, EvalArgs, FinetuneArgs, PretrainArgs,
};
