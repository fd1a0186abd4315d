//! VecEnv: batch layout, thread-count independence, auto-reset with final
//! observations, robot weights, instability accounting.
mod env_common;
use env_common::*;

use morphadapt::sim::layout::{ACT_SLOTS, MAX_LIMBS, OBS_DIM};
use morphadapt::sim::task::TaskKind;
use morphadapt::sim::vec_env::VecEnv;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn run(
    files: &[std::path::PathBuf],
    task: TaskKind,
    threads: usize,
    steps: usize,
) -> (Vec<u32>, Vec<u32>, Vec<String>) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let mut v = VecEnv::new(files, task, 6, 11).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut bits = Vec::new();
        let mut rew = Vec::new();
        let mut eps = Vec::new();
        for _ in 0..steps {
            let a: Vec<f32> = (0..6 * ACT_SLOTS)
                .map(|_| rng.gen_range(-1.0..=1.0))
                .collect();
            let out = v.step(&a);
            rew.extend(out.reward.iter().map(|x| x.to_bits()));
            rew.extend(out.terminated.iter().map(|x| x.to_bits()));
            eps.extend(out.episodes.iter().map(|e| format!("{e:?}")));
            bits.extend(v.obs().obs.iter().map(|x| x.to_bits()));
            bits.extend(v.obs().hfield.iter().map(|x| x.to_bits()));
        }
        (bits, rew, eps)
    })
}

#[test]
fn identical_bits_for_one_and_two_threads() {
    let dir = scratch("vec-threads");
    let mut files = generated(&dir, 3, 4);
    files.push(write_three_body(&dir));
    for task in [TaskKind::Flat, TaskKind::Variable] {
        let a = run(&files, task, 1, 40);
        let b = run(&files, task, 2, 40);
        assert!(
            a.0 == b.0,
            "{task:?}: observations differ between 1 and 2 threads"
        );
        assert!(a.1 == b.1, "{task:?}: rewards differ");
        assert_eq!(a.2, b.2, "{task:?}: episodes differ");
    }
}

#[test]
fn batch_buffers_have_the_device_layout() {
    let dir = scratch("vec-layout");
    let files = vec![write_three_body(&dir), write_quad(&dir)];
    let v = VecEnv::new(&files, TaskKind::Variable, 4, 0).unwrap();
    let o = v.obs();
    assert_eq!(o.obs.len(), 4 * OBS_DIM);
    assert_eq!(o.obs_padding_mask.len(), 4 * MAX_LIMBS);
    assert_eq!(o.act_padding_mask.len(), 4 * ACT_SLOTS);
    assert_eq!(o.hfield.len(), 4 * v.hfield_dim());
    assert!(v.hfield_dim() > 0);
    // env i runs robot i mod 2: 3 bodies, then 5 bodies.
    assert_eq!(v.env_robots(), vec![0, 1, 0, 1]);
    let valid = |e: usize| {
        o.obs_padding_mask[e * MAX_LIMBS..(e + 1) * MAX_LIMBS]
            .iter()
            .filter(|&&m| m == 0.0)
            .count()
    };
    assert_eq!((valid(0), valid(1), valid(2), valid(3)), (3, 5, 3, 5));
    // The corridor's first 3 m ahead are flat: relative heights there are 0.
    let offs = morphadapt::sim::terrain::hfield_offsets();
    for (h, (dx, _)) in o.hfield[..v.hfield_dim()].iter().zip(&offs) {
        assert!(h.is_finite());
        if *dx <= 2.5 {
            assert!(h.abs() < 1e-3, "height {h} at dx {dx}");
        }
    }
    let _: &[u8] = bytemuck::cast_slice(o.obs);
    assert_eq!(
        v.robot_names(),
        vec!["three_body".to_string(), "quad".to_string()]
    );
}

#[test]
fn finished_episodes_auto_reset_with_the_final_observation() {
    let dir = scratch("vec-reset");
    let files = vec![write_quad(&dir)];
    let mut v = VecEnv::new(&files, TaskKind::Flat, 2, 3).unwrap();
    let zero = vec![0.0f32; 2 * ACT_SLOTS];
    for _ in 0..5 {
        v.step(&zero);
    }
    // Push env 1's torso under the floor, below the fall threshold
    // (0.5 × (0.3 − FLOOR_OFFSET) = 0.05 m).
    v.set_torso_position(1, [0.0, 0.0, -0.5]);
    let mut done_step = None;
    for s in 0..50 {
        let out = v.step(&zero);
        if out.terminated[1] == 1.0 {
            assert_eq!(out.episodes.len(), 1);
            assert_eq!(out.episodes[0].env, 1);
            let z_final = out.final_obs[OBS_DIM + 2];
            assert!(z_final < 0.05, "final obs torso z {z_final}");
            done_step = Some(s);
            break;
        }
        assert_eq!(out.terminated[0], 0.0);
    }
    assert!(done_step.is_some(), "env 1 never terminated");
    // obs() now holds the reset robot standing at its initial height.
    let z_new = v.obs().obs[OBS_DIM + 2];
    assert!((z_new - 0.3).abs() < 0.01, "reset torso z {z_new}");
}

#[test]
fn nan_states_end_the_episode_and_are_counted() {
    let dir = scratch("vec-nan");
    let files = vec![write_quad(&dir)];
    let mut v = VecEnv::new(&files, TaskKind::Flat, 3, 3).unwrap();
    v.set_torso_velocity(2, [f32::NAN, 0.0, 0.0]);
    let a = vec![f32::NAN; 3 * ACT_SLOTS];
    let out = v.step(&a);
    assert_eq!(out.terminated, vec![0.0, 0.0, 1.0]);
    assert!(out.episodes.len() == 1 && out.episodes[0].unstable);
    assert!(out.reward.iter().all(|r| r.is_finite()));
    assert_eq!(v.unstable_episodes(), 1);
    assert!(
        v.obs().obs.iter().all(|x| x.is_finite()),
        "obs after reset must be finite"
    );
    // The env keeps running after its rebuild.
    let out = v.step(&vec![0.0; 3 * ACT_SLOTS]);
    assert_eq!(out.terminated[2], 0.0);
}

#[test]
fn robot_weights_steer_resets() {
    let dir = scratch("vec-weights");
    let files = vec![write_three_body(&dir), write_quad(&dir)];
    let mut v = VecEnv::new(&files, TaskKind::Flat, 2, 3).unwrap();
    assert!(v.set_robot_weights(&[1.0]).is_err());
    assert!(v.set_robot_weights(&[0.0, 0.0]).is_err());
    assert!(v.set_robot_weights(&[1.0, f64::NAN]).is_err());
    v.set_robot_weights(&[0.0, 1.0]).unwrap();
    v.set_torso_position(0, [0.0, 0.0, -0.5]);
    let zero = vec![0.0f32; 2 * ACT_SLOTS];
    let mut reset = false;
    for _ in 0..50 {
        if v.step(&zero).terminated[0] == 1.0 {
            reset = true;
            break;
        }
    }
    assert!(reset);
    assert_eq!(
        v.env_robots()[0],
        1,
        "the reset must draw the only weighted robot"
    );
}
