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
    let embedded = Config::parse(morphadapt::exp::quick::QUICK_FLAT, "embedded").unwrap();
    assert_eq!(c, embedded);
    assert!(c.env.num_robots >= 2 && c.env.task == "flat");
}

/// Every base recipe loads; the pyramidal-cone candidate is flat-mujoco's
/// recipe with only the friction cone changed.
#[test]
fn base_configs_load_and_the_pyramidal_one_changes_only_the_cone() {
    use morphadapt::sim::physics::FrictionCone;
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/bases");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            Config::load(&p).unwrap_or_else(|e| panic!("{}: {e:#}", p.display()));
            n += 1;
        }
    }
    assert!(n >= 3, "{n} base configs");
    let m = Config::load(&dir.join("flat-mujoco.toml")).unwrap();
    let p = Config::load(&dir.join("flat-mujoco-pyramidal.toml")).unwrap();
    let (mp, pp) = (m.physics.params(), p.physics.params());
    assert_eq!(mp.friction_cone, FrictionCone::Elliptic);
    assert_eq!(pp.friction_cone, FrictionCone::Pyramidal);
    assert_eq!(
        mp,
        morphadapt::sim::physics::PhysicsParams {
            friction_cone: FrictionCone::Elliptic,
            ..pp
        }
    );
    // and the recipe (env, model, PPO, run) is the same, line for line
    let recipe = |c: &Config| -> Vec<String> {
        c.to_toml()
            .lines()
            .filter(|l| !l.starts_with("name") && !l.starts_with("friction_cone"))
            .map(String::from)
            .collect()
    };
    assert_eq!(recipe(&m), recipe(&p));
}
