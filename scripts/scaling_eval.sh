#!/usr/bin/env bash
# The bases' scaling curve: evaluates the snapshots a base run keeps
# (run.keep_every; iter_NNNNNN.safetensors, then final) on three sets and
# adds one point per snapshot to docs/results/scaling/NAME.json:
#   train  the mean return over the run's own training robots
#          (4 sampled episodes each, eval seed 0)
#   near   zero-shot on the near test set (`morph testset --near
#          ../shared/unimal/mutate --train ../shared/unimal/train --seed 0`;
#          16 sampled episodes each, eval seed 0)
#   far    zero-shot on the far test set (`morph testset --holdout
#          ../shared/unimal/holdout --seed 0`; 16 sampled episodes each)
#   scripts/scaling_eval.sh RUN NAME [--watch]
# from the repository root, with ../shared beside it (SHARED=DIR to move
# it) and the release binary (BIN=PATH). A snapshot already in NAME.json is
# skipped, so re-running adds only new ones; --watch keeps looking for new
# snapshots every 5 minutes until the run has its final checkpoint.
# RAYON_NUM_THREADS sets the eval's threads (default 1).
set -euo pipefail
run=${1:?usage: scripts/scaling_eval.sh RUN NAME [--watch]}
name=${2:?usage: scripts/scaling_eval.sh RUN NAME [--watch]}
watch=${3:-}
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
B=${BIN:-target/release/morphadapt}
shared=${SHARED:-../shared}
export RAYON_NUM_THREADS=${RAYON_NUM_THREADS:-1}
out=docs/results/scaling/$name.json
mkdir -p docs/results/scaling
near=runs/testset-near
far=runs/testset-far
[[ -f $near/testset.json ]] || $B morph testset --near "$shared/unimal/mutate" --train "$shared/unimal/train" --seed 0 --out "$near" >/dev/null
[[ -f $far/testset.json ]] || $B morph testset --holdout "$shared/unimal/holdout" --seed 0 --out "$far" >/dev/null

# prints the snapshots not yet in $out, by iteration (final last)
pending() {
  python3 - "$run" "$out" <<'PY'
import json, os, re, sys, tomllib
run, out = sys.argv[1:]
every = tomllib.load(open(os.path.join(run, "config.toml"), "rb"))["run"].get("keep_every")
done = set()
if os.path.exists(out):
    done = {p["checkpoint"] for p in json.load(open(out))["points"]}
ck = os.path.join(run, "checkpoints")
names = sorted(os.listdir(ck)) if os.path.isdir(ck) else []
snaps = [n for n in names if (m := re.fullmatch(r"iter_(\d+)\.safetensors", n))
         and every and int(m.group(1)) % every == 0]
if "final.safetensors" in names:
    snaps.append("final.safetensors")
for n in snaps:
    if n not in done:
        print(n)
PY
}

evaluate() {
  local ck=$run/checkpoints/$1 tmp
  tmp=$(mktemp -d)
  $B eval --checkpoint "$ck" --episodes 4 --sampled --seed 0 --device cpu --json >"$tmp/train.json"
  $B eval --checkpoint "$ck" --robots "$near/xml" --episodes 16 --sampled --seed 0 --device cpu --json >"$tmp/near.json"
  $B eval --checkpoint "$ck" --robots "$far/xml" --episodes 16 --sampled --seed 0 --device cpu --json >"$tmp/far.json"
  python3 - "$run" "$out" "$1" "$tmp" "$name" <<'PY'
import json, os, re, sys
run, out, snap, tmp, name = sys.argv[1:]
rows = [json.loads(l) for l in open(os.path.join(run, "metrics.jsonl"))]
if snap == "final.safetensors":
    it = rows[-1]["iteration"]
else:
    it = int(re.fullmatch(r"iter_(\d+)\.safetensors", snap).group(1))
row = next(r for r in rows if r["iteration"] == it)
def fig(k):
    e = json.load(open(os.path.join(tmp, k + ".json")))
    return {"mean_return": e["mean_return"],
            "per_robot": {r["robot"]: round(r["mean_return"], 2) for r in e["robots"]}}
doc = {"name": name, "run": run, "protocol": {
    "train": "the run's own robots, 4 sampled episodes each, eval seed 0",
    "near": "runs/testset-near (morph testset --near ../shared/unimal/mutate --train ../shared/unimal/train --seed 0), 16 sampled episodes each, eval seed 0",
    "far": "runs/testset-far (morph testset --holdout ../shared/unimal/holdout --seed 0), 16 sampled episodes each, eval seed 0"},
    "points": []}
if os.path.exists(out):
    doc = json.load(open(out))
doc["points"].append({"checkpoint": snap, "iteration": it, "env_steps": row["env_steps"],
                      "wall_s": row["wall_s"], "train": fig("train"), "near": fig("near"),
                      "far": fig("far")})
doc["points"].sort(key=lambda p: p["env_steps"])
with open(out + ".tmp", "w") as f:
    json.dump(doc, f, indent=1)
    f.write("\n")
os.replace(out + ".tmp", out)
p = doc["points"][-1]
print(f"{name} {snap}: {p['env_steps']/1e6:.1f}M env steps: train {p['train']['mean_return']:.1f}, "
      f"near {p['near']['mean_return']:.1f}, far {p['far']['mean_return']:.1f}")
PY
  rm -rf "$tmp"
}

while :; do
  for s in $(pending); do evaluate "$s"; done
  [[ $watch == --watch && ! -f $run/checkpoints/final.safetensors ]] || break
  sleep 300
done
