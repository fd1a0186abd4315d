//! Every WGSL kernel, forward and backward, against the CPU reference
//! (`reference::CpuBackend`) on random inputs with awkward shapes.
//!
//! Error measure: max |gpu − cpu| / max(max |cpu|, 1e-6) over each output
//! tensor; ≤ 1e-4 for forwards, ≤ 1e-3 for backwards. Runs on the software
//! adapter (or the first adapter with MORPHADAPT_TEST_ADAPTER=gpu); with no
//! adapter it fails naming the package to install.

mod common;

use common::{check, gpu, pad_mask, rand_vec, rng, BWD_TOL, FWD_TOL};
use morphadapt::device::backend::{
    AdamConfig, AdamSlot, Backend, PpoBatch, PpoLossConfig, TensorLike,
};
use morphadapt::device::tensor::GpuTensor;
use morphadapt::kernels::GpuBackend;
use morphadapt::reference::{CpuBackend, CpuTensor};

/// Binding size for the chunked variants (every chunked case below splits
/// into several chunks at this size).
const CAP: u64 = 64 << 10;

struct Pair {
    cpu: CpuBackend,
    gpu: GpuBackend,
}

impl Pair {
    fn new() -> Self {
        Pair {
            cpu: CpuBackend::new(),
            gpu: gpu(),
        }
    }
    /// Plans chunks for bindings of at most `bytes`, to exercise the chunked paths.
    fn chunked(bytes: u64) -> Self {
        let p = Pair::new();
        p.gpu.rt.set_binding_cap(bytes);
        p
    }
    fn up(&self, data: &[f32], shape: &[usize]) -> (CpuTensor, GpuTensor) {
        (self.cpu.upload(data, shape), self.gpu.upload(data, shape))
    }
    #[track_caller]
    fn cmp(&self, what: &str, want: &CpuTensor, got: &GpuTensor, tol: f32) {
        assert_eq!(got.shape(), &want.shape[..], "{what}: shape");
        check(what, &self.gpu.download(got), &want.data, tol);
    }
}

fn linear_case(p: &Pair, seed: u64, n: usize, din: usize, dout: usize, bias: bool, relu: bool) {
    let mut r = rng(seed);
    let what = format!("linear n{n} in{din} out{dout} bias{bias} relu{relu}");
    let (cx, gx) = p.up(&rand_vec(&mut r, n * din), &[n, din]);
    let (cw, gw) = p.up(&rand_vec(&mut r, dout * din), &[dout, din]);
    let (cb, gb) = p.up(&rand_vec(&mut r, dout), &[dout]);
    let cy = p.cpu.linear(&cx, &cw, bias.then_some(&cb), relu);
    let gy = p.gpu.linear(&gx, &gw, bias.then_some(&gb), relu);
    p.cmp(&format!("{what} forward"), &cy, &gy, FWD_TOL);
    // The backward sees the same y on both sides (the ReLU mask must agree).
    let (_, gy_ref) = p.up(&cy.data, &cy.shape);
    let (cdy, gdy) = p.up(&rand_vec(&mut r, n * dout), &[n, dout]);
    let cg = p
        .cpu
        .linear_backward(&cx, &cw, Some(&cy), &cdy, relu, bias, true, true);
    let gg = p
        .gpu
        .linear_backward(&gx, &gw, Some(&gy_ref), &gdy, relu, bias, true, true);
    p.cmp(
        &format!("{what} dx"),
        cg.dx.as_ref().unwrap(),
        gg.dx.as_ref().unwrap(),
        BWD_TOL,
    );
    p.cmp(
        &format!("{what} dw"),
        cg.dw.as_ref().unwrap(),
        gg.dw.as_ref().unwrap(),
        BWD_TOL,
    );
    assert_eq!(cg.db.is_some(), gg.db.is_some(), "{what}: db presence");
    if let (Some(c), Some(g)) = (&cg.db, &gg.db) {
        p.cmp(&format!("{what} db"), c, g, BWD_TOL);
    }
    let only = p
        .gpu
        .linear_backward(&gx, &gw, None, &gdy, false, bias, false, true);
    assert!(only.dx.is_none() && only.dw.is_some(), "{what}: want flags");
}

/// `linear_case` over `(rows, in, out)` shapes, seeds from `seed0`, with
/// bias on even and ReLU on every third case.
fn linear_cases(p: &Pair, seed0: u64, shapes: &[(usize, usize, usize)]) {
    for (i, &(n, din, dout)) in shapes.iter().enumerate() {
        linear_case(p, seed0 + i as u64, n, din, dout, i % 2 == 0, i % 3 == 0);
    }
}

#[test]
fn linear_matches_reference() {
    let p = Pair::new();
    let mut seed = 1;
    for &n in &[1, 7, 13, 129, 1000] {
        // (4, 4) and (36, 72) take every vec4 layout (x·wᵀ, dy·w, dyᵀ·x); the
        // others fall back in some or all of them.
        for &(din, dout) in &[
            (1, 1),
            (5, 3),
            (17, 33),
            (128, 129),
            (64, 70),
            (4, 4),
            (36, 72),
        ] {
            seed += 1;
            linear_case(&p, seed, n, din, dout, seed % 2 == 0, seed % 3 == 0);
        }
    }
    // Paper widths, and a batch long enough for split-K and two-pass column sums.
    linear_case(&p, 100, 129, 128, 1024, true, true);
    linear_case(&p, 101, 3000, 40, 24, true, false);
}

#[test]
fn other_kernel_family_matches_reference() {
    // The adapter picks one kernel family for matmul and layer norm (vec4
    // register tiles and a row per invocation on CPU adapters,
    // workgroup-shared tiles and row trees elsewhere); run the other too.
    let p = Pair::new();
    let direct = p.gpu.rt.cpu_style();
    p.gpu.rt.set_cpu_style(!direct);
    linear_cases(
        &p,
        150,
        &[
            (1, 4, 8),
            (13, 128, 129),
            (129, 64, 64),
            (1000, 17, 33),
            (3000, 40, 24),
        ],
    );
    lora_case(&p, 160, 129, 128, 384, 8, true);
    mlp_case(&p, 161, 129, 128, 1024, 128);
    for (i, &(n, d)) in [(1, 1), (7, 128), (1000, 200)].iter().enumerate() {
        layernorm_case(&p, 170 + i as u64, n, d);
    }
}

#[test]
fn gpu_tile128_matmul_matches_reference() {
    // The GPU family with 128x128 tiles (MORPHADAPT_GPU_MATMUL=tile128):
    // every layout, edges in both dimensions, split-K and chunked rows.
    let p = Pair::new();
    p.gpu.rt.set_cpu_style(false);
    p.gpu.rt.set_gpu_tile128(true);
    linear_cases(
        &p,
        190,
        &[
            (1, 4, 8),
            (13, 128, 129),
            (129, 64, 64),
            (1000, 17, 33),
            (300, 136, 260),
            (3000, 40, 24),
        ],
    );
    mlp_case(&p, 197, 129, 128, 1024, 128);
    let c = Pair::chunked(CAP);
    c.gpu.rt.set_cpu_style(false);
    c.gpu.rt.set_gpu_tile128(true);
    linear_case(&c, 198, 1000, 36, 72, true, true);
}

#[test]
fn software_adapter_uses_the_subgroup_kernels() {
    // lavapipe has subgroups of exactly 8, so its matmuls take
    // matmul_subgroup.wgsl; the cases above ran through it.
    let p = Pair::new();
    let info = p.gpu.rt.adapter_info.clone();
    if info.device_type == wgpu::DeviceType::Cpu {
        assert!(
            p.gpu.rt.cpu_style() && p.gpu.rt.subgroup_kernels(),
            "{}: expected the CPU-style subgroup kernels",
            info.name
        );
    }
}

#[test]
fn vec4_kernels_without_subgroups_match_reference() {
    // CPU adapters whose subgroups are not 8 wide take matmul_vec4.wgsl.
    let p = Pair::new();
    p.gpu.rt.set_cpu_style(true);
    p.gpu.rt.set_subgroup_kernels(false);
    linear_cases(
        &p,
        180,
        &[
            (1, 4, 8),
            (13, 128, 129),
            (129, 64, 64),
            (1000, 36, 72),
            (3000, 40, 24),
        ],
    );
    mlp_case(&p, 186, 129, 128, 1024, 128);
}

#[test]
fn linear_chunked_matches_reference() {
    // 64 KiB bindings: rows, split-K pieces and column sums all in several chunks.
    let p = Pair::chunked(CAP);
    assert!(
        p.gpu.rt.row_chunks(1000, &[13 * 4, 70 * 4], 1).len() > 1,
        "the cap must split the rows"
    );
    linear_case(&p, 7, 1000, 13, 70, true, true);
    linear_case(&p, 9, 1000, 36, 72, true, true);
    linear_case(&p, 8, 2500, 9, 5, true, false);
}

fn layernorm_case(p: &Pair, seed: u64, n: usize, d: usize) {
    let mut r = rng(seed);
    let what = format!("layernorm n{n} d{d}");
    let x: Vec<f32> = rand_vec(&mut r, n * d)
        .iter()
        .map(|v| v * 3.0 + 0.5)
        .collect();
    let (cx, gx) = p.up(&x, &[n, d]);
    let (cg, gg) = p.up(&rand_vec(&mut r, d), &[d]);
    let (cb, gb) = p.up(&rand_vec(&mut r, d), &[d]);
    let (cy, cs) = p.cpu.layernorm(&cx, &cg, &cb);
    let (gy, gs) = p.gpu.layernorm(&gx, &gg, &gb);
    p.cmp(&format!("{what} y"), &cy, &gy, FWD_TOL);
    p.cmp(&format!("{what} mean"), &cs.mean, &gs.mean, FWD_TOL);
    p.cmp(&format!("{what} rstd"), &cs.rstd, &gs.rstd, FWD_TOL);
    let (cdy, gdy) = p.up(&rand_vec(&mut r, n * d), &[n, d]);
    let c = p.cpu.layernorm_backward(&cx, &cg, &cs, &cdy, true);
    let g = p.gpu.layernorm_backward(&gx, &gg, &gs, &gdy, true);
    p.cmp(&format!("{what} dx"), &c.dx, &g.dx, BWD_TOL);
    p.cmp(
        &format!("{what} dgamma"),
        c.dgamma.as_ref().unwrap(),
        g.dgamma.as_ref().unwrap(),
        BWD_TOL,
    );
    p.cmp(
        &format!("{what} dbeta"),
        c.dbeta.as_ref().unwrap(),
        g.dbeta.as_ref().unwrap(),
        BWD_TOL,
    );
    let none = p.gpu.layernorm_backward(&gx, &gg, &gs, &gdy, false);
    assert!(none.dgamma.is_none() && none.dbeta.is_none());
}

#[test]
fn layernorm_matches_reference() {
    let p = Pair::new();
    let mut seed = 200;
    for &n in &[1, 7, 13, 129, 1000] {
        for &d in &[1, 7, 128, 200] {
            seed += 1;
            layernorm_case(&p, seed, n, d);
        }
    }
    layernorm_case(&p, 299, 2600, 16);
    let c = Pair::chunked(CAP);
    layernorm_case(&c, 298, 1000, 40);
}

fn attention_case(p: &Pair, seed: u64, b: usize, s: usize, d: usize, heads: usize, m: usize) {
    let mut r = rng(seed);
    let what = format!("attention B{b} S{s} d{d} heads{heads} prefix{m}");
    let (cq, gq) = p.up(&rand_vec(&mut r, b * s * 3 * d), &[b, s, 3 * d]);
    // The first m tokens (prefix) are never masked; limbs pad from the end,
    // and the last sample of a batch of 3+ has no real key at all.
    let mask = pad_mask(b, s, |bi| {
        if b >= 3 && bi == b - 1 && m == 0 {
            0
        } else {
            m + (s - m).saturating_sub(bi % 4).max(1)
        }
    });
    let (cm, gm) = p.up(&mask, &[b, s]);
    let (cctx, cp) = p.cpu.attention(&cq, &cm, heads);
    let (gctx, gp) = p.gpu.attention(&gq, &gm, heads);
    p.cmp(&format!("{what} ctx"), &cctx, &gctx, FWD_TOL);
    p.cmp(&format!("{what} probs"), &cp, &gp, FWD_TOL);
    let (cd, gd) = p.up(&rand_vec(&mut r, b * s * d), &[b, s, d]);
    let (_, gp_ref) = p.up(&cp.data, &cp.shape);
    let c = p.cpu.attention_backward(&cq, &cp, &cd, heads);
    let g = p.gpu.attention_backward(&gq, &gp_ref, &gd, heads);
    p.cmp(&format!("{what} dqkv"), &c, &g, BWD_TOL);
}

#[test]
fn attention_matches_reference() {
    let p = Pair::new();
    let mut seed = 300;
    for &s in &[1, 2, 5, 12] {
        for &b in &[1, 3, 7] {
            seed += 1;
            attention_case(&p, seed, b, s, 16, 2, 0);
        }
    }
    // 12 limbs after m prefix tokens, m up to 64.
    for &m in &[1, 8, 50, 64] {
        seed += 1;
        attention_case(&p, seed, 3, 12 + m, 16, 2, m);
    }
    attention_case(&p, 399, 2, 12, 128, 2, 0);
    attention_case(&p, 398, 2, 12, 12, 3, 0);
    // Head widths that are not a multiple of 4 take the scalar kernels.
    attention_case(&p, 396, 3, 12, 6, 2, 0);
    attention_case(&p, 395, 2, 20, 15, 3, 8);
    let c = Pair::chunked(CAP);
    assert!(
        c.gpu
            .rt
            .row_chunks(40, &[12 * 48 * 4, 2 * 144 * 4], 1)
            .len()
            > 1
    );
    attention_case(&c, 397, 40, 12, 16, 2, 0);
}

fn lora_case(p: &Pair, seed: u64, n: usize, din: usize, dout: usize, rank: usize, bias: bool) {
    let mut r = rng(seed);
    let what = format!("lora n{n} in{din} out{dout} r{rank}");
    let s = 16.0 / rank as f32;
    let (cx, gx) = p.up(&rand_vec(&mut r, n * din), &[n, din]);
    let (cw, gw) = p.up(&rand_vec(&mut r, dout * din), &[dout, din]);
    let (cb, gb) = p.up(&rand_vec(&mut r, dout), &[dout]);
    let (ca, ga) = p.up(&rand_vec(&mut r, din * rank), &[din, rank]);
    let (cbm, gbm) = p.up(&rand_vec(&mut r, rank * dout), &[rank, dout]);
    let (cy, cxa) = p.cpu.lora(&cx, &cw, bias.then_some(&cb), &ca, &cbm, s);
    let (gy, gxa) = p.gpu.lora(&gx, &gw, bias.then_some(&gb), &ga, &gbm, s);
    p.cmp(&format!("{what} y"), &cy, &gy, FWD_TOL);
    p.cmp(&format!("{what} xa"), &cxa, &gxa, FWD_TOL);
    let (cdy, gdy) = p.up(&rand_vec(&mut r, n * dout), &[n, dout]);
    let c = p
        .cpu
        .lora_backward(&cx, &cw, &ca, &cbm, &cxa, &cdy, s, true);
    let g = p
        .gpu
        .lora_backward(&gx, &gw, &ga, &gbm, &gxa, &gdy, s, true);
    p.cmp(
        &format!("{what} dx"),
        c.dx.as_ref().unwrap(),
        g.dx.as_ref().unwrap(),
        BWD_TOL,
    );
    p.cmp(&format!("{what} da"), &c.da, &g.da, BWD_TOL);
    p.cmp(&format!("{what} db"), &c.dbm, &g.dbm, BWD_TOL);
}

#[test]
fn lora_matches_reference() {
    let p = Pair::new();
    let mut seed = 400;
    for &n in &[1, 7, 13, 129, 1000] {
        for &(din, dout, rank) in &[(128, 128, 8), (128, 384, 64), (17, 9, 1), (33, 70, 5)] {
            seed += 1;
            lora_case(&p, seed, n, din, dout, rank, seed % 2 == 0);
        }
    }
}

fn prefix_case(p: &Pair, seed: u64, b: usize, m: usize, l: usize, d: usize) {
    let mut r = rng(seed);
    let what = format!("prefix B{b} m{m} L{l} d{d}");
    let (cp, gp) = p.up(&rand_vec(&mut r, m * d), &[m, d]);
    let (cx, gx) = p.up(&rand_vec(&mut r, b * l * d), &[b, l, d]);
    p.cmp(
        &format!("{what} concat"),
        &p.cpu.prefix_concat(&cp, &cx),
        &p.gpu.prefix_concat(&gp, &gx),
        FWD_TOL,
    );
    let (cdy, gdy) = p.up(&rand_vec(&mut r, b * (m + l) * d), &[b, m + l, d]);
    let (cdp, cdx) = p.cpu.prefix_concat_backward(&cdy, m);
    let (gdp, gdx) = p.gpu.prefix_concat_backward(&gdy, m);
    p.cmp(&format!("{what} dp"), &cdp, &gdp, BWD_TOL);
    p.cmp(&format!("{what} dx"), &cdx, &gdx, BWD_TOL);
}

#[test]
fn prefix_matches_reference() {
    let p = Pair::new();
    let mut seed = 500;
    for &b in &[1, 7, 129] {
        for &(m, l, d) in &[(1, 1, 1), (50, 12, 16), (64, 12, 128), (3, 1, 7)] {
            seed += 1;
            prefix_case(&p, seed, b, m, l, d);
        }
    }
    prefix_case(&p, 599, 3000, 2, 3, 4);
    let c = Pair::chunked(CAP);
    prefix_case(&c, 598, 300, 3, 12, 8);
}

fn embed_case(p: &Pair, seed: u64, b: usize, l: usize, f: usize, d: usize, pos_rows: usize) {
    let mut r = rng(seed);
    let what = format!("embed B{b} L{l} f{f} d{d}");
    let scale = (d as f32).sqrt();
    let (co, go) = p.up(&rand_vec(&mut r, b * l * f), &[b, l, f]);
    let (cw, gw) = p.up(&rand_vec(&mut r, d * f), &[d, f]);
    let (cb, gb) = p.up(&rand_vec(&mut r, d), &[d]);
    let (cpos, gpos) = p.up(&rand_vec(&mut r, pos_rows * d), &[pos_rows, d]);
    let (cm, gm) = p.up(&pad_mask(b, l, |bi| l - (bi % l.max(1))), &[b, l]);
    let cy = p.cpu.embed(&co, &cw, &cb, &cpos, &cm, scale);
    let gy = p.gpu.embed(&go, &gw, &gb, &gpos, &gm, scale);
    p.cmp(&format!("{what} y"), &cy, &gy, FWD_TOL);
    let (cdy, gdy) = p.up(&rand_vec(&mut r, b * l * d), &[b, l, d]);
    let c = p.cpu.embed_backward(&co, &cm, &cdy, scale);
    let g = p.gpu.embed_backward(&go, &gm, &gdy, scale);
    p.cmp(&format!("{what} dw"), &c.dw, &g.dw, BWD_TOL);
    p.cmp(&format!("{what} db"), &c.db, &g.db, BWD_TOL);
    p.cmp(&format!("{what} dpos"), &c.dpos, &g.dpos, BWD_TOL);
}

#[test]
fn embed_matches_reference() {
    let p = Pair::new();
    let mut seed = 600;
    for &b in &[1, 7, 13, 129] {
        for &(l, f, d, pr) in &[(1, 5, 16, 1), (12, 52, 128, 12), (7, 3, 9, 20)] {
            seed += 1;
            embed_case(&p, seed, b, l, f, d, pr);
        }
    }
    let c = Pair::chunked(CAP);
    embed_case(&c, 699, 129, 12, 5, 16, 14);
}

fn mlp_case(p: &Pair, seed: u64, n: usize, din: usize, hidden: usize, dout: usize) {
    let mut r = rng(seed);
    let what = format!("mlp n{n} {din}-{hidden}-{dout}");
    let (cx, gx) = p.up(&rand_vec(&mut r, n * din), &[n, din]);
    let (cw1, gw1) = p.up(&rand_vec(&mut r, hidden * din), &[hidden, din]);
    let (cb1, gb1) = p.up(&rand_vec(&mut r, hidden), &[hidden]);
    let (cw2, gw2) = p.up(&rand_vec(&mut r, dout * hidden), &[dout, hidden]);
    let (cb2, gb2) = p.up(&rand_vec(&mut r, dout), &[dout]);
    let (cy, ch) = p.cpu.mlp(&cx, &cw1, &cb1, &cw2, &cb2);
    let (gy, gh) = p.gpu.mlp(&gx, &gw1, &gb1, &gw2, &gb2);
    p.cmp(&format!("{what} y"), &cy, &gy, FWD_TOL);
    p.cmp(&format!("{what} h"), &ch, &gh, FWD_TOL);
    let (_, gh_ref) = p.up(&ch.data, &ch.shape);
    let (cdy, gdy) = p.up(&rand_vec(&mut r, n * dout), &[n, dout]);
    let c = p.cpu.mlp_backward(&cx, &cw1, &cw2, &ch, &cdy, true);
    let g = p.gpu.mlp_backward(&gx, &gw1, &gw2, &gh_ref, &gdy, true);
    p.cmp(
        &format!("{what} dx"),
        c.0.as_ref().unwrap(),
        g.0.as_ref().unwrap(),
        BWD_TOL,
    );
    p.cmp(&format!("{what} dw1"), &c.1, &g.1, BWD_TOL);
    p.cmp(&format!("{what} db1"), &c.2, &g.2, BWD_TOL);
    p.cmp(&format!("{what} dw2"), &c.3, &g.3, BWD_TOL);
    p.cmp(&format!("{what} db2"), &c.4, &g.4, BWD_TOL);
}

#[test]
fn mlp_matches_reference() {
    let p = Pair::new();
    let mut seed = 700;
    for &n in &[1, 7, 13, 129, 1000] {
        seed += 1;
        mlp_case(&p, seed, n, 7, 33, 5);
    }
    mlp_case(&p, 790, 129, 128, 1024, 128);
}

#[test]
fn elementwise_matches_reference() {
    let p = Pair::new();
    let mut r = rng(800);
    for &(b, s, d, h) in &[
        (1, 1, 1, 1),
        (7, 12, 16, 9),
        (13, 5, 3, 0),
        (129, 12, 128, 32),
        (257, 12, 16, 4),
    ] {
        let what = format!("B{b} S{s} d{d} h{h}");
        let (ca, ga) = p.up(&rand_vec(&mut r, b * s * d), &[b, s, d]);
        let (cb, gb) = p.up(&rand_vec(&mut r, b * s * d), &[b, s, d]);
        p.cmp(
            &format!("add {what}"),
            &p.cpu.add(&ca, &cb),
            &p.gpu.add(&ga, &gb),
            FWD_TOL,
        );
        p.cmp(
            &format!("scale {what}"),
            &p.cpu.scale(&ca, -0.37),
            &p.gpu.scale(&ga, -0.37),
            FWD_TOL,
        );
        // cb as a ReLU output: the backward keeps ca where cb > 0
        p.cmp(
            &format!("relu {what}"),
            &p.cpu.relu(&ca),
            &p.gpu.relu(&ga),
            0.0,
        );
        p.cmp(
            &format!("relu_backward {what}"),
            &p.cpu.relu_backward(&ca, &cb),
            &p.gpu.relu_backward(&ga, &gb),
            0.0,
        );
        p.cmp(
            &format!("reshape {what}"),
            &p.cpu.reshape(&ca, &[b * s, d]),
            &p.gpu.reshape(&ga, &[b * s, d]),
            0.0,
        );
        let (cf, gf) = p.up(&rand_vec(&mut r, b * h), &[b, h]);
        p.cmp(
            &format!("concat_broadcast {what}"),
            &p.cpu.concat_broadcast(&ca, &cf),
            &p.gpu.concat_broadcast(&ga, &gf),
            FWD_TOL,
        );
        let (cdy, gdy) = p.up(&rand_vec(&mut r, b * s * (d + h)), &[b, s, d + h]);
        let (ct, cfe) = p.cpu.concat_broadcast_backward(&cdy, d);
        let (gt, gfe) = p.gpu.concat_broadcast_backward(&gdy, d);
        p.cmp(&format!("concat_broadcast dtok {what}"), &ct, &gt, BWD_TOL);
        p.cmp(
            &format!("concat_broadcast dfeat {what}"),
            &cfe,
            &gfe,
            BWD_TOL,
        );
        // Channel gains; dg sums B·S rows (two passes past 2048).
        let (cg, gg) = p.up(&rand_vec(&mut r, d), &[d]);
        p.cmp(
            &format!("mul_channels {what}"),
            &p.cpu.mul_channels(&ca, &cg),
            &p.gpu.mul_channels(&ga, &gg),
            0.0,
        );
        let (cdx, cdg) = p.cpu.mul_channels_backward(&ca, &cg, &cb);
        let (gdx, gdg) = p.gpu.mul_channels_backward(&ga, &gg, &gb);
        p.cmp(&format!("mul_channels dx {what}"), &cdx, &gdx, 0.0);
        p.cmp(&format!("mul_channels dg {what}"), &cdg, &gdg, BWD_TOL);
        // Some samples fully padded (mean of nothing is 0).
        let (cm, gm) = p.up(&pad_mask(b, s, |bi| (bi * 5) % (s + 1)), &[b, s]);
        p.cmp(
            &format!("mask_rows {what}"),
            &p.cpu.mask_rows(&ca, &cm),
            &p.gpu.mask_rows(&ga, &gm),
            0.0,
        );
        p.cmp(
            &format!("masked_token_mean {what}"),
            &p.cpu.masked_token_mean(&ca, &cm),
            &p.gpu.masked_token_mean(&ga, &gm),
            FWD_TOL,
        );
        let (cdm, gdm) = p.up(&rand_vec(&mut r, b * d), &[b, d]);
        p.cmp(
            &format!("masked_token_mean backward {what}"),
            &p.cpu.masked_token_mean_backward(&cdm, &cm),
            &p.gpu.masked_token_mean_backward(&gdm, &gm),
            BWD_TOL,
        );
    }
}

fn ppo_case(p: &Pair, seed: u64, b: usize, a: usize) {
    let mut r = rng(seed);
    let what = format!("ppo B{b} A{a}");
    let mu = rand_vec(&mut r, b * a);
    let (cmu, gmu) = p.up(&mu, &[b, a]);
    let act: Vec<f32> = mu
        .iter()
        .zip(rand_vec(&mut r, b * a))
        .map(|(m, e)| m + 0.6 * e)
        .collect();
    let (cact, gact) = p.up(&act, &[b, a]);
    let amask: Vec<f32> = (0..b * a)
        .map(|i| {
            if a > 1 && (i % a) + (i / a) % 3 >= a {
                1.0
            } else {
                0.0
            }
        })
        .collect();
    let (cam, gam) = p.up(&amask, &[b, a]);
    let lp = p.cpu.gaussian_logp(&cmu, &cact, &cam, 0.9);
    p.cmp(
        &format!("{what} gaussian_logp"),
        &lp,
        &p.gpu.gaussian_logp(&gmu, &gact, &gam, 0.9),
        FWD_TOL,
    );
    // logp_old near logp so ratios fall both inside and outside the clip range.
    let lo: Vec<f32> = lp
        .data
        .iter()
        .zip(rand_vec(&mut r, b))
        .map(|(l, e)| l + 0.4 * e)
        .collect();
    let (clo, glo) = p.up(&lo, &[b, 1]);
    let (cv, gv) = p.up(&rand_vec(&mut r, b), &[b, 1]);
    let (cvo, gvo) = p.up(&rand_vec(&mut r, b), &[b, 1]);
    let (cret, gret) = p.up(&rand_vec(&mut r, b), &[b, 1]);
    let (cadv, gadv) = p.up(&rand_vec(&mut r, b), &[b, 1]);
    let cfg = PpoLossConfig::default();
    let cb = PpoBatch {
        act: &cact,
        act_mask: &cam,
        logp_old: &clo,
        val_old: &cvo,
        ret: &cret,
        adv: &cadv,
    };
    let gb = PpoBatch {
        act: &gact,
        act_mask: &gam,
        logp_old: &glo,
        val_old: &gvo,
        ret: &gret,
        adv: &gadv,
    };
    let c = p.cpu.ppo_head(&cmu, &cv, &cb, &cfg);
    let g = p.gpu.ppo_head(&gmu, &gv, &gb, &cfg);
    p.cmp(&format!("{what} logp"), &c.logp, &g.logp, FWD_TOL);
    p.cmp(&format!("{what} scalars"), &c.scalars, &g.scalars, FWD_TOL);
    p.cmp(&format!("{what} dmu"), &c.dmu, &g.dmu, BWD_TOL);
    p.cmp(&format!("{what} dval"), &c.dval, &g.dval, BWD_TOL);
}

#[test]
fn ppo_head_matches_reference() {
    let p = Pair::new();
    let mut seed = 900;
    for &b in &[1, 7, 13, 1000] {
        for &a in &[1, 8, 24] {
            seed += 1;
            ppo_case(&p, seed, b, a);
        }
    }
}

#[test]
fn adam_and_grad_norm_match_reference() {
    let p = Pair::new();
    let mut r = rng(1000);
    let shapes: [&[usize]; 5] = [&[1], &[7], &[5000], &[13, 129], &[128, 1024]];
    for &(max_norm, gscale) in &[(0.5f32, 1.0f32), (0.0, 1.0), (1e6, 0.01)] {
        let cfg = AdamConfig {
            max_grad_norm: max_norm,
            ..AdamConfig::default()
        };
        let mut cp = Vec::new();
        let mut gp = Vec::new();
        for s in shapes {
            let n: usize = s.iter().product();
            let (c, g) = p.up(&rand_vec(&mut r, n), s);
            let (cm, gm) = p.up(&vec![0.0; n], s);
            let (cv, gv) = p.up(&vec![0.0; n], s);
            cp.push((c, cm, cv));
            gp.push((g, gm, gv));
        }
        for step in 1..=3u32 {
            let grads: Vec<Vec<f32>> = shapes
                .iter()
                .map(|s| {
                    rand_vec(&mut r, s.iter().product())
                        .iter()
                        .map(|v| v * gscale)
                        .collect()
                })
                .collect();
            let cg: Vec<CpuTensor> = grads
                .iter()
                .zip(shapes)
                .map(|(g, s)| p.cpu.upload(g, s))
                .collect();
            let gg: Vec<GpuTensor> = grads
                .iter()
                .zip(shapes)
                .map(|(g, s)| p.gpu.upload(g, s))
                .collect();
            let cn = p.cpu.grad_norm(&cg.iter().collect::<Vec<_>>());
            let gn = p.gpu.grad_norm(&gg.iter().collect::<Vec<_>>());
            p.cmp("grad_norm", &cn, &gn, FWD_TOL);
            let mut cs: Vec<AdamSlot<'_, CpuTensor>> = cp
                .iter_mut()
                .zip(&cg)
                .map(|((pa, m, v), g)| AdamSlot {
                    param: pa,
                    grad: g,
                    m,
                    v,
                })
                .collect();
            let mut gs: Vec<AdamSlot<'_, GpuTensor>> = gp
                .iter_mut()
                .zip(&gg)
                .map(|((pa, m, v), g)| AdamSlot {
                    param: pa,
                    grad: g,
                    m,
                    v,
                })
                .collect();
            let cnorm = p.cpu.adam_step(&mut cs, step, &cfg);
            let gnorm = p.gpu.adam_step(&mut gs, step, &cfg);
            p.cmp("adam norm", &cnorm, &gnorm, FWD_TOL);
            for (i, ((c, cm, cv), (g, gm, gv))) in cp.iter().zip(&gp).enumerate() {
                let what = format!("adam max_norm {max_norm} step {step} tensor {i}");
                p.cmp(&format!("{what} param"), c, g, FWD_TOL);
                p.cmp(&format!("{what} m"), cm, gm, BWD_TOL);
                p.cmp(&format!("{what} v"), cv, gv, BWD_TOL);
            }
        }
    }
}
