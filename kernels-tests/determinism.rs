//! Same inputs twice give identical bits (on one device and on a second,
//! fresh device), for the reductions in particular; and the runtime's
//! steady state neither allocates nor submits per dispatch.

mod common;

use common::{gpu, pad_mask, rand_vec, rng};
use morphadapt::device::backend::{AdamConfig, AdamSlot, Backend, PpoBatch, PpoLossConfig};
use morphadapt::device::tensor::GpuTensor;
use morphadapt::kernels::GpuBackend;

/// Every reduction-bearing kernel on fixed inputs; returns all outputs' bits.
fn run_all(g: &GpuBackend) -> Vec<(String, Vec<u32>)> {
    let mut r = rng(42);
    let mut out: Vec<(String, GpuTensor)> = Vec::new();
    let up = |r: &mut rand_chacha::ChaCha8Rng, shape: &[usize]| {
        g.upload(&rand_vec(r, shape.iter().product()), shape)
    };
    // Long batch: split-K dW and two-pass column sums.
    let (n, din, dout) = (3000, 40, 70);
    let x = up(&mut r, &[n, din]);
    let w = up(&mut r, &[dout, din]);
    let b = up(&mut r, &[dout]);
    let y = g.linear(&x, &w, Some(&b), true);
    let dy = up(&mut r, &[n, dout]);
    let lg = g.linear_backward(&x, &w, Some(&y), &dy, true, true, true, true);
    out.push(("linear y".into(), y));
    out.push(("linear dx".into(), lg.dx.unwrap()));
    out.push(("linear dw".into(), lg.dw.unwrap()));
    out.push(("linear db".into(), lg.db.unwrap()));

    let gamma = up(&mut r, &[din]);
    let beta = up(&mut r, &[din]);
    let (ln, saved) = g.layernorm(&x, &gamma, &beta);
    let dln = up(&mut r, &[n, din]);
    let lng = g.layernorm_backward(&x, &gamma, &saved, &dln, true);
    out.push(("layernorm y".into(), ln));
    out.push(("layernorm dx".into(), lng.dx));
    out.push(("layernorm dgamma".into(), lng.dgamma.unwrap()));
    out.push(("layernorm dbeta".into(), lng.dbeta.unwrap()));

    let (bs, s, d) = (40, 62, 32);
    let qkv = up(&mut r, &[bs, s, 3 * d]);
    let mask = g.upload(&pad_mask(bs, s, |bi| s - bi % 5), &[bs, s]);
    let (ctx, probs) = g.attention(&qkv, &mask, 2);
    let dctx = up(&mut r, &[bs, s, d]);
    out.push((
        "attention dqkv".into(),
        g.attention_backward(&qkv, &probs, &dctx, 2),
    ));
    out.push(("attention ctx".into(), ctx));
    out.push(("attention probs".into(), probs));

    let (m, l) = (50, 12);
    let dyp = up(&mut r, &[bs, m + l, d]);
    let (dp, _) = g.prefix_concat_backward(&dyp, m);
    out.push(("prefix dp".into(), dp));

    let obs = up(&mut r, &[bs * 10, l, 7]);
    let emask = g.upload(&pad_mask(bs * 10, l, |bi| l - bi % 4), &[bs * 10, l]);
    let dye = up(&mut r, &[bs * 10, l, d]);
    let eg = g.embed_backward(&obs, &emask, &dye, 5.0);
    out.push(("embed dw".into(), eg.dw));
    out.push(("embed db".into(), eg.db));
    out.push(("embed dpos".into(), eg.dpos));

    let tok = up(&mut r, &[bs, s, d]);
    out.push(("masked mean".into(), g.masked_token_mean(&tok, &mask)));

    let (pb, pa) = (1000, 8);
    let mu = up(&mut r, &[pb, pa]);
    let act = up(&mut r, &[pb, pa]);
    let am = g.zeros(&[pb, pa]);
    let cols: Vec<GpuTensor> = (0..5).map(|_| up(&mut r, &[pb, 1])).collect();
    let head = g.ppo_head(
        &mu,
        &cols[0],
        &PpoBatch {
            act: &act,
            act_mask: &am,
            logp_old: &cols[1],
            val_old: &cols[2],
            ret: &cols[3],
            adv: &cols[4],
        },
        &PpoLossConfig::default(),
    );
    out.push(("ppo scalars".into(), head.scalars));

    let grads: Vec<GpuTensor> = [5000usize, 7, 129 * 13]
        .iter()
        .map(|&k| up(&mut r, &[k]))
        .collect();
    out.push((
        "grad_norm".into(),
        g.grad_norm(&grads.iter().collect::<Vec<_>>()),
    ));
    let mut params: Vec<(GpuTensor, GpuTensor, GpuTensor)> = [5000usize, 7, 129 * 13]
        .iter()
        .map(|&k| (up(&mut r, &[k]), g.zeros(&[k]), g.zeros(&[k])))
        .collect();
    for step in 1..=2 {
        let mut slots: Vec<AdamSlot<'_, GpuTensor>> = params
            .iter_mut()
            .zip(&grads)
            .map(|((p, m, v), gr)| AdamSlot {
                param: p,
                grad: gr,
                m,
                v,
            })
            .collect();
        let nrm = g.adam_step(&mut slots, step, &AdamConfig::default());
        out.push((format!("adam norm {step}"), nrm));
    }
    for (i, (p, m, v)) in params.into_iter().enumerate() {
        out.push((format!("adam param {i}"), p));
        out.push((format!("adam m {i}"), m));
        out.push((format!("adam v {i}"), v));
    }
    out.into_iter()
        .map(|(k, t)| (k, g.download(&t).iter().map(|v| v.to_bits()).collect()))
        .collect()
}

#[test]
fn same_inputs_give_identical_bits() {
    let g = gpu();
    let first = run_all(&g);
    let second = run_all(&g);
    let fresh = run_all(&gpu());
    for ((k, a), ((_, b), (_, c))) in first.iter().zip(second.iter().zip(&fresh)) {
        assert!(!a.is_empty(), "{k}: empty output");
        assert!(a == b, "{k}: differs between two runs on one device");
        assert!(a == c, "{k}: differs on a fresh device");
    }
}

#[test]
fn steady_state_allocates_nothing_and_batches_dispatches() {
    let g = gpu();
    let mut r = rng(7);
    let x = g.upload(&rand_vec(&mut r, 500 * 64), &[500, 64]);
    let w1 = g.upload(&rand_vec(&mut r, 256 * 64), &[256, 64]);
    let b1 = g.upload(&rand_vec(&mut r, 256), &[256]);
    let w2 = g.upload(&rand_vec(&mut r, 64 * 256), &[64, 256]);
    let b2 = g.upload(&rand_vec(&mut r, 64), &[64]);
    let dy = g.upload(&rand_vec(&mut r, 500 * 64), &[500, 64]);
    let step = || {
        let (y, h) = g.mlp(&x, &w1, &b1, &w2, &b2);
        let grads = g.mlp_backward(&x, &w1, &w2, &h, &dy, true);
        let (ln, saved) = g.layernorm(&y, &b2, &b2);
        let lg = g.layernorm_backward(&y, &b2, &saved, &ln, true);
        let n = g.grad_norm(&[&grads.1, &grads.3, lg.dgamma.as_ref().unwrap()]);
        drop((y, h, grads, ln, lg));
        n
    };
    drop(step());
    g.sync();
    let allocs = g.rt.allocations();
    let submits = g.rt.submits.get();
    for _ in 0..3 {
        drop(step());
    }
    assert_eq!(
        g.rt.allocations(),
        allocs,
        "a warmed-up step allocated device buffers"
    );
    assert!(
        g.rt.submits.get() - submits <= 1,
        "three steps of ~40 dispatches took {} submits",
        g.rt.submits.get() - submits
    );
    let n = step();
    assert!(g.read_scalar(&n)[0].is_finite());
}
