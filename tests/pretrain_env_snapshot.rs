//! `VecEnv::snapshot` / `restore`: a VecEnv restored (into one built from
//! another seed) from a snapshot taken mid-episode steps on to exactly the
//! bits of the original, on each task, through episode ends and resets
//! (robot draws from the per-env streams, terrain regenerated), with
//! contacts in progress (warm-started solver). Mismatched restores are
//! errors that say what differs.

use morphadapt::sim::task::TaskKind;
use morphadapt::sim::vec_env::VecEnv;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};

fn robots(d: &Path) -> Vec<PathBuf> {
    morphadapt::sim::generate::write_random(2, 13, &d.join("robots")).unwrap()
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn actions(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n * 24).map(|_| rng.gen_range(-1.5..1.5)).collect()
}

/// Steps `a` and `b` alike for `steps` steps, comparing every output; a
/// torso knocked to the ground at `knock` ends an episode in env 0.
/// Returns the episodes that ended.
fn step_alike(a: &mut VecEnv, b: &mut VecEnv, steps: usize, knock: usize, seed: u64) -> usize {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = a.num_envs();
    let mut ended = 0;
    for t in 0..steps {
        if t == knock {
            for v in [&mut *a, &mut *b] {
                v.set_torso_position(0, [0.3, 0.1, -0.5]);
            }
        }
        let act = actions(&mut rng, n);
        let oa = a.step(&act).clone();
        let ob = b.step(&act).clone();
        assert_eq!(bits(&oa.reward), bits(&ob.reward), "reward, step {t}");
        assert_eq!(oa.terminated, ob.terminated, "terminated, step {t}");
        assert_eq!(oa.truncated, ob.truncated, "truncated, step {t}");
        assert_eq!(oa.episodes, ob.episodes, "episodes, step {t}");
        for e in 0..n {
            if oa.terminated[e] + oa.truncated[e] > 0.0 {
                let r = e * 624..(e + 1) * 624;
                assert_eq!(bits(&oa.final_obs[r.clone()]), bits(&ob.final_obs[r]));
            }
        }
        let (xa, xb) = (a.obs(), b.obs());
        assert_eq!(bits(xa.obs), bits(xb.obs), "observation, step {t}");
        assert_eq!(bits(xa.hfield), bits(xb.hfield), "heightfield, step {t}");
        assert_eq!(bits(xa.obs_padding_mask), bits(xb.obs_padding_mask));
        ended += oa.episodes.len();
    }
    assert_eq!(a.env_robots(), b.env_robots());
    ended
}

fn round_trip(task: TaskKind, files: &[PathBuf]) {
    let mut a = VecEnv::new(files, task, 3, 21).unwrap();
    a.set_robot_weights(&[1.0, 3.0]).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for _ in 0..30 {
        let act = actions(&mut rng, 3);
        a.step(&act);
    }
    let snap = a.snapshot().unwrap();
    let mut b = VecEnv::new(files, task, 3, 99).unwrap();
    assert_ne!(
        bits(a.obs().obs),
        bits(b.obs().obs),
        "{task:?}: another seed must start elsewhere"
    );
    b.restore(&snap).unwrap();
    assert_eq!(bits(a.obs().obs), bits(b.obs().obs));
    let ended = step_alike(&mut a, &mut b, 150, 10, 6);
    assert!(ended >= 1, "{task:?}: no episode ended, resets untested");
    // a snapshot of the restored env, taken after the same steps, holds the
    // same bytes as the original's
    assert!(
        a.snapshot().unwrap() == b.snapshot().unwrap(),
        "{task:?}: snapshots differ after the same steps"
    );
}

#[test]
fn restored_envs_step_to_the_same_bits_on_every_task() {
    let d = std::env::temp_dir().join(format!("morphadapt-envsnap-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    let files = robots(&d);
    for task in [TaskKind::Flat, TaskKind::Variable, TaskKind::Obstacle] {
        round_trip(task, &files);
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn restore_into_a_different_vec_env_is_an_error_naming_the_difference() {
    let d = std::env::temp_dir().join(format!("morphadapt-envsnap-bad-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    let files = robots(&d);
    let snap = VecEnv::new(&files, TaskKind::Flat, 2, 1)
        .unwrap()
        .snapshot()
        .unwrap();
    let err = |mut v: VecEnv| format!("{:#}", v.restore(&snap).unwrap_err());
    let e = err(VecEnv::new(&files, TaskKind::Flat, 3, 1).unwrap());
    assert!(e.contains("2 environments") && e.contains("3"), "{e}");
    let e = err(VecEnv::new(&files, TaskKind::Obstacle, 2, 1).unwrap());
    assert!(e.contains("Flat") && e.contains("Obstacle"), "{e}");
    let e = err(VecEnv::new(&files[..1], TaskKind::Flat, 2, 1).unwrap());
    assert!(e.contains("robots"), "{e}");
    let mut v = VecEnv::new(&files, TaskKind::Flat, 2, 1).unwrap();
    let e = format!("{:#}", v.restore(&snap[..snap.len() / 2]).unwrap_err());
    assert!(e.contains("malformed"), "{e}");
    std::fs::remove_dir_all(&d).ok();
}
