//! `policy`, `pretrain`, `finetune`, `eval`, `demo`, `bench train` (argument types live
//! beside the code they drive).

pub use super::bench_train::{run_bench_train, BenchTrainArgs};
pub use super::policy_cli::{run_policy, PolicyCmd};
pub use super::run_cli::{
    run_demo, run_eval, run_finetune, run_pretrain, DemoArgs, EvalArgs, FinetuneArgs, PretrainArgs,
};
