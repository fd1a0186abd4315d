#!/usr/bin/env python3
"""PyTorch's CUDA fp32 GEMM at the kernel target's product, and the card's fp32
peak, as the yardstick for `bench kernels --device gpu` (run on a GPU machine).

Prints one JSON object: {"device", "sms", "max_sm_clock_mhz", "fp32_peak_gflops",
"kernels": [{"kernel", "pass", "shape", "ms", "gflops"}]}. TF32 is off, so the
product is true fp32 like ours. Peak = SMs x 128 fp32 lanes x 2 x max SM clock
(128 lanes per SM on Ampere and Hopper).

    python3 scripts/bench_torch_cuda.py [--repeats 20]
"""
import argparse
import json
import subprocess

import torch
import torch.nn.functional as F


def timeit(fn, repeats):
    for _ in range(3):
        fn()
    start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
    times = []
    for _ in range(repeats):
        start.record()
        fn()
        end.record()
        torch.cuda.synchronize()
        times.append(start.elapsed_time(end))
    times.sort()
    return times[len(times) // 2]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()
    torch.backends.cuda.matmul.allow_tf32 = False
    torch.backends.cudnn.allow_tf32 = False
    props = torch.cuda.get_device_properties(0)
    clock = float(subprocess.run(
        ["nvidia-smi", "--query-gpu=clocks.max.sm", "--format=csv,noheader,nounits"],
        capture_output=True, text=True, check=True).stdout.split()[0])
    peak = props.multi_processor_count * 128 * 2 * clock / 1e3
    n, d, ff = 61440, 128, 1024
    x = torch.randn(n, d, device="cuda")
    w = torch.randn(ff, d, device="cuda")
    b = torch.randn(ff, device="cuda")
    dy = torch.randn(n, ff, device="cuda")
    fl = 2.0 * n * d * ff
    out = []
    for pas, fn, flops in [
        ("forward", lambda: F.linear(x, w, b), fl),
        ("backward", lambda: (dy @ w, dy.t() @ x, dy.sum(0)), 2 * fl),
    ]:
        ms = timeit(fn, args.repeats)
        out.append({"kernel": "matmul", "pass": pas, "shape": [n, d, ff], "ms": round(ms, 4),
                    "gflops": round(flops / (ms * 1e6), 1)})
    print(json.dumps({"device": props.name, "sms": props.multi_processor_count,
                      "max_sm_clock_mhz": clock, "fp32_peak_gflops": round(peak, 1),
                      "kernels": out}))


if __name__ == "__main__":
    main()
