//! The finetune method an adapter file describes, told from peft's own keys:
//! `peft_type`, and for DIRECT the modules saved whole. peft's files have no
//! `method` key, so a file written by another tool in peft's layout loads
//! without one; where the key is present it must agree with what this reads.

use super::net::{Net, NETS};
use super::spec::Method;
use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// `peft_type` of `adapter_config.json` (`adapter_file`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum PeftType {
    Lora,
    PrefixTuning,
    InputAdapter,
    Direct,
}

/// The method of a file whose `method` key is absent (`path`: its config,
/// for the errors).
pub fn derive(peft_type: PeftType, modules_to_save: &[String], path: &Path) -> Result<Method> {
    Ok(match peft_type {
        PeftType::Lora => Method::Lora,
        PeftType::PrefixTuning => Method::Prefix,
        PeftType::InputAdapter => Method::Adapter,
        PeftType::Direct => direct(modules_to_save, path)?,
    })
}

/// A DIRECT file's method: every module it saves whole, the critic saved
/// whole under `--critic full` (`v_net`) aside, belongs to that one method
/// (as `layers.rs`, `embedding.rs` and `decoder.rs` name them).
pub fn direct(modules_to_save: &[String], path: &Path) -> Result<Method> {
    let mut found: Vec<(Method, &str)> = Vec::new();
    for m in modules_to_save
        .iter()
        .filter(|m| m.as_str() != Net::V.name())
    {
        let Some(k) = module_method(m) else {
            bail!(
                "{}: modules_to_save: {m:?} is not a module a DIRECT adapter saves \
                 (NET.transformer_encoder.layers.I: layers; NET.limb_embed, NET.pos_embedding: \
                 embedding; NET.decoder, NET.hfield_encoder: decoder; NET mu_net or v_net)",
                path.display()
            );
        };
        found.push((k, m));
    }
    let Some(&(method, first)) = found.first() else {
        bail!(
            "{}: modules_to_save {modules_to_save:?} names no module of layers, embedding or \
             decoder, so the DIRECT adapter's method cannot be told",
            path.display()
        );
    };
    if let Some((other, m)) = found.iter().find(|(k, _)| *k != method) {
        bail!(
            "{}: modules_to_save is ambiguous: {first:?} belongs to {} but {m:?} to {}; a \
             DIRECT adapter is one method's",
            path.display(),
            method.name(),
            other.name()
        );
    }
    Ok(method)
}

/// The encoder layer a saved module is (`mu_net.transformer_encoder.layers.2` → 2).
pub fn layer_of(module: &str) -> Option<usize> {
    let i = without_net(module)?.strip_prefix("transformer_encoder.layers.")?;
    if i.is_empty() || !i.bytes().all(|c| c.is_ascii_digit()) {
        return None;
    }
    i.parse().ok()
}

fn without_net(module: &str) -> Option<&str> {
    NETS.iter().find_map(|n| module.strip_prefix(n.prefix()))
}

/// The direct method that saves `module` whole.
fn module_method(module: &str) -> Option<Method> {
    match without_net(module)? {
        "limb_embed" | "pos_embedding" => Some(Method::Embedding),
        "decoder" | "hfield_encoder" => Some(Method::Decoder),
        _ => layer_of(module).map(|_| Method::Layers),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::peft::apply::modules_to_save;
    use crate::peft::spec::{Critic, EmbedPart, MethodOptions};

    fn told(modules: &[&str]) -> Result<Method> {
        let m: Vec<String> = modules.iter().map(|s| s.to_string()).collect();
        direct(&m, Path::new("a/adapter_config.json"))
    }

    /// Each direct method's own modules_to_save, as finetune writes them,
    /// tell that method: every option, heightfield or not, either critic.
    #[test]
    fn every_direct_method_is_told_from_what_it_writes() {
        let mut n = 0;
        for method in [Method::Layers, Method::Embedding, Method::Decoder] {
            for critic in [Critic::Same, Critic::Full] {
                for has_hfield in [false, true] {
                    for layers in [vec![0], vec![2], vec![0, 2]] {
                        for embedding in [EmbedPart::Embed, EmbedPart::Pos, EmbedPart::Both] {
                            let mut spec = MethodOptions::default().resolve(method, 3).unwrap();
                            spec.critic = critic;
                            spec.layers = layers.clone();
                            spec.embedding = embedding;
                            let mods = modules_to_save(&spec, has_hfield);
                            let got = direct(&mods, Path::new("c.json")).unwrap();
                            assert_eq!(got, method, "{mods:?}");
                            n += 1;
                        }
                    }
                }
            }
        }
        assert_eq!(n, 3 * 2 * 2 * 3 * 3);
    }

    #[test]
    fn the_other_peft_types_name_their_method() {
        let p = Path::new("c.json");
        assert_eq!(derive(PeftType::Lora, &[], p).unwrap(), Method::Lora);
        assert_eq!(
            derive(PeftType::PrefixTuning, &[], p).unwrap(),
            Method::Prefix
        );
        assert_eq!(
            derive(PeftType::InputAdapter, &["v_net".into()], p).unwrap(),
            Method::Adapter
        );
    }

    #[test]
    fn unknown_ambiguous_and_empty_sets_are_refused() {
        for (mods, what) in [
            (vec!["mu_net.decoder", "mu_net.limb_embed"], "ambiguous"),
            (
                vec!["mu_net.transformer_encoder.layers.1", "v_net.decoder"],
                "ambiguous",
            ),
            (vec!["mu_net.head"], "\"mu_net.head\" is not a module"),
            (vec!["decoder"], "\"decoder\" is not a module"),
            (
                vec!["mu_net.transformer_encoder.layers.x"],
                "is not a module",
            ),
            (
                vec!["mu_net.transformer_encoder.layers.+1"],
                "is not a module",
            ),
            (vec!["mu_net.transformer_encoder.layers"], "is not a module"),
            (vec![], "names no module"),
            (vec!["v_net"], "names no module"),
        ] {
            let e = format!("{:#}", told(&mods).unwrap_err());
            assert!(
                e.contains("a/adapter_config.json") && e.contains("modules_to_save"),
                "{e}"
            );
            assert!(e.contains(what), "{mods:?}: {what:?} not in {e}");
        }
    }

    #[test]
    fn layer_indices() {
        assert_eq!(layer_of("v_net.transformer_encoder.layers.12"), Some(12));
        assert_eq!(layer_of("mu_net.transformer_encoder.layers.0"), Some(0));
        assert_eq!(layer_of("mu_net.decoder"), None);
        assert_eq!(layer_of("x_net.transformer_encoder.layers.0"), None);
    }
}
