//! `morphadapt env rollout` and `morphadapt bench env`.
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::physics::PhysicsParams;
use super::physics_config::PhysicsArgs;
use super::rollout::{rollout, ActionKind, RolloutSpec};
use super::task::TaskKind;
use super::vec_env::{list_robot_files, Robot, VecEnv};

#[derive(clap::Subcommand, Debug)]
pub enum EnvCmd {
    /// One environment with fixed (zero) or uniformly random actions.
    Rollout {
        #[arg(long)]
        robot: PathBuf,
        #[arg(long, value_enum, default_value = "flat")]
        task: TaskKind,
        #[arg(long, default_value_t = 1000)]
        steps: u32,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, value_enum, default_value = "zero")]
        actions: ActionKind,
        /// Keep stepping after a termination (no reset), for drop tests.
        #[arg(long)]
        no_terminate: bool,
        #[command(flatten)]
        physics: PhysicsArgs,
        /// Half-width of the uniform reset noise (default: the task's 5e-3).
        #[arg(long)]
        reset_noise: Option<f32>,
        #[arg(long)]
        json: bool,
    },
}

#[derive(clap::Args, Debug)]
pub struct BenchEnvArgs {
    /// A directory of robot files (its `xml/` subdirectory if present).
    #[arg(long)]
    pub robots: PathBuf,
    /// Use the first K robots in file-name order.
    #[arg(long)]
    pub limit: Option<usize>,
    #[arg(long, value_enum, default_value = "flat")]
    pub task: TaskKind,
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Environments per robot.
    #[arg(long, default_value_t = 1)]
    pub envs_per_robot: usize,
    /// Control steps per environment.
    #[arg(long, default_value_t = 200)]
    pub steps: usize,
    #[command(flatten)]
    pub physics: PhysicsArgs,
    /// Instead of timing: hold every action at +1, then at −1, for
    /// `--steps` control steps and report how far joints pass their limits
    /// (fraction of the range; solver study).
    #[arg(long)]
    pub overshoot: bool,
    #[arg(long)]
    pub json: bool,
}

pub fn run_env(cmd: EnvCmd) -> Result<()> {
    match cmd {
        EnvCmd::Rollout {
            robot,
            task,
            steps,
            seed,
            actions,
            no_terminate,
            physics,
            reset_noise,
            json,
        } => {
            // The full load (MuJoCo-style compile + rapier) so a non-UNIMAL
            // file is refused here exactly as in training.
            let loaded = Robot::load(&robot)?;
            let params = physics.resolve()?;
            if let Some(c) = reset_noise {
                if !(c >= 0.0 && c.is_finite()) {
                    bail!("--reset-noise must be finite and ≥ 0");
                }
            }
            let r = rollout(
                &loaded.template,
                &RolloutSpec {
                    task,
                    steps: steps as usize,
                    seed,
                    actions,
                    no_terminate,
                    reset_noise,
                    params,
                },
            );
            let p = r.torso_final;
            let out = serde_json::json!({
                "steps": r.steps,
                "return": r.ret,
                "terminated_at": r.terminated_at,
                "torso_final": p,
                "qpos_final": r.qpos_final,
                "params": params,
                // diag(M⁻¹) of each actuated DoF at the rest pose, armature
                // included (actuator order): the multibody's inertia as
                // rapier sees it, for comparison with MuJoCo's; and the
                // factor the speculative cut uses
                "inv_inertia": loaded.template.actuators.iter().map(|a| a.rest_inv_inertia).collect::<Vec<_>>(),
                "inv_inertia_cut": loaded.template.actuators.iter().map(|a| a.inv_inertia).collect::<Vec<_>>(),
            });
            if json {
                println!("{out}");
            } else {
                println!(
                    "{}: {} steps, return {:.3}, terminated at {:?}, torso ({:.3}, {:.3}, {:.3})",
                    robot.display(),
                    r.steps,
                    r.ret,
                    r.terminated_at,
                    p[0],
                    p[1],
                    p[2]
                );
            }
            Ok(())
        }
    }
}

pub fn run_bench_env(a: &BenchEnvArgs) -> Result<()> {
    if a.threads == 0 {
        bail!("--threads must be at least 1");
    }
    let mut files = list_robot_files(&a.robots)?;
    if let Some(k) = a.limit {
        files.truncate(k);
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(a.threads)
        .build()
        .context("building the rayon pool")?;
    let num_envs = (files.len() * a.envs_per_robot).max(a.threads);
    let p = a.physics.resolve()?;
    if a.overshoot {
        return pool.install(|| run_overshoot(a, &files, p));
    }
    let (steps_per_s, total, cpu_s, unstable) =
        pool.install(|| -> Result<(f64, usize, Option<f64>, u64)> {
            let mut venv = VecEnv::with_params(&files, a.task, num_envs, 0, p)?;
            // Envs i take robot i mod M so every robot is stepped.
            venv.assign_robots_round_robin();
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let mut actions = vec![0.0f32; num_envs * super::layout::ACT_SLOTS];
            // Warm-up (page-in, first contacts).
            venv.step(&actions);
            let bar = crate::util::progress::bar(a.steps as u64, "steps");
            let c0 = process_cpu_seconds();
            let t0 = Instant::now();
            for _ in 0..a.steps {
                for x in actions.iter_mut() {
                    *x = rng.gen_range(-1.0..=1.0);
                }
                venv.step(&actions);
                bar.inc(1);
            }
            let dt = t0.elapsed().as_secs_f64();
            bar.finish_and_clear();
            let cpu = match (c0, process_cpu_seconds()) {
                (Some(a), Some(b)) if b > a => Some(b - a),
                _ => None,
            };
            Ok((
                (a.steps * num_envs) as f64 / dt,
                a.steps * num_envs,
                cpu,
                venv.unstable_episodes(),
            ))
        })?;
    let per_core = steps_per_s / a.threads as f64;
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "env_steps_per_s": steps_per_s,
                "per_core": per_core,
                "threads": a.threads,
                "robots": files.len(),
                "num_envs": num_envs,
                "env_steps": total,
                "task": format!("{:?}", a.task).to_lowercase(),
                // env steps per CPU-second: robust to other load on the machine
                "per_cpu_s": cpu_s.map(|c| total as f64 / c),
                "unstable_episodes": unstable,
                "params": p,
            })
        );
    } else {
        println!(
            "{} robots, {num_envs} envs, {} threads: {:.0} env steps/s ({:.0} per core)",
            files.len(),
            a.threads,
            steps_per_s,
            per_core
        );
    }
    Ok(())
}

/// Joint-limit overshoot under full torque: one env per robot, every action
/// +1 then −1 for `a.steps` steps from a fresh reset; the rescaled joint
/// angle (0 … 1 within the range) is read from the observation, so an
/// overshoot is `max(q − 1, −q)` as a fraction of the range.
fn run_overshoot(a: &BenchEnvArgs, files: &[PathBuf], p: PhysicsParams) -> Result<()> {
    use super::layout::{ACT_SLOTS, JOINTS_PER_LIMB, JOINT_FEATS, LIMB_FEATS, MAX_LIMBS};
    use super::observation::{F_JOINT, J_GEAR, J_QPOS};
    let mut per_robot = vec![0.0f32; files.len()];
    for sign in [1.0f32, -1.0] {
        let mut venv = VecEnv::with_params(files, a.task, files.len(), 0, p)?;
        venv.assign_robots_round_robin();
        let actions = vec![sign; files.len() * ACT_SLOTS];
        for _ in 0..a.steps {
            venv.step(&actions);
            let obs = venv.obs().obs;
            for (e, worst) in per_robot.iter_mut().enumerate() {
                for b in 1..MAX_LIMBS {
                    for j in 0..JOINTS_PER_LIMB {
                        let at =
                            e * MAX_LIMBS * LIMB_FEATS + b * LIMB_FEATS + F_JOINT + j * JOINT_FEATS;
                        if obs[at + J_GEAR] > 0.0 {
                            let q = obs[at + J_QPOS];
                            *worst = worst.max(q - 1.0).max(-q);
                        }
                    }
                }
            }
        }
    }
    let mut sorted = per_robot.clone();
    sorted.sort_by(|x, y| x.total_cmp(y));
    let median = sorted[sorted.len() / 2];
    let over = |t: f32| per_robot.iter().filter(|&&x| x > t).count();
    println!(
        "{}",
        serde_json::json!({
            "robots": files.len(),
            "steps": a.steps,
            "max_overshoot": sorted.last(),
            "median_robot_overshoot": median,
            "robots_over_5pct": over(0.05),
            "robots_over_10pct": over(0.10),
            "per_robot": per_robot,
            "params": p,
        })
    );
    Ok(())
}

/// User + system CPU time of this process (all threads), from /proc.
fn process_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime, stime are 14, 15.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = f.get(11)?.parse().ok()?;
    let stime: f64 = f.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}
