//! The shipped configs parse, and the pretrain ones are at the paper's scale.

use morphadapt::exp::config::Config;
use morphadapt::model::Task;
use std::path::Path;

#[test]
fn pretrain_configs_are_paper_scale() {
    for (t, task) in [
        ("flat", Task::Flat),
        ("variable", Task::Variable),
        ("obstacle", Task::Obstacle),
    ] {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("configs/pretrain/{t}.toml"));
        let c = Config::load(&p).unwrap();
        assert_eq!(c.env.task, t);
        assert_eq!(c.env.num_robots, 100);
        assert_eq!(c.ppo.total_env_steps, 10_000_000);
        assert_eq!(
            (
                c.ppo.num_envs,
                c.ppo.timesteps,
                c.ppo.epochs,
                c.ppo.minibatch
            ),
            (32, 2560, 8, 5120)
        );
        assert_eq!(c.iterations(), 122);
        assert_eq!(
            (c.model.d_model, c.model.layers, c.model.heads, c.model.ff),
            (128, 5, 2, 1024)
        );
        assert_eq!(
            (c.ppo.lr, c.ppo.gamma, c.ppo.gae_lambda, c.ppo.action_std),
            (3e-4, 0.99, 0.95, 0.9)
        );
        let mut m = c.model.clone();
        m.set_task(task, if task == Task::Flat { 0 } else { 100 })
            .unwrap();
        if task == Task::Flat {
            let n = m.param_count() as f64;
            assert!((n / 3.32e6 - 1.0).abs() < 0.01, "{n} parameters");
        }
    }
}

#[test]
fn quick_config_is_the_embedded_one() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/quick/flat.toml");
    let c = Config::load(&p).unwrap();
    let embedded = Config::parse(morphadapt::exp::demo::QUICK_FLAT, "embedded").unwrap();
    assert_eq!(c, embedded);
    assert!(c.env.num_robots >= 2 && c.env.task == "flat");
}
