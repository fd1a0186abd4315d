//! The `morphadapt` command line: parses arguments and dispatches, nothing else.

use clap::{Parser, Subcommand};
use morphadapt::{demo, device, exp, kernels, peft, report, sim, stats, sweep};

#[derive(Parser)]
#[command(
    name = "morphadapt",
    version,
    about = "Morphology-aware robot policies: PPO pretraining and parameter-efficient adaptation"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// List the compute adapters (hardware GPU, software adapter) and the cpu device.
    Info(device::select::InfoArgs),
    /// Benchmarks: kernels, environments, training step.
    #[command(subcommand)]
    Bench(BenchCmd),
    /// Robot morphologies: inspect MJCF files, generate UNIMAL robots.
    #[command(subcommand)]
    Morph(sim::cli::MorphCmd),
    /// Run environments.
    #[command(subcommand)]
    Env(sim::cli::EnvCmd),
    /// Evaluate the policy network on given inputs (checkpoint interop checks).
    #[command(subcommand)]
    Policy(exp::cli::PolicyCmd),
    /// PPO pretraining over many robots.
    Pretrain(exp::cli::PretrainArgs),
    /// Adapt a pretrained base to one robot, training what a PEFT method names.
    Finetune(exp::cli::FinetuneArgs),
    /// Adapter directories: merge into a base, inspect.
    #[command(subcommand)]
    Adapter(peft::cli::AdapterCmd),
    /// Evaluate a checkpoint or run on robots.
    Eval(exp::cli::EvalArgs),
    /// The main job: a pretrained base adapted to a robot it has never seen (zero-shot, then four methods).
    Demo(demo::cli::DemoArgs),
    /// Statistics of the study: compare two samples, aggregate methods (rliable).
    #[command(subcommand)]
    Stats(stats::cli::StatsCmd),
    /// Sweeps of finetune runs: plan, run locally or on Slurm, status.
    #[command(subcommand)]
    Sweep(sweep::cli::SweepCmd),
    /// A sweep's tables, tests, aggregates and figures (Markdown, LaTeX, HTML).
    Report(report::cli::ReportArgs),
}

#[derive(Subcommand)]
enum BenchCmd {
    /// Every kernel, forward and backward, at the paper's shapes.
    Kernels(kernels::bench::BenchKernelsArgs),
    /// Environment steps per second.
    Env(sim::cli::BenchEnvArgs),
    /// One PPO update minibatch and one rollout forward at paper size.
    Train(exp::cli::BenchTrainArgs),
    /// The same with a PEFT method applied: what each method costs.
    Finetune(exp::bench_finetune::BenchFinetuneArgs),
    /// Peak resident memory over a long run of the quick config: does it stay flat?
    Memory(exp::bench_memory::BenchMemoryArgs),
}

fn main() {
    morphadapt::util::init_logging();
    let cli = Cli::parse();
    let result = morphadapt::util::in_pool(|| match cli.cmd {
        Cmd::Info(a) => device::select::run_info(&a),
        Cmd::Bench(BenchCmd::Kernels(a)) => kernels::bench::run(&a),
        Cmd::Bench(BenchCmd::Env(a)) => sim::cli::run_bench_env(&a),
        Cmd::Bench(BenchCmd::Train(a)) => exp::cli::run_bench_train(&a),
        Cmd::Bench(BenchCmd::Finetune(a)) => exp::bench_finetune::run(&a),
        Cmd::Bench(BenchCmd::Memory(a)) => exp::bench_memory::run(&a),
        Cmd::Morph(c) => sim::cli::run_morph(c),
        Cmd::Env(c) => sim::cli::run_env(c),
        Cmd::Policy(c) => exp::cli::run_policy(c),
        Cmd::Pretrain(a) => exp::cli::run_pretrain(&a),
        Cmd::Finetune(a) => exp::cli::run_finetune(&a),
        Cmd::Adapter(c) => peft::cli::run(c),
        Cmd::Eval(a) => exp::cli::run_eval(&a),
        Cmd::Demo(a) => demo::cli::run_demo(&a),
        Cmd::Stats(c) => stats::cli::run(c),
        Cmd::Sweep(c) => sweep::cli::run_sweep(c),
        Cmd::Report(a) => report::cli::run(&a),
    });
    if let Err(e) = result {
        // a stop for SIGTERM/SIGINT after saving is not an error: 128 + n
        match e.downcast_ref::<morphadapt::util::signals::Stopped>() {
            Some(stop) => eprintln!("{stop}"),
            None => eprintln!("error: {e:#}"),
        }
        std::process::exit(morphadapt::util::signals::exit_status(&e));
    }
}
