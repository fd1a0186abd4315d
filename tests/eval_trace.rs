//! `eval --trace`: the recorded episode is the one `eval` scores (same
//! return), its rewards are the torso's x steps, the actions are per motor
//! and clipped, and the recorded start state is the env's.

mod run_common;
use morphadapt::device::DeviceArg;
use morphadapt::exp::eval::eval;
use morphadapt::exp::pretrain::pretrain;
use morphadapt::exp::trace::{trace, TraceOptions};
use morphadapt::rl::physics_env::PhysicsFactory;
use morphadapt::sim::layout::OBS_DIM;
use morphadapt::sim::task::TaskKind;
use morphadapt::sim::vec_env::VecEnv;
use run_common::{eval_opts, pretrain_opts, Tiny};

/// The tiny run this file's tests train.
fn tiny() -> String {
    Tiny {
        seed: 3,
        num_robots: Some(2),
        num_envs: 2,
        timesteps: 16,
        total_env_steps: 32,
        epochs: 1,
        minibatch: 16,
        checkpoint_every: None,
    }
    .toml()
}

#[test]
fn trace_records_the_evaluated_episode() {
    let d = std::env::temp_dir().join(format!("morphadapt-trace-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    morphadapt::sim::generate::write_random(2, 11, &d.join("robots")).unwrap();
    std::fs::write(d.join("cfg.toml"), tiny()).unwrap();
    let run = d.join("run");
    pretrain(&pretrain_opts(&d, &run), &PhysicsFactory).unwrap();
    let out = d.join("trace.json");
    let eps = trace(&TraceOptions {
        checkpoint: run.clone(),
        robots: vec![],
        task: None,
        device: DeviceArg::Cpu,
        seed: 5,
        out: out.clone(),
        physics: Default::default(),
    })
    .unwrap();
    assert_eq!(eps.len(), 2, "one episode per run robot");
    let on_disk: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(on_disk.as_array().unwrap().len(), 2);

    // eval with one episode per robot and the same seed plays the same episodes
    let rep = eval(&eval_opts(&run, 1, 5), &PhysicsFactory).unwrap();
    for (e, r) in eps.iter().zip(&rep.robots) {
        assert_eq!(e.robot, r.robot);
        assert!(
            (e.ret - r.mean_return).abs() < 1e-9,
            "{}: trace {} vs eval {}",
            e.robot,
            e.ret,
            r.mean_return
        );
        let n = e.actions.len();
        assert_eq!(n, e.len);
        assert_eq!(e.rewards.len(), n);
        assert_eq!(e.obs.len(), n);
        assert_eq!(e.obs[0], e.obs0);
        if n > 1 {
            assert_eq!(e.obs[1], e.obs1);
        }
        let sum: f64 = e.rewards.iter().map(|&x| x as f64).sum();
        assert!((sum - e.ret).abs() < 1e-3 * (1.0 + e.ret.abs()));
        // every step but a terminating last one has its torso position, and
        // each reward is that step's torso Δx / 0.02 s
        assert_eq!(e.torso.len(), if e.terminated { n - 1 } else { n });
        let mut prev = e.torso0[0];
        for (k, p) in e.torso.iter().enumerate() {
            let r = (p[0] - prev) / 0.02;
            assert!(
                (r - e.rewards[k]).abs() < 1e-3,
                "step {k}: {r} vs {}",
                e.rewards[k]
            );
            prev = p[0];
        }
        for a in &e.actions {
            assert_eq!(a.len(), e.actuators.len());
            assert!(a.iter().all(|x| (-1.0..=1.0).contains(x)));
        }
        // the recorded start state is the env's own (same seed, same robot)
        let k = rep.robots.iter().position(|x| x.robot == e.robot).unwrap() as u64;
        let env = VecEnv::new(std::slice::from_ref(&e.file), TaskKind::Flat, 1, 5 + k).unwrap();
        assert_eq!(env.obs().obs, &e.obs0[..]);
        assert_eq!(e.obs0.len(), OBS_DIM);
        assert_eq!(env.joint_state(0).0, &e.qpos0[..]);
        assert_eq!(e.obs1.len(), if n > 1 { OBS_DIM } else { 0 });
    }

    // the CLI with --json prints the same episodes as JSON
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_morphadapt"))
        .args(["eval", "--checkpoint"])
        .arg(&run)
        .args(["--seed", "5", "--json", "--trace"])
        .arg(d.join("trace2.json"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let printed = j["episodes"].as_array().unwrap();
    assert_eq!(printed.len(), eps.len());
    for (p, e) in printed.iter().zip(&eps) {
        assert_eq!(p["robot"], e.robot.as_str());
        assert_eq!(p["return"].as_f64().unwrap(), e.ret);
        assert_eq!(p["steps"].as_u64().unwrap() as usize, e.len);
    }
    std::fs::remove_dir_all(&d).ok();
}
