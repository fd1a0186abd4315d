//! Trainable counts, and peft's `print_trainable_parameters` line.

use crate::device::{Backend, TensorLike};
use crate::model::actor_critic::is_peft_tensor;
use crate::model::ActorCritic;
use serde::Serialize;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Counts {
    pub trainable: usize,
    /// The base model's parameters.
    pub base: usize,
    /// The base's plus what the method adds.
    pub all: usize,
}

impl Counts {
    pub fn of<B: Backend>(model: &ActorCritic<B>) -> Counts {
        let p = model.params();
        let base = p
            .iter()
            .filter(|q| !is_peft_tensor(&q.name))
            .map(|q| q.value.numel())
            .sum();
        Counts {
            trainable: p.trainable_numel(),
            base,
            all: p.numel(),
        }
    }

    /// trainable / base: the paper's x axis.
    pub fn ratio(&self) -> f64 {
        self.trainable as f64 / self.base.max(1) as f64
    }

    /// `trainable params: 3,072 || all params: 24,443 || trainable%: 12.5680`.
    pub fn line(&self) -> String {
        format!(
            "trainable params: {} || all params: {} || trainable%: {:.4}",
            thousands(self.trainable),
            thousands(self.all),
            100.0 * self.trainable as f64 / self.all.max(1) as f64
        )
    }
}

/// `1234567` → `1,234,567`.
pub fn thousands(n: usize) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i) % 3 == 0 {
            out.push(',');
        }
        out.push(c);
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn thousands_separators() {
        assert_eq!(super::thousands(0), "0");
        assert_eq!(super::thousands(999), "999");
        assert_eq!(super::thousands(3072), "3,072");
        assert_eq!(super::thousands(3315611), "3,315,611");
    }
}
