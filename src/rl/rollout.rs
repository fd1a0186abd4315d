//! The rollout buffer: `T` steps × `N` environments, step-major, on the host
//! (acting and GAE stay on the host; minibatches are gathered here and
//! uploaded once each).

use rand::seq::SliceRandom;
use rand::Rng;

/// Per-sample widths of the observation parts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Widths {
    pub obs: usize,
    pub obs_mask: usize,
    pub act: usize,
    pub hfield: usize,
}

/// Host copies of a set of samples, each field `[B, width]` row-major.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Samples {
    pub len: usize,
    /// Normalised proprioceptive observation.
    pub obs: Vec<f32>,
    pub obs_mask: Vec<f32>,
    pub act_mask: Vec<f32>,
    pub hfield: Vec<f32>,
    pub act: Vec<f32>,
    pub logp: Vec<f32>,
    pub val: Vec<f32>,
    pub ret: Vec<f32>,
    pub adv: Vec<f32>,
}

pub struct RolloutBuffer {
    pub timesteps: usize,
    pub num_envs: usize,
    pub w: Widths,
    pub step: usize,
    pub obs: Vec<f32>,
    pub obs_mask: Vec<f32>,
    pub act_mask: Vec<f32>,
    pub hfield: Vec<f32>,
    pub act: Vec<f32>,
    pub logp: Vec<f32>,
    pub val: Vec<f32>,
    /// Normalised reward, plus γ·V(final obs) on a truncated step.
    pub rew: Vec<f32>,
    /// The episode ended at this step (terminated or truncated).
    pub done: Vec<bool>,
    /// Filled by `finish`.
    pub ret: Vec<f32>,
    pub adv: Vec<f32>,
}

/// One step of all `N` environments, as it goes into the buffer.
pub struct StepRecord<'a> {
    pub obs: &'a [f32],
    pub obs_mask: &'a [f32],
    pub act_mask: &'a [f32],
    pub hfield: &'a [f32],
    pub act: &'a [f32],
    pub logp: &'a [f32],
    pub val: &'a [f32],
    pub rew: &'a [f32],
    pub done: &'a [bool],
}

impl RolloutBuffer {
    pub fn new(timesteps: usize, num_envs: usize, w: Widths) -> Self {
        let s = timesteps * num_envs;
        RolloutBuffer {
            timesteps,
            num_envs,
            w,
            step: 0,
            obs: vec![0.0; s * w.obs],
            obs_mask: vec![0.0; s * w.obs_mask],
            act_mask: vec![0.0; s * w.act],
            hfield: vec![0.0; s * w.hfield],
            act: vec![0.0; s * w.act],
            logp: vec![0.0; s],
            val: vec![0.0; s],
            rew: vec![0.0; s],
            done: vec![false; s],
            ret: vec![0.0; s],
            adv: vec![0.0; s],
        }
    }

    pub fn len(&self) -> usize {
        self.timesteps * self.num_envs
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn is_full(&self) -> bool {
        self.step == self.timesteps
    }

    pub fn clear(&mut self) {
        self.step = 0;
    }

    pub fn push(&mut self, r: &StepRecord<'_>) {
        assert!(self.step < self.timesteps, "rollout buffer is full");
        let n = self.num_envs;
        let t = self.step;
        fn put<T: Copy>(dst: &mut [T], src: &[T], t: usize, row: usize) {
            assert_eq!(src.len(), row, "step record field has the wrong length");
            dst[t * row..(t + 1) * row].copy_from_slice(src);
        }
        put(&mut self.obs, r.obs, t, n * self.w.obs);
        put(&mut self.obs_mask, r.obs_mask, t, n * self.w.obs_mask);
        put(&mut self.act_mask, r.act_mask, t, n * self.w.act);
        put(&mut self.hfield, r.hfield, t, n * self.w.hfield);
        put(&mut self.act, r.act, t, n * self.w.act);
        put(&mut self.logp, r.logp, t, n);
        put(&mut self.val, r.val, t, n);
        put(&mut self.rew, r.rew, t, n);
        put(&mut self.done, r.done, t, n);
        self.step += 1;
    }

    /// GAE over the full buffer, then advantages normalised over all of it.
    pub fn finish(&mut self, next_val: &[f32], gamma: f64, lambda: f64) {
        assert!(self.is_full(), "finish on a partial rollout");
        let (mut adv, ret) = super::gae::compute_gae(
            &self.rew,
            &self.val,
            &self.done,
            next_val,
            self.num_envs,
            gamma,
            lambda,
        );
        super::gae::normalize_advantages(&mut adv);
        self.adv = adv;
        self.ret = ret;
    }

    /// Shuffled minibatches of `size` sample indices, the remainder dropped
    /// (as torch's BatchSampler with drop_last).
    pub fn minibatch_indices<R: Rng>(&self, size: usize, rng: &mut R) -> Vec<Vec<usize>> {
        let mut idx: Vec<usize> = (0..self.len()).collect();
        idx.shuffle(rng);
        idx.chunks_exact(size).map(|c| c.to_vec()).collect()
    }

    /// Host copies of the samples at `idx` (flat index t·N + e).
    pub fn gather(&self, idx: &[usize]) -> Samples {
        fn rows<T: Copy>(src: &[T], idx: &[usize], w: usize) -> Vec<T> {
            let mut out = Vec::with_capacity(idx.len() * w);
            for &i in idx {
                out.extend_from_slice(&src[i * w..(i + 1) * w]);
            }
            out
        }
        Samples {
            len: idx.len(),
            obs: rows(&self.obs, idx, self.w.obs),
            obs_mask: rows(&self.obs_mask, idx, self.w.obs_mask),
            act_mask: rows(&self.act_mask, idx, self.w.act),
            hfield: rows(&self.hfield, idx, self.w.hfield),
            act: rows(&self.act, idx, self.w.act),
            logp: rows(&self.logp, idx, 1),
            val: rows(&self.val, idx, 1),
            ret: rows(&self.ret, idx, 1),
            adv: rows(&self.adv, idx, 1),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn widths() -> Widths {
        Widths {
            obs: 3,
            obs_mask: 1,
            act: 2,
            hfield: 0,
        }
    }

    fn fill(b: &mut RolloutBuffer) {
        let n = b.num_envs;
        for t in 0..b.timesteps {
            let base = (t * n) as f32;
            let obs: Vec<f32> = (0..n * 3).map(|k| base * 10.0 + k as f32).collect();
            let idx: Vec<f32> = (0..n).map(|e| base + e as f32).collect();
            let act: Vec<f32> = idx.iter().flat_map(|&v| [v, -v]).collect();
            b.push(&StepRecord {
                obs: &obs,
                obs_mask: &vec![0.0; n],
                act_mask: &vec![0.0; 2 * n],
                hfield: &[],
                act: &act,
                logp: &idx,
                val: &idx,
                rew: &vec![1.0; n],
                done: &vec![false; n],
            });
        }
    }

    #[test]
    fn gather_picks_rows_by_flat_index() {
        let mut b = RolloutBuffer::new(3, 2, widths());
        fill(&mut b);
        assert!(b.is_full());
        b.finish(&[0.0, 0.0], 0.99, 0.95);
        let s = b.gather(&[5, 0]);
        assert_eq!(s.len, 2);
        assert_eq!(s.logp, vec![5.0, 0.0]);
        assert_eq!(s.act, vec![5.0, -5.0, 0.0, -0.0]);
        // sample 5 = step 2, env 1: obs of step 2 start at 2·2·10 = 40, env 1 at +3
        assert_eq!(&s.obs[0..3], &[43.0, 44.0, 45.0]);
        assert_eq!(s.ret[0], b.ret[5]);
        let mean: f32 = b.adv.iter().sum::<f32>() / 6.0;
        assert!(mean.abs() < 1e-5);
    }

    #[test]
    fn minibatches_cover_without_repeats() {
        let mut b = RolloutBuffer::new(5, 2, widths());
        fill(&mut b);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mbs = b.minibatch_indices(3, &mut rng);
        assert_eq!(mbs.len(), 3); // 10 samples, 3 per batch, 1 dropped
        let mut all: Vec<usize> = mbs.concat();
        all.sort();
        all.dedup();
        assert_eq!(all.len(), 9);
        let mut rng2 = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        assert_eq!(b.minibatch_indices(3, &mut rng2), mbs);
    }
}
