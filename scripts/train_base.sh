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
#                      statistics, config and robot list in its metadata)
#   base.json          what made it and how it scores: the command, env
#                      steps, wall time, last training return, and the
#                      zero-shot return on the six test robots
#                      (`morph testset` of ../shared/unimal/holdout, seed 0;
#                      16 sampled episodes each, eval seed 0)
# and removes run/checkpoints (the base is the final one); run/config.toml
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

testset=runs/testset
[[ -f $testset/testset.json ]] || $B morph testset --holdout "$shared/unimal/holdout" --out "$testset"
$B eval --checkpoint "$run/checkpoints/final.safetensors" --robots "$testset/xml" \
  --episodes 16 --sampled --seed 0 --device cpu --json > "$dir/zero-shot.json.tmp"
cp "$run/checkpoints/final.safetensors" "$dir/base.safetensors.tmp"
python3 - "$dir" "$run" "$config" "$cmd" <<'EOF'
import json, os, sys
d, run, config, cmd = sys.argv[1:]
rows = [json.loads(l) for l in open(os.path.join(run, "metrics.jsonl"))]
zs = json.load(open(os.path.join(d, "zero-shot.json.tmp")))
last = rows[-10:]
meta = {
    "config": "run/config.toml",
    "config_source": config,
    "command": cmd,
    "env_steps": rows[-1]["env_steps"],
    "iterations": rows[-1]["iteration"],
    "wall_s": rows[-1]["wall_s"],
    "train_return_last10": sum(r["mean_return"] or 0 for r in last) / len(last),
    "train_ep_len_last10": sum(r["mean_ep_len"] or 0 for r in last) / len(last),
    "zero_shot": {
        "robots": "morphadapt morph testset --holdout ../shared/unimal/holdout --out runs/testset",
        "eval": "morphadapt eval --checkpoint base.safetensors --robots runs/testset/xml --episodes 16 --sampled --seed 0",
        "per_robot": {r["robot"]: r["mean_return"] for r in zs["robots"]},
        "mean_return": zs["mean_return"],
    },
}
with open(os.path.join(d, "base.json.tmp"), "w") as f:
    json.dump(meta, f, indent=2)
    f.write("\n")
EOF
mv "$dir/base.json.tmp" "$dir/base.json"
rm "$dir/zero-shot.json.tmp"
mv "$dir/base.safetensors.tmp" "$dir/base.safetensors"
rm -rf "$run/checkpoints"
echo "$dir: zero-shot mean return $(python3 -c "import json;print(round(json.load(open('$dir/base.json'))['zero_shot']['mean_return'],1))")"
