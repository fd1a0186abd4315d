//! Reading models that may carry a method: a finetune run's checkpoints
//! (the method in metadata `morphadapt.peft`, its tensors beside the
//! base's), and a base with an adapter directory.

use super::adapter_file::AdapterDir;
use super::apply::{self, META_PEFT};
use super::spec::{MethodSpec, PrefixInit};
use crate::device::Backend;
use crate::model::actor_critic::is_peft_tensor;
use crate::model::checkpoint::Checkpoint;
use crate::model::ActorCritic;
use anyhow::{Context, Result};
use std::path::Path;

/// The method a checkpoint was trained with, if any.
pub fn checkpoint_spec(ck: &Checkpoint) -> Result<Option<MethodSpec>> {
    ck.meta(META_PEFT)
        .map(|s| {
            serde_json::from_str(s)
                .with_context(|| format!("{}: metadata {META_PEFT} is malformed", ck.origin()))
        })
        .transpose()
}

/// The model a checkpoint holds, with its method's tensors attached and
/// its trainable flags as training left them.
pub fn model_from_checkpoint<B: Backend>(b: &B, ck: &Checkpoint) -> Result<ActorCritic<B>> {
    let Some(mut spec) = checkpoint_spec(ck)? else {
        return ActorCritic::from_checkpoint(b, ck);
    };
    let mut m = ActorCritic::from_checkpoint_base(b, ck, true)?;
    // The tensors' values come from the checkpoint, not from their init.
    spec.prefix_init = PrefixInit::Zero;
    apply::apply(b, &mut m, &spec, 0, None)?;
    let ids: Vec<_> = (0..m.params().len())
        .filter(|&i| is_peft_tensor(m.params().name(i)))
        .collect();
    m.load_params(b, ck, &ids)?;
    Ok(m)
}

/// `model_from_checkpoint` of a file; returns the whole checkpoint too.
pub fn load_model<B: Backend>(b: &B, path: &Path) -> Result<(ActorCritic<B>, Checkpoint)> {
    let ck = Checkpoint::load(path)?;
    let m = model_from_checkpoint(b, &ck)?;
    Ok((m, ck))
}

/// A base checkpoint, with an adapter directory applied when given.
pub fn load_with_adapter<B: Backend>(
    b: &B,
    base: &Path,
    adapter: Option<&Path>,
) -> Result<(ActorCritic<B>, Checkpoint)> {
    let (mut m, ck) = load_model(b, base)?;
    if let Some(dir) = adapter {
        let a = AdapterDir::load(dir)?;
        a.apply_to(b, &mut m, base)?;
    }
    Ok((m, ck))
}
