#!/usr/bin/env bash
# A one-node Slurm on this machine, for running and testing `morphadapt sweep
# slurm` job arrays: installs Debian's slurm-wlm and munge when missing,
# writes /etc/slurm/slurm.conf from this machine's CPUs and memory, starts
# munged, slurmctld and slurmd directly (no systemd, no cgroup delegation on
# these machines) and waits until the node is idle.
#
# Idempotent: when the daemons already run with the same slurm.conf it only
# waits for the node; a changed slurm.conf restarts them.
#
# Environment:
#   SLURM_CRED_EXPIRE  job credential lifetime in seconds (AuthInfo=cred_expire,
#                      default 120, Slurm's own). A requeued job waits this
#                      long (plus one second) before it can start again, so
#                      tests use a small value; Slurm refuses values under 5.
#   SLURM_PARTITION    partition name (default: debug)
set -euo pipefail

CONF_DIR=/etc/slurm
CONF=$CONF_DIR/slurm.conf
STATE=/var/spool/slurmctld
SPOOL=/var/spool/slurmd
LOGS=/var/log/slurm
RUN=/run/slurm
CRED_EXPIRE=${SLURM_CRED_EXPIRE:-120}
PARTITION=${SLURM_PARTITION:-debug}

say() { echo "slurm-up: $*" >&2; }

if [ "$(id -u)" != 0 ]; then
  say "must run as root (installs packages, writes $CONF, starts daemons)"
  exit 1
fi
case $CRED_EXPIRE in
  ''|*[!0-9]*) say "SLURM_CRED_EXPIRE must be a whole number of seconds, got '$CRED_EXPIRE'"; exit 1 ;;
esac
if [ "$CRED_EXPIRE" -lt 5 ]; then
  # slurmctld logs "AuthInfo=cred_expire=N invalid" and falls back to 120
  say "SLURM_CRED_EXPIRE must be at least 5 (Slurm ignores smaller values), got $CRED_EXPIRE"
  exit 1
fi

if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null \
   || ! command -v sbatch >/dev/null || ! command -v munged >/dev/null; then
  say "installing slurm-wlm and munge"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends slurm-wlm munge >/dev/null
fi

# --- slurm.conf ----------------------------------------------------------------
NODE=$(hostname -s)
CPUS=$(nproc)
# slurmd refuses a node whose RealMemory exceeds what it measures: MemTotal
# in MiB, less 2% headroom.
MEM_MB=$(awk '/^MemTotal:/ { printf "%d", $2 / 1024 * 0.98 }' /proc/meminfo)

mkdir -p "$CONF_DIR" "$STATE" "$SPOOL" "$LOGS" "$RUN"
NEW=$(mktemp)
cat >"$NEW" <<EOF
# Written by morphadapt scripts/slurm-up.sh: one node, this machine.
ClusterName=local
SlurmctldHost=$NODE(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=cred_expire=$CRED_EXPIRE
StateSaveLocation=$STATE
SlurmdSpoolDir=$SPOOL
SlurmctldPidFile=$RUN/slurmctld.pid
SlurmdPidFile=$RUN/slurmd.pid
SlurmctldLogFile=$LOGS/slurmctld.log
SlurmdLogFile=$LOGS/slurmd.log
# no systemd and no cgroup delegation here
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU_Memory
# without it a job is given the whole node's memory and tasks run one at a time
DefMemPerCPU=$((MEM_MB / CPUS))
SchedulerType=sched/backfill
# a pending job (e.g. requeued, past its BeginTime) is looked at within 5 s
SchedulerParameters=sched_interval=5,bf_interval=5
MpiDefault=none
ReturnToService=2
# accounting off: no slurmdbd
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
# a node with these CPUs even if slurmd counts its hardware differently
SlurmdParameters=config_overrides
MaxArraySize=100001
NodeName=$NODE NodeAddr=127.0.0.1 CPUs=$CPUS RealMemory=$MEM_MB State=UNKNOWN
PartitionName=$PARTITION Nodes=ALL Default=YES MaxTime=INFINITE State=UP OverSubscribe=NO
EOF

running() { [ -f "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }

if [ -f "$CONF" ] && cmp -s "$NEW" "$CONF"; then
  rm -f "$NEW"
else
  say "writing $CONF ($CPUS CPUs, $MEM_MB MiB, cred_expire=$CRED_EXPIRE)"
  if running "$RUN/slurmctld.pid" || running "$RUN/slurmd.pid"; then
    say "slurm.conf changed: restarting the daemons"
    "$(dirname "$0")/slurm-down.sh"
  fi
  mv "$NEW" "$CONF"
  chmod 644 "$CONF"
fi

# --- munge -------------------------------------------------------------------
if [ ! -s /etc/munge/munge.key ]; then
  say "creating /etc/munge/munge.key"
  mkdir -p /etc/munge
  dd if=/dev/urandom of=/etc/munge/munge.key bs=1 count=128 status=none
fi
mkdir -p /run/munge /var/lib/munge /var/log/munge
if id munge >/dev/null 2>&1; then
  chown munge:munge /etc/munge /etc/munge/munge.key /run/munge /var/lib/munge /var/log/munge
fi
chmod 700 /etc/munge
chmod 400 /etc/munge/munge.key
chmod 755 /run/munge

if ! munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
  say "starting munged"
  if id munge >/dev/null 2>&1 && command -v runuser >/dev/null; then
    runuser -u munge -- munged --force
  else
    munged --force
  fi
  for _ in $(seq 50); do
    munge -n 2>/dev/null | unmunge >/dev/null 2>&1 && break
    sleep 0.1
  done
  munge -n | unmunge >/dev/null || { say "munged does not answer"; exit 1; }
fi

# --- daemons -------------------------------------------------------------------
if ! running "$RUN/slurmctld.pid"; then
  say "starting slurmctld"
  slurmctld
fi
if ! running "$RUN/slurmd.pid"; then
  say "starting slurmd"
  slurmd
fi

# --- wait for the node -------------------------------------------------------------
for _ in $(seq 60); do
  state=$(sinfo -h -n "$NODE" -o '%t' 2>/dev/null | head -n1 || true)
  case $state in
    idle|mix|alloc) say "node $NODE is $state (partition $PARTITION)"; exit 0 ;;
    down*|drain*|fail*)
      # a node that was down before (e.g. a stale state file) comes back here
      scontrol update NodeName="$NODE" State=RESUME >/dev/null 2>&1 || true ;;
  esac
  sleep 1
done
say "node $NODE did not become idle within 60 s (state: '${state:-none}'); logs in $LOGS"
sinfo >&2 || true
tail -n 20 "$LOGS/slurmctld.log" "$LOGS/slurmd.log" >&2 || true
exit 1
