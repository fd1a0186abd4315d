//! Which robot an environment gets at reset (Metamorph's "balanced replay
//! buffer"): probability ∝ 1000 / the robot's mean episode length over its
//! last episodes, so robots that fall early get more resets; uniform for the
//! first iterations while those lengths are unknown.

use std::collections::VecDeque;

/// Episodes per robot in the moving window of lengths.
pub const EP_LEN_WINDOW: usize = 10;

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct RobotSampler {
    /// The last `EP_LEN_WINDOW` episode lengths of each robot.
    ep_lens: Vec<VecDeque<f64>>,
    pub uniform_iters: usize,
    /// The length assumed for a robot that has no finished episode yet.
    pub default_len: f64,
}

impl RobotSampler {
    pub fn new(num_robots: usize, uniform_iters: usize) -> Self {
        RobotSampler {
            ep_lens: vec![VecDeque::new(); num_robots],
            uniform_iters,
            default_len: 1000.0,
        }
    }

    pub fn record_episode(&mut self, robot: usize, len: usize) {
        let q = &mut self.ep_lens[robot];
        if q.len() == EP_LEN_WINDOW {
            q.pop_front();
        }
        q.push_back(len as f64);
    }

    pub fn mean_len(&self, robot: usize) -> f64 {
        let q = &self.ep_lens[robot];
        if q.is_empty() {
            self.default_len
        } else {
            q.iter().sum::<f64>() / q.len() as f64
        }
    }

    /// Normalised weights for iteration `iter` (counted from 0).
    pub fn weights(&self, iter: usize) -> Vec<f64> {
        let n = self.ep_lens.len();
        let raw: Vec<f64> = if iter < self.uniform_iters {
            vec![1.0; n]
        } else {
            (0..n).map(|r| 1000.0 / self.mean_len(r).max(1.0)).collect()
        };
        let sum: f64 = raw.iter().sum();
        raw.iter().map(|w| w / sum).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_then_inverse_length() {
        let mut s = RobotSampler::new(3, 30);
        s.record_episode(0, 100);
        s.record_episode(0, 300); // mean 200
        s.record_episode(1, 1000);
        // robot 2 has none: assumed 1000
        let w = s.weights(29);
        assert!(w.iter().all(|&x| (x - 1.0 / 3.0).abs() < 1e-12));
        let w = s.weights(30);
        // raw 5, 1, 1
        assert!((w[0] - 5.0 / 7.0).abs() < 1e-12, "{w:?}");
        assert!((w[1] - 1.0 / 7.0).abs() < 1e-12);
        assert!((w[2] - 1.0 / 7.0).abs() < 1e-12);
    }

    #[test]
    fn window_keeps_the_last_episodes() {
        let mut s = RobotSampler::new(1, 0);
        for _ in 0..EP_LEN_WINDOW {
            s.record_episode(0, 10);
        }
        for _ in 0..EP_LEN_WINDOW {
            s.record_episode(0, 50);
        }
        assert_eq!(s.mean_len(0), 50.0);
    }
}
