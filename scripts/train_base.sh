#!/usr/bin/env bash
# Trains one shipped base, or resumes its run, and exports it:
#   scripts/train_base.sh SEED [NAME]          (configs/bases/NAME.toml, default flat)
# from the repository root, with ../shared beside it (SHARED=DIR to move it)
# and the release binary (BIN=PATH to pick another).
#
# The run lives in assets/bases/TASK-sSEED/run/ and is committed while it
# trains (its last iteration checkpoint only, run.keep_checkpoints = 1), so
# that a later call with the same arguments resumes it bit for bit on
# another machine. When the run is final the script writes, beside it:
#   base.safetensors   the run's final checkpoint (weights, observation
#                      statistics, config and robot list in its metadata;
#                      the robots relative to run/, which eval finds beside it)
#   base.json          what made it and how it scores: the command, machine,
#                      env steps, wall time, last training return, and the
#                      final point of its scaling curve (scripts/scaling_eval.sh,
#                      docs/results/scaling/NAME-sSEED.json): the mean over
#                      its training robots (4 sampled episodes each) and the
#                      zero-shot return on the near and far test sets (16
#                      sampled episodes each, eval seed 0)
# and removes run/checkpoints (the base is the final one; the curve's
# snapshots are in its JSON); run/config.toml
# is the config it was trained with. RAYON_NUM_THREADS sets the threads
# (the committed bases: 1 each, two trained side by side).
set -euo pipefail
seed=${1:?usage: scripts/train_base.sh SEED [NAME]}
name=${2:-flat}
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
B=${BIN:-target/release/morphadapt}
shared=${SHARED:-../shared}
config=configs/bases/$name.toml
dir=assets/bases/$name-s$seed
run=$dir/run
[[ -x $B ]] || cargo build --release
[[ -f $config ]] || { echo "train_base.sh: $config: no such config" >&2; exit 1; }

cmd="morphadapt pretrain --config $config --seed $seed --robots ../shared/unimal/train --out $run --device cpu"
if [[ ! -f $run/checkpoints/final.safetensors && ! -f $dir/base.safetensors ]]; then
  if [[ -f $run/config.toml ]]; then
    $B pretrain --out "$run" --resume --device cpu
  else
    mkdir -p "$dir"
    $B pretrain --config "$config" --seed "$seed" --robots "$shared/unimal/train" --out "$run" --device cpu
  fi
fi
[[ -f $dir/base.safetensors ]] && { echo "$dir: exported already"; exit 0; }

# the final point of the scaling curve: training robots, near and far
curve=docs/results/scaling/$name-s$seed.json
scripts/scaling_eval.sh "$run" "$name-s$seed"
cp "$run/checkpoints/final.safetensors" "$dir/base.safetensors.tmp"
cpu="$(lscpu | sed -n 's/^Model name: *//p' | head -1), $(grep -q avx512f /proc/cpuinfo && echo AVX-512 || echo AVX2 only), $(nproc) vCPUs"
python3 - "$dir" "$run" "$config" "$cmd" "$curve" "$cpu" "${RAYON_NUM_THREADS:-all}" <<'EOF'
import json, os, sys
d, run, config, cmd, curve, cpu, threads = sys.argv[1:]
rows = [json.loads(l) for l in open(os.path.join(run, "metrics.jsonl"))]
c = json.load(open(curve))
final = next(p for p in c["points"] if p["checkpoint"] == "final.safetensors")
last = rows[-10:]
meta = {
    "config": "run/config.toml",
    "config_source": config,
    "command": cmd,
    "machine": cpu,
    "threads": threads,
    "env_steps": rows[-1]["env_steps"],
    "iterations": rows[-1]["iteration"],
    "wall_s": rows[-1]["wall_s"],
    "train_return_last10": sum(r["mean_return"] or 0 for r in last) / len(last),
    "train_ep_len_last10": sum(r["mean_ep_len"] or 0 for r in last) / len(last),
    "scaling_curve": os.path.relpath(curve, d),
    "train": dict(final["train"], eval=c["protocol"]["train"]),
    "zero_shot": {
        "near": dict(final["near"], eval=c["protocol"]["near"]),
        "far": dict(final["far"], eval=c["protocol"]["far"]),
    },
}
with open(os.path.join(d, "base.json.tmp"), "w") as f:
    json.dump(meta, f, indent=2)
    f.write("\n")
EOF
mv "$dir/base.json.tmp" "$dir/base.json"
mv "$dir/base.safetensors.tmp" "$dir/base.safetensors"
rm -rf "$run/checkpoints"
python3 -c "import json; m = json.load(open('$dir/base.json')); print('$dir: training robots', round(m['train']['mean_return'], 1), '| zero-shot near', round(m['zero_shot']['near']['mean_return'], 1), '| far', round(m['zero_shot']['far']['mean_return'], 1))"
