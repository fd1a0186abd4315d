#!/usr/bin/env bash
# How long `pretrain` at the quick config takes from SIGTERM to its exit
# (the stop iteration's checkpoint written): the signal is sent a fraction F
# of iteration 2's length into iteration 3, for each F given.
# Usage: [MORPHADAPT=target/release/morphadapt] scripts/sigterm_latency.sh [F...]
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${MORPHADAPT:-target/release/morphadapt}
[ -x "$bin" ] || { echo "sigterm_latency: $bin not found (cargo build --release)" >&2; exit 1; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$bin" morph generate --count 3 --seed 11 --out "$work/robots" >/dev/null
for f in "${@:-0.02 0.5 0.9}"; do
  for frac in $f; do
    rm -rf "$work/run"
    "$bin" pretrain --config configs/quick/flat.toml --robots "$work/robots" --out "$work/run" \
      --device cpu --iterations 6 >/dev/null 2>"$work/err" &
    pid=$!
    while [ "$(cat "$work/run/metrics.jsonl" 2>/dev/null | wc -l)" -lt 2 ]; do sleep 0.01; done
    it=$(python3 -c 'import json,sys; r=[json.loads(l) for l in open(sys.argv[1])]; print(r[1]["wall_s"]-r[0]["wall_s"])' "$work/run/metrics.jsonl")
    sleep "$(python3 -c "print($it * $frac)")"
    t0=$(date +%s.%N)
    kill -TERM "$pid"
    rc=0; wait "$pid" || rc=$?
    t1=$(date +%s.%N)
    printf 'F=%s iteration 2: %.2f s, exit %s after %.2f s, stopped after iteration %s\n' \
      "$frac" "$it" "$rc" "$(python3 -c "print($t1 - $t0)")" "$(wc -l < "$work/run/metrics.jsonl")"
  done
done
