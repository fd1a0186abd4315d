//! `adapter`: an MLP on each limb token's normalised observation before
//! `limb_embed` (direct `h(o)`, or residual `o + h(o)`, hidden 256). W_in and
//! b_in start as PyTorch's Linear default; the residual kind's W_out and
//! b_out start at zero, so step 0 is the base.

use super::net::Net;
use super::spec::{AdapterKind, MethodSpec};
use crate::device::Backend;
use crate::model::init::{self, InitRng};
use crate::model::input_adapter::{InputAdapter, ADAPTER_NAMES};
use crate::model::ActorCritic;

pub fn attach<B: Backend>(
    b: &B,
    model: &mut ActorCritic<B>,
    net: Net,
    spec: &MethodSpec,
    rng: &mut InitRng,
) {
    let f = model.config().limb_obs;
    let h = spec.adapter_hidden;
    let (w_in, b_in) = init::linear_default(rng, h, f);
    let (w_out, b_out) = match spec.adapter_kind {
        AdapterKind::Residual => (vec![0.0; f * h], vec![0.0; f]),
        AdapterKind::Direct => init::linear_default(rng, f, h),
    };
    let p = net.prefix();
    let mut add = |k: usize, data: &[f32], shape: &[usize]| {
        model.add_param(b, &format!("{p}{}", ADAPTER_NAMES[k]), data, shape)
    };
    let inp = (add(0, &w_in, &[h, f]), add(1, &b_in, &[h]));
    let out = (add(2, &w_out, &[f, h]), add(3, &b_out, &[f]));
    net.get_mut(model).input_adapter = Some(InputAdapter {
        inp,
        out,
        residual: spec.adapter_kind == AdapterKind::Residual,
    });
}
