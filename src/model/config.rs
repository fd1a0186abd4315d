//! Model sizes: one `ModelConfig` describes both transformers (mu_net and
//! v_net share every size; only their per-token output width differs).

use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};

/// Which of Metamorph's three tasks a model is built for; it decides the
/// decoder depth and whether there is a heightfield encoder.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Task {
    Flat,
    Variable,
    Obstacle,
}

/// Sizes of the actor-critic; a `[model]` TOML section deserialises into it
/// (unknown keys are errors). Defaults are the paper's flat-terrain model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// Token width (Metamorph: LIMB_EMBED_SIZE).
    pub d_model: usize,
    /// Encoder layers per transformer (NLAYERS).
    pub layers: usize,
    /// Attention heads (NHEAD); must divide `d_model`.
    pub heads: usize,
    /// Feed-forward hidden width (DIM_FEEDFORWARD).
    pub ff: usize,
    /// Limb tokens (MAX_LIMBS) and rows of the positional table.
    pub max_limbs: usize,
    /// A learnt positional table added to each limb token (Metamorph's
    /// POS_EMBEDDING = "learnt"). `false` keeps the table at zero and out of
    /// every method's trainable set (ModuMorph's POS_EMBEDDING = None), so
    /// a token says only what its limb's features say.
    pub pos_embedding: bool,
    /// Proprioceptive features per limb.
    pub limb_obs: usize,
    /// Action slots per limb (mu_net's output per token).
    pub act_per_limb: usize,
    /// Hidden widths of the decoder MLP (DECODER_DIMS): [] flat, [64]
    /// variable terrain, [64, 64] obstacles.
    pub decoder_dims: Vec<usize>,
    /// Heightfield observation length H; 0 = no heightfield encoder.
    pub hfield_dim: usize,
    /// Widths of the heightfield encoder MLP (EXT_HIDDEN_DIMS), ReLU after each.
    pub hfield_dims: Vec<usize>,
    /// Fixed policy std (ACTION_STD); stored as log_std, never trained.
    pub std: f32,
    /// Limb embedding weight init U(±embed_init) (EMBED_INIT).
    pub embed_init: f32,
    /// Last decoder layer weight init U(±decoder_init) (DECODER_INIT).
    pub decoder_init: f32,
}

impl Default for ModelConfig {
    fn default() -> Self {
        ModelConfig {
            d_model: 128,
            layers: 5,
            heads: 2,
            ff: 1024,
            max_limbs: 12,
            pos_embedding: true,
            limb_obs: 52,
            act_per_limb: 2,
            decoder_dims: vec![],
            hfield_dim: 0,
            hfield_dims: vec![],
            std: 0.9,
            embed_init: 0.1,
            decoder_init: 0.01,
        }
    }
}

impl ModelConfig {
    /// The paper's model for `task`; `hfield_dim` is the heightfield length
    /// (ignored on flat terrain, required on the two terrain tasks).
    pub fn for_task(task: Task, hfield_dim: usize) -> Result<Self> {
        let mut c = ModelConfig::default();
        c.set_task(task, hfield_dim)?;
        Ok(c)
    }

    /// Sets the decoder and heightfield encoder Metamorph uses for `task`.
    pub fn set_task(&mut self, task: Task, hfield_dim: usize) -> Result<()> {
        match task {
            Task::Flat => {
                self.decoder_dims = vec![];
                self.hfield_dim = 0;
                self.hfield_dims = vec![];
            }
            Task::Variable | Task::Obstacle => {
                if hfield_dim == 0 {
                    bail!("task {task:?} needs a heightfield length (hfield_dim > 0)");
                }
                self.decoder_dims = if task == Task::Variable {
                    vec![64]
                } else {
                    vec![64, 64]
                };
                self.hfield_dim = hfield_dim;
                self.hfield_dims = vec![64, 64];
            }
        }
        Ok(())
    }

    /// Action vector length (mu's width): max_limbs × act_per_limb.
    pub fn num_actions(&self) -> usize {
        self.max_limbs * self.act_per_limb
    }

    /// Proprioceptive vector length: max_limbs × limb_obs.
    pub fn proprio_dim(&self) -> usize {
        self.max_limbs * self.limb_obs
    }

    pub fn has_hfield(&self) -> bool {
        self.hfield_dim > 0
    }

    /// Width of the heightfield encoding joined to every token.
    pub fn hfield_feat(&self) -> usize {
        if self.has_hfield() {
            *self.hfield_dims.last().unwrap_or(&self.hfield_dim)
        } else {
            0
        }
    }

    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("d_model", self.d_model),
            ("layers", self.layers),
            ("heads", self.heads),
            ("ff", self.ff),
            ("max_limbs", self.max_limbs),
            ("limb_obs", self.limb_obs),
            ("act_per_limb", self.act_per_limb),
        ];
        for (k, v) in positive {
            if v == 0 {
                bail!("model config: {k} must be > 0");
            }
        }
        if self.d_model % self.heads != 0 {
            bail!(
                "model config: heads ({}) must divide d_model ({})",
                self.heads,
                self.d_model
            );
        }
        if self.decoder_dims.contains(&0) || self.hfield_dims.contains(&0) {
            bail!("model config: decoder_dims and hfield_dims must be > 0");
        }
        if self.has_hfield() && self.hfield_dims.is_empty() {
            bail!("model config: hfield_dim > 0 needs hfield_dims (the encoder MLP widths)");
        }
        if !(self.std > 0.0 && self.std.is_finite()) {
            bail!("model config: std must be a positive number");
        }
        Ok(())
    }

    /// Parameter count, by formula (both transformers plus log_std).
    pub fn param_count(&self) -> usize {
        self.net_param_count(self.act_per_limb) + self.net_param_count(1) + self.num_actions()
    }

    /// Parameters of one transformer whose decoder emits `out` per token.
    pub fn net_param_count(&self, out: usize) -> usize {
        let d = self.d_model;
        let embed = self.limb_obs * d + d + self.max_limbs * d;
        let layer =
            (3 * d * d + 3 * d) + (d * d + d) + (d * self.ff + self.ff) + (self.ff * d + d) + 4 * d;
        let mlp = |dims: &[usize]| -> usize {
            dims.windows(2).map(|w| w[0] * w[1] + w[1]).sum::<usize>()
        };
        let hf = if self.has_hfield() {
            let mut dims = vec![self.hfield_dim];
            dims.extend(&self.hfield_dims);
            mlp(&dims)
        } else {
            0
        };
        let mut dec = vec![d + self.hfield_feat()];
        dec.extend(&self.decoder_dims);
        dec.push(out);
        embed + self.layers * layer + hf + mlp(&dec)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_section_rejects_unknown_keys() {
        let c: ModelConfig = toml::from_str("d_model = 32\nlayers = 2").unwrap();
        assert_eq!(c.d_model, 32);
        assert_eq!(c.heads, 2);
        assert!(c.pos_embedding);
        let off: ModelConfig = toml::from_str("pos_embedding = false").unwrap();
        assert!(!off.pos_embedding);
        let e = toml::from_str::<ModelConfig>("d_modle = 32").unwrap_err();
        assert!(e.to_string().contains("d_modle"), "{e}");
    }

    #[test]
    fn terrain_tasks_need_a_heightfield() {
        assert!(ModelConfig::for_task(Task::Variable, 0).is_err());
        let c = ModelConfig::for_task(Task::Obstacle, 10).unwrap();
        assert_eq!(c.decoder_dims, vec![64, 64]);
        assert_eq!(c.hfield_feat(), 64);
    }
}
