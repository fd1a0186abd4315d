//! Launcher of shaders/ppo_head.wgsl (per-sample loss terms and gradients)
//! and reduce.wgsl's `ppo_scalars` (batch means in a fixed order).

use super::reduce;
use crate::device::backend::{PpoBatch, PpoHead, PpoLossConfig};
use crate::device::runtime::{Access::*, Kernel, Runtime, Slice};
use crate::device::tensor::GpuTensor;

const SRC: &str = include_str!("../../shaders/ppo_head.wgsl");
const BINDINGS: &[crate::device::runtime::Access] = &[
    Read, Read, Read, ReadWrite, ReadWrite, ReadWrite, ReadWrite, ReadWrite,
];
pub const HEAD: Kernel = Kernel {
    name: "ppo_head",
    src: SRC,
    entry: "head",
    bindings: BINDINGS,
};
pub const LOGP: Kernel = Kernel {
    name: "ppo_head",
    src: SRC,
    entry: "gaussian_logp",
    bindings: BINDINGS.split_at(4).0,
};

fn ba(mu: &GpuTensor) -> (usize, usize) {
    assert_eq!(
        mu.shape.len(),
        2,
        "ppo_head: mu must be [B, A], got {:?}",
        mu.shape
    );
    (mu.shape[0], mu.shape[1])
}

fn params(b: usize, a: usize, std: f32, cfg: Option<&PpoLossConfig>) -> [u32; 8] {
    let (ce, vce, vc) = cfg.map_or((0.0, 0.0, 0.0), |c| {
        (c.clip_eps, c.value_clip_eps, c.value_coef)
    });
    [
        b as u32,
        a as u32,
        std.to_bits(),
        ce.to_bits(),
        vce.to_bits(),
        vc.to_bits(),
        0,
        0,
    ]
}

pub fn gaussian_logp(
    rt: &Runtime,
    mu: &GpuTensor,
    act: &GpuTensor,
    act_mask: &GpuTensor,
    std: f32,
) -> GpuTensor {
    let (b, a) = ba(mu);
    assert_eq!(act.numel(), b * a, "gaussian_logp: act must be [B, A]");
    assert_eq!(
        act_mask.numel(),
        b * a,
        "gaussian_logp: act_mask must be [B, A]"
    );
    let logp = rt.alloc(&[b, 1]);
    rt.dispatch(
        &LOGP,
        &params(b, a, std, None),
        &[
            Slice::whole(mu),
            Slice::whole(act),
            Slice::whole(act_mask),
            Slice::whole(&logp),
        ],
        rt.fold(b.div_ceil(64)),
    );
    logp
}

pub fn head(
    rt: &Runtime,
    mu: &GpuTensor,
    val: &GpuTensor,
    batch: &PpoBatch<'_, GpuTensor>,
    cfg: &PpoLossConfig,
) -> PpoHead<GpuTensor> {
    let (b, a) = ba(mu);
    assert_eq!(batch.act.numel(), b * a, "ppo_head: act must be [B, A]");
    assert_eq!(
        batch.act_mask.numel(),
        b * a,
        "ppo_head: act_mask must be [B, A]"
    );
    // val | logp_old | val_old | ret | adv in one buffer (8 storage bindings at most).
    let packed = rt.alloc(&[5, b]);
    for (i, (name, t)) in [
        ("val", val),
        ("logp_old", batch.logp_old),
        ("val_old", batch.val_old),
        ("ret", batch.ret),
        ("adv", batch.adv),
    ]
    .into_iter()
    .enumerate()
    {
        assert_eq!(t.numel(), b, "ppo_head: {name} must be [B, 1]");
        rt.copy_region(t, 0, &packed, i * b, b);
    }
    let dmu = rt.alloc(&[b, a]);
    let dval = rt.alloc(&[b, 1]);
    let logp = rt.alloc(&[b, 1]);
    let terms = rt.alloc(&[b, 3]);
    rt.dispatch(
        &HEAD,
        &params(b, a, cfg.std, Some(cfg)),
        &[
            Slice::whole(mu),
            Slice::whole(batch.act),
            Slice::whole(batch.act_mask),
            Slice::whole(&logp),
            Slice::whole(&packed),
            Slice::whole(&dmu),
            Slice::whole(&dval),
            Slice::whole(&terms),
        ],
        rt.fold(b.div_ceil(64)),
    );
    let scalars = reduce::ppo_scalars(rt, &terms, b, cfg.value_coef);
    PpoHead {
        dmu,
        dval,
        logp,
        scalars,
    }
}
