#!/usr/bin/env bash
# Thread scaling of `bench env`, next to the machine's own ceiling.
#
# Per round, back to back: 1 thread; 2 threads; two independent 1-thread
# processes at once. The last is what two busy vCPUs of this machine give
# to work that shares nothing (turbo, host contention and neighbours
# included), so "threads ÷ ceiling" is what our threading loses.
# Usage: [STEPS=3000] scripts/bench_threads.sh [ROBOTS_DIR] [ROUNDS]
set -euo pipefail
robots=${1:-../shared/unimal/train}
rounds=${2:-3}
bin=${MORPHADAPT:-target/release/morphadapt}
[ -x "$bin" ] || { echo "bench_threads: $bin not found (cargo build --release)" >&2; exit 1; }
run() { "$bin" bench env --robots "$robots" --limit 20 --envs-per-robot 2 --steps "${STEPS:-3000}" --json --threads "$1" 2>/dev/null |
  python3 -c 'import json,sys; print(json.loads(sys.stdin.read().strip().splitlines()[-1])["env_steps_per_s"])'; }
printf "%-6s %10s %10s %10s %8s %8s\n" round 1thread 2threads 2procs speedup ceiling
for r in $(seq "$rounds"); do
  one=$(run 1)
  two=$(run 2)
  a=$(mktemp); b=$(mktemp)
  run 1 >"$a" & run 1 >"$b"; wait
  procs=$(python3 -c "print(float(open('$a').read())+float(open('$b').read()))")
  rm -f "$a" "$b"
  python3 -c "o,t,p=$one,$two,$procs; print(f'{$r:<6d} {o:10.0f} {t:10.0f} {p:10.0f} {t/o:8.2f} {p/o:8.2f}')"
done
