//! Generalised advantage estimation over a `[T, N]` rollout (step-major).
//!
//! Time-limit truncation is handled before this runs: the rollout adds
//! γ·V(final obs) to the reward of a truncated step, so here every episode
//! end (terminated or truncated) simply cuts the recursion.

/// Advantages and returns (`ret = adv + val`), each `[T·N]`, step-major.
///
/// - `rew`, `val`, `done`: `[T·N]`; `done[t·N + e]` is true when env `e`'s
///   episode ended at step `t` (the next observation belongs to a new episode);
/// - `next_val`: `[N]`, V of the observation after the last step.
pub fn compute_gae(
    rew: &[f32],
    val: &[f32],
    done: &[bool],
    next_val: &[f32],
    num_envs: usize,
    gamma: f64,
    lambda: f64,
) -> (Vec<f32>, Vec<f32>) {
    let n = num_envs;
    assert!(n > 0 && rew.len() % n == 0, "rollout is not [T, N]");
    assert_eq!(val.len(), rew.len());
    assert_eq!(done.len(), rew.len());
    assert_eq!(next_val.len(), n);
    let t_len = rew.len() / n;
    let mut adv = vec![0f32; rew.len()];
    let mut ret = vec![0f32; rew.len()];
    for e in 0..n {
        let mut gae = 0f64;
        for t in (0..t_len).rev() {
            let i = t * n + e;
            let not_done = if done[i] { 0.0 } else { 1.0 };
            let v_next = if t + 1 == t_len {
                next_val[e] as f64
            } else {
                val[i + n] as f64
            };
            let delta = rew[i] as f64 + gamma * v_next * not_done - val[i] as f64;
            gae = delta + gamma * lambda * not_done * gae;
            adv[i] = gae as f32;
            ret[i] = (gae + val[i] as f64) as f32;
        }
    }
    (adv, ret)
}

/// `(x − mean) / (std + 1e-5)` over the whole rollout (Metamorph's
/// normalisation; std is the unbiased sample std, as torch's `.std()`).
pub fn normalize_advantages(adv: &mut [f32]) {
    let n = adv.len();
    if n == 0 {
        return;
    }
    let mean = adv.iter().map(|&a| a as f64).sum::<f64>() / n as f64;
    let var = if n > 1 {
        adv.iter().map(|&a| (a as f64 - mean).powi(2)).sum::<f64>() / (n - 1) as f64
    } else {
        0.0
    };
    let denom = var.sqrt() + 1e-5;
    for a in adv.iter_mut() {
        *a = ((*a as f64 - mean) / denom) as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One env, 4 steps, an episode that terminates at t=1 and a new one that
    /// is cut by the time limit at t=3 (its bootstrap already in rew[3]).
    #[test]
    fn hand_computed_single_env() {
        let (g, l) = (0.9f64, 0.5f64);
        let rew = [1.0f32, 2.0, 0.5, 3.0];
        let val = [0.5f32, 1.0, 2.0, 1.5];
        let done = [false, true, false, true];
        let next_val = [7.0f32]; // ignored: the last step is an episode end
        let (adv, ret) = compute_gae(&rew, &val, &done, &next_val, 1, g, l);
        // by hand, backwards:
        // t=3: done → delta = 3 − 1.5 = 1.5, gae = 1.5
        // t=2: delta = 0.5 + 0.9·1.5 − 2 = −0.15; gae = −0.15 + 0.45·1.5 = 0.525
        // t=1: done → delta = 2 − 1 = 1, gae = 1
        // t=0: delta = 1 + 0.9·1 − 0.5 = 1.4; gae = 1.4 + 0.45·1 = 1.85
        let want_adv = [1.85, 1.0, 0.525, 1.5];
        for (a, w) in adv.iter().zip(want_adv) {
            assert!((*a as f64 - w).abs() < 1e-6, "{adv:?}");
        }
        for i in 0..4 {
            assert!((ret[i] - (adv[i] + val[i])).abs() < 1e-6);
        }
    }

    /// Two envs interleaved step-major; env 1 never ends so it bootstraps
    /// from next_val, and must not see env 0's values.
    #[test]
    fn two_envs_and_bootstrap_from_next_value() {
        let (g, l) = (0.99f64, 0.95f64);
        // [t0e0, t0e1, t1e0, t1e1]
        let rew = [1.0f32, 0.0, 1.0, 1.0];
        let val = [0.0f32, 10.0, 0.0, 20.0];
        let done = [false, false, true, false];
        let next_val = [100.0f32, 2.0];
        let (adv, _) = compute_gae(&rew, &val, &done, &next_val, 2, g, l);
        // env 0: t1 done: gae1 = 1; t0: delta = 1 + 0 − 0 = 1, gae0 = 1 + g·l·1
        assert!((adv[2] as f64 - 1.0).abs() < 1e-6);
        assert!((adv[0] as f64 - (1.0 + g * l)).abs() < 1e-6);
        // env 1: t1: delta = 1 + g·2 − 20; t0: delta = 0 + g·20 − 10
        let d1 = 1.0 + g * 2.0 - 20.0;
        let d0 = g * 20.0 - 10.0;
        assert!((adv[3] as f64 - d1).abs() < 1e-4);
        assert!((adv[1] as f64 - (d0 + g * l * d1)).abs() < 1e-4);
    }

    #[test]
    fn advantage_normalisation() {
        let mut a = vec![1.0f32, 2.0, 3.0, 4.0];
        normalize_advantages(&mut a);
        let std = (5.0f64 / 3.0).sqrt(); // unbiased std of 1..4
        assert!((a[0] as f64 - (-1.5 / (std + 1e-5))).abs() < 1e-6);
        assert!(a.iter().map(|&x| x as f64).sum::<f64>().abs() < 1e-6);
    }
}
