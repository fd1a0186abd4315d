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

#[test]
fn ppo_learns_the_toy_task() {
    let cfg = Config::parse(CFG, "toy").unwrap();
    let b = CpuBackend::new();
    let mut mc = cfg.model.clone();
    mc.set_task(Task::Flat, 0).unwrap();
    let model = ActorCritic::new(&b, mc, cfg.seed).unwrap();
    let env = ToyEnv::new(3, cfg.ppo.num_envs, 20, 11);
    let state = PpoState::new(&cfg.ppo, 624, env.num_robots());
    let iters = cfg.iterations();
    let mut ppo = Ppo::new(
        cfg.ppo.clone(),
        cfg.seed,
        iters,
        env,
        DevicePolicy::new(&b, model),
        state,
    )
    .unwrap();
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
