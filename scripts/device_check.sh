#!/usr/bin/env bash
# The GPU checks, in one call on the lent device machine (prepare with
# scripts/device_pack.sh here; carry .devbin and .gl):
#   device tool: run  command="bash scripts/device_check.sh"  carry=[".devbin", ".gl"]
# Writes to $OUT: gpu.txt (card and clocks), info.json (adapters),
# tests.txt (every WGSL kernel against the CPU reference, and determinism, on
# the GPU), bench_gpu.json (`bench kernels --device gpu`), bench_gpu_tile128.json
# (the products again with MORPHADAPT_GPU_MATMUL=tile128), torch_cuda.json
# (PyTorch's fp32 GEMM at the same product and the card's fp32 peak).
# DEVICE=software runs the same steps on lavapipe, to try the script here.
set -uo pipefail
cd "$(dirname "$0")/.."
out=${OUT:-/tmp/device_check}
mkdir -p "$out"
device=${DEVICE:-gpu}
if [ "$device" = gpu ]; then
  for f in .gl/*.deb; do dpkg -x "$f" /; done
  ldconfig
  icd=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
  [ -f "$icd" ] && export VK_DRIVER_FILES=$icd
  export MORPHADAPT_TEST_ADAPTER=gpu
  nvidia-smi --query-gpu=name,clocks.sm,clocks.max.sm,driver_version --format=csv | tee "$out/gpu.txt"
fi
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp}
step() { echo "== $* ($(date +%T))"; }
step info
.devbin/morphadapt info --json | tee "$out/info.json"
step kernel tests
{ .devbin/wgsl_vs_reference; .devbin/determinism; } 2>&1 | tee "$out/tests.txt" | grep -E "^test |test result|panicked"
step bench kernels
# The table for people goes to stderr (the call's output), the JSON to $OUT.
.devbin/morphadapt bench kernels --device "$device" --json >"$out/bench_gpu.json"
if [ "$device" = gpu ]; then
  step bench matmul and mlp with 128x128 tiles
  MORPHADAPT_GPU_MATMUL=tile128 .devbin/morphadapt bench kernels --device gpu \
    --kernel matmul --kernel mlp --kernel lora --json >"$out/bench_gpu_tile128.json"
fi
if [ "$device" = gpu ]; then
  step torch cuda
  python3 scripts/bench_torch_cuda.py | tee "$out/torch_cuda.json"
fi
step done
