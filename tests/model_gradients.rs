//! Full-model gradients against central finite differences, and the
//! trainable flags: frozen tensors get no gradient, backward stops below the
//! earliest trainable one, Adam touches only trainable tensors.

mod model_common;
use model_common::{batch, tiny_cfg, upload, widen_decoders, Counting};
use morphadapt::device::backend::AdamConfig;
use morphadapt::device::{Backend, TensorLike};
use morphadapt::model::{ActorCritic, Grads, ModelConfig, Task};
use morphadapt::reference::{CpuBackend, CpuTensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// L = Σ mu·r_mu + Σ val·r_val, summed in f64 on the host.
fn objective<B: Backend<Tensor = CpuTensor>>(
    b: &B,
    m: &ActorCritic<B>,
    d: &model_common::Dev<CpuTensor>,
    r_mu: &[f32],
    r_val: &[f32],
) -> f64 {
    let (mu, val) = m.act(b, &d.obs());
    let dot =
        |x: &[f32], r: &[f32]| -> f64 { x.iter().zip(r).map(|(a, b)| *a as f64 * *b as f64).sum() };
    dot(&mu.data, r_mu) + dot(&val.data, r_val)
}

fn model_grads<B: Backend<Tensor = CpuTensor>>(
    b: &B,
    m: &ActorCritic<B>,
    d: &model_common::Dev<CpuTensor>,
    r_mu: &CpuTensor,
    r_val: &CpuTensor,
) -> Grads<CpuTensor> {
    let f = m.forward(b, &d.obs());
    m.backward(b, &d.obs(), &f.cache, r_mu, r_val)
}

type Setup<B> = (
    ModelConfig,
    ActorCritic<B>,
    model_common::Dev<CpuTensor>,
    CpuTensor,
    CpuTensor,
);

fn setup<B: Backend<Tensor = CpuTensor>>(b: &B, task: Task, seed: u64) -> Setup<B> {
    let cfg = tiny_cfg(task);
    let mut m = ActorCritic::new(b, cfg.clone(), seed).unwrap();
    widen_decoders(b, &mut m, seed + 1);
    let hb = batch(&cfg, seed + 2);
    let d = upload(b, &cfg, &hb);
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 3);
    let mut r = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.gen_range(-1.0..1.0)).collect() };
    let r_mu = b.upload(&r(hb.bsz * cfg.num_actions()), &[hb.bsz, cfg.num_actions()]);
    let r_val = b.upload(&r(hb.bsz), &[hb.bsz, 1]);
    (cfg, m, d, r_mu, r_val)
}

/// Directional central differences per parameter tensor: perturb the whole
/// tensor along a random ±1 direction u by ±eps and compare
/// (L(θ+εu) − L(θ−εu)) / 2ε with ⟨g, u⟩. f32 forward, eps 2.5e-4 (few ReLU kinks crossed): tolerance
/// 2% of |⟨g, u⟩| plus 2e-3 (the f32 rounding of L over 2·eps).
fn check_fd(task: Task, seed: u64) {
    let b = CpuBackend::new();
    let (_cfg, mut m, d, r_mu, r_val) = setup(&b, task, seed);
    let grads = model_grads(&b, &m, &d, &r_mu, &r_val);
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 10);
    let eps = 2.5e-4f32;
    let ids: Vec<usize> = (0..m.params().len())
        .filter(|&i| m.params().trainable(i))
        .collect();
    assert!(ids.len() > 20);
    let mut checked = 0;
    for id in ids {
        let g = grads
            .get(id)
            .unwrap_or_else(|| panic!("no gradient for {}", m.params().name(id)));
        let orig = m.params().get(id).clone();
        assert_eq!(g.shape(), orig.shape(), "{}", m.params().name(id));
        let u: Vec<f32> = (0..orig.numel())
            .map(|_| if rng.gen_bool(0.5) { 1.0 } else { -1.0 })
            .collect();
        let analytic: f64 = g
            .data
            .iter()
            .zip(&u)
            .map(|(a, b)| *a as f64 * *b as f64)
            .sum();
        let shifted = |s: f32| {
            let v: Vec<f32> = orig.data.iter().zip(&u).map(|(x, d)| x + s * d).collect();
            b.upload(&v, orig.shape())
        };
        m.params_mut().param_mut(id).value = shifted(eps);
        let lp = objective(&b, &m, &d, &r_mu.data, &r_val.data);
        m.params_mut().param_mut(id).value = shifted(-eps);
        let lm = objective(&b, &m, &d, &r_mu.data, &r_val.data);
        m.params_mut().param_mut(id).value = orig;
        let fd = (lp - lm) / (2.0 * eps as f64);
        let tol = 2e-2 * analytic.abs() + 2e-3;
        assert!(
            (fd - analytic).abs() <= tol,
            "{task:?} {}: finite difference {fd:.6} vs backward {analytic:.6} (tol {tol:.2e})",
            m.params().name(id)
        );
        checked += 1;
    }
    assert!(checked > 20);
}

#[test]
fn gradients_match_finite_differences_flat() {
    check_fd(Task::Flat, 100);
}

#[test]
fn gradients_match_finite_differences_obstacle() {
    check_fd(Task::Obstacle, 200);
}

#[test]
fn frozen_parameters_get_no_gradient_and_backward_stops_early() {
    let c = Counting::default();
    let (_cfg, mut m, d, r_mu, r_val) = setup(&c, Task::Flat, 7);
    let full = model_grads(&c, &m, &d, &r_mu, &r_val);
    assert_eq!(full.count(), m.params().len() - 1, "all but log_std");
    let run = |m: &ActorCritic<Counting>| {
        c.reset();
        model_grads(&c, m, &d, &r_mu, &r_val)
    };

    // Only mu_net's layer 1 (the last of 2) and v_net's decoder train.
    let keep = |n: &str| {
        n.starts_with("mu_net.transformer_encoder.layers.1.") || n.starts_with("v_net.decoder.")
    };
    m.params_mut().set_trainable_where(|_| true, false);
    let n = m.params_mut().set_trainable_where(keep, true);
    assert_eq!(n, 12 + 2);
    let g = run(&m);
    for (id, p) in m.params().iter().enumerate() {
        match (p.trainable, g.get(id)) {
            (true, Some(t)) => {
                let want = full.get(id).unwrap();
                let err = t
                    .data
                    .iter()
                    .zip(&want.data)
                    .fold(0f32, |a, (x, y)| a.max((x - y).abs()));
                assert!(err <= 1e-5, "{}: {err}", p.name);
            }
            (true, None) => panic!("{} trains but got no gradient", p.name),
            (false, Some(_)) => panic!("{} is frozen but got a gradient", p.name),
            (false, None) => {}
        }
    }
    assert_eq!(c.count("attention_backward"), 1, "only mu layer 1");
    assert_eq!(c.count("embed_backward"), 0);
    assert_eq!(c.count("layernorm_backward"), 2, "mu layer 1: norm2, norm1");
    assert_eq!(c.count("masked_token_mean_backward"), 1);

    // Only the decoders: no attention, no layer norm, no dx anywhere.
    m.params_mut().set_trainable_where(|_| true, false);
    m.params_mut()
        .set_trainable_where(|n| n.contains(".decoder."), true);
    let g = run(&m);
    assert_eq!(g.count(), 4);
    assert_eq!(c.count("attention_backward"), 0);
    assert_eq!(c.count("layernorm_backward"), 0);
    assert_eq!(c.count("linear_backward.dx"), 0);
    assert_eq!(c.count("linear_backward"), 2);

    // Only mu_net's positional table: the whole mu trunk runs, v_net not at all.
    m.params_mut().set_trainable_where(|_| true, false);
    m.params_mut()
        .set_trainable_where(|n| n == "mu_net.pos_embedding.pe", true);
    let g = run(&m);
    assert_eq!(g.count(), 1);
    assert_eq!(c.count("attention_backward"), 2);
    assert_eq!(c.count("embed_backward"), 1);
    assert_eq!(c.count("masked_token_mean_backward"), 0);
    let id = m.params().id("mu_net.pos_embedding.pe").unwrap();
    let err = g
        .get(id)
        .unwrap()
        .data
        .iter()
        .zip(&full.get(id).unwrap().data)
        .fold(0f32, |a, (x, y)| a.max((x - y).abs()));
    assert!(err <= 1e-5, "pe grad {err}");

    // Adam moves only the trainable tensors.
    let before: Vec<Vec<f32>> = m.params().iter().map(|p| p.value.data.clone()).collect();
    m.adam_step(&c, &g, &AdamConfig::default()).unwrap();
    for (p, old) in m.params().iter().zip(&before) {
        assert_eq!(p.trainable, &p.value.data != old, "{}", p.name);
    }
}
