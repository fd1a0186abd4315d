//! Running statistics for observation and reward normalisation (as gym's
//! `VecNormalize`, which Metamorph uses): a running mean and variance per
//! feature merged batch by batch (Chan et al.), values clipped to ±clip.

use serde::{Deserialize, Serialize};

const EPS: f64 = 1e-8;

/// Mean and (population) variance per feature over everything seen.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunningMeanStd {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
    /// Starts at 1e-4 as gym's, so the first merge is well defined.
    pub count: f64,
}

impl RunningMeanStd {
    pub fn new(dim: usize) -> Self {
        RunningMeanStd {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 1e-4,
        }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// `[count, mean…, var…]`: what a checkpoint stores (as f64, exactly).
    pub fn to_state(&self) -> Vec<f64> {
        let mut s = Vec::with_capacity(1 + 2 * self.dim());
        s.push(self.count);
        s.extend(&self.mean);
        s.extend(&self.var);
        s
    }

    pub fn from_state(s: &[f64]) -> anyhow::Result<Self> {
        if s.len() < 3 || s.len() % 2 == 0 {
            anyhow::bail!(
                "running mean/std state has {} values, want 1 + 2·dim",
                s.len()
            );
        }
        let dim = (s.len() - 1) / 2;
        if let Some(i) = s.iter().position(|v| !v.is_finite()) {
            anyhow::bail!("running mean/std state holds {} at index {i}", s[i]);
        }
        if s[0] <= 0.0 || s[1 + dim..].iter().any(|&v| v < 0.0) {
            anyhow::bail!("running mean/std state has a count ≤ 0 or a negative variance");
        }
        Ok(RunningMeanStd {
            count: s[0],
            mean: s[1..1 + dim].to_vec(),
            var: s[1 + dim..].to_vec(),
        })
    }

    /// Merges a `[rows, dim]` batch.
    pub fn update(&mut self, batch: &[f32], rows: usize) {
        let dim = self.dim();
        assert_eq!(batch.len(), rows * dim, "batch is not [rows, dim]");
        if rows == 0 {
            return;
        }
        let n = rows as f64;
        let mut bmean = vec![0f64; dim];
        for r in 0..rows {
            for (m, &x) in bmean.iter_mut().zip(&batch[r * dim..(r + 1) * dim]) {
                *m += x as f64;
            }
        }
        bmean.iter_mut().for_each(|m| *m /= n);
        let mut bvar = vec![0f64; dim];
        for r in 0..rows {
            for ((v, &x), m) in bvar
                .iter_mut()
                .zip(&batch[r * dim..(r + 1) * dim])
                .zip(&bmean)
            {
                *v += (x as f64 - m).powi(2);
            }
        }
        bvar.iter_mut().for_each(|v| *v /= n);
        self.merge(&bmean, &bvar, n);
    }

    /// Merges the moments of a batch of `n` rows.
    pub fn merge(&mut self, bmean: &[f64], bvar: &[f64], n: f64) {
        let tot = self.count + n;
        for i in 0..self.dim() {
            let delta = bmean[i] - self.mean[i];
            let m_a = self.var[i] * self.count;
            let m_b = bvar[i] * n;
            let m2 = m_a + m_b + delta * delta * self.count * n / tot;
            self.mean[i] += delta * n / tot;
            self.var[i] = m2 / tot;
        }
        self.count = tot;
    }
}

/// Observation normaliser: one running statistic per padded observation slot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObsNormalizer {
    pub rms: RunningMeanStd,
    pub clip: f64,
}

impl ObsNormalizer {
    pub fn new(dim: usize, clip: f64) -> Self {
        ObsNormalizer {
            rms: RunningMeanStd::new(dim),
            clip,
        }
    }

    /// Normalises a `[rows, dim]` batch in place with the current statistics.
    pub fn normalize(&self, batch: &mut [f32]) {
        let dim = self.rms.dim();
        assert_eq!(batch.len() % dim, 0);
        let scale: Vec<f64> = self
            .rms
            .var
            .iter()
            .map(|v| 1.0 / (v + EPS).sqrt())
            .collect();
        for row in batch.chunks_mut(dim) {
            for ((x, m), s) in row.iter_mut().zip(&self.rms.mean).zip(&scale) {
                *x = ((*x as f64 - m) * s).clamp(-self.clip, self.clip) as f32;
            }
        }
    }

    /// Training: merge the batch into the statistics, then normalise it.
    pub fn update_and_normalize(&mut self, batch: &mut [f32]) {
        let rows = batch.len() / self.rms.dim();
        self.rms.update(batch, rows);
        self.normalize(batch);
    }
}

/// Reward normaliser: rewards divided by the running std of each env's
/// discounted return (not centred), clipped; the return restarts at 0 after
/// an episode end.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RewardNormalizer {
    pub rms: RunningMeanStd,
    /// Per env: the discounted return so far.
    pub ret: Vec<f64>,
    pub gamma: f64,
    pub clip: f64,
}

impl RewardNormalizer {
    pub fn new(num_envs: usize, gamma: f64, clip: f64) -> Self {
        RewardNormalizer {
            rms: RunningMeanStd::new(1),
            ret: vec![0.0; num_envs],
            gamma,
            clip,
        }
    }

    /// Normalises one step's rewards `[N]` in place; `done[e]` ends env e's
    /// episode after this step.
    pub fn step(&mut self, rew: &mut [f32], done: &[bool]) {
        assert_eq!(rew.len(), self.ret.len());
        let mut rets = Vec::with_capacity(rew.len());
        for (r, &x) in self.ret.iter_mut().zip(rew.iter()) {
            *r = *r * self.gamma + x as f64;
            rets.push(*r as f32);
        }
        // merge the f64 returns directly (the f32 copy is not used for stats)
        let n = rets.len() as f64;
        let mean = self.ret.iter().sum::<f64>() / n;
        let var = self.ret.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
        self.rms.merge(&[mean], &[var], n);
        let s = 1.0 / (self.rms.var[0] + EPS).sqrt();
        for x in rew.iter_mut() {
            *x = (*x as f64 * s).clamp(-self.clip, self.clip) as f32;
        }
        for (r, &d) in self.ret.iter_mut().zip(done) {
            if d {
                *r = 0.0;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn direct_moments(xs: &[f64]) -> (f64, f64) {
        let m = xs.iter().sum::<f64>() / xs.len() as f64;
        let v = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / xs.len() as f64;
        (m, v)
    }

    #[test]
    fn merged_batches_match_the_whole() {
        let data: Vec<f32> = (0..40)
            .map(|i| ((i * 37) % 11) as f32 * 0.5 - 2.0)
            .collect();
        // dim 2, 20 rows, merged as 3 batches of 7 + 7 + 6 rows
        let mut rms = RunningMeanStd::new(2);
        rms.update(&data[0..14], 7);
        rms.update(&data[14..28], 7);
        rms.update(&data[28..40], 6);
        for f in 0..2 {
            let col: Vec<f64> = data.iter().skip(f).step_by(2).map(|&x| x as f64).collect();
            let (m, v) = direct_moments(&col);
            // the 1e-4 prior count moves the result by ~1e-5 relative
            assert!((rms.mean[f] - m).abs() < 1e-4, "{} vs {m}", rms.mean[f]);
            assert!((rms.var[f] - v).abs() < 1e-4, "{} vs {v}", rms.var[f]);
        }
        assert!((rms.count - 20.0).abs() < 1e-3);
    }

    #[test]
    fn obs_normalisation_and_clipping() {
        let mut n = ObsNormalizer::new(2, 10.0);
        // feature 0 varies, feature 1 is constant (a padding slot)
        let mut batch = vec![1.0f32, 0.0, 3.0, 0.0, 1.0, 0.0, 3.0, 0.0];
        n.update_and_normalize(&mut batch);
        assert!((batch[0] + 1.0).abs() < 1e-3 && (batch[2] - 1.0).abs() < 1e-3);
        assert!(batch.iter().skip(1).step_by(2).all(|&x| x == 0.0));
        let mut far = vec![1000.0f32, 5.0];
        n.normalize(&mut far);
        assert_eq!(far, vec![10.0, 10.0]);
        let mut low = vec![-1000.0f32, -5.0];
        n.normalize(&mut low);
        assert_eq!(low, vec![-10.0, -10.0]);
    }

    #[test]
    fn reward_scaled_by_return_std_and_reset_at_done() {
        let mut rn = RewardNormalizer::new(2, 0.5, 10.0);
        let mut r = vec![1.0f32, 3.0];
        rn.step(&mut r, &[false, true]);
        assert_eq!(rn.ret, vec![1.0, 0.0]);
        // returns so far {1, 3}: var 1 (prior count 1e-4 ≈ no weight)
        assert!(
            (r[0] - 1.0).abs() < 1e-3 && (r[1] - 3.0).abs() < 1e-3,
            "{r:?}"
        );
        let mut r = vec![2.0f32, 2.0];
        rn.step(&mut r, &[false, false]);
        assert_eq!(rn.ret, vec![2.5, 2.0]);
        let mut tight = RewardNormalizer::new(2, 0.5, 0.5);
        let mut r = vec![1.0f32, -3.0];
        tight.step(&mut r, &[false, false]);
        assert_eq!(r, vec![0.5, -0.5]);
    }

    #[test]
    fn save_and_load_round_trip_exactly() {
        let mut n = ObsNormalizer::new(3, 10.0);
        let mut b = vec![0.1f32, 0.2, 0.3, 0.7, -1.1, 2.9];
        n.update_and_normalize(&mut b);
        let back = RunningMeanStd::from_state(&n.rms.to_state()).unwrap();
        assert_eq!(back, n.rms);
        assert!(RunningMeanStd::from_state(&[1.0, 2.0]).is_err());
        assert!(RunningMeanStd::from_state(&[1.0, f64::NAN, 1.0]).is_err());
        assert!(RunningMeanStd::from_state(&[1.0, 0.0, -1.0]).is_err());
        assert!(RunningMeanStd::from_state(&[0.0, 0.0, 1.0]).is_err());
    }
}
