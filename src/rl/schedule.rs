//! Learning rate per iteration, as Metamorph's `get_iter_lr`: cosine decay
//! from the base rate to 0 over the run, multiplied during the first
//! `warmup_iters` by a factor rising linearly from `warmup_factor` to 1.
//! After a critic warm-up of `restart` iterations the factor starts again:
//! the actor's first steps would otherwise come at the full rate.

#[derive(Clone, Copy, Debug)]
pub struct LrSchedule {
    pub base_lr: f64,
    pub max_iters: usize,
    pub warmup_iters: usize,
    pub warmup_factor: f64,
    /// The iteration the warm-up factor starts again at (0: once, at 0).
    pub restart: usize,
}

impl LrSchedule {
    /// `iter` counted from 0.
    pub fn lr(&self, iter: usize) -> f64 {
        let t = iter as f64 / self.max_iters.max(1) as f64;
        let mut lr = 0.5 * self.base_lr * (1.0 + (std::f64::consts::PI * t).cos());
        let since = if iter >= self.restart {
            iter - self.restart
        } else {
            iter
        };
        if since < self.warmup_iters {
            let alpha = since as f64 / self.warmup_iters as f64;
            lr *= self.warmup_factor * (1.0 - alpha) + alpha;
        }
        lr
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warmup_then_cosine() {
        let s = LrSchedule {
            base_lr: 3e-4,
            max_iters: 100,
            warmup_iters: 5,
            warmup_factor: 0.1,
            restart: 0,
        };
        let cos = |i: f64| 0.5 * 3e-4 * (1.0 + (std::f64::consts::PI * i / 100.0).cos());
        assert!((s.lr(0) - 3e-5).abs() < 1e-12);
        // iter 2: factor 0.1·0.6 + 0.4 = 0.46
        assert!((s.lr(2) - 0.46 * cos(2.0)).abs() < 1e-12);
        assert!((s.lr(5) - cos(5.0)).abs() < 1e-12);
        assert!((s.lr(50) - 1.5e-4).abs() < 1e-12);
        assert!(s.lr(99) > 0.0 && s.lr(99) < 1e-6);
        assert!(s.lr(100).abs() < 1e-15);
        for i in 5..99 {
            assert!(s.lr(i + 1) < s.lr(i));
        }
    }

    #[test]
    fn the_warmup_starts_again_when_the_actor_joins() {
        let once = LrSchedule {
            base_lr: 3e-4,
            max_iters: 100,
            warmup_iters: 5,
            warmup_factor: 0.1,
            restart: 0,
        };
        let again = LrSchedule {
            restart: 20,
            ..once
        };
        for i in 0..20 {
            assert_eq!(again.lr(i), once.lr(i), "iteration {i}");
        }
        let cos = |i: f64| 0.5 * 3e-4 * (1.0 + (std::f64::consts::PI * i / 100.0).cos());
        assert!((again.lr(20) - 0.1 * cos(20.0)).abs() < 1e-12);
        assert!((again.lr(22) - 0.46 * cos(22.0)).abs() < 1e-12);
        for i in 25..100 {
            assert_eq!(again.lr(i), once.lr(i), "iteration {i}");
        }
    }
}
