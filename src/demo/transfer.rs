//! `morphadapt demo`: the transfer in one command. A pretrained base (the
//! shipped flat base unless `--base`) meets a robot it has never seen
//! (`--robot`, else the first generated robot that passes the viability
//! test); the base is evaluated zero-shot, then finetuned with the decoder,
//! LoRA in the last layer, a prefix at the last layer and end to end, each
//! with the same step budget. The runs are a one-seed sweep (plan, pool,
//! report), so they resume and report like any sweep.

pub use super::targets::Row;
use super::targets::{Targets, E2E, ZERO_SHOT};
use crate::exp::metrics::read_rows;
use crate::exp::quick::viable_robots;
use crate::model::actor_critic::infer_config;
use crate::sweep::plan::{write_plan, Plan, PlanRun};
use crate::sweep::pool::run_pool;
use crate::sweep::spec::Spec;
use crate::sweep::task::RunResult;
use crate::util::atomic::write_atomic;
use crate::util::paths::{record_string, relative_to};
use anyhow::{bail, Context, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// configs/finetune/demo.toml, built into the binary.
pub const DEMO_FINETUNE: &str = include_str!("../../configs/finetune/demo.toml");
/// The shipped base the demo adapts, relative to the repository root. Seed
/// 3: on the default robot s1 only stands, and its prefix falls below Zero
/// Shot under every setting tried, where s3's every method clears the
/// targets (docs/results/demo/README.md, "Base s3, the demo's base").
pub const SHIPPED_BASE: &str = "assets/bases/flat-mujoco-s3/base.safetensors";
/// Env steps per finetune run (default): 400k, because on base s1 the decoder
/// left the standing gait on the default robot only after ~350k.
pub const DEMO_STEPS: u64 = 400_000;
/// Evaluation episodes of each method's final policy (sampled actions).
pub const DEMO_EVAL_EPISODES: usize = 16;
/// Seed of every finetune run unless `--seed` says otherwise.
pub const DEMO_SEED: u64 = 1;

/// What `demo` was given: a new demo takes the defaults for what was left
/// out, a picked-up one its plan's (and refuses a given value that differs).
pub struct TransferOptions {
    pub base: Option<PathBuf>,
    pub robot: Option<PathBuf>,
    pub out: Option<PathBuf>,
    /// Default: DEMO_STEPS.
    pub steps: Option<u64>,
    /// Default: DEMO_SEED.
    pub seed: Option<u64>,
    pub jobs: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct TransferResult {
    /// The robot and the base: printed (`--json`) relative to the working
    /// directory, as a path given on the command line is.
    #[serde(serialize_with = "from_working_dir")]
    pub robot: PathBuf,
    #[serde(serialize_with = "from_working_dir")]
    pub base: PathBuf,
    /// The seed of every finetune run.
    pub seed: u64,
    /// Env steps of each finetune run.
    pub steps: u64,
    pub rows: Vec<Row>,
    /// This call's wall time, robot search to report; none when it picked
    /// up an earlier call's demo (whose time it does not know).
    pub wall_s: Option<f64>,
    /// The demo's targets, checked on `rows` and `wall_s`.
    pub targets: Targets,
    /// Where the runs and report.html are.
    #[serde(skip)]
    pub dir: PathBuf,
}

/// `p` relative to the working directory (as it is when either cannot be
/// resolved).
fn from_working_dir<S: serde::Serializer>(p: &Path, s: S) -> Result<S::Ok, S::Error> {
    let rel = std::env::current_dir()
        .ok()
        .and_then(|here| relative_to(p, &here).ok())
        .map_or_else(|| p.display().to_string(), |r| record_string(&r));
    s.serialize_str(&rel)
}

/// The shipped base: under the working directory, else under the source
/// tree the binary was built from.
pub fn shipped_base() -> Result<PathBuf> {
    let here = PathBuf::from(SHIPPED_BASE);
    if here.is_file() {
        return Ok(here);
    }
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join(SHIPPED_BASE);
    if built.is_file() {
        return Ok(built);
    }
    bail!(
        "no shipped base: neither ./{SHIPPED_BASE} nor {} exists; pass --base CK (a checkpoint of `morphadapt pretrain`)",
        built.display()
    )
}

/// The demo's methods: TOML `[[method]]` tables for a base of `layers`
/// encoder layers (the last one is `layers - 1`).
fn methods(layers: usize) -> String {
    let last = layers - 1;
    format!(
        r#"
[[method]]
name = "{ZERO_SHOT}"
method = "zero-shot"

[[method]]
name = "Decoder Only"
method = "decoder"

[[method]]
name = "Lora (layer {last})"
group = "Lora"
method = "lora"
layers = [{last}]
lora_targets = ["attn", "mlp"]
rank = 8
alpha = 16

[[method]]
name = "Prefix (layer {last})"
group = "Prefix"
method = "prefix"
prefix_tokens = 10
prefix_layer = {last}
prefix_init = "normal"

[[method]]
name = "{E2E}"
group = "Full Model"
method = "e2e"
"#
    )
}

fn toml_str(p: &Path) -> String {
    toml::Value::String(p.to_string_lossy().into_owned()).to_string()
}

fn new_dir_name() -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    std::env::temp_dir().join(format!("morphadapt-demo-{}-{secs}", std::process::id()))
}

fn canonical(p: &Path, what: &str) -> Result<PathBuf> {
    p.canonicalize()
        .with_context(|| format!("{what} {}: not found", p.display()))
}

/// A picked-up demo runs as it was planned: each option given again must
/// agree with its plan (its first run, whose `base` and `robot` are the
/// plan's resolved paths), so that the table never names another base,
/// robot, seed or budget than the runs had.
fn check_pick_up(
    dir: &Path,
    run: &PlanRun,
    base: &Path,
    robot: &Path,
    o: &TransferOptions,
) -> Result<()> {
    let refuse = |flag: &str, now: String, then: String| -> Result<()> {
        if now != then {
            bail!(
                "{} holds a demo with {flag} {then}; this call's {flag} {now} differs: leave \
                 {flag} out to pick that demo up, or choose another --out",
                dir.display()
            );
        }
        Ok(())
    };
    let show = |p: &Path| p.display().to_string();
    if let Some(b) = &o.base {
        refuse("--base", show(&canonical(b, "base")?), show(base))?;
    }
    if let Some(r) = &o.robot {
        refuse("--robot", show(&canonical(r, "robot")?), show(robot))?;
    }
    if let Some(n) = o.steps {
        refuse("--steps", n.to_string(), run.steps.to_string())?;
    }
    if let Some(n) = o.seed {
        refuse("--seed", n.to_string(), run.seed.to_string())?;
    }
    Ok(())
}

/// Plans (or picks up) the demo's sweep in `dir`, runs it, writes the report.
pub fn transfer(o: &TransferOptions) -> Result<TransferResult> {
    let started = std::time::Instant::now();
    let dir = o.out.clone().unwrap_or_else(new_dir_name);
    let spec_path = dir.join("demo.toml");
    let picked_up = dir.join("plan.jsonl").is_file();
    // a new demo's base, loaded once: it must load before anything is written
    let mut new_base = None;
    if picked_up {
        eprintln!("demo: picking up the demo in {}", dir.display());
    } else {
        let base = match &o.base {
            Some(b) => b.clone(),
            None => shipped_base()?,
        };
        let base = canonical(&base, "base")?;
        let ck = crate::model::checkpoint::Checkpoint::load(&base)?;
        let mc = infer_config(&ck).with_context(|| format!("base {}", base.display()))?;
        if dir.exists() && std::fs::read_dir(&dir).map_or(true, |mut d| d.next().is_some()) {
            bail!(
                "{} already exists and is not a demo directory: choose another --out",
                dir.display()
            );
        }
        // a given robot must load before anything is written
        let given = match &o.robot {
            Some(r) => {
                let p =
                    std::path::absolute(r).with_context(|| format!("resolving {}", r.display()))?;
                crate::sim::vec_env::Robot::load(&p)?;
                Some(p)
            }
            None => None,
        };
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let robot = match given {
            Some(p) => p,
            None => {
                let (files, tried) = viable_robots(1, &dir)?;
                eprintln!(
                    "demo: generated {tried} UNIMAL robots, kept the first that stands and survives random actions"
                );
                std::path::absolute(&files[0])?
            }
        };
        let cfg = dir.join("finetune.toml");
        write_atomic(&cfg, DEMO_FINETUNE.as_bytes())?;
        // the spec's paths are relative to its own directory, the demo's
        let in_dir = |p: &Path| relative_to(p, &dir).map(|r| PathBuf::from(record_string(&r)));
        let spec = format!(
            "name = \"demo\"\ntask = \"flat\"\nconfig = \"finetune.toml\"\nbases = [{}]\nrobots = [{}]\nseeds = 1\nfirst_seed = {}\nsteps = {}\neval_episodes = {DEMO_EVAL_EPISODES}\n{}",
            toml_str(&in_dir(&base)?),
            toml_str(&in_dir(&robot)?),
            o.seed.unwrap_or(DEMO_SEED),
            o.steps.unwrap_or(DEMO_STEPS),
            methods(mc.layers)
        );
        write_atomic(&spec_path, spec.as_bytes())?;
        write_plan(&Spec::load(&spec_path)?, &dir)?;
        new_base = Some((base, mc));
    }
    let plan = Plan::load(&dir)?;
    let resolved = |p: &Path| {
        let p = plan.resolve(p);
        p.canonicalize().unwrap_or(p)
    };
    let robot = resolved(&plan.runs[0].robot_file);
    let (base, mc) = match new_base {
        Some(loaded) => loaded,
        None => {
            let base = resolved(&plan.runs[0].base);
            check_pick_up(&dir, &plan.runs[0], &base, &robot, o)?;
            let base = canonical(&base, "base")?;
            let ck = crate::model::checkpoint::Checkpoint::load(&base)?;
            let mc = infer_config(&ck).with_context(|| format!("base {}", base.display()))?;
            (base, mc)
        }
    };
    eprintln!(
        "demo: base {} ({} layers, d {}), robot {}; {} env steps per method, seed {}; runs in {}",
        base.display(),
        mc.layers,
        mc.d_model,
        robot.display(),
        plan.runs[0].steps,
        plan.runs[0].seed,
        dir.display()
    );
    let outcome = run_pool(&dir, o.jobs)?;
    if outcome.code != 0 {
        // stopped by a signal: the runs resume with the same command
        std::process::exit(outcome.code);
    }
    if outcome.done < outcome.total {
        bail!(
            "{} of the demo's {} runs did not finish: see {} and `morphadapt sweep status {}`",
            outcome.total - outcome.done,
            outcome.total,
            dir.join("logs").display(),
            dir.display()
        );
    }
    let report = crate::report::Report::build(&dir, 2000, 0)?;
    let report_dir = dir.join("report");
    if report_dir.exists() {
        std::fs::remove_dir_all(&report_dir)
            .with_context(|| format!("replacing {}", report_dir.display()))?;
    }
    report.write(&report_dir)?;
    let mut rows = Vec::new();
    for r in &plan.runs {
        let run_dir = plan.dir.run(&r.id);
        let res = RunResult::load(&run_dir.join("result.json"))?;
        let wall_s = read_rows(&run_dir.join("metrics.jsonl"))
            .ok()
            .and_then(|rows| rows.last().map(|x| x.wall_s))
            .unwrap_or(0.0);
        rows.push(Row {
            method: r.method.clone(),
            trainable_params: res.trainable_params,
            trainable_ratio: res.trainable_ratio,
            return_mean: res.final_return_mean,
            return_std: res.final_return_std,
            wall_s,
        });
    }
    let wall_s = (!picked_up).then(|| started.elapsed().as_secs_f64());
    let targets = Targets::check(&rows, wall_s);
    Ok(TransferResult {
        robot,
        base,
        seed: plan.runs[0].seed,
        steps: plan.runs[0].steps,
        rows,
        wall_s,
        targets,
        dir,
    })
}

impl TransferResult {
    /// The demo's table: method, trainable params, trainable %, return
    /// (mean ± std over the evaluation episodes), its gain over Zero Shot
    /// (✗: under the 20 % target), wall time; then the targets.
    pub fn table(&self) -> String {
        let mut s = format!(
            "{:<22} {:>16} {:>11} {:>20} {:>13} {:>8}\n",
            "method",
            "trainable params",
            "trainable %",
            "return (mean ± std)",
            "vs Zero Shot",
            "wall s"
        );
        let zs = self
            .rows
            .iter()
            .find(|r| r.method == ZERO_SHOT)
            .map(|r| r.return_mean);
        for r in &self.rows {
            let gain = match zs {
                Some(z) if r.method != ZERO_SHOT => {
                    let miss = self.targets.below_floor.contains(&r.method);
                    format!(
                        "{:+.1}{}",
                        r.return_mean - z,
                        if miss { " ✗" } else { "  " }
                    )
                }
                _ => "–  ".to_string(),
            };
            s.push_str(&format!(
                "{:<22} {:>16} {:>11.4} {:>20} {:>13} {:>8.0}\n",
                r.method,
                crate::peft::counts::thousands(r.trainable_params as usize),
                100.0 * r.trainable_ratio,
                format!("{:.1} ± {:.1}", r.return_mean, r.return_std),
                gain,
                r.wall_s
            ));
        }
        s.push('\n');
        s.push_str(&self.targets.summary(&self.rows, self.wall_s));
        s
    }
}
