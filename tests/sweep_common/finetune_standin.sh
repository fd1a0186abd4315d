#!/usr/bin/env bash
# A stand-in for `morphadapt finetune` in the sweep tests: takes the same
# arguments and writes the files of the finetune contract (config.toml,
# metrics.jsonl, checkpoints/, peft.json, eval.json last) with values that
# follow from the robot file, seed, method and steps, so that two runs of one
# plan give the same results. Four "iterations"; on SIGTERM/SIGINT it saves
# its checkpoint and exits 143/130; --resume continues from the checkpoint.
#
# Test controls (environment):
#   STANDIN_ITER_SLEEP   seconds per iteration (default 0)
#   STANDIN_FAIL_ROBOT   fail ("error: ...", exit 1) when the robot path
#                        contains this string
# Every invocation appends its arguments and RAYON_NUM_THREADS to
# RUN/argv.log.
set -u
[ "${1:-}" = finetune ] || { echo "error: stand-in called without 'finetune'" >&2; exit 2; }
shift
base= robot= task= method= out= steps= seed= episodes=32 det=false resume=false
while [ $# -gt 0 ]; do
  case $1 in
    --base) base=$2; shift ;;
    --robot) robot=$2; shift ;;
    --task) task=$2; shift ;;
    --method) method=$2; shift ;;
    --out) out=$2; shift ;;
    --steps) steps=$2; shift ;;
    --seed) seed=$2; shift ;;
    --eval-episodes) episodes=$2; shift ;;
    --eval-deterministic) det=true ;;
    --resume) resume=true ;;
    --rslora|--prefix-per-layer) ;;
    --config|--layers|--embedding|--lora-targets|--rank|--alpha|--lora-init-std|--adapter-kind|--adapter-hidden|--prefix-tokens|--prefix-layer|--prefix-init|--critic|--checkpoint-every|--device) shift ;;
    *) echo "error: unexpected argument '$1'" >&2; exit 2 ;;
  esac
  shift
done
for v in base robot task method out steps seed; do
  [ -n "${!v}" ] || { echo "error: missing --$v" >&2; exit 2; }
done
[ -f "$base" ] || { echo "error: base checkpoint $base: no such file" >&2; exit 1; }
[ -f "$robot" ] || { echo "error: robot file $robot: no such file" >&2; exit 1; }
if [ "$resume" = false ] && [ -d "$out" ] && [ -n "$(ls -A "$out")" ]; then
  echo "error: $out is not empty (use --resume)" >&2; exit 1
fi
if [ "$resume" = true ] && [ ! -f "$out/config.toml" ]; then
  echo "error: --resume: $out/config.toml does not exist" >&2; exit 1
fi
if [ "$resume" = true ] && [ ! -f "$out/checkpoints/state" ]; then
  echo "error: --resume: $out/checkpoints has no checkpoint" >&2; exit 1
fi
mkdir -p "$out/checkpoints"
printf 'resume=%s threads=%s method=%s seed=%s steps=%s\n' "$resume" "${RAYON_NUM_THREADS:-unset}" "$method" "$seed" "$steps" >>"$out/argv.log"
if [ -n "${STANDIN_FAIL_ROBOT:-}" ] && [[ $robot == *"$STANDIN_FAIL_ROBOT"* ]]; then
  echo "training on $robot" >&2
  echo "error: stand-in failure for $(basename "$robot")" >&2
  exit 1
fi

atomic() { cat >"$1.tmp$$" && mv "$1.tmp$$" "$1"; }
[ -f "$out/config.toml" ] || printf 'method = "%s"\nseed = %s\n' "$method" "$seed" | atomic "$out/config.toml"

sig=0
trap 'sig=15' TERM
trap 'sig=2' INT
h=$(cksum <"$robot" | cut -d' ' -f1)
ret() { echo "$(( (h % 97) + seed * 10 + $1 )).25"; }
iters=4
it=$(cat "$out/checkpoints/state" 2>/dev/null || echo 0)
rows() {
  local i
  for ((i = 1; i <= $1; i++)); do
    if [ "$i" = 1 ]; then r=null; else r=$(ret "$i"); fi
    printf '{"iteration":%d,"env_steps":%d,"mean_return":%s,"wall_s":0.0}\n' "$i" $((i * steps / iters)) "$r"
  done
}
[ "$method" = zero-shot ] && it=$iters
while [ "$it" -lt "$iters" ]; do
  if [ "$sig" != 0 ]; then
    echo "stand-in: signal $sig at iteration $it: checkpoint saved" >&2
    exit $((128 + sig))
  fi
  sleep "${STANDIN_ITER_SLEEP:-0}" &
  wait $!
  if [ "$sig" != 0 ]; then
    echo "stand-in: signal $sig during iteration $((it + 1)): back to the checkpoint of iteration $it" >&2
    exit $((128 + sig))
  fi
  it=$((it + 1))
  rows "$it" | atomic "$out/metrics.jsonl"
  echo "$it" | atomic "$out/checkpoints/state"
done
if [ "$method" = zero-shot ]; then trainable=0; else trainable=$((1000 + ${#method})); fi
printf '{"method":"%s","options":{},"trainable_params":%d,"base_params":100000,"trainable_ratio":%s,"base":"%s","base_sha256":"0"}\n' \
  "$method" "$trainable" "$(awk -v t=$trainable 'BEGIN{printf "%.6f", t/100000}')" "$base" | atomic "$out/peft.json"
printf '{"return_mean":%s,"return_std":1.5,"episodes":%d,"deterministic":%s,"env_steps":%d,"device":"stand-in"}\n' \
  "$(ret 100)" "$episodes" "$det" "$steps" | atomic "$out/eval.json"
