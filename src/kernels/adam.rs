//! Launcher of shaders/adam.wgsl: the global norm first (reduce), then one
//! in-place step per slot that reads the norm on the device (no readback).

use super::reduce;
use crate::device::backend::{AdamConfig, AdamSlot};
use crate::device::runtime::{Access::*, Kernel, Runtime, Slice, WG};
use crate::device::tensor::GpuTensor;

pub const STEP: Kernel = Kernel {
    name: "adam",
    src: include_str!("../../shaders/adam.wgsl"),
    entry: "step",
    bindings: &[Read, Read, ReadWrite, ReadWrite, ReadWrite],
};

pub fn step(
    rt: &Runtime,
    slots: &mut [AdamSlot<'_, GpuTensor>],
    step: u32,
    cfg: &AdamConfig,
) -> GpuTensor {
    assert!(step >= 1, "adam: step counts from 1");
    let grads: Vec<&GpuTensor> = slots.iter().map(|s| s.grad).collect();
    let norm = reduce::global_norm(rt, &grads);
    let t = step as i32;
    let bc1 = (1.0 - (cfg.beta1 as f64).powi(t)) as f32;
    let bc2 = (1.0 - (cfg.beta2 as f64).powi(t)) as f32;
    for s in slots.iter_mut() {
        let n = s.param.numel();
        assert_eq!(
            s.param.shape, s.grad.shape,
            "adam_step: param and grad shapes differ"
        );
        assert!(
            s.m.numel() == n && s.v.numel() == n,
            "adam_step: m, v shapes differ from param"
        );
        assert!(
            s.param.bytes() <= rt.limits.max_storage_buffer_binding_size,
            "adam_step: parameter {:?} exceeds one binding",
            s.param.shape
        );
        let params = [
            n as u32,
            cfg.lr.to_bits(),
            cfg.beta1.to_bits(),
            cfg.beta2.to_bits(),
            cfg.eps.to_bits(),
            bc1.to_bits(),
            bc2.to_bits(),
            cfg.max_grad_norm.to_bits(),
        ];
        rt.dispatch(
            &STEP,
            &params,
            &[
                Slice::whole(s.grad),
                Slice::whole(&norm),
                Slice::whole(s.param),
                Slice::whole(s.m),
                Slice::whole(s.v),
            ],
            rt.fold(n.div_ceil(WG as usize)),
        );
    }
    norm
}
