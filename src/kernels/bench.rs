//! `morphadapt bench kernels`: every kernel, forward and backward, at the
//! paper's shapes (update minibatch 5120 samples × 12 tokens = 61440 rows,
//! d 128, FF 1024, 2 heads, LoRA rank 8 and 64, 50 prefix tokens) and at
//! the rollout batch (32 samples × 12 tokens, forward only, as rollouts
//! run). Written once over `Backend`, so `--device cpu` runs the CPU
//! reference through the same cases.
//!
//! Timing: one warm-up run, then the median of a few reps (fewer for slow
//! cases; a case whose warm-up took over 10 s is timed by one more run).
//! A rep is timed by GPU timestamp queries around its commands when the
//! adapter has them, else by wall time around a full sync.
//!
//! GFLOPS counts the multiply-adds of the products as 2 flops each, plus the
//! stated elementwise flops; GB/s counts compulsory traffic: every input read
//! once and every output written once, in f32 (re-reads and temporaries are
//! not counted). The formulas sit next to each case.

use crate::device::backend::{AdamConfig, AdamSlot, Backend};
use crate::device::select::{self, DeviceInfo, Resolved};
use crate::kernels::GpuBackend;
use crate::reference::CpuBackend;
use anyhow::Result;
use rand::{Rng, SeedableRng};
use serde::Serialize;
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct BenchKernelsArgs {
    #[arg(long, value_enum, default_value_t = crate::device::DeviceArg::Auto)]
    pub device: crate::device::DeviceArg,
    #[arg(long)]
    pub json: bool,
    /// Smaller shapes (512 samples per minibatch instead of 5120), for a quick look.
    #[arg(long)]
    pub quick: bool,
    /// Only these kernels (repeatable: --kernel matmul --kernel mlp); default all.
    #[arg(long = "kernel", value_parser = clap::builder::PossibleValuesParser::new(KERNELS))]
    pub kernels: Vec<String>,
}

/// The kernel names of the report, in its order.
pub const KERNELS: [&str; 8] = [
    "matmul",
    "layernorm",
    "attention",
    "lora",
    "prefix",
    "embedding",
    "mlp",
    "adam",
];

/// Device-side timing where a backend has it.
pub trait Timed: Backend {
    fn timer_begin(&self) {}
    /// Milliseconds since `timer_begin`, measured on the device (None: use wall time).
    fn timer_end(&self) -> Option<f64> {
        None
    }
}

impl Timed for CpuBackend {}

impl Timed for GpuBackend {
    fn timer_begin(&self) {
        self.rt.timer_begin()
    }
    fn timer_end(&self) -> Option<f64> {
        self.rt.timer_end()
    }
}

#[derive(Serialize, Clone, Debug)]
pub struct Row {
    pub kernel: &'static str,
    pub pass: &'static str,
    pub shape: String,
    pub ms: f64,
    pub gflops: f64,
    pub gbps: f64,
}

#[derive(Serialize)]
struct Report {
    device: DeviceInfo,
    kernels: Vec<Row>,
}

/// The shapes one run uses.
#[derive(Clone, Copy, Debug)]
pub struct Shapes {
    /// Samples per update minibatch.
    pub samples: usize,
    /// Samples per rollout batch.
    pub rollout: usize,
    pub limbs: usize,
    pub d: usize,
    pub ff: usize,
    pub heads: usize,
    pub prefix: usize,
    /// Per-limb observation width fed to the embedding.
    pub limb_obs: usize,
    pub layers: usize,
}

impl Shapes {
    pub fn paper() -> Self {
        Shapes {
            samples: 5120,
            rollout: 32,
            limbs: 12,
            d: 128,
            ff: 1024,
            heads: 2,
            prefix: 50,
            limb_obs: 52,
            layers: 5,
        }
    }
    pub fn quick() -> Self {
        Shapes {
            samples: 512,
            ..Shapes::paper()
        }
    }
}

const MB: f64 = 1e6;

fn rand_t<B: Backend>(be: &B, r: &mut rand_chacha::ChaCha8Rng, shape: &[usize]) -> B::Tensor {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| r.gen_range(-1.0f32..1.0)).collect();
    be.upload(&v, shape)
}

/// A case whose warm-up took longer than this (ms) is timed by a single
/// further run, so the default run stays within minutes on the software
/// adapter.
const SLOW_MS: f64 = 10_000.0;

/// Times `f` (which records work and drops its outputs): warm-up, then the
/// median of up to 5 reps within about 3 s.
fn time<B: Timed>(be: &B, mut f: impl FnMut()) -> f64 {
    let once = |f: &mut dyn FnMut()| {
        be.sync();
        let t0 = Instant::now();
        be.timer_begin();
        f();
        let dev = be.timer_end();
        be.sync();
        dev.unwrap_or_else(|| t0.elapsed().as_secs_f64() * 1e3)
    };
    let warm = once(&mut f);
    if warm > SLOW_MS {
        // The warm-up includes first-use costs (pipeline compiles: seconds
        // per kernel on lavapipe with a cold shader cache), so time one more.
        return once(&mut f);
    }
    let reps = if warm > 1500.0 {
        1
    } else {
        ((3000.0 / warm.max(1e-3)) as usize).clamp(1, 5)
    };
    let mut v: Vec<f64> = (0..reps).map(|_| once(&mut f)).collect();
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

struct Sink<'a> {
    rows: Vec<Row>,
    progress: &'a dyn Fn(&Row),
}

impl Sink<'_> {
    fn push(
        &mut self,
        kernel: &'static str,
        pass: &'static str,
        shape: String,
        ms: f64,
        flops: f64,
        bytes: f64,
    ) {
        let row = Row {
            kernel,
            pass,
            shape,
            ms,
            gflops: flops / (ms * MB),
            gbps: bytes / (ms * MB),
        };
        (self.progress)(&row);
        self.rows.push(row);
    }
}

/// Runs every case on `be`, or those of the kernels in `only` when it is not empty.
pub fn bench_all<B: Timed>(
    be: &B,
    sh: &Shapes,
    only: &[String],
    progress: &dyn Fn(&Row),
) -> Vec<Row> {
    let want = |k: &str| only.is_empty() || only.iter().any(|o| o == k);
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut s = Sink {
        rows: Vec::new(),
        progress,
    };
    let (d, ff, l, heads) = (sh.d, sh.ff, sh.limbs, sh.heads);
    let f4 = 4.0f64;
    for (batch, samples, backward) in [("update", sh.samples, true), ("rollout", sh.rollout, false)]
    {
        let n = samples * l;
        let nf = n as f64;
        let (df, fff) = (d as f64, ff as f64);

        // matmul: y [n, ff] = relu(x [n, d]·w [ff, d]ᵀ + b).
        // fwd flops 2·n·d·ff, bytes 4·(n·d + ff·d + ff + n·ff);
        // bwd (dx, dw, db) flops 4·n·d·ff + n·ff (ReLU mask) + n·ff (db),
        // bytes 4·(n·d + ff·d + 2·n·ff (dy, y) + n·d + ff·d + ff).
        if want("matmul") {
            let x = rand_t(be, &mut r, &[n, d]);
            let w = rand_t(be, &mut r, &[ff, d]);
            let b = rand_t(be, &mut r, &[ff]);
            let shape = format!("{batch} [{n}x{d}]·[{ff}x{d}]ᵀ");
            let ms = time(be, || drop(be.linear(&x, &w, Some(&b), true)));
            s.push(
                "matmul",
                "forward",
                shape.clone(),
                ms,
                2.0 * nf * df * fff,
                f4 * (nf * df + fff * df + fff + nf * fff),
            );
            if backward {
                let y = be.linear(&x, &w, Some(&b), true);
                let dy = rand_t(be, &mut r, &[n, ff]);
                let ms = time(be, || {
                    drop(be.linear_backward(&x, &w, Some(&y), &dy, true, true, true, true))
                });
                s.push(
                    "matmul",
                    "backward",
                    shape,
                    ms,
                    4.0 * nf * df * fff + 2.0 * nf * fff,
                    f4 * (2.0 * nf * df + 2.0 * fff * df + 2.0 * nf * fff + fff),
                );
            }
        }

        // layernorm [n, d]: fwd flops 8·n·d (mean, variance, normalise, affine),
        // bytes 4·(2·n·d + 2·d + 2·n); bwd flops 14·n·d (dx) + 2·n·d (dgamma, dbeta),
        // bytes 4·(3·n·d + 2·n + 3·d).
        if want("layernorm") {
            let x = rand_t(be, &mut r, &[n, d]);
            let g = rand_t(be, &mut r, &[d]);
            let b = rand_t(be, &mut r, &[d]);
            let shape = format!("{batch} [{n}x{d}]");
            let ms = time(be, || drop(be.layernorm(&x, &g, &b)));
            s.push(
                "layernorm",
                "forward",
                shape.clone(),
                ms,
                8.0 * nf * df,
                f4 * (2.0 * nf * df + 2.0 * df + 2.0 * nf),
            );
            if backward {
                let (_, saved) = be.layernorm(&x, &g, &b);
                let dy = rand_t(be, &mut r, &[n, d]);
                let ms = time(be, || {
                    drop(be.layernorm_backward(&x, &g, &saved, &dy, true))
                });
                s.push(
                    "layernorm",
                    "backward",
                    shape,
                    ms,
                    16.0 * nf * df,
                    f4 * (3.0 * nf * df + 2.0 * nf + 3.0 * df),
                );
            }
        }

        // attention core over S tokens (S = 12, and 12 + 50 prefix tokens):
        // fwd flops B·(4·S²·d + 5·heads·S²) (scores, softmax, context),
        // bytes 4·(B·S·3d + B·S + B·S·d + B·heads·S²);
        // bwd flops B·8·S²·d (dP, dq, dk, dv) + 3·B·heads·S²,
        // bytes 4·(B·S·3d + B·heads·S² + B·S·d + B·S·3d).
        for m in [0, sh.prefix].into_iter().filter(|_| want("attention")) {
            let st = l + m;
            let (bf, sf, hf) = (samples as f64, st as f64, heads as f64);
            let qkv = rand_t(be, &mut r, &[samples, st, 3 * d]);
            let mask: Vec<f32> = (0..samples * st)
                .map(|i| {
                    if i % st >= m && (i % st) - m >= l - (i / st) % 4 {
                        1.0
                    } else {
                        0.0
                    }
                })
                .collect();
            let mask = be.upload(&mask, &[samples, st]);
            let shape = format!("{batch} B{samples} S{st} d{d} heads{heads}");
            let ms = time(be, || drop(be.attention(&qkv, &mask, heads)));
            s.push(
                "attention",
                "forward",
                shape.clone(),
                ms,
                bf * (4.0 * sf * sf * df + 5.0 * hf * sf * sf),
                f4 * bf * (sf * 3.0 * df + sf + sf * df + hf * sf * sf),
            );
            if backward {
                let (_, probs) = be.attention(&qkv, &mask, heads);
                let dctx = rand_t(be, &mut r, &[samples, st, d]);
                let ms = time(be, || {
                    drop(be.attention_backward(&qkv, &probs, &dctx, heads))
                });
                s.push(
                    "attention",
                    "backward",
                    shape,
                    ms,
                    bf * (8.0 * sf * sf * df + 3.0 * hf * sf * sf),
                    f4 * bf * (6.0 * sf * df + hf * sf * sf + sf * df),
                );
            }
        }

        // lora on the in-projection (out 3d) at rank r:
        // fwd flops 2·n·d·3d + 2·n·d·r + 2·n·r·3d, bytes 4·(n·d + 3d·d + 3d + d·r + r·3d + n·3d + n·r);
        // bwd (dx, dA, dB) flops 2·n·3d·d + 2·n·3d·r (t = dy·Bᵀ) + 2·n·r·d (t·Aᵀ) + 2·n·d·r (dA) + 2·n·r·3d (dB),
        // bytes 4·(n·d + n·3d + n·r + 3d·d + 2·(d·r + r·3d) + n·d).
        for rank in [8usize, 64].into_iter().filter(|_| want("lora")) {
            let o = 3 * d;
            let (of, rf) = (o as f64, rank as f64);
            let x = rand_t(be, &mut r, &[n, d]);
            let w = rand_t(be, &mut r, &[o, d]);
            let b = rand_t(be, &mut r, &[o]);
            let a = rand_t(be, &mut r, &[d, rank]);
            let bm = rand_t(be, &mut r, &[rank, o]);
            let sc = 16.0 / rank as f32;
            let shape = format!("{batch} [{n}x{d}]->{o} r{rank}");
            let ms = time(be, || drop(be.lora(&x, &w, Some(&b), &a, &bm, sc)));
            s.push(
                "lora",
                "forward",
                shape.clone(),
                ms,
                2.0 * nf * (df * of + df * rf + rf * of),
                f4 * (nf * df + of * df + of + df * rf + rf * of + nf * of + nf * rf),
            );
            if backward {
                let (_, xa) = be.lora(&x, &w, Some(&b), &a, &bm, sc);
                let dy = rand_t(be, &mut r, &[n, o]);
                let ms = time(be, || {
                    drop(be.lora_backward(&x, &w, &a, &bm, &xa, &dy, sc, true))
                });
                s.push(
                    "lora",
                    "backward",
                    shape,
                    ms,
                    2.0 * nf * (of * df + of * rf + rf * df + df * rf + rf * of),
                    f4 * (2.0 * nf * df + nf * of + nf * rf + of * df + 2.0 * (df * rf + rf * of)),
                );
            }
        }

        // prefix: p [m, d] before x [B, L, d]: fwd 0 flops, bytes 4·(m·d + B·L·d + B·(m+L)·d);
        // bwd flops B·m·d (the batch sum of dp), bytes 4·(B·(m+L)·d + m·d + B·L·d).
        if want("prefix") {
            let m = sh.prefix;
            let (bf, mf, lf) = (samples as f64, m as f64, l as f64);
            let p = rand_t(be, &mut r, &[m, d]);
            let x = rand_t(be, &mut r, &[samples, l, d]);
            let shape = format!("{batch} m{m} [{samples}x{l}x{d}]");
            let bytes = f4 * (mf * df + bf * lf * df + bf * (mf + lf) * df);
            let ms = time(be, || drop(be.prefix_concat(&p, &x)));
            s.push("prefix", "forward", shape.clone(), ms, 0.0, bytes);
            if backward {
                let dy = rand_t(be, &mut r, &[samples, m + l, d]);
                let ms = time(be, || drop(be.prefix_concat_backward(&dy, m)));
                s.push("prefix", "backward", shape, ms, bf * mf * df, bytes);
            }
        }

        // embedding: obs [B, L, f]·w [d, f]ᵀ: fwd flops 2·n·f·d + 3·n·d,
        // bytes 4·(n·f + d·f + d + L·d + n + n·d); bwd (dw, db, dpos) flops 2·n·f·d + 3·n·d,
        // bytes 4·(n·f + n + n·d + d·f + d + L·d).
        if want("embedding") {
            let f = sh.limb_obs;
            let ffl = f as f64;
            let obs = rand_t(be, &mut r, &[samples, l, f]);
            let w = rand_t(be, &mut r, &[d, f]);
            let b = rand_t(be, &mut r, &[d]);
            let pos = rand_t(be, &mut r, &[l, d]);
            let mask: Vec<f32> = (0..n)
                .map(|i| if i % l >= l - (i / l) % 4 { 1.0 } else { 0.0 })
                .collect();
            let mask = be.upload(&mask, &[samples, l]);
            let sc = (d as f32).sqrt();
            let shape = format!("{batch} [{samples}x{l}x{f}]->{d}");
            let bytes = f4 * (nf * ffl + df * ffl + df + l as f64 * df + nf + nf * df);
            let ms = time(be, || drop(be.embed(&obs, &w, &b, &pos, &mask, sc)));
            s.push(
                "embedding",
                "forward",
                shape.clone(),
                ms,
                2.0 * nf * ffl * df + 3.0 * nf * df,
                bytes,
            );
            if backward {
                let dy = rand_t(be, &mut r, &[samples, l, d]);
                let ms = time(be, || drop(be.embed_backward(&obs, &mask, &dy, sc)));
                s.push(
                    "embedding",
                    "backward",
                    shape,
                    ms,
                    2.0 * nf * ffl * df + 3.0 * nf * df,
                    bytes,
                );
            }
        }

        // mlp d→ff→d: fwd flops 4·n·d·ff + n·ff (ReLU), bytes 4·(n·d + 2·ff·d + ff + d + n·ff + n·d);
        // bwd flops 8·n·d·ff + 3·n·ff, bytes 4·(2·n·d + n·ff + 2·ff·d + n·d + 2·ff·d + ff + d).
        if want("mlp") {
            let x = rand_t(be, &mut r, &[n, d]);
            let w1 = rand_t(be, &mut r, &[ff, d]);
            let b1 = rand_t(be, &mut r, &[ff]);
            let w2 = rand_t(be, &mut r, &[d, ff]);
            let b2 = rand_t(be, &mut r, &[d]);
            let shape = format!("{batch} [{n}x{d}] {d}-{ff}-{d}");
            let ms = time(be, || drop(be.mlp(&x, &w1, &b1, &w2, &b2)));
            s.push(
                "mlp",
                "forward",
                shape.clone(),
                ms,
                4.0 * nf * df * fff + nf * fff,
                f4 * (2.0 * nf * df + 2.0 * fff * df + fff + df + nf * fff),
            );
            if backward {
                let (_, h) = be.mlp(&x, &w1, &b1, &w2, &b2);
                let dy = rand_t(be, &mut r, &[n, d]);
                let ms = time(be, || drop(be.mlp_backward(&x, &w1, &w2, &h, &dy, true)));
                s.push(
                    "mlp",
                    "backward",
                    shape,
                    ms,
                    8.0 * nf * df * fff + 3.0 * nf * fff,
                    f4 * (3.0 * nf * df + nf * fff + 4.0 * fff * df + fff + df),
                );
            }
        }
    }

    // adam over the policy's parameters (per layer: in_proj, out_proj, two
    // FF linears, two layer norms; plus embedding and decoder), one step with
    // clipping: flops ≈ 14 per element + 2 (norm), bytes 4·7 per element
    // (param, grad, m, v read; param, m, v written).
    if want("adam") {
        let (d, ff) = (sh.d, sh.ff);
        let mut shapes: Vec<Vec<usize>> = Vec::new();
        for _ in 0..sh.layers {
            shapes.extend([
                vec![3 * d, d],
                vec![3 * d],
                vec![d, d],
                vec![d],
                vec![ff, d],
                vec![ff],
                vec![d, ff],
                vec![d],
                vec![d],
                vec![d],
                vec![d],
                vec![d],
            ]);
        }
        shapes.extend([
            vec![d, sh.limb_obs],
            vec![d],
            vec![sh.limbs, d],
            vec![2, d],
            vec![2],
        ]);
        let total: usize = shapes.iter().map(|s| s.iter().product::<usize>()).sum();
        let mut params: Vec<(B::Tensor, B::Tensor, B::Tensor, B::Tensor)> = shapes
            .iter()
            .map(|sh| {
                (
                    rand_t(be, &mut r, sh),
                    rand_t(be, &mut r, sh),
                    be.zeros(sh),
                    be.zeros(sh),
                )
            })
            .collect();
        let cfg = AdamConfig::default();
        let mut step = 0u32;
        let ms = time(be, || {
            step += 1;
            let mut slots: Vec<AdamSlot<'_, B::Tensor>> = params
                .iter_mut()
                .map(|(p, g, m, v)| AdamSlot {
                    param: p,
                    grad: g,
                    m,
                    v,
                })
                .collect();
            drop(be.adam_step(&mut slots, step, &cfg));
        });
        let tf = total as f64;
        s.push(
            "adam",
            "forward",
            format!("{} tensors, {total} params", shapes.len()),
            ms,
            16.0 * tf,
            f4 * 7.0 * tf,
        );
    }
    s.rows
}

pub fn run(a: &BenchKernelsArgs) -> Result<()> {
    let resolved = select::resolve(a.device)?;
    let info = resolved.describe();
    let sh = if a.quick {
        Shapes::quick()
    } else {
        Shapes::paper()
    };
    eprintln!(
        "bench kernels on {} [{} / {}], {sh:?}",
        info.name, info.backend, info.kind
    );
    let progress = |r: &Row| {
        eprintln!(
            "  {:<10} {:<8} {:<40} {:>10.3} ms {:>9.2} GFLOPS {:>8.2} GB/s",
            r.kernel, r.pass, r.shape, r.ms, r.gflops, r.gbps
        )
    };
    let rows = match resolved {
        Resolved::Cpu => bench_all(&CpuBackend::new(), &sh, &a.kernels, &progress),
        Resolved::Wgpu(adapter) => {
            let be = GpuBackend::new(adapter)?;
            if !be.rt.has_timestamps() {
                eprintln!("  (no timestamp queries: wall time around a full sync)");
            }
            bench_all(&be, &sh, &a.kernels, &progress)
        }
    };
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&Report {
                device: info,
                kernels: rows
            })?
        );
    } else {
        println!("device: {} [{} / {}]", info.name, info.backend, info.kind);
        println!(
            "{:<10} {:<8} {:<40} {:>10} {:>9} {:>8}",
            "kernel", "pass", "shape", "ms", "GFLOPS", "GB/s"
        );
        for r in &rows {
            println!(
                "{:<10} {:<8} {:<40} {:>10.3} {:>9.2} {:>8.2}",
                r.kernel, r.pass, r.shape, r.ms, r.gflops, r.gbps
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> Shapes {
        Shapes {
            samples: 3,
            rollout: 2,
            limbs: 12,
            d: 8,
            ff: 16,
            heads: 2,
            prefix: 3,
            limb_obs: 52,
            layers: 1,
        }
    }

    #[test]
    fn every_kernel_is_reported_unless_filtered() {
        let be = CpuBackend::new();
        let all = bench_all(&be, &tiny(), &[], &|_| {});
        for k in KERNELS {
            assert!(all.iter().any(|r| r.kernel == k), "no {k} row");
        }
        let only = ["lora".to_string(), "adam".to_string()];
        let some = bench_all(&be, &tiny(), &only, &|_| {});
        assert!(some.iter().all(|r| only.iter().any(|o| o == r.kernel)));
        assert!(some.iter().any(|r| r.kernel == "lora") && some.iter().any(|r| r.kernel == "adam"));
        assert!(some.iter().all(|r| r.ms > 0.0 && r.ms.is_finite()));
    }
}
