//! The CPU reference kernels against central finite differences (f64), small
//! hand-computable forwards, the f32 `CpuBackend` against the f64 kernels,
//! and thread-count determinism.
//!
//! Finite differences: loss = Σ y ⊙ R for a fixed random R (so dy = R),
//! h = 1e-6, and every gradient entry must satisfy
//! |analytic − numeric| ≤ FD_TOL · max(1, |numeric|) with FD_TOL = 1e-6
//! (f64 rounding error of the difference quotient is ~1e-9 here).
use morphadapt::device::backend::{AdamConfig, AdamSlot, Backend, PpoBatch, PpoLossConfig};
use morphadapt::reference::{
    adam, attention, elementwise, embed, gemm, layernorm, linear, lora, mlp, ppo_head, prefix,
    CpuBackend, CpuTensor,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const FD_TOL: f64 = 1e-6;
const H: f64 = 1e-6;

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn randn(r: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
    (0..n).map(|_| r.gen_range(-1.0..1.0)).collect()
}

/// A padding mask `[b, s]` (1 = pad) with at least one real token per row.
fn pad_mask(r: &mut ChaCha8Rng, b: usize, s: usize) -> Vec<f64> {
    let mut m = vec![0.0; b * s];
    for bi in 0..b {
        let real = r.gen_range(1..=s);
        for si in real..s {
            m[bi * s + si] = 1.0;
        }
    }
    m
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Central differences of `f` at `x`.
fn num_grad(x: &[f64], f: impl Fn(&[f64]) -> f64) -> Vec<f64> {
    let mut xp = x.to_vec();
    (0..x.len())
        .map(|i| {
            let o = xp[i];
            xp[i] = o + H;
            let fp = f(&xp);
            xp[i] = o - H;
            let fm = f(&xp);
            xp[i] = o;
            (fp - fm) / (2.0 * H)
        })
        .collect()
}

fn assert_grad(name: &str, analytic: &[f64], numeric: &[f64]) {
    assert_eq!(analytic.len(), numeric.len(), "{name}: lengths");
    for (i, (a, n)) in analytic.iter().zip(numeric).enumerate() {
        let err = (a - n).abs() / n.abs().max(1.0);
        assert!(
            err <= FD_TOL,
            "{name}[{i}]: analytic {a} vs numeric {n} (err {err:e})"
        );
    }
}

fn assert_close_f32(name: &str, got: &[f32], want: &[f64], tol: f64) {
    assert_eq!(got.len(), want.len(), "{name}: lengths");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let err = (*g as f64 - w).abs() / w.abs().max(1.0);
        assert!(err <= tol, "{name}[{i}]: got {g} want {w} (err {err:e})");
    }
}

// ---------------------------------------------------------------- GEMM

/// Tolerance (relative to max(1, |want|)) of an f32 product with depth k.
fn f32_tol(k: usize) -> f64 {
    1e-7 * k.max(10) as f64
}

fn naive_gemm(ta: bool, tb: bool, m: usize, n: usize, k: usize, a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut c = vec![0.0; m * n];
    for i in 0..m {
        for j in 0..n {
            let mut s = 0.0;
            for p in 0..k {
                let av = if ta { a[p * m + i] } else { a[i * k + p] };
                let bv = if tb { b[j * k + p] } else { b[p * n + j] };
                s += av * bv;
            }
            c[i * n + j] = s;
        }
    }
    c
}

#[test]
fn gemm_matches_naive_every_layout_and_awkward_shape() {
    let mut r = rng(1);
    for &(m, n, k) in &[
        (1, 1, 1),
        (7, 13, 5),
        (13, 7, 129),
        (129, 33, 17),
        (1000, 19, 3),
        (37, 130, 128),
        (5, 1024, 128),
        (15, 33, 300),
        (61, 97, 513),
        (14, 32, 1),
    ] {
        for ta in [false, true] {
            for tb in [false, true] {
                let a = randn(&mut r, m * k);
                let b = randn(&mut r, k * n);
                let c0 = randn(&mut r, m * n);
                let want: Vec<f64> = naive_gemm(ta, tb, m, n, k, &a, &b)
                    .iter()
                    .zip(&c0)
                    .map(|(p, c)| 0.5 * p + 2.0 * c)
                    .collect();
                let mut c = c0.clone();
                gemm::gemm(ta, tb, m, n, k, 0.5, &a, &b, 2.0, &mut c);
                assert_grad(&format!("gemm f64 {m}x{n}x{k} ta={ta} tb={tb}"), &c, &want);
                let af: Vec<f32> = a.iter().map(|&v| v as f32).collect();
                let bf: Vec<f32> = b.iter().map(|&v| v as f32).collect();
                let mut cf: Vec<f32> = c0.iter().map(|&v| v as f32).collect();
                gemm::gemm(ta, tb, m, n, k, 0.5f32, &af, &bf, 2.0f32, &mut cf);
                // f32 sums of k products in [-1, 1]: rounding error ≲ k·2⁻²⁴ ≈ k·6e-8.
                assert_close_f32(
                    &format!("gemm f32 {m}x{n}x{k} ta={ta} tb={tb}"),
                    &cf,
                    &want,
                    f32_tol(k),
                );
                // beta = 0 ignores whatever C held (NaN included).
                let mut cn = vec![f32::NAN; m * n];
                gemm::gemm(ta, tb, m, n, k, 1.0f32, &af, &bf, 0.0f32, &mut cn);
                let plain = naive_gemm(ta, tb, m, n, k, &a, &b);
                assert_close_f32(
                    &format!("gemm f32 beta=0 {m}x{n}x{k}"),
                    &cn,
                    &plain,
                    f32_tol(k),
                );
            }
        }
    }
}

// ---------------------------------------------------------------- linear

#[test]
fn linear_backward_matches_finite_differences() {
    let mut r = rng(2);
    for &n in &[1usize, 7, 13] {
        for relu in [false, true] {
            for bias in [false, true] {
                let (din, dout) = (5, 4);
                let x = randn(&mut r, n * din);
                let w = randn(&mut r, dout * din);
                let b = randn(&mut r, dout);
                let rr = randn(&mut r, n * dout);
                let fwd = |x: &[f64], w: &[f64], b: &[f64]| {
                    let mut y = vec![0.0; n * dout];
                    linear::linear_forward(x, w, bias.then_some(b), relu, n, din, dout, &mut y);
                    y
                };
                let y = fwd(&x, &w, &b);
                let g = linear::linear_backward(
                    &x,
                    &w,
                    Some(&y),
                    &rr,
                    relu,
                    bias,
                    true,
                    true,
                    n,
                    din,
                    dout,
                );
                let tag = format!("linear n={n} relu={relu} bias={bias}");
                assert_grad(
                    &format!("{tag} dx"),
                    g.dx.as_ref().unwrap(),
                    &num_grad(&x, |x| dot(&fwd(x, &w, &b), &rr)),
                );
                assert_grad(
                    &format!("{tag} dw"),
                    g.dw.as_ref().unwrap(),
                    &num_grad(&w, |w| dot(&fwd(&x, w, &b), &rr)),
                );
                if bias {
                    assert_grad(
                        &format!("{tag} db"),
                        g.db.as_ref().unwrap(),
                        &num_grad(&b, |b| dot(&fwd(&x, &w, b), &rr)),
                    );
                } else {
                    assert!(g.db.is_none(), "{tag}: db without a bias");
                }
                let only_dx = linear::linear_backward(
                    &x,
                    &w,
                    Some(&y),
                    &rr,
                    relu,
                    bias,
                    true,
                    false,
                    n,
                    din,
                    dout,
                );
                assert!(
                    only_dx.dw.is_none() && only_dx.db.is_none(),
                    "{tag}: dw not asked for"
                );
            }
        }
    }
}

#[test]
fn linear_forward_relu_clamps_and_adds_bias() {
    // x = [1, -2], w = [[1, 1], [2, 0]], b = [0.5, 4]: z = [-0.5, 6], relu → [0, 6].
    let mut y = vec![0.0; 2];
    linear::linear_forward(
        &[1.0, -2.0],
        &[1.0, 1.0, 2.0, 0.0],
        Some(&[0.5, 4.0]),
        true,
        1,
        2,
        2,
        &mut y,
    );
    assert_eq!(y, vec![0.0, 6.0]);
    linear::linear_forward(
        &[1.0, -2.0],
        &[1.0, 1.0, 2.0, 0.0],
        Some(&[0.5, 4.0]),
        false,
        1,
        2,
        2,
        &mut y,
    );
    assert_eq!(y, vec![-0.5, 6.0]);
}

// ---------------------------------------------------------------- layernorm

#[test]
fn layernorm_backward_matches_finite_differences() {
    let mut r = rng(3);
    for &(n, c) in &[(1usize, 5usize), (7, 8), (13, 3)] {
        let x = randn(&mut r, n * c);
        let g = randn(&mut r, c);
        let b = randn(&mut r, c);
        let rr = randn(&mut r, n * c);
        let f = |x: &[f64], g: &[f64], b: &[f64]| {
            dot(&layernorm::layernorm_forward(x, g, b, n, c).0, &rr)
        };
        let (_, mean, rstd) = layernorm::layernorm_forward(&x, &g, &b, n, c);
        let (dx, p) = layernorm::layernorm_backward(&x, &g, &mean, &rstd, &rr, n, c, true);
        let (dg, db) = p.unwrap();
        assert_grad("layernorm dx", &dx, &num_grad(&x, |x| f(x, &g, &b)));
        assert_grad("layernorm dgamma", &dg, &num_grad(&g, |g| f(&x, g, &b)));
        assert_grad("layernorm dbeta", &db, &num_grad(&b, |b| f(&x, &g, b)));
    }
}

#[test]
fn layernorm_forward_normalises_rows() {
    let (y, mean, rstd) =
        layernorm::layernorm_forward(&[1.0f64, 2.0, 3.0, 4.0], &[1.0; 4], &[0.0; 4], 1, 4);
    assert!((mean[0] - 2.5).abs() < 1e-12);
    let want_rstd = 1.0 / (1.25f64 + 1e-5).sqrt();
    assert!((rstd[0] - want_rstd).abs() < 1e-12);
    for (v, x) in y.iter().zip([1.0, 2.0, 3.0, 4.0]) {
        assert!((v - (x - 2.5) * want_rstd).abs() < 1e-12);
    }
}

// ---------------------------------------------------------------- attention

#[test]
fn attention_backward_matches_finite_differences_with_masks_and_prefix() {
    let mut r = rng(4);
    let (d, heads) = (4, 2);
    // (batch, limb tokens, prefix tokens m): sequences from 1 to 12 + m.
    for &(b, l, m) in &[
        (1usize, 1usize, 0usize),
        (2, 5, 0),
        (3, 12, 0),
        (2, 3, 2),
        (2, 12, 3),
    ] {
        let s = l + m;
        let mut mask = vec![0.0; b * s];
        let limb = pad_mask(&mut r, b, l);
        for bi in 0..b {
            for li in 0..l {
                mask[bi * s + m + li] = limb[bi * l + li];
            }
        }
        let qkv: Vec<f64> = randn(&mut r, b * s * 3 * d)
            .iter()
            .map(|v| 2.0 * v)
            .collect();
        let rr = randn(&mut r, b * s * d);
        let (_, probs) = attention::attention_forward(&qkv, &mask, b, s, d, heads);
        for (idx, p) in probs.iter().enumerate() {
            let key = idx % s;
            let bi = idx / (heads * s * s);
            if mask[bi * s + key] == 1.0 {
                assert_eq!(*p, 0.0, "a padded key gets zero probability");
            }
        }
        let dqkv = attention::attention_backward(&qkv, &probs, &rr, b, s, d, heads);
        let num = num_grad(&qkv, |q| {
            dot(
                &attention::attention_forward(q, &mask, b, s, d, heads).0,
                &rr,
            )
        });
        assert_grad(&format!("attention dqkv b={b} l={l} m={m}"), &dqkv, &num);
    }
}

#[test]
fn attention_one_real_key_returns_its_value() {
    // B 1, S 3, d 4, 2 heads; only key 1 is real, so every query's context is v_1.
    let (s, d) = (3, 4);
    let mut r = rng(5);
    let qkv = randn(&mut r, s * 3 * d);
    let mask = [1.0, 0.0, 1.0];
    let (ctx, probs) = attention::attention_forward(&qkv, &mask, 1, s, d, 2);
    for i in 0..s {
        for c in 0..d {
            assert!(
                (ctx[i * d + c] - qkv[3 * d + 2 * d + c]).abs() < 1e-12,
                "ctx[{i},{c}] = v_1"
            );
        }
    }
    for h in 0..2 {
        for i in 0..s {
            assert_eq!(
                &probs[(h * s + i) * s..(h * s + i + 1) * s],
                &[0.0, 1.0, 0.0]
            );
        }
    }
}

#[test]
fn attention_probabilities_follow_scaled_scores() {
    // One head, dh 2: scale 1/sqrt(2); q·k scores [0, 2] → softmax([0, 2/√2]).
    let (s, d) = (2, 2);
    let mut qkv = vec![0.0f64; s * 3 * d];
    qkv[0..2].copy_from_slice(&[1.0, 1.0]); // q_0
    qkv[2..4].copy_from_slice(&[0.0, 0.0]); // k_0
    qkv[4..6].copy_from_slice(&[1.0, 0.0]); // v_0
    qkv[6..8].copy_from_slice(&[0.0, 0.0]); // q_1
    qkv[8..10].copy_from_slice(&[1.0, 1.0]); // k_1
    qkv[10..12].copy_from_slice(&[0.0, 1.0]); // v_1
    let (ctx, probs) = attention::attention_forward(&qkv, &[0.0, 0.0], 1, s, d, 1);
    let e = (2.0f64 / 2f64.sqrt()).exp();
    let (p0, p1) = (1.0 / (1.0 + e), e / (1.0 + e));
    assert!((probs[0] - p0).abs() < 1e-12 && (probs[1] - p1).abs() < 1e-12);
    assert!((probs[2] - 0.5).abs() < 1e-12 && (probs[3] - 0.5).abs() < 1e-12);
    assert!((ctx[0] - p0).abs() < 1e-12 && (ctx[1] - p1).abs() < 1e-12);
}

// ---------------------------------------------------------------- LoRA

#[test]
fn lora_backward_matches_finite_differences() {
    let mut r = rng(6);
    for &(n, rank) in &[(1usize, 1usize), (7, 2), (13, 3)] {
        let (din, dout, s) = (5, 4, 0.75);
        let x = randn(&mut r, n * din);
        let w = randn(&mut r, dout * din);
        let b = randn(&mut r, dout);
        let a = randn(&mut r, din * rank);
        let bm = randn(&mut r, rank * dout);
        let rr = randn(&mut r, n * dout);
        let f = |x: &[f64], a: &[f64], bm: &[f64]| {
            dot(
                &lora::lora_forward(x, &w, Some(&b), a, bm, s, n, din, dout, rank).0,
                &rr,
            )
        };
        let (y, xa) = lora::lora_forward(&x, &w, Some(&b), &a, &bm, s, n, din, dout, rank);
        // The forward is the frozen linear plus the scaled low-rank path.
        let mut base = vec![0.0; n * dout];
        linear::linear_forward(&x, &w, Some(&b), false, n, din, dout, &mut base);
        let low = naive_gemm(
            false,
            false,
            n,
            dout,
            rank,
            &naive_gemm(false, false, n, rank, din, &x, &a),
            &bm,
        );
        let want: Vec<f64> = base.iter().zip(&low).map(|(p, q)| p + s * q).collect();
        assert_grad("lora forward", &y, &want);
        let g = lora::lora_backward(&x, &w, &a, &bm, &xa, &rr, s, true, n, din, dout, rank);
        assert_grad(
            "lora dx",
            g.dx.as_ref().unwrap(),
            &num_grad(&x, |x| f(x, &a, &bm)),
        );
        assert_grad("lora dA", &g.da, &num_grad(&a, |a| f(&x, a, &bm)));
        assert_grad("lora dB", &g.dbm, &num_grad(&bm, |bm| f(&x, &a, bm)));
    }
}

// ---------------------------------------------------------------- prefix, layout

#[test]
fn prefix_concat_backward_matches_finite_differences() {
    let mut r = rng(7);
    for &(b, m, l, d) in &[
        (1usize, 1usize, 1usize, 3usize),
        (3, 2, 5, 4),
        (5, 4, 12, 2),
        (2, 0, 3, 2),
    ] {
        let p = randn(&mut r, m * d);
        let x = randn(&mut r, b * l * d);
        let rr = randn(&mut r, b * (m + l) * d);
        let y = prefix::prefix_concat(&p, &x, m, b, l, d);
        assert_eq!(&y[..m * d], &p[..], "prefix first");
        assert_eq!(&y[m * d..(m + l) * d], &x[..l * d], "then the tokens");
        let (dp, dx) = prefix::prefix_concat_backward(&rr, m, b, l, d);
        let f = |p: &[f64], x: &[f64]| dot(&prefix::prefix_concat(p, x, m, b, l, d), &rr);
        assert_grad("prefix dp", &dp, &num_grad(&p, |p| f(p, &x)));
        assert_grad("prefix dx", &dx, &num_grad(&x, |x| f(&p, x)));
    }
}

#[test]
fn mul_channels_backward_matches_finite_differences() {
    let mut r = rng(9);
    for &(rows, c) in &[(1usize, 1usize), (7, 3), (40, 5)] {
        let x = randn(&mut r, rows * c);
        let g = randn(&mut r, c);
        let rr = randn(&mut r, rows * c);
        let dx = elementwise::mul_channels(&rr, &g);
        let dg = elementwise::mul_channels_dg(&x, &rr, c);
        let f = |x: &[f64], g: &[f64]| dot(&elementwise::mul_channels(x, g), &rr);
        assert_grad("mul_channels dx", &dx, &num_grad(&x, |x| f(x, &g)));
        assert_grad("mul_channels dg", &dg, &num_grad(&g, |g| f(&x, g)));
    }
}

#[test]
fn concat_broadcast_backward_matches_finite_differences() {
    let mut r = rng(8);
    for &(b, s, d, h) in &[
        (1usize, 1usize, 2usize, 1usize),
        (3, 7, 4, 3),
        (2, 13, 1, 5),
    ] {
        let tok = randn(&mut r, b * s * d);
        let feat = randn(&mut r, b * h);
        let rr = randn(&mut r, b * s * (d + h));
        let y = elementwise::concat_broadcast(&tok, &feat, b, s, d, h);
        assert_eq!(
            &y[(s - 1) * (d + h) + d..s * (d + h)],
            &feat[..h],
            "every token carries its sample's feature"
        );
        let (dt, df) = elementwise::concat_broadcast_backward(&rr, b, s, d, h);
        let f = |t: &[f64], fe: &[f64]| dot(&elementwise::concat_broadcast(t, fe, b, s, d, h), &rr);
        assert_grad(
            "concat_broadcast dtok",
            &dt,
            &num_grad(&tok, |t| f(t, &feat)),
        );
        assert_grad(
            "concat_broadcast dfeat",
            &df,
            &num_grad(&feat, |fe| f(&tok, fe)),
        );
    }
}

#[test]
fn masked_token_mean_backward_matches_finite_differences() {
    let mut r = rng(9);
    for &(b, s, c) in &[(1usize, 1usize, 3usize), (4, 7, 2), (3, 12, 5)] {
        let x = randn(&mut r, b * s * c);
        let mask = pad_mask(&mut r, b, s);
        let rr = randn(&mut r, b * c);
        let y = elementwise::masked_token_mean(&x, &mask, b, s, c);
        // Hand mean of sample 0's real tokens.
        let real: Vec<usize> = (0..s).filter(|&si| mask[si] == 0.0).collect();
        let want0 = real.iter().map(|&si| x[si * c]).sum::<f64>() / real.len() as f64;
        assert!((y[0] - want0).abs() < 1e-12, "mean over real tokens");
        let dx = elementwise::masked_token_mean_backward(&rr, &mask, b, s, c);
        let num = num_grad(&x, |x| {
            dot(&elementwise::masked_token_mean(x, &mask, b, s, c), &rr)
        });
        assert_grad("masked_token_mean dx", &dx, &num);
    }
}

// ---------------------------------------------------------------- embedding, MLP

#[test]
fn embed_backward_matches_finite_differences() {
    let mut r = rng(10);
    for &(b, l, f, d, p) in &[
        (1usize, 1usize, 3usize, 2usize, 1usize),
        (3, 7, 4, 5, 9),
        (2, 12, 2, 3, 12),
    ] {
        let obs = randn(&mut r, b * l * f);
        let w = randn(&mut r, d * f);
        let bias = randn(&mut r, d);
        let pos = randn(&mut r, p * d);
        let mask = pad_mask(&mut r, b, l);
        let rr = randn(&mut r, b * l * d);
        let scale = 11.3;
        let fwd = |w: &[f64], bias: &[f64], pos: &[f64]| {
            embed::embed_forward(&obs, w, bias, pos, &mask, scale, b, l, f, d)
        };
        let y = fwd(&w, &bias, &pos);
        for row in 0..b * l {
            if mask[row] == 1.0 {
                assert!(
                    y[row * d..(row + 1) * d].iter().all(|&v| v == 0.0),
                    "padded limbs come out zero"
                );
            }
        }
        let (dw, db, dpos) = embed::embed_backward(&obs, &mask, &rr, scale, b, l, f, d);
        assert_grad(
            "embed dw",
            &dw,
            &num_grad(&w, |w| dot(&fwd(w, &bias, &pos), &rr)),
        );
        assert_grad(
            "embed db",
            &db,
            &num_grad(&bias, |bb| dot(&fwd(&w, bb, &pos), &rr)),
        );
        let num_pos = num_grad(&pos, |pp| dot(&fwd(&w, &bias, pp), &rr));
        assert_grad("embed dpos", &dpos, &num_pos[..l * d]);
        assert!(
            num_pos[l * d..].iter().all(|&v| v.abs() < 1e-9),
            "rows past L are unused"
        );
    }
}

#[test]
fn mlp_backward_matches_finite_differences() {
    let mut r = rng(11);
    for &n in &[1usize, 7, 13] {
        let (din, hid, dout) = (4, 6, 3);
        let x = randn(&mut r, n * din);
        let w1 = randn(&mut r, hid * din);
        let b1 = randn(&mut r, hid);
        let w2 = randn(&mut r, dout * hid);
        let b2 = randn(&mut r, dout);
        let rr = randn(&mut r, n * dout);
        let f = |x: &[f64], w1: &[f64], b1: &[f64], w2: &[f64], b2: &[f64]| {
            dot(
                &mlp::mlp_forward(x, w1, b1, w2, b2, n, din, hid, dout).0,
                &rr,
            )
        };
        let (_, h) = mlp::mlp_forward(&x, &w1, &b1, &w2, &b2, n, din, hid, dout);
        let g = mlp::mlp_backward(&x, &w1, &w2, &h, &rr, true, n, din, hid, dout);
        assert_grad(
            "mlp dx",
            g.dx.as_ref().unwrap(),
            &num_grad(&x, |v| f(v, &w1, &b1, &w2, &b2)),
        );
        assert_grad(
            "mlp dw1",
            &g.dw1,
            &num_grad(&w1, |v| f(&x, v, &b1, &w2, &b2)),
        );
        assert_grad(
            "mlp db1",
            &g.db1,
            &num_grad(&b1, |v| f(&x, &w1, v, &w2, &b2)),
        );
        assert_grad(
            "mlp dw2",
            &g.dw2,
            &num_grad(&w2, |v| f(&x, &w1, &b1, v, &b2)),
        );
        assert_grad(
            "mlp db2",
            &g.db2,
            &num_grad(&b2, |v| f(&x, &w1, &b1, &w2, v)),
        );
    }
}

// ---------------------------------------------------------------- PPO head

#[test]
fn ppo_head_gradients_match_finite_differences_away_from_kinks() {
    let mut r = rng(12);
    let (b, a, std) = (13usize, 4usize, 0.9);
    let (eps, veps, vcoef) = (0.2, 0.2, 0.5);
    let mu = randn(&mut r, b * a);
    let act = randn(&mut r, b * a);
    let mut act_mask = vec![0.0; b * a];
    for i in 0..b {
        for j in (i % a + 1)..a {
            act_mask[i * a + j] = 1.0;
        }
    }
    let logp = ppo_head::gaussian_logp(&mu, &act, &act_mask, std, b, a);
    // ratios spread over both sides of the clip range, none near its edges:
    // samples cycle through log-ratios −0.5, −0.05, 0.1, 0.6.
    let lr = [-0.5, -0.05, 0.1, 0.6];
    let logp_old: Vec<f64> = (0..b).map(|i| logp[i] - lr[i % 4]).collect();
    let adv: Vec<f64> = (0..b)
        .map(|i| {
            if i % 3 == 0 {
                -1.3
            } else {
                0.7 + 0.1 * i as f64
            }
        })
        .collect();
    let val = randn(&mut r, b);
    // val − val_old either well inside ±0.2 or well outside.
    let val_old: Vec<f64> = (0..b)
        .map(|i| val[i] - [0.05, -0.6, 0.7, -0.1][i % 4])
        .collect();
    let ret: Vec<f64> = (0..b)
        .map(|i| val[i] + [0.9, -0.4, 0.3, -1.1][i % 4])
        .collect();
    let batch = ppo_head::PpoBatchF {
        act: &act,
        act_mask: &act_mask,
        logp_old: &logp_old,
        val_old: &val_old,
        ret: &ret,
        adv: &adv,
    };
    let loss = |mu: &[f64], val: &[f64]| {
        ppo_head::ppo_head(mu, val, &batch, std, eps, veps, vcoef, b, a).scalars[0]
    };
    let h = ppo_head::ppo_head(&mu, &val, &batch, std, eps, veps, vcoef, b, a);
    assert_grad("ppo dmu", &h.dmu, &num_grad(&mu, |m| loss(m, &val)));
    assert_grad("ppo dval", &h.dval, &num_grad(&val, |v| loss(&mu, v)));
    // The scalars by hand.
    let mut pi = 0.0;
    let mut vl = 0.0;
    let mut kl = 0.0;
    for i in 0..b {
        let ratio: f64 = (logp[i] - logp_old[i]).exp();
        pi += (ratio * adv[i]).min(ratio.clamp(1.0 - eps, 1.0 + eps) * adv[i]);
        let vc = val_old[i] + (val[i] - val_old[i]).clamp(-veps, veps);
        vl += ((val[i] - ret[i]).powi(2)).max((vc - ret[i]).powi(2));
        kl += logp_old[i] - logp[i];
    }
    let (pi, vl, kl) = (-pi / b as f64, 0.5 * vl / b as f64, kl / b as f64);
    let want = [vcoef * vl + pi, pi, vl, kl];
    assert_grad("ppo scalars", &h.scalars, &want);
    assert_grad("ppo logp", &h.logp, &logp);
}

#[test]
fn gaussian_logp_sums_valid_slots_only() {
    // mu 0, std 2, a = [1, 5 (masked), −2]: two valid slots.
    let lp = ppo_head::gaussian_logp(
        &[0.0, 0.0, 0.0],
        &[1.0, 5.0, -2.0],
        &[0.0, 1.0, 0.0],
        2.0,
        1,
        3,
    );
    let c = 2f64.ln() + 0.5 * (2.0 * std::f64::consts::PI).ln();
    let want = -0.5 * 0.25 - c - 0.5 * 1.0 - c;
    assert!((lp[0] - want).abs() < 1e-12, "{} vs {want}", lp[0]);
}

// ---------------------------------------------------------------- Adam, clipping

#[test]
fn adam_first_step_matches_hand_update() {
    let h = adam::AdamF {
        lr: 0.01,
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-5,
    };
    let mut p = vec![1.0f64, -2.0, 0.5];
    let g = [0.3, -4.0, 0.0];
    let mut m = vec![0.0; 3];
    let mut v = vec![0.0; 3];
    adam::adam_update(&mut p, &g, &mut m, &mut v, 1.0, 1, &h);
    // Step 1: m̂ = g, v̂ = g², so p −= lr·g/(|g| + eps).
    for i in 0..3 {
        let want_p = [1.0, -2.0, 0.5][i] - 0.01 * g[i] / (g[i].abs() + 1e-5);
        assert!((p[i] - want_p).abs() < 1e-12, "p[{i}] {} vs {want_p}", p[i]);
        assert!((m[i] - 0.1 * g[i]).abs() < 1e-15);
        assert!((v[i] - 0.001 * g[i] * g[i]).abs() < 1e-15);
    }
    // Step 2 with g' = g: m = 0.19 g, v = 0.001999 g²; bias corrections 0.19, 0.001999.
    let p1 = p.clone();
    adam::adam_update(&mut p, &g, &mut m, &mut v, 1.0, 2, &h);
    for i in 0..3 {
        let mh = (0.9 * 0.1 * g[i] + 0.1 * g[i]) / (1.0 - 0.81);
        let vh = (0.999 * 0.001 * g[i] * g[i] + 0.001 * g[i] * g[i]) / (1.0 - 0.999f64.powi(2));
        let want = p1[i] - 0.01 * mh / (vh.sqrt() + 1e-5);
        assert!((p[i] - want).abs() < 1e-12, "step 2 p[{i}]");
    }
}

#[test]
fn backend_adam_step_clips_by_global_norm() {
    let be = CpuBackend::new();
    // Two tensors with global norm sqrt(3² + 4²) = 5 (and zeros).
    let g1 = be.upload(&[3.0, 0.0], &[2]);
    let g2 = be.upload(&[0.0, 4.0, 0.0], &[3]);
    let mut p1 = be.upload(&[1.0, 1.0], &[2]);
    let mut p2 = be.upload(&[1.0, 1.0, 1.0], &[3]);
    let (mut m1, mut v1, mut m2, mut v2) = (
        be.zeros(&[2]),
        be.zeros(&[2]),
        be.zeros(&[3]),
        be.zeros(&[3]),
    );
    assert_eq!(be.read_scalar(&be.grad_norm(&[&g1, &g2])), vec![5.0]);
    let cfg = AdamConfig {
        lr: 0.1,
        max_grad_norm: 0.5,
        ..AdamConfig::default()
    };
    let norm = {
        let mut slots = [
            AdamSlot {
                param: &mut p1,
                grad: &g1,
                m: &mut m1,
                v: &mut v1,
            },
            AdamSlot {
                param: &mut p2,
                grad: &g2,
                m: &mut m2,
                v: &mut v2,
            },
        ];
        be.adam_step(&mut slots, 1, &cfg)
    };
    assert_eq!(
        be.read_scalar(&norm),
        vec![5.0],
        "returns the pre-clip norm"
    );
    // clip coefficient min(1, 0.5 / (5 + 1e-6)); m = (1 − β1)·coef·g.
    let coef = 0.5 / (5.0 + 1e-6);
    assert_close_f32("clipped m1", &m1.data, &[0.1 * coef * 3.0, 0.0], 1e-7);
    assert_close_f32("clipped m2", &m2.data, &[0.0, 0.1 * coef * 4.0, 0.0], 1e-7);
    assert_close_f32("p2 untouched where g = 0", &p2.data[..1], &[1.0], 0.0);
    // Under the limit nothing is scaled.
    let cfg_loose = AdamConfig {
        max_grad_norm: 100.0,
        ..cfg
    };
    let (mut m3, mut v3) = (be.zeros(&[2]), be.zeros(&[2]));
    let mut p3 = be.upload(&[1.0, 1.0], &[2]);
    be.adam_step(
        &mut [AdamSlot {
            param: &mut p3,
            grad: &g1,
            m: &mut m3,
            v: &mut v3,
        }],
        1,
        &cfg_loose,
    );
    assert_close_f32("unclipped m", &m3.data, &[0.3, 0.0], 1e-7);
    assert_eq!(
        adam::clip_coef(5.0, 0.0),
        1.0,
        "max_grad_norm <= 0 disables clipping"
    );
}

// ---------------------------------------------------------------- the f32 backend

fn f32v(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

fn up(be: &CpuBackend, v: &[f64], shape: &[usize]) -> CpuTensor {
    be.upload(&f32v(v), shape)
}

/// The f32 inputs rounded back to f64, so the f64 kernels see the same values.
fn round32(v: &[f64]) -> Vec<f64> {
    v.iter().map(|&x| x as f32 as f64).collect()
}

#[test]
fn cpu_backend_matches_f64_kernels_and_shapes() {
    let be = CpuBackend::new();
    let mut r = rng(13);
    let (b, l, m, d, heads, ff, rank) = (3usize, 7usize, 2usize, 8usize, 2usize, 16usize, 3usize);
    let n = b * l;
    let tol = 1e-4;
    // linear with bias and ReLU, through a [B, L, d] tensor.
    let x = round32(&randn(&mut r, n * d));
    let w = round32(&randn(&mut r, ff * d));
    let bias = round32(&randn(&mut r, ff));
    let (tx, tw, tb) = (
        up(&be, &x, &[b, l, d]),
        up(&be, &w, &[ff, d]),
        up(&be, &bias, &[ff]),
    );
    let ty = be.linear(&tx, &tw, Some(&tb), true);
    assert_eq!(ty.shape, vec![b, l, ff]);
    let mut y = vec![0.0; n * ff];
    linear::linear_forward(&x, &w, Some(&bias), true, n, d, ff, &mut y);
    assert_close_f32("backend linear", &ty.data, &y, tol);
    let dy = round32(&randn(&mut r, n * ff));
    let g = be.linear_backward(
        &tx,
        &tw,
        Some(&ty),
        &up(&be, &dy, &[b, l, ff]),
        true,
        true,
        true,
        true,
    );
    let want = linear::linear_backward(&x, &w, Some(&y), &dy, true, true, true, true, n, d, ff);
    assert_eq!(g.dx.as_ref().unwrap().shape, vec![b, l, d]);
    assert_close_f32(
        "backend linear dx",
        &g.dx.unwrap().data,
        want.dx.as_ref().unwrap(),
        tol,
    );
    assert_close_f32(
        "backend linear dw",
        &g.dw.unwrap().data,
        want.dw.as_ref().unwrap(),
        tol,
    );
    assert_close_f32(
        "backend linear db",
        &g.db.unwrap().data,
        want.db.as_ref().unwrap(),
        tol,
    );
    // layernorm.
    let gam = round32(&randn(&mut r, d));
    let bet = round32(&randn(&mut r, d));
    let (tln, saved) = be.layernorm(&tx, &up(&be, &gam, &[d]), &up(&be, &bet, &[d]));
    let (yln, mean, rstd) = layernorm::layernorm_forward(&x, &gam, &bet, n, d);
    assert_close_f32("backend layernorm", &tln.data, &yln, tol);
    let dyl = round32(&randn(&mut r, n * d));
    let lg = be.layernorm_backward(
        &tx,
        &up(&be, &gam, &[d]),
        &saved,
        &up(&be, &dyl, &[b, l, d]),
        true,
    );
    let (dxl, pl) = layernorm::layernorm_backward(&x, &gam, &mean, &rstd, &dyl, n, d, true);
    assert_close_f32("backend layernorm dx", &lg.dx.data, &dxl, tol);
    assert_close_f32(
        "backend layernorm dgamma",
        &lg.dgamma.unwrap().data,
        &pl.as_ref().unwrap().0,
        tol,
    );
    // prefix → attention over m + L tokens.
    let p = round32(&randn(&mut r, m * d));
    let tp = be.prefix_concat(&up(&be, &p, &[m, d]), &tx);
    assert_eq!(tp.shape, vec![b, m + l, d]);
    let s = m + l;
    let qkv = round32(&randn(&mut r, b * s * 3 * d));
    let mask = pad_mask(&mut r, b, s);
    let (tc, tprobs) = be.attention(
        &up(&be, &qkv, &[b, s, 3 * d]),
        &up(&be, &mask, &[b, s]),
        heads,
    );
    let (ctx, probs) = attention::attention_forward(&qkv, &mask, b, s, d, heads);
    assert_eq!(tprobs.shape, vec![b, heads, s, s]);
    assert_close_f32("backend attention", &tc.data, &ctx, tol);
    let dc = round32(&randn(&mut r, b * s * d));
    let tdq = be.attention_backward(
        &up(&be, &qkv, &[b, s, 3 * d]),
        &tprobs,
        &up(&be, &dc, &[b, s, d]),
        heads,
    );
    assert_close_f32(
        "backend attention dqkv",
        &tdq.data,
        &attention::attention_backward(&qkv, &probs, &dc, b, s, d, heads),
        tol,
    );
    let (tdp, tdx) = be.prefix_concat_backward(&up(&be, &dc, &[b, s, d]), m);
    let (dp, dxp) = prefix::prefix_concat_backward(&dc, m, b, l, d);
    assert_close_f32("backend prefix dp", &tdp.data, &dp, tol);
    assert_close_f32("backend prefix dx", &tdx.data, &dxp, tol);
    // LoRA.
    let a = round32(&randn(&mut r, d * rank));
    let bm = round32(&randn(&mut r, rank * ff));
    let (tyl, txa) = be.lora(
        &tx,
        &tw,
        Some(&tb),
        &up(&be, &a, &[d, rank]),
        &up(&be, &bm, &[rank, ff]),
        0.5,
    );
    let (yl, xa) = lora::lora_forward(&x, &w, Some(&bias), &a, &bm, 0.5, n, d, ff, rank);
    assert_close_f32("backend lora", &tyl.data, &yl, tol);
    let lgr = be.lora_backward(
        &tx,
        &tw,
        &up(&be, &a, &[d, rank]),
        &up(&be, &bm, &[rank, ff]),
        &txa,
        &up(&be, &dy, &[n, ff]),
        0.5,
        true,
    );
    let wl = lora::lora_backward(&x, &w, &a, &bm, &xa, &dy, 0.5, true, n, d, ff, rank);
    assert_close_f32("backend lora dA", &lgr.da.data, &wl.da, tol);
    assert_close_f32("backend lora dB", &lgr.dbm.data, &wl.dbm, tol);
    assert_close_f32(
        "backend lora dx",
        &lgr.dx.unwrap().data,
        wl.dx.as_ref().unwrap(),
        tol,
    );
    // MLP.
    let w2 = round32(&randn(&mut r, d * ff));
    let b2 = round32(&randn(&mut r, d));
    let (tym, th) = be.mlp(&tx, &tw, &tb, &up(&be, &w2, &[d, ff]), &up(&be, &b2, &[d]));
    let (ym, h) = mlp::mlp_forward(&x, &w, &bias, &w2, &b2, n, d, ff, d);
    assert_close_f32("backend mlp", &tym.data, &ym, tol);
    let mg = be.mlp_backward(
        &tx,
        &tw,
        &up(&be, &w2, &[d, ff]),
        &th,
        &up(&be, &dyl, &[b, l, d]),
        true,
    );
    let wm = mlp::mlp_backward(&x, &w, &w2, &h, &dyl, true, n, d, ff, d);
    assert_close_f32(
        "backend mlp dx",
        &mg.0.unwrap().data,
        wm.dx.as_ref().unwrap(),
        tol,
    );
    assert_close_f32("backend mlp dw1", &mg.1.data, &wm.dw1, tol);
    assert_close_f32("backend mlp db2", &mg.4.data, &wm.db2, tol);
    // embedding.
    let f = 5;
    let obs = round32(&randn(&mut r, n * f));
    let we = round32(&randn(&mut r, d * f));
    let pos = round32(&randn(&mut r, 12 * d));
    let lmask = pad_mask(&mut r, b, l);
    let te = be.embed(
        &up(&be, &obs, &[b, l, f]),
        &up(&be, &we, &[d, f]),
        &up(&be, &b2, &[d]),
        &up(&be, &pos, &[12, d]),
        &up(&be, &lmask, &[b, l]),
        2.0,
    );
    assert_close_f32(
        "backend embed",
        &te.data,
        &embed::embed_forward(&obs, &we, &b2, &pos, &lmask, 2.0, b, l, f, d),
        tol,
    );
    let eg = be.embed_backward(
        &up(&be, &obs, &[b, l, f]),
        &up(&be, &lmask, &[b, l]),
        &up(&be, &dyl, &[b, l, d]),
        2.0,
    );
    let (dwe, dbe, dpe) = embed::embed_backward(&obs, &lmask, &dyl, 2.0, b, l, f, d);
    assert_eq!(eg.dpos.shape, vec![l, d]);
    assert_close_f32("backend embed dw", &eg.dw.data, &dwe, tol);
    assert_close_f32("backend embed db", &eg.db.data, &dbe, tol);
    assert_close_f32("backend embed dpos", &eg.dpos.data, &dpe, tol);
    // concat_broadcast and masked_token_mean.
    let feat = round32(&randn(&mut r, b * 3));
    let tcb = be.concat_broadcast(&tx, &up(&be, &feat, &[b, 3]));
    assert_eq!(tcb.shape, vec![b, l, d + 3]);
    let (tdt, tdf) = be.concat_broadcast_backward(&tcb, d);
    assert_eq!(
        (tdt.shape.clone(), tdf.shape.clone()),
        (vec![b, l, d], vec![b, 3])
    );
    let tmm = be.masked_token_mean(&tx, &up(&be, &lmask, &[b, l]));
    assert_close_f32(
        "backend masked mean",
        &tmm.data,
        &elementwise::masked_token_mean(&x, &lmask, b, l, d),
        tol,
    );
    let tmb = be.masked_token_mean_backward(&tmm, &up(&be, &lmask, &[b, l]));
    assert_eq!(tmb.shape, vec![b, l, d]);
    // add, scale, reshape.
    let sum = be.add(&tx, &tx);
    assert_close_f32("backend add/scale", &be.scale(&sum, 0.5).data, &x, 0.0);
    assert_eq!(be.reshape(&tx, &[n, d]).shape, vec![n, d]);
    // PPO head and logp.
    let (pb, pa) = (5usize, 3usize);
    let mu = round32(&randn(&mut r, pb * pa));
    let act = round32(&randn(&mut r, pb * pa));
    let am = vec![
        0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
    ];
    let cols: Vec<Vec<f64>> = (0..5).map(|_| round32(&randn(&mut r, pb))).collect();
    let cfg = PpoLossConfig::default();
    let tt = |v: &[f64], s: &[usize]| up(&be, v, s);
    let (tact, tam) = (tt(&act, &[pb, pa]), tt(&am, &[pb, pa]));
    let tcols: Vec<CpuTensor> = cols.iter().map(|c| tt(c, &[pb, 1])).collect();
    let batch = PpoBatch {
        act: &tact,
        act_mask: &tam,
        logp_old: &tcols[0],
        val_old: &tcols[1],
        ret: &tcols[2],
        adv: &tcols[3],
    };
    let ph = be.ppo_head(&tt(&mu, &[pb, pa]), &tcols[4], &batch, &cfg);
    let fb = ppo_head::PpoBatchF {
        act: &act,
        act_mask: &am,
        logp_old: &cols[0],
        val_old: &cols[1],
        ret: &cols[2],
        adv: &cols[3],
    };
    let wp = ppo_head::ppo_head(
        &mu,
        &cols[4],
        &fb,
        0.9f32 as f64,
        0.2f32 as f64,
        0.2f32 as f64,
        0.5,
        pb,
        pa,
    );
    assert_close_f32("backend ppo dmu", &ph.dmu.data, &wp.dmu, tol);
    assert_close_f32("backend ppo dval", &ph.dval.data, &wp.dval, tol);
    assert_close_f32("backend ppo scalars", &ph.scalars.data, &wp.scalars, tol);
    assert_eq!(ph.scalars.shape, vec![4]);
    let lp = be.gaussian_logp(&tt(&mu, &[pb, pa]), &tact, &tam, 0.9);
    assert_close_f32("backend logp", &lp.data, &wp.logp, tol);
}

// ---------------------------------------------------------------- determinism

/// Every reduction-carrying kernel at sizes that span several row chunks.
fn battery() -> Vec<Vec<f32>> {
    let be = CpuBackend::new();
    let mut r = rng(14);
    let (b, s, d, ff) = (90usize, 14usize, 32usize, 64usize);
    let n = b * s;
    let x = up(&be, &randn(&mut r, n * d), &[b, s, d]);
    let w = up(&be, &randn(&mut r, ff * d), &[ff, d]);
    let bias = up(&be, &randn(&mut r, ff), &[ff]);
    let y = be.linear(&x, &w, Some(&bias), true);
    let dy = up(&be, &randn(&mut r, n * ff), &[b, s, ff]);
    let lg = be.linear_backward(&x, &w, Some(&y), &dy, true, true, true, true);
    let gam = up(&be, &randn(&mut r, d), &[d]);
    let beta = up(&be, &randn(&mut r, d), &[d]);
    let (ln, saved) = be.layernorm(&x, &gam, &beta);
    let dx = up(&be, &randn(&mut r, n * d), &[b, s, d]);
    let lng = be.layernorm_backward(&x, &gam, &saved, &dx, true);
    let qkv = up(&be, &randn(&mut r, n * 3 * d), &[b, s, 3 * d]);
    let mask = up(&be, &pad_mask(&mut r, b, s), &[b, s]);
    let (ctx, probs) = be.attention(&qkv, &mask, 2);
    let dq = be.attention_backward(&qkv, &probs, &dx, 2);
    let (dp, _) = be.prefix_concat_backward(&dx, 3);
    let a = up(&be, &randn(&mut r, d * 8), &[d, 8]);
    let bm = up(&be, &randn(&mut r, 8 * ff), &[8, ff]);
    let (yl, xa) = be.lora(&x, &w, Some(&bias), &a, &bm, 2.0);
    let lo = be.lora_backward(&x, &w, &a, &bm, &xa, &dy, 2.0, true);
    let eg = be.embed_backward(&x, &mask, &dy, 3.0);
    let gn = be.grad_norm(&[&lg.dw.as_ref().unwrap().clone(), &lo.da]);
    // Skinny products: an Aᵀ·B over three K parts (both orientations) and a
    // narrow output with its rows split between tasks.
    let (kl, wl) = (5000usize, 40usize);
    let ul = f32v(&randn(&mut r, kl * 8));
    let vl = f32v(&randn(&mut r, kl * wl));
    let mut lk = vec![0.0f32; 8 * wl];
    gemm::gemm(true, false, 8, wl, kl, 1.0, &ul, &vl, 0.0, &mut lk);
    let mut lkt = vec![0.0f32; wl * 8];
    gemm::gemm(true, false, wl, 8, kl, 1.0, &vl, &ul, 0.0, &mut lkt);
    let mut nar = vec![0.0f32; kl * 8];
    gemm::gemm(
        false,
        true,
        kl,
        8,
        wl,
        1.0,
        &vl,
        &ul[..8 * wl],
        0.0,
        &mut nar,
    );
    vec![
        y.data,
        lg.dx.unwrap().data,
        lg.dw.unwrap().data,
        lg.db.unwrap().data,
        ln.data,
        lng.dx.data,
        lng.dgamma.unwrap().data,
        lng.dbeta.unwrap().data,
        ctx.data,
        dq.data,
        dp.data,
        yl.data,
        lo.da.data,
        lo.dbm.data,
        lo.dx.unwrap().data,
        eg.dw.data,
        eg.db.data,
        eg.dpos.data,
        gn.data,
        lk,
        lkt,
        nar,
    ]
}

#[test]
fn results_are_bit_identical_across_rayon_thread_counts() {
    let runs: Vec<Vec<Vec<f32>>> = [1usize, 2, 3]
        .iter()
        .map(|&t| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .unwrap()
                .install(battery)
        })
        .collect();
    for (t, run) in runs.iter().enumerate().skip(1) {
        for (k, (a, b)) in runs[0].iter().zip(run).enumerate() {
            let same =
                a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
            assert!(
                same,
                "output {k} differs between 1 and {} threads",
                [1, 2, 3][t]
            );
        }
    }
}

#[test]
fn gemm_bias_relu_f32_matches_naive() {
    let mut r = rng(15);
    // Shapes that take the AVX-512 path where the CPU has it (m ≥ 14, n ≥ 32),
    // with K past one 256-deep block so the epilogue must run exactly once.
    for &(m, n, k) in &[
        (14usize, 32usize, 1usize),
        (29, 70, 300),
        (100, 33, 600),
        (7, 40, 9),
    ] {
        let a = randn(&mut r, m * k);
        let b = randn(&mut r, n * k);
        let bias = randn(&mut r, n);
        for relu in [false, true] {
            let want: Vec<f64> = naive_gemm(false, true, m, n, k, &a, &b)
                .chunks(n)
                .flat_map(|row| {
                    row.iter()
                        .zip(&bias)
                        .map(|(v, bb)| if relu { (v + bb).max(0.0) } else { v + bb })
                        .collect::<Vec<_>>()
                })
                .collect();
            let mut c = vec![f32::NAN; m * n];
            gemm::gemm_bias_relu(
                false,
                true,
                m,
                n,
                k,
                1.0f32,
                &f32v(&a),
                &f32v(&b),
                0.0,
                &mut c,
                Some(&f32v(&bias)),
                relu,
            );
            assert_close_f32(
                &format!("gemm_bias_relu {m}x{n}x{k} relu={relu}"),
                &c,
                &want,
                f32_tol(k),
            );
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[test]
fn avx512_sgemm_every_layout_matches_naive() {
    // `gemm` routes some layouts elsewhere; this drives the AVX-512 kernel
    // directly. Without AVX-512F there is nothing of ours to test (matrixmultiply
    // is covered above), and the test says so.
    if !std::arch::is_x86_feature_detected!("avx512f") {
        eprintln!("avx512_sgemm: this CPU has no AVX-512F; the kernel is not used here");
        return;
    }
    let mut r = rng(16);
    for &(m, n, k) in &[
        (14usize, 32usize, 1usize),
        (15, 33, 300),
        (61, 97, 129),
        (28, 64, 7),
    ] {
        for ta in [false, true] {
            for tb in [false, true] {
                let a = randn(&mut r, m * k);
                let b = randn(&mut r, k * n);
                let c0 = randn(&mut r, m * n);
                let want: Vec<f64> = naive_gemm(ta, tb, m, n, k, &a, &b)
                    .iter()
                    .zip(&c0)
                    .map(|(p, c)| 1.5 * p - c)
                    .collect();
                let mut c = f32v(&c0);
                gemm::avx512::sgemm(ta, tb, m, n, k, 1.5, &f32v(&a), &f32v(&b), -1.0, &mut c);
                assert_close_f32(
                    &format!("avx512 {m}x{n}x{k} ta={ta} tb={tb}"),
                    &c,
                    &want,
                    f32_tol(k),
                );
            }
        }
    }
}

/// Drives `skinny::sgemm` (and `gemm`'s dispatch to it) over every width
/// 1..=16, row counts that are not multiples of its 16-row tile, every
/// layout it takes, alpha and beta, K from 1 to past several `KPART`
/// parts, and wide sides past one column chunk; against the f64 naive
/// product, tolerance `f32_tol(k)` (k·1e-7 relative to
/// max(1, |want|): f32 rounding of a k-term sum of products in [-1, 1]).
#[cfg(target_arch = "x86_64")]
#[test]
fn skinny_sgemm_matches_naive_every_layout_and_width() {
    use morphadapt::reference::skinny;
    if !std::arch::is_x86_feature_detected!("avx512f") {
        eprintln!("skinny_sgemm: this CPU has no AVX-512F; the kernel is not used here");
        return;
    }
    let mut r = rng(17);
    let mut cases: Vec<(bool, bool, usize, usize, usize)> = Vec::new();
    // narrow: A [m, k] in place, n ≤ 16, B either way round.
    for n in 1usize..=16 {
        for &(m, k) in &[
            (1usize, 1usize),
            (5, 17),
            (16, 128),
            (17, 3),
            (45, 300),
            (300, 33),
            (37, 5000),
        ] {
            for tb in [false, true] {
                cases.push((false, tb, m, n, k));
            }
        }
    }
    // long_k: Aᵀ·B, the small side either m or n, K over 1, 2 and 3 parts.
    for &(m, n, k) in &[
        (1usize, 1usize, 1usize),
        (8, 40, 4500),
        (8, 1, 2049),
        (3, 600, 2100),
        (16, 16, 100),
        (13, 7, 9),
        (5, 13, 3),
        (33, 5, 4097),
        (700, 9, 300),
        (9, 17, 2048),
    ] {
        cases.push((true, false, m, n, k));
    }
    for (ta, tb, m, n, k) in cases {
        assert!(skinny::applies(ta, tb, m, n), "{m}x{n}x{k} ta={ta} tb={tb}");
        let a = randn(&mut r, m * k);
        let b = randn(&mut r, k * n);
        let c0 = randn(&mut r, m * n);
        let prod = naive_gemm(ta, tb, m, n, k, &a, &b);
        let (af, bf) = (f32v(&a), f32v(&b));
        let want: Vec<f64> = prod.iter().zip(&c0).map(|(p, c)| 1.5 * p - c).collect();
        let mut c = f32v(&c0);
        skinny::sgemm(ta, tb, m, n, k, 1.5, &af, &bf, -1.0, &mut c);
        let name = format!("skinny {m}x{n}x{k} ta={ta} tb={tb}");
        assert_close_f32(&name, &c, &want, f32_tol(k));
        // beta = 0 ignores whatever C held; gemm dispatches here.
        let mut cn = vec![f32::NAN; m * n];
        gemm::gemm(ta, tb, m, n, k, 1.0f32, &af, &bf, 0.0, &mut cn);
        assert_close_f32(&format!("{name} via gemm"), &cn, &prod, f32_tol(k));
        let mut cs = vec![f32::NAN; m * n];
        skinny::sgemm(ta, tb, m, n, k, 1.0, &af, &bf, 0.0, &mut cs);
        assert!(
            cn.iter().zip(&cs).all(|(x, y)| x.to_bits() == y.to_bits()),
            "{name}: gemm did not take the skinny path"
        );
    }
}

/// `gemm_new_plus` (LoRA's two products in one set of accumulators, bias
/// and ReLU after their sum) against the f64 naive sum, over shapes that
/// take the AVX-512 path with a short last row panel and K past one
/// 128-deep block, both B layouts of each product; f32 tolerance
/// `f32_tol(k + k2)`, and the f64 path (accumulated separately) to 1e-12.
#[test]
fn gemm_new_plus_matches_naive_sum_of_products() {
    let mut r = rng(18);
    for &(m, n, k, k2) in &[
        (14usize, 32usize, 1usize, 1usize),
        (45, 70, 40, 5),
        (33, 300, 130, 8),
        (29, 33, 300, 16),
        (7, 20, 9, 3),
    ] {
        for (tb, tb2) in [(false, false), (true, false), (false, true), (true, true)] {
            let a = randn(&mut r, m * k);
            let b = randn(&mut r, k * n);
            let a2 = randn(&mut r, m * k2);
            let b2 = randn(&mut r, k2 * n);
            let bias = randn(&mut r, n);
            let (p1, p2) = (
                naive_gemm(false, tb, m, n, k, &a, &b),
                naive_gemm(false, tb2, m, n, k2, &a2, &b2),
            );
            for relu in [false, true] {
                let want: Vec<f64> = (0..m * n)
                    .map(|i| {
                        let v = 0.5 * (p1[i] + 2.0 * p2[i]) + bias[i % n];
                        if relu {
                            v.max(0.0)
                        } else {
                            v
                        }
                    })
                    .collect();
                let name = format!("gemm_new_plus {m}x{n}x{k}+{k2} tb={tb} tb2={tb2} relu={relu}");
                let (a2f, b2f) = (f32v(&a2), f32v(&b2));
                let plus = gemm::Plus {
                    k: k2,
                    a: &a2f,
                    b: &b2f,
                    tb: tb2,
                    s: 2.0f32,
                };
                let c = gemm::gemm_new_plus(
                    tb,
                    m,
                    n,
                    k,
                    0.5f32,
                    &f32v(&a),
                    &f32v(&b),
                    plus,
                    Some(&f32v(&bias)),
                    relu,
                );
                assert_close_f32(&name, &c, &want, f32_tol(k + k2));
                let plus64 = gemm::Plus {
                    k: k2,
                    a: &a2,
                    b: &b2,
                    tb: tb2,
                    s: 2.0f64,
                };
                let c64 = gemm::gemm_new_plus(tb, m, n, k, 0.5, &a, &b, plus64, Some(&bias), relu);
                for (i, (g, w)) in c64.iter().zip(&want).enumerate() {
                    assert!(
                        (g - w).abs() <= 1e-12 * w.abs().max(1.0),
                        "{name} f64[{i}]: {g} vs {w}"
                    );
                }
            }
        }
    }
}

/// The f32 LoRA forward and backward (fused products, skinny rank-r
/// products) against the f64 kernels at shapes where the AVX-512 paths run:
/// more than 14 rows with a short last panel, outputs ≥ 32 wide, and depths
/// past one 128-deep block. Tolerance 1e-6·depth relative to max(1, |want|),
/// depth the longest reduction (n for dA and dB): ten times a plain f32
/// product's, since the f32 chain rounds x·A (or dy·Bᵀ) before the second
/// product uses it.
#[test]
fn lora_f32_matches_f64_where_the_avx512_paths_run() {
    let be = CpuBackend::new();
    let mut r = rng(19);
    for &(n, din, dout, rank) in &[
        (45usize, 40usize, 70usize, 5usize),
        (61, 130, 300, 8),
        (3000, 33, 40, 16),
    ] {
        let x = round32(&randn(&mut r, n * din));
        let w = round32(&randn(&mut r, dout * din));
        let bias = round32(&randn(&mut r, dout));
        let a = round32(&randn(&mut r, din * rank));
        let bm = round32(&randn(&mut r, rank * dout));
        let dy = round32(&randn(&mut r, n * dout));
        let s = 2.0;
        let (tx, tw, ta, tbm) = (
            up(&be, &x, &[n, din]),
            up(&be, &w, &[dout, din]),
            up(&be, &a, &[din, rank]),
            up(&be, &bm, &[rank, dout]),
        );
        let (ty, txa) = be.lora(
            &tx,
            &tw,
            Some(&up(&be, &bias, &[dout])),
            &ta,
            &tbm,
            s as f32,
        );
        let (y, xa) = lora::lora_forward(&x, &w, Some(&bias), &a, &bm, s, n, din, dout, rank);
        let name = format!("lora {n}x{din}->{dout} r{rank}");
        assert_close_f32(
            &format!("{name} y"),
            &ty.data,
            &y,
            f32_tol(din + rank) * 10.0,
        );
        assert_close_f32(&format!("{name} xa"), &txa.data, &xa, f32_tol(din));
        let g = be.lora_backward(
            &tx,
            &tw,
            &ta,
            &tbm,
            &txa,
            &up(&be, &dy, &[n, dout]),
            s as f32,
            true,
        );
        let wg = lora::lora_backward(&x, &w, &a, &bm, &xa, &dy, s, true, n, din, dout, rank);
        assert_close_f32(
            &format!("{name} dx"),
            &g.dx.unwrap().data,
            wg.dx.as_ref().unwrap(),
            f32_tol(dout) * 10.0,
        );
        assert_close_f32(&format!("{name} dA"), &g.da.data, &wg.da, f32_tol(n) * 10.0);
        assert_close_f32(
            &format!("{name} dB"),
            &g.dbm.data,
            &wg.dbm,
            f32_tol(n) * 10.0,
        );
    }
}

/// FNV-1a over the bits of every battery output.
fn battery_hash() -> u64 {
    let mut h = 0xcbf29ce484222325u64;
    for out in battery() {
        for v in out {
            for byte in v.to_bits().to_le_bytes() {
                h = (h ^ byte as u64).wrapping_mul(0x100000001b3);
            }
        }
    }
    h
}

/// Prints the battery's hash; `..._across_process_thread_settings` runs this
/// test in child processes under different thread settings.
#[test]
fn battery_hash_for_subprocess() {
    println!("BATTERY_HASH={:016x}", battery_hash());
}

#[test]
fn results_are_bit_identical_across_process_thread_settings() {
    // matrixmultiply sizes its own thread pool from MATMUL_NUM_THREADS once per
    // process, and rayon's global pool reads RAYON_NUM_THREADS, so each setting
    // needs its own process.
    let exe = std::env::current_exe().expect("test binary path");
    let hashes: Vec<String> = ["1", "2", "3"]
        .iter()
        .map(|t| {
            let out = std::process::Command::new(&exe)
                .args([
                    "--exact",
                    "battery_hash_for_subprocess",
                    "--nocapture",
                    "--test-threads=1",
                ])
                .env("RAYON_NUM_THREADS", t)
                .env("MATMUL_NUM_THREADS", t)
                .output()
                .expect("run the test binary");
            let text = String::from_utf8_lossy(&out.stdout).to_string();
            assert!(
                out.status.success(),
                "child with {t} threads failed: {text}"
            );
            text.lines()
                .find_map(|l| {
                    l.split("BATTERY_HASH=")
                        .nth(1)
                        .map(|h| h.chars().take(16).collect::<String>())
                })
                .unwrap_or_else(|| panic!("no hash from the child with {t} threads: {text}"))
        })
        .collect();
    assert!(
        hashes.iter().all(|h| h == &hashes[0]),
        "hashes differ across thread settings: {hashes:?}"
    );
    assert_eq!(
        hashes[0],
        format!("{:016x}", battery_hash()),
        "child and parent disagree"
    );
}
