//! What a parameter-efficient method is: its name and options, as the
//! `finetune` flags give them, as a sweep spec writes them (snake_case keys)
//! and as `peft.json` and run checkpoints record them.

use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Everything trains.
    E2e,
    /// A fresh model of the base's sizes, everything trains.
    Scratch,
    /// No training: the base evaluated as it is.
    ZeroShot,
    /// All tensors of the given encoder layers.
    Layers,
    /// The limb embedding and/or the positional table.
    Embedding,
    /// The decoders (and the heightfield encoder on terrain tasks).
    Decoder,
    /// LoRA pairs on attention and/or MLP linears of the given layers.
    Lora,
    /// An MLP on each limb's observation before the embedding.
    Adapter,
    /// Prefix tokens at an encoder layer's input.
    Prefix,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::E2e => "e2e",
            Method::Scratch => "scratch",
            Method::ZeroShot => "zero-shot",
            Method::Layers => "layers",
            Method::Embedding => "embedding",
            Method::Decoder => "decoder",
            Method::Lora => "lora",
            Method::Adapter => "adapter",
            Method::Prefix => "prefix",
        }
    }

    /// The option keys (snake_case) this method reads.
    pub fn keys(self) -> &'static [&'static str] {
        match self {
            Method::E2e | Method::Scratch | Method::ZeroShot => &[],
            Method::Layers => &["layers", "critic"],
            Method::Embedding => &["embedding", "critic"],
            Method::Decoder => &["critic"],
            Method::Lora => &[
                "lora_targets",
                "layers",
                "rank",
                "alpha",
                "rslora",
                "lora_init_std",
                "critic",
            ],
            Method::Adapter => &["adapter_kind", "adapter_hidden", "critic"],
            Method::Prefix => &[
                "prefix_tokens",
                "prefix_layer",
                "prefix_per_layer",
                "prefix_init",
                "prefix_gate",
                "critic",
            ],
        }
    }

    /// Whether the method writes adapter directories (e2e and scratch write
    /// full checkpoints; zero-shot trains nothing).
    pub fn has_adapter(self) -> bool {
        !matches!(self, Method::E2e | Method::Scratch | Method::ZeroShot)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum EmbedPart {
    /// `limb_embed` (W_embed).
    Embed,
    /// `pos_embedding.pe` (W_pos).
    Pos,
    Both,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum LoraGroup {
    /// `self_attn.in_proj` and `self_attn.out_proj`.
    Attn,
    /// `linear1` and `linear2`.
    Mlp,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum AdapterKind {
    Direct,
    Residual,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Critic {
    /// The critic gets its own copy of the method.
    Same,
    /// The whole critic trains.
    Full,
}

/// Where prefix tokens start: zeros, N(0, std 0.01), or the tokens of an
/// adapter directory (the paper's pretrained prefixes).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PrefixInit {
    Zero,
    Normal,
    Dir(String),
}

impl PrefixInit {
    pub fn parse(s: &str) -> PrefixInit {
        match s {
            "zero" => PrefixInit::Zero,
            "normal" => PrefixInit::Normal,
            d => PrefixInit::Dir(d.to_string()),
        }
    }
    pub fn label(&self) -> String {
        match self {
            PrefixInit::Zero => "zero".into(),
            PrefixInit::Normal => "normal".into(),
            PrefixInit::Dir(d) => d.clone(),
        }
    }
}

/// A method with every option resolved (defaults filled in for the base's
/// sizes). Options a method does not read keep their defaults and are left
/// out of `options_json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodSpec {
    pub method: Method,
    /// Encoder layers (0-based) for `layers` and `lora`.
    pub layers: Vec<usize>,
    pub embedding: EmbedPart,
    pub lora_targets: Vec<LoraGroup>,
    pub rank: usize,
    pub alpha: f64,
    pub rslora: bool,
    pub lora_init_std: f64,
    pub adapter_kind: AdapterKind,
    pub adapter_hidden: usize,
    pub prefix_tokens: usize,
    pub prefix_layer: usize,
    pub prefix_per_layer: bool,
    pub prefix_init: PrefixInit,
    /// Zero-init gains on the prefix's attention (runs before the option
    /// existed have none).
    #[serde(default)]
    pub prefix_gate: bool,
    pub critic: Critic,
}

/// The options as given (flags or a sweep spec); None = the default.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, clap::Args)]
#[serde(deny_unknown_fields)]
pub struct MethodOptions {
    /// Encoder layers, 0-based, comma separated (default: the last).
    #[arg(long, value_delimiter = ',')]
    pub layers: Option<Vec<usize>>,
    /// embed | pos | both (default both).
    #[arg(long, value_enum)]
    pub embedding: Option<EmbedPart>,
    /// attn | mlp | attn,mlp (default attn,mlp).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub lora_targets: Option<Vec<LoraGroup>>,
    /// LoRA rank (default 8).
    #[arg(long)]
    pub rank: Option<usize>,
    /// LoRA alpha (default 2 × rank).
    #[arg(long)]
    pub alpha: Option<f64>,
    /// Scale by alpha/√r instead of alpha/r.
    #[arg(long)]
    #[serde(default)]
    pub rslora: bool,
    /// Std of lora_B's normal init (default 0.01: the paper's variance 1e-4).
    #[arg(long)]
    pub lora_init_std: Option<f64>,
    /// direct | residual (default residual).
    #[arg(long, value_enum)]
    pub adapter_kind: Option<AdapterKind>,
    /// Input adapter hidden width (default 256).
    #[arg(long)]
    pub adapter_hidden: Option<usize>,
    /// Prefix tokens per set (default 10).
    #[arg(long)]
    pub prefix_tokens: Option<usize>,
    /// Layer whose input gets the prefix (0-based; default the last).
    #[arg(long)]
    pub prefix_layer: Option<usize>,
    /// A set of tokens for every layer from --prefix-layer on (deep prompts).
    #[arg(long)]
    #[serde(default)]
    pub prefix_per_layer: bool,
    /// zero | normal | an adapter directory holding pretrained prefix tokens
    /// (default normal).
    #[arg(long)]
    pub prefix_init: Option<String>,
    /// Attend to the prefix in a softmax of its own, times per-channel gains
    /// that start at zero (LLaMA-Adapter's zero-init attention): training
    /// starts exactly at the base.
    #[arg(long)]
    #[serde(default)]
    pub prefix_gate: bool,
    /// same (the critic gets its own copy of the method) | full (the whole
    /// critic trains). Default same.
    #[arg(long, value_enum)]
    pub critic: Option<Critic>,
}

impl MethodOptions {
    /// The keys that were given.
    fn given(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        let mut k = |b: bool, name: &'static str| {
            if b {
                v.push(name)
            }
        };
        k(self.layers.is_some(), "layers");
        k(self.embedding.is_some(), "embedding");
        k(self.lora_targets.is_some(), "lora_targets");
        k(self.rank.is_some(), "rank");
        k(self.alpha.is_some(), "alpha");
        k(self.rslora, "rslora");
        k(self.lora_init_std.is_some(), "lora_init_std");
        k(self.adapter_kind.is_some(), "adapter_kind");
        k(self.adapter_hidden.is_some(), "adapter_hidden");
        k(self.prefix_tokens.is_some(), "prefix_tokens");
        k(self.prefix_layer.is_some(), "prefix_layer");
        k(self.prefix_per_layer, "prefix_per_layer");
        k(self.prefix_init.is_some(), "prefix_init");
        k(self.prefix_gate, "prefix_gate");
        k(self.critic.is_some(), "critic");
        v
    }

    /// Fills the defaults for a base with `n_layers` encoder layers and
    /// checks every value against it.
    pub fn resolve(&self, method: Method, n_layers: usize) -> Result<MethodSpec> {
        for k in self.given() {
            if !method.keys().contains(&k) {
                bail!(
                    "option --{} does not apply to method {} (it takes: {})",
                    k.replace('_', "-"),
                    method.name(),
                    if method.keys().is_empty() {
                        "no options".to_string()
                    } else {
                        method
                            .keys()
                            .iter()
                            .map(|k| format!("--{}", k.replace('_', "-")))
                            .collect::<Vec<_>>()
                            .join(", ")
                    }
                );
            }
        }
        let last = n_layers.saturating_sub(1);
        let mut layers = self.layers.clone().unwrap_or_else(|| vec![last]);
        layers.sort_unstable();
        layers.dedup();
        if layers.is_empty() {
            bail!("--layers: no layer given");
        }
        if let Some(&bad) = layers.iter().find(|&&l| l >= n_layers) {
            bail!("--layers: layer {bad} does not exist (the base has layers 0..={last})");
        }
        let rank = self.rank.unwrap_or(8);
        if rank == 0 {
            bail!("--rank must be > 0");
        }
        let alpha = self.alpha.unwrap_or(2.0 * rank as f64);
        if !(alpha.is_finite() && alpha > 0.0) {
            bail!("--alpha must be a positive number");
        }
        let lora_init_std = self.lora_init_std.unwrap_or(0.01);
        if !(lora_init_std.is_finite() && lora_init_std >= 0.0) {
            bail!("--lora-init-std must be a non-negative number");
        }
        let mut lora_targets = self
            .lora_targets
            .clone()
            .unwrap_or_else(|| vec![LoraGroup::Attn, LoraGroup::Mlp]);
        lora_targets.sort_by_key(|g| *g as u8);
        lora_targets.dedup();
        let adapter_hidden = self.adapter_hidden.unwrap_or(256);
        if adapter_hidden == 0 {
            bail!("--adapter-hidden must be > 0");
        }
        let prefix_tokens = self.prefix_tokens.unwrap_or(10);
        if prefix_tokens == 0 {
            bail!("--prefix-tokens must be > 0");
        }
        let prefix_layer = self.prefix_layer.unwrap_or(last);
        if prefix_layer >= n_layers {
            bail!("--prefix-layer {prefix_layer} does not exist (the base has layers 0..={last})");
        }
        Ok(MethodSpec {
            method,
            layers,
            embedding: self.embedding.unwrap_or(EmbedPart::Both),
            lora_targets,
            rank,
            alpha,
            rslora: self.rslora,
            lora_init_std,
            adapter_kind: self.adapter_kind.unwrap_or(AdapterKind::Residual),
            adapter_hidden,
            prefix_tokens,
            prefix_layer,
            prefix_per_layer: self.prefix_per_layer,
            prefix_init: PrefixInit::parse(self.prefix_init.as_deref().unwrap_or("normal")),
            prefix_gate: self.prefix_gate,
            critic: self.critic.unwrap_or(Critic::Same),
        })
    }
}

impl MethodSpec {
    /// The options this method reads, resolved, as a JSON object with the
    /// snake_case keys (`peft.json`'s "options").
    pub fn options_json(&self) -> serde_json::Value {
        let all = serde_json::to_value(self).expect("spec serialises");
        let mut out = serde_json::Map::new();
        for k in self.method.keys() {
            let v = match *k {
                "prefix_init" => serde_json::Value::String(self.prefix_init.label()),
                k => all[k].clone(),
            };
            out.insert(k.to_string(), v);
        }
        serde_json::Value::Object(out)
    }

    /// Does the critic get the method (else it trains whole)?
    pub fn critic_same(&self) -> bool {
        self.critic == Critic::Same
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_follow_the_base() {
        let s = MethodOptions::default().resolve(Method::Lora, 5).unwrap();
        assert_eq!(s.layers, vec![4]);
        assert_eq!((s.rank, s.alpha), (8, 16.0));
        assert_eq!(s.lora_targets, vec![LoraGroup::Attn, LoraGroup::Mlp]);
        let j = s.options_json();
        assert_eq!(j["rank"], 8);
        assert!(j.get("prefix_tokens").is_none());
    }

    #[test]
    fn options_of_other_methods_are_refused() {
        let o = MethodOptions {
            rank: Some(4),
            ..Default::default()
        };
        let e = o.resolve(Method::Decoder, 5).unwrap_err().to_string();
        assert!(e.contains("--rank") && e.contains("decoder"), "{e}");
        let o = MethodOptions {
            layers: Some(vec![5]),
            ..Default::default()
        };
        let e = o.resolve(Method::Layers, 5).unwrap_err().to_string();
        assert!(e.contains("layer 5"), "{e}");
    }

    #[test]
    fn sweep_keys_are_snake_case() {
        let o: MethodOptions =
            toml::from_str("lora_targets = [\"attn\"]\nlayers = [4]\nrank = 8\nalpha = 16.0")
                .unwrap();
        assert_eq!(o.lora_targets, Some(vec![LoraGroup::Attn]));
        assert!(toml::from_str::<MethodOptions>("ranks = 8").is_err());
    }
}
