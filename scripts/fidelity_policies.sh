#!/usr/bin/env bash
# The policies of the fidelity benchmark (scripts/fidelity_mujoco.py): the
# quick config (configs/quick/flat.toml) trained on the first 3 UNIMAL
# training robots and on the first 3 held-out robots, seeds 1 and 2 each
# (or $SEEDS), runs under OUT: train-s1, train-s2, holdout-s1, holdout-s2.
# Arguments after OUT go to every `pretrain` (e.g. --physics fast, or
# --physics-set substeps=2). A finished run is kept; an interrupted one is
# resumed. Training is deterministic for a given machine, device and
# thread count, so the same command gives the same policies.
#
#   BIN=target/release/morphadapt scripts/fidelity_policies.sh OUT [--physics fast]
#   STEPS=600000 ...   shorter runs (the config's 1.2M env steps otherwise)
#   SEEDS="1 2 3 4" ...  more policies per split (seeds 1 and 2 otherwise)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:?usage: fidelity_policies.sh OUT [pretrain physics flags...]}
shift
bin=${BIN:-target/release/morphadapt}
shared=${SHARED:-../shared/unimal}
extra=()
if [[ -n "${STEPS:-}" ]]; then
  # quick config: 8 envs x 256 steps per iteration
  extra+=(--iterations $(( STEPS / 2048 )))
fi
mkdir -p "$out"
for split in train holdout; do
  for seed in ${SEEDS:-1 2}; do
    run="$out/$split-s$seed"
    if [[ -f "$run/checkpoints/final.safetensors" ]]; then
      echo "$run: done" >&2
    elif [[ -d "$run" ]]; then
      "$bin" pretrain --out "$run" --resume --device cpu
    else
      "$bin" pretrain --config configs/quick/flat.toml --robots "$shared/$split" \
        --seed "$seed" --out "$run" --device cpu "${extra[@]}" "$@"
    fi
  done
done
