#!/usr/bin/env bash
# Stops the one-node Slurm that scripts/slurm-up.sh started: cancels every job
# (so no slurmstepd outlives its slurmd), then stops slurmd, slurmctld and
# munged. Idempotent.
set -euo pipefail

RUN=/run/slurm

say() { echo "slurm-down: $*" >&2; }

if [ "$(id -u)" != 0 ]; then
  say "must run as root"
  exit 1
fi

stop() {
  local name=$1 pidfile=$RUN/$1.pid pid
  [ -f "$pidfile" ] || return 0
  pid=$(cat "$pidfile")
  if kill -0 "$pid" 2>/dev/null; then
    say "stopping $name ($pid)"
    kill -TERM "$pid"
    for _ in $(seq 100); do
      kill -0 "$pid" 2>/dev/null || break
      sleep 0.1
    done
    if kill -0 "$pid" 2>/dev/null; then
      say "$name ($pid) ignored SIGTERM for 10 s: SIGKILL"
      kill -KILL "$pid" 2>/dev/null || true
    fi
  fi
  rm -f "$pidfile"
}

if [ -f $RUN/slurmctld.pid ] && kill -0 "$(cat $RUN/slurmctld.pid)" 2>/dev/null \
   && squeue -h -o %i 2>/dev/null | grep -q .; then
  say "cancelling every job"
  scancel --full --quiet $(squeue -h -o %A | sort -u) 2>/dev/null || true
  for _ in $(seq 100); do
    squeue -h -o %i 2>/dev/null | grep -q . || break
    sleep 0.2
  done
fi

stop slurmd
stop slurmctld
RUN=/run/munge stop munged
