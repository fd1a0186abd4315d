//! PPO with the real model on the cpu device learns the toy task (see
//! `rl::toy_env`): its mean episode return must rise well above the
//! untrained policy's, which it can only do by reading each limb's sign.

use morphadapt::exp::config::Config;
use morphadapt::model::{ActorCritic, Task};
use morphadapt::reference::CpuBackend;
use morphadapt::rl::device_policy::DevicePolicy;
use morphadapt::rl::env_api::VecEnvApi;
use morphadapt::rl::ppo::{Ppo, PpoState};
use morphadapt::rl::toy_env::ToyEnv;

const CFG: &str = r#"
    seed = 5
    [env]
    task = "flat"
    [model]
    d_model = 16
    layers = 1
    heads = 2
    ff = 32
    [ppo]
    num_envs = 8
    timesteps = 40
    total_env_steps = 6400
    epochs = 4
    minibatch = 80
    lr = 3e-3
"#;

type ToyPpo<'b> = Ppo<ToyEnv, DevicePolicy<'b, CpuBackend>>;

/// PPO on the toy env for `iters` iterations, with the config's model
/// (seeded) after `prepare` has edited it.
fn toy_ppo<'b>(
    b: &'b CpuBackend,
    cfg: &Config,
    iters: usize,
    prepare: impl FnOnce(&mut ActorCritic<CpuBackend>),
) -> ToyPpo<'b> {
    let mut mc = cfg.model.clone();
    mc.set_task(Task::Flat, 0).unwrap();
    let mut model = ActorCritic::new(b, mc, cfg.seed).unwrap();
    prepare(&mut model);
    let env = ToyEnv::new(3, cfg.ppo.num_envs, 20, 11);
    let state = PpoState::new(&cfg.ppo, 624, env.num_robots());
    let policy = DevicePolicy::new(b, model);
    Ppo::new(cfg.ppo.clone(), cfg.seed, iters, env, policy, state).unwrap()
}

#[test]
fn ppo_learns_the_toy_task() {
    let cfg = Config::parse(CFG, "toy").unwrap();
    let b = CpuBackend::new();
    let iters = cfg.iterations();
    let mut ppo = toy_ppo(&b, &cfg, iters, |_| {});
    let mut returns = Vec::new();
    for _ in 0..iters {
        let s = ppo.iteration().unwrap();
        assert!(s.pi_loss.is_finite() && s.val_loss.is_finite());
        assert!(s.updates > 0, "no Adam step in iteration {}", s.iteration);
        returns.push(s.mean_return.expect("episodes end every 20 steps"));
    }
    eprintln!("toy returns per iteration: {returns:?}");
    let first = returns[0];
    let last = returns[iters - 3..].iter().sum::<f64>() / 3.0;
    // untrained ≈ −3 per 20-step episode; reading the signs gives ≈ +11
    assert!(
        last > first + 6.0,
        "no learning: first {first:.2}, last {last:.2}"
    );
}

/// Each parameter's values, by name.
fn values(b: &CpuBackend, m: &ActorCritic<CpuBackend>) -> Vec<(String, Vec<f32>)> {
    use morphadapt::device::Backend;
    m.params()
        .iter()
        .map(|p| (p.name.clone(), b.download(&p.value)))
        .collect()
}

/// Which of the parameters whose names start with `net` differ.
fn moved(a: &[(String, Vec<f32>)], b: &[(String, Vec<f32>)], net: &str) -> usize {
    a.iter()
        .zip(b)
        .filter(|((n, x), (_, y))| n.starts_with(net) && x != y)
        .count()
}

#[test]
fn critic_warmup_iterations_step_the_critic_alone() {
    let mut cfg = Config::parse(CFG, "toy").unwrap();
    cfg.ppo.critic_warmup_iters = 2;
    let b = CpuBackend::new();
    let mut ppo = toy_ppo(&b, &cfg, 4, |_| {});
    let trainable = |m: &ActorCritic<CpuBackend>| -> Vec<bool> {
        m.params().iter().map(|p| p.trainable).collect()
    };
    let before = trainable(&ppo.policy.model);
    let start = values(&b, &ppo.policy.model);
    for it in 1..=2 {
        let s = ppo.iteration().unwrap();
        assert!(s.updates > 0, "iteration {it}: the critic took no step");
        let now = values(&b, &ppo.policy.model);
        assert_eq!(
            moved(&start, &now, "mu_net."),
            0,
            "iteration {it}: the actor moved"
        );
        assert!(
            moved(&start, &now, "v_net.") > 0,
            "iteration {it}: the critic did not move"
        );
    }
    assert_eq!(
        trainable(&ppo.policy.model),
        before,
        "the warm-up left the trainable set changed"
    );
    ppo.iteration().unwrap();
    let now = values(&b, &ppo.policy.model);
    assert!(
        moved(&start, &now, "mu_net.") > 0,
        "the actor did not train after the warm-up"
    );
}

#[test]
fn a_warmup_iteration_with_nothing_but_the_actor_trainable_takes_no_step() {
    let mut cfg = Config::parse(CFG, "toy").unwrap();
    cfg.ppo.critic_warmup_iters = 1;
    let b = CpuBackend::new();
    let mut ppo = toy_ppo(&b, &cfg, 2, |m| {
        m.params_mut()
            .set_trainable_where(|n| n.starts_with("v_net."), false);
    });
    assert_eq!(ppo.iteration().unwrap().updates, 0);
    assert!(ppo.iteration().unwrap().updates > 0);
}
