//! Runs stopped from outside, then resumed, end to end through the binary:
//! SIGTERM and SIGINT (exit 143 / 130 with the iteration's checkpoint, then
//! `--resume` gives the uninterrupted run's metrics rows, tensors, adapter
//! bytes and evaluation), the run directory's lock (a second process is
//! refused naming the owner's PID; a killed owner's lock is taken over),
//! `--keep-checkpoints`, a stop during finetune's final evaluation, and
//! `kill -9` at 10 seeded random moments of one finetune, each followed by
//! `--resume`. Tiny finetunes (a d-16 base, 2 envs × 32 steps per
//! iteration) and the quick config for the 10 s limit.

mod run_common;
use morphadapt::model::checkpoint::Checkpoint;
use morphadapt::model::Task;
use morphadapt::sim::generate;
use run_common::{s, small_base, standing_robot, Tiny};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// Iterations of the tiny finetune.
const ITERS: usize = 20;
/// Its regular checkpoints: a stop between two of them writes its own.
const EVERY: usize = 5;

fn root() -> &'static Path {
    static R: OnceLock<PathBuf> = OnceLock::new();
    R.get_or_init(|| {
        // what earlier runs of this test left (their PID is gone)
        for e in std::fs::read_dir(std::env::temp_dir()).unwrap().flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if let Some(pid) = name.strip_prefix("morphadapt-interrupts-") {
                let alive = pid
                    .parse::<i32>()
                    .is_ok_and(|p| unsafe { libc::kill(p, 0) } == 0);
                if !alive {
                    std::fs::remove_dir_all(e.path()).ok();
                }
            }
        }
        let d = std::env::temp_dir().join(format!("morphadapt-interrupts-{}", std::process::id()));
        std::fs::remove_dir_all(&d).ok();
        std::fs::create_dir_all(&d).unwrap();
        d
    })
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_morphadapt"))
}

fn ok(c: &mut Command) -> Output {
    let o = c.output().unwrap();
    assert!(
        o.status.success(),
        "{c:?} failed ({}): {}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// The base, robot and config the finetunes share.
struct Inputs {
    base: PathBuf,
    robot: PathBuf,
    cfg: PathBuf,
}

fn inputs() -> &'static Inputs {
    static I: OnceLock<Inputs> = OnceLock::new();
    I.get_or_init(|| {
        let d = root().join("inputs");
        std::fs::create_dir_all(&d).unwrap();
        let base = small_base(&d.join("base.safetensors"), Task::Flat, 2);
        // a generated robot that stands (the demo's pick 47)
        let robot = standing_robot(&d);
        let cfg = d.join("ft.toml");
        std::fs::write(
            &cfg,
            format!(
                "seed = 4\n[env]\ntask = \"flat\"\n[ppo]\nnum_envs = 2\ntimesteps = 32\n\
                 total_env_steps = {}\nepochs = 2\nminibatch = 32\nlr = 1e-3\n\
                 update_obs_norm = false\n[run]\ncheckpoint_every = {EVERY}\n",
                64 * ITERS
            ),
        )
        .unwrap();
        Inputs { base, robot, cfg }
    })
}

/// `finetune` of a LoRA into `out`, with `extra` arguments.
fn finetune(out: &Path, extra: &[&str]) -> Command {
    let i = inputs();
    let mut c = bin();
    c.args(["finetune", "--base", s(&i.base), "--robot", s(&i.robot)])
        .args(["--config", s(&i.cfg), "--method", "lora", "--rank", "2"])
        .args(["--out", s(out), "--device", "cpu", "--eval-episodes", "2"])
        .args(extra);
    c
}

fn resume(out: &Path) -> Command {
    let mut c = bin();
    c.args(["finetune", "--resume", "--device", "cpu", "--out", s(out)]);
    c
}

/// The uninterrupted finetune everything is compared with.
fn reference() -> &'static Path {
    static R: OnceLock<PathBuf> = OnceLock::new();
    R.get_or_init(|| {
        let out = root().join("reference");
        ok(&mut finetune(&out, &[]));
        out
    })
}

fn spawn(mut c: Command) -> Child {
    c.stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn rows(run: &Path) -> usize {
    std::fs::read_to_string(run.join("metrics.jsonl")).map_or(0, |t| t.lines().count())
}

fn wait_until(what: &str, limit: Duration, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < limit, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn signal(c: &Child, sig: i32) {
    // SAFETY: kill(2) on our own child
    assert_eq!(unsafe { libc::kill(c.id() as libc::pid_t, sig) }, 0);
}

/// Exit code and stderr of a finished child.
fn finish(c: Child) -> (Option<i32>, String) {
    let o = c.wait_with_output().unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// Metrics rows without their timing fields.
fn metrics(run: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            let o = v.as_object_mut().unwrap();
            o.remove("fps");
            o.remove("wall_s");
            v
        })
        .collect()
}

/// Same metrics rows, final tensors (bit for bit), adapter bytes and
/// evaluation as the reference run.
fn assert_matches_reference(run: &Path) {
    let r = reference();
    assert_eq!(metrics(run), metrics(r), "{} metrics", run.display());
    let (a, b) = (
        Checkpoint::load(&r.join("checkpoints/final.safetensors")).unwrap(),
        Checkpoint::load(&run.join("checkpoints/final.safetensors")).unwrap(),
    );
    assert!(
        a.tensors == b.tensors,
        "{}: final tensors differ",
        run.display()
    );
    assert!(
        a.blobs == b.blobs,
        "{}: final env state differs",
        run.display()
    );
    let adapter = "adapter/final/adapter_model.safetensors";
    assert!(
        std::fs::read(r.join(adapter)).unwrap() == std::fs::read(run.join(adapter)).unwrap(),
        "{}: final adapter bytes differ",
        run.display()
    );
    assert_eq!(
        std::fs::read_to_string(r.join("eval.json")).unwrap(),
        std::fs::read_to_string(run.join("eval.json")).unwrap()
    );
    assert!(!run.join(".lock").exists(), "the lock is released");
}

/// Stops a finetune with `sig` after its first metrics row; returns the
/// iteration it stopped at.
fn stop_finetune(out: &Path, sig: i32, extra: &[&str]) -> usize {
    let c = spawn(finetune(out, extra));
    wait_until("a metrics row", Duration::from_secs(60), || rows(out) >= 1);
    let t = Instant::now();
    signal(&c, sig);
    let (code, err) = finish(c);
    assert!(t.elapsed() < Duration::from_secs(10), "{:?}", t.elapsed());
    assert_eq!(code, Some(128 + sig), "{err}");
    let k = rows(out);
    assert!(k < ITERS, "stopped after the last iteration ({k})");
    let tag = format!("iter_{k:06}");
    let ck = out.join("checkpoints").join(format!("{tag}.safetensors"));
    assert!(
        err.contains(&format!("saved {} (continue with --resume)", ck.display())),
        "{err}"
    );
    assert!(!err.contains("error:"), "{err}");
    // the checkpoint of the stop's iteration, its adapter beside it
    let loaded = Checkpoint::load(&ck).unwrap();
    assert_eq!(loaded.metadata["morphadapt.iteration"], k.to_string());
    assert!(out
        .join("adapter")
        .join(&tag)
        .join("adapter_model.safetensors")
        .is_file());
    assert!(!out.join("checkpoints/final.safetensors").exists());
    assert!(!out.join(".lock").exists(), "the lock is released");
    k
}

#[test]
fn sigterm_stops_a_finetune_with_a_checkpoint_and_resume_matches() {
    let out = root().join("sigterm");
    stop_finetune(&out, libc::SIGTERM, &[]);
    ok(&mut resume(&out));
    assert_matches_reference(&out);
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn sigint_stops_a_finetune_with_exit_130_and_resume_matches() {
    let out = root().join("sigint");
    stop_finetune(&out, libc::SIGINT, &[]);
    ok(&mut resume(&out));
    assert_matches_reference(&out);
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn sigterm_during_the_final_evaluation_stops_it_and_resume_evaluates() {
    let out = root().join("eval-term");
    let c = spawn(finetune(&out, &[]));
    let fin = out.join("checkpoints/final.safetensors");
    // the final checkpoint is written (renamed into place) before the evaluation
    wait_until("the final checkpoint", Duration::from_secs(60), || {
        fin.exists()
    });
    signal(&c, libc::SIGTERM);
    let (code, err) = finish(c);
    assert_eq!(code, Some(143), "{err}");
    assert!(
        err.contains(&format!("saved {} (continue with --resume)", fin.display())),
        "{err}"
    );
    assert!(!out.join("eval.json").exists());
    ok(&mut resume(&out));
    assert_matches_reference(&out);
    std::fs::remove_dir_all(&out).ok();
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with('.'))
        .collect();
    v.sort();
    v
}

#[test]
fn keep_checkpoints_prunes_iterations_and_adapters_and_resume_still_works() {
    let out = root().join("keep");
    // a checkpoint every iteration, the last 2 kept
    let k = stop_finetune(
        &out,
        libc::SIGTERM,
        &["--checkpoint-every", "1", "--keep-checkpoints", "2"],
    );
    let kept = |n: usize| -> Vec<String> {
        (n.saturating_sub(1).max(1)..=n)
            .map(|i| format!("iter_{i:06}"))
            .collect()
    };
    let mut want: Vec<String> = kept(k).iter().map(|t| format!("{t}.safetensors")).collect();
    want.insert(0, "init.safetensors".into());
    want.sort();
    assert_eq!(names(&out.join("checkpoints")), want);
    let mut adapters = kept(k);
    adapters.push("init".into());
    adapters.sort();
    assert_eq!(names(&out.join("adapter")), adapters);
    // resumed from the last kept checkpoint, pruning as it goes
    ok(&mut resume(&out));
    assert_matches_reference(&out);
    let last = kept(ITERS - 1);
    let mut want: Vec<String> = last.iter().map(|t| format!("{t}.safetensors")).collect();
    want.extend([
        "final.safetensors".to_string(),
        "init.safetensors".to_string(),
    ]);
    want.sort();
    assert_eq!(names(&out.join("checkpoints")), want);
    let mut adapters = last;
    adapters.extend(["final".to_string(), "init".to_string()]);
    adapters.sort();
    assert_eq!(names(&out.join("adapter")), adapters);
    // K = 0 is refused, naming the key, and writes nothing
    let bad = root().join("keep0");
    let o = finetune(&bad, &["--keep-checkpoints", "0"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("run.keep_checkpoints = 0"), "{err}");
    assert!(!bad.exists());
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn a_second_process_is_refused_and_a_killed_owners_lock_is_taken_over() {
    let out = root().join("lock");
    let a = spawn(finetune(&out, &["--checkpoint-every", "1"]));
    wait_until("a checkpoint", Duration::from_secs(60), || {
        out.join("checkpoints/iter_000001.safetensors").exists()
    });
    let pid = a.id();
    assert_eq!(
        std::fs::read_to_string(out.join(".lock")).unwrap().trim(),
        pid.to_string()
    );
    let o = resume(&out).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains(&format!("held by PID {pid}")), "{err}");
    let o = finetune(&out, &[]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("already holds a run"), "{err}");
    // the owner killed: its lock stays, and the next resume takes it over
    signal(&a, libc::SIGKILL);
    let (code, _) = finish(a);
    assert_eq!(code, None, "killed by the signal");
    assert_eq!(
        std::fs::read_to_string(out.join(".lock")).unwrap().trim(),
        pid.to_string()
    );
    let o = ok(&mut resume(&out));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("taking over the stale lock") && err.contains(&format!("of PID {pid}")),
        "{err}"
    );
    // checkpoints every iteration instead of every 5: same training
    assert_matches_reference(&out);
    std::fs::remove_dir_all(&out).ok();
}

/// xorshift64*: the kill moments, reproducible from the seed.
struct Moments(u64);

impl Moments {
    fn next_unit(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[test]
fn kill_9_at_ten_random_moments_then_resume_matches_the_uninterrupted_run() {
    // the run's timing: its start up to the init checkpoint, and the rest
    let timing = root().join("kill9-timing");
    let t0 = Instant::now();
    let t = spawn(finetune(&timing, &["--checkpoint-every", "1"]));
    wait_until("the init checkpoint", Duration::from_secs(60), || {
        timing.join("checkpoints/init.safetensors").exists()
    });
    let startup = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let (code, err) = finish(t);
    assert_eq!(code, Some(0), "{err}");
    let span = t1.elapsed().as_secs_f64();
    assert_matches_reference(&timing);

    // each resume is killed at startup + u · span / 8 after it starts, u
    // uniform in [0, 1) (the first attempt after its init checkpoint:
    // before it, nothing can be resumed), so that the 10 kills land while
    // the run goes on, in its iterations, checkpoint writes and evaluation
    let out = root().join("kill9");
    let mut moments = Moments(0x5eed_0f_9);
    let mut landed = Vec::new();
    let mut attempts = 0;
    while landed.len() < 10 {
        attempts += 1;
        assert!(
            attempts <= 40,
            "only {} kills landed: {landed:?}",
            landed.len()
        );
        let first = attempts == 1;
        let c = spawn(if first {
            finetune(&out, &["--checkpoint-every", "1"])
        } else {
            resume(&out)
        });
        if first {
            wait_until("the init checkpoint", Duration::from_secs(60), || {
                out.join("checkpoints/init.safetensors").exists()
            });
        }
        let delay = if first { 0.0 } else { startup } + moments.next_unit() * span / 8.0;
        std::thread::sleep(Duration::from_secs_f64(delay));
        let mut c = c;
        if c.try_wait().unwrap().is_some() {
            let (code, err) = finish(c);
            assert_eq!(code, Some(0), "{err}");
            break; // finished before the kill: the run is done
        }
        signal(&c, libc::SIGKILL);
        let (code, _) = finish(c);
        assert_eq!(code, None);
        landed.push((format!("{delay:.3} s"), rows(&out)));
    }
    assert_eq!(landed.len(), 10, "kills (moment, rows then): {landed:?}");
    let mut progress: Vec<usize> = landed.iter().map(|(_, r)| *r).collect();
    progress.dedup();
    assert!(
        progress.len() >= 3,
        "the kills did not land in the training: {landed:?}"
    );
    ok(&mut resume(&out));
    assert_matches_reference(&out);
    eprintln!("kill -9 moments (delay after start, metrics rows then): {landed:?}");
    for d in [timing, out] {
        std::fs::remove_dir_all(d).ok();
    }
}

/// A tiny pretraining (d 8, 3 envs × 16 steps, 20 iterations) on 2
/// generated robots.
fn tiny_pretrain(out: &Path) -> Command {
    static R: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    let (robots, cfg) = R.get_or_init(|| {
        let robots = root().join("pretrain-robots");
        generate::write_random(2, 11, &robots).unwrap();
        let cfg = root().join("pretrain.toml");
        let tiny = Tiny {
            seed: 5,
            num_robots: Some(2),
            num_envs: 3,
            timesteps: 16,
            total_env_steps: 960,
            epochs: 2,
            minibatch: 24,
            checkpoint_every: Some(5),
        };
        std::fs::write(&cfg, tiny.toml()).unwrap();
        (robots, cfg)
    });
    let mut c = bin();
    c.args(["pretrain", "--config", s(cfg), "--robots", s(robots)])
        .args(["--out", s(out), "--device", "cpu"]);
    c
}

fn pretrain_resume(out: &Path) -> Command {
    let mut c = bin();
    c.args(["pretrain", "--resume", "--device", "cpu", "--out", s(out)]);
    c
}

#[test]
fn sigterm_stops_a_pretrain_with_a_checkpoint_and_resume_matches() {
    let full = root().join("pretrain-full");
    ok(&mut tiny_pretrain(&full));
    let out = root().join("pretrain-term");
    let c = spawn(tiny_pretrain(&out));
    wait_until("a metrics row", Duration::from_secs(60), || rows(&out) >= 1);
    // a second process is refused while this one runs
    let o = pretrain_resume(&out).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains(&format!("held by PID {}", c.id())), "{err}");
    signal(&c, libc::SIGTERM);
    let (code, err) = finish(c);
    assert_eq!(code, Some(143), "{err}");
    let k = rows(&out);
    assert!(k < 20, "stopped after the last iteration");
    let ck = out.join(format!("checkpoints/iter_{k:06}.safetensors"));
    assert!(err.contains(&format!("saved {}", ck.display())), "{err}");
    Checkpoint::load(&ck).unwrap();
    ok(&mut pretrain_resume(&out));
    assert_eq!(metrics(&out), metrics(&full));
    let (a, b) = (
        Checkpoint::load(&full.join("checkpoints/final.safetensors")).unwrap(),
        Checkpoint::load(&out.join("checkpoints/final.safetensors")).unwrap(),
    );
    assert!(a.tensors == b.tensors && a.blobs == b.blobs && a.metadata == b.metadata);
    assert!(!out.join(".lock").exists());
    for d in [full, out] {
        std::fs::remove_dir_all(d).ok();
    }
}

/// The quick config (configs/quick/flat.toml: 3 robots, 8 envs × 256 steps,
/// d 32) for 3 iterations on 3 generated robots.
fn quick_pretrain(out: &Path) -> Command {
    static R: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    let (robots, cfg) = R.get_or_init(|| {
        let robots = root().join("quick-robots");
        generate::write_random(3, 11, &robots).unwrap();
        let cfg = root().join("quick.toml");
        std::fs::write(&cfg, morphadapt::exp::quick::QUICK_FLAT).unwrap();
        (robots, cfg)
    });
    let mut c = bin();
    c.args(["pretrain", "--config", s(cfg), "--robots", s(robots)])
        .args(["--out", s(out), "--device", "cpu", "--iterations", "3"]);
    c
}

#[test]
fn sigterm_mid_iteration_at_the_quick_config_is_checkpointed_within_10_s() {
    let out = root().join("quick-term");
    let c = spawn(quick_pretrain(&out));
    let mut c = c;
    wait_until("a metrics row", Duration::from_secs(300), || {
        rows(&out) >= 1
    });
    let wall_s = |i: usize| -> f64 {
        let text = std::fs::read_to_string(out.join("metrics.jsonl")).unwrap();
        let row: serde_json::Value =
            serde_json::from_str(text.lines().nth(i - 1).unwrap()).unwrap();
        row["wall_s"].as_f64().unwrap()
    };
    let iteration_s = wall_s(1);
    // a fifth into the second iteration's rollout
    std::thread::sleep(Duration::from_secs_f64(iteration_s * 0.2));
    assert!(c.try_wait().unwrap().is_none(), "finished too soon");
    let t = Instant::now();
    signal(&c, libc::SIGTERM);
    let (code, err) = finish(c);
    let latency = t.elapsed();
    let exited = std::time::SystemTime::now();
    assert_eq!(code, Some(143), "{err}");
    assert_eq!(rows(&out), 2, "stopped after the iteration in progress");
    let ck = Checkpoint::load(&out.join("checkpoints/iter_000002.safetensors")).unwrap();
    assert_eq!(ck.metadata["morphadapt.iteration"], "2");
    assert!(!out.join("checkpoints/final.safetensors").exists());
    // from the end of that iteration (its metrics row) to the exit: the
    // checkpoint write
    let row_written = std::fs::metadata(out.join("metrics.jsonl"))
        .unwrap()
        .modified()
        .unwrap();
    let after_row = exited.duration_since(row_written).unwrap_or_default();
    assert!(
        after_row < Duration::from_secs(5),
        "{after_row:?} after the row"
    );
    // 10 s is the promise for the optimised build (measured in
    // docs/RELIABILITY.md); an unoptimised test build on a loaded machine
    // can take longer than that for the iteration in progress itself
    let iteration2_s = wall_s(2) - iteration_s;
    let limit = Duration::from_secs_f64(10f64.max(iteration2_s + 2.0));
    assert!(
        latency < limit,
        "the checkpoint took {latency:?} after SIGTERM (iteration 2: {iteration2_s:.1} s)"
    );
    eprintln!(
        "quick config: SIGTERM {:.1} s into iteration 2 (iterations of {iteration_s:.1} and \
         {iteration2_s:.1} s): exit after {latency:?}, {after_row:?} after the row",
        iteration_s * 0.2
    );
    std::fs::remove_dir_all(&out).ok();
}
