#!/usr/bin/env python3
"""Times PyTorch's CPU kernels at the paper's shapes, as the yardstick for the
`cpu` device (`morphadapt bench kernels --device cpu`).

Prints one JSON object: {"device": {...}, "threads": T, "kernels": [{"kernel",
"pass", "shape", "ms", "gflops"}]}, ms the median of the timed repeats.

    python3 scripts/bench_torch_kernels.py [--threads 2] [--repeats 5] [--quick]

--quick times only the linear forward/backward (the GEMM target shape).
The shapes: the update minibatch of 5120 samples x 12 limb tokens = 61440
rows, d 128, FF 1024, 2 heads, LoRA rank 8..64, 50 prefix tokens.
"""
import argparse
import json
import math
import platform
import time

import torch
import torch.nn.functional as F


def timeit(fn, repeats, warmup=1):
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    times.sort()
    return 1e3 * times[len(times) // 2]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="only the linear forward/backward")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    out = []

    def record(kernel, pas, shape, ms, flops):
        out.append({
            "kernel": kernel,
            "pass": pas,
            "shape": shape,
            "ms": round(ms, 3),
            "gflops": round(flops / (ms * 1e6), 2),
        })

    n, d, ff, heads, samples, seq, prefix_m = 61440, 128, 1024, 2, 5120, 12, 50
    r = args.repeats
    with torch.no_grad():
        # linear (the GEMM target): [61440x128]·[1024x128]ᵀ + b.
        x = torch.randn(n, d)
        w = torch.randn(ff, d)
        b = torch.randn(ff)
        fl = 2.0 * n * d * ff
        record("matmul", "forward", [n, d, ff], timeit(lambda: F.linear(x, w, b), r), fl)
        dy = torch.randn(n, ff)

        def lin_bwd():
            dy @ w
            dy.t() @ x
            dy.sum(0)

        record("matmul", "backward", [n, d, ff], timeit(lin_bwd, r), 2 * fl)
        if args.quick:
            print(json.dumps({"device": device(), "threads": args.threads, "kernels": out}))
            return

        # layernorm over d.
        xl = torch.randn(n, d)
        g = torch.randn(d)
        bb = torch.randn(d)
        record("layernorm", "forward", [n, d], timeit(lambda: F.layer_norm(xl, (d,), g, bb, 1e-5), r), 8.0 * n * d)

        # MLP 128 -> 1024 -> 128.
        w1, b1 = torch.randn(ff, d), torch.randn(ff)
        w2, b2 = torch.randn(d, ff), torch.randn(d)
        record("mlp", "forward", [n, d, ff],
               timeit(lambda: F.linear(F.relu(F.linear(x, w1, b1)), w2, b2), r), 4.0 * n * d * ff)

        # LoRA rank r on the d -> d projection (W frozen).
        wd, bd = torch.randn(d, d), torch.randn(d)
        for rank in (8, 16, 32, 64):
            a = torch.randn(d, rank)
            bm = torch.randn(rank, d)
            record("lora", "forward", [n, d, d, rank],
                   timeit(lambda: F.linear(x, wd, bd) + 0.5 * ((x @ a) @ bm), r),
                   2.0 * n * d * d + 4.0 * n * d * rank)

        # limb embedding (f = 52 features per limb, as Metamorph's proprioception + context).
        f = 52
        obs = torch.randn(samples, seq, f)
        we, be_ = torch.randn(d, f), torch.randn(d)
        pos = torch.randn(seq, d)
        mask = (torch.rand(samples, seq) < 0.3).float()
        record("embedding", "forward", [samples, seq, f, d],
               timeit(lambda: ((F.linear(obs, we, be_) * math.sqrt(d) + pos) * (1 - mask)[..., None]), r),
               2.0 * samples * seq * f * d)

        # prefix concat of 50 tokens.
        p = torch.randn(prefix_m, d)
        xt = torch.randn(samples, seq, d)
        record("prefix", "forward", [samples, prefix_m, seq, d],
               timeit(lambda: torch.cat([p.expand(samples, -1, -1), xt], 1), r), 0.0)

    # attention core (forward and backward through autograd), S = 12 and 12 + 50.
    for s in (seq, seq + prefix_m):
        bsz = samples if s == seq else 1024
        dh = d // heads
        qkv = torch.randn(bsz, s, 3 * d, requires_grad=True)
        kmask = torch.zeros(bsz, s, dtype=torch.bool)
        kmask[:, s - 3:] = True

        def attn():
            q, k, v = qkv.split(d, -1)
            q = q.view(bsz, s, heads, dh).transpose(1, 2)
            k = k.view(bsz, s, heads, dh).transpose(1, 2)
            v = v.view(bsz, s, heads, dh).transpose(1, 2)
            sc = (q @ k.transpose(-1, -2)) / math.sqrt(dh)
            sc = sc.masked_fill(kmask[:, None, None, :], float("-inf"))
            pr = sc.softmax(-1)
            return (pr @ v).transpose(1, 2).reshape(bsz, s, d)

        fl = 4.0 * bsz * heads * s * s * dh
        with torch.no_grad():
            record("attention", "forward", [bsz, s, d, heads], timeit(attn, r), fl)
        dctx = torch.randn(bsz, s, d)

        def attn_bwd():
            qkv.grad = None
            attn().backward(dctx)

        record("attention", "forward+backward", [bsz, s, d, heads], timeit(attn_bwd, r), 3 * fl)

    # Adam over a paper-size parameter count (~1.2M), torch's foreach implementation.
    params = [torch.randn(1024, 128, requires_grad=True) for _ in range(9)]
    for q in params:
        q.grad = torch.randn_like(q)
    opt = torch.optim.Adam(params, lr=3e-4, eps=1e-5)

    def adam():
        torch.nn.utils.clip_grad_norm_(params, 0.5)
        opt.step()

    numel = sum(q.numel() for q in params)
    record("adam", "step", [numel], timeit(adam, r), 0.0)
    print(json.dumps({"device": device(), "threads": args.threads, "kernels": out}))


def device():
    return {"name": platform.processor() or platform.machine(), "backend": "torch " + torch.__version__,
            "type": "cpu"}


if __name__ == "__main__":
    main()
