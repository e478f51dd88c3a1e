#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, for the tests and for trying the sbatch script:
# munged, slurmctld and slurmd started on localhost with a minimal slurm.conf (this
# machine's CPUs) kept in STATE_DIR (default /tmp/softspin-slurm), nothing in /etc changed.
#
#   scripts/slurm/local-cluster.sh start    # starts the daemons (idempotent), waits for the
#                                           # node to be idle, prints `export SLURM_CONF=...`
#   scripts/slurm/local-cluster.sh stop     # stops them
#   scripts/slurm/local-cluster.sh status
#
# Needs Debian's slurm-wlm and munge (scripts/setup.sh installs them when run as root) and
# root (slurmd starts jobs as their user). Exit 0: running; exit 2: cannot run here, with the
# reason on standard error (the tests then skip).
set -euo pipefail
PATH="$PATH:/usr/sbin:/sbin"
STATE_DIR=${SOFTSPIN_SLURM_DIR:-/tmp/softspin-slurm}
CONF="$STATE_DIR/slurm.conf"
cmd=${1:-start}

cannot() { echo "local-cluster: cannot run Slurm here: $*" >&2; exit 2; }

# Whether PID is the daemon NAME (munged, slurmctld or slurmd) started for this STATE_DIR: its
# command is NAME and its command line names the state folder. A pid file outlives its daemon
# (a reboot, a container ending, a CI run sharing /tmp) and its number is then another
# process's: trusting it killed the test run itself (regression.rs).
ours() {
  local name=$1 pid=$2
  [[ "$pid" =~ ^[0-9]+$ ]] || return 1
  [ "$(cat "/proc/$pid/comm" 2>/dev/null)" = "$name" ] || return 1
  tr '\0' ' ' < "/proc/$pid/cmdline" 2>/dev/null | grep -qF -- "$STATE_DIR/"
}

# Stops the daemon NAME of this state folder, if its pid file names it, and removes the file.
stop_pid() {
  local name=$1 f="$STATE_DIR/$1.pid"
  if [ -f "$f" ]; then
    local pid
    pid=$(cat "$f")
    if ours "$name" "$pid"; then
      kill "$pid" 2>/dev/null || true
      for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    fi
    rm -f "$f"
  fi
}

running() {
  local d
  for d in slurmctld slurmd munged; do
    [ -f "$STATE_DIR/$d.pid" ] && ours "$d" "$(cat "$STATE_DIR/$d.pid")" || return 1
  done
}

case "$cmd" in
  stop)
    stop_pid slurmd
    stop_pid slurmctld
    stop_pid munged
    exit 0
    ;;
  status)
    if running; then echo "running: export SLURM_CONF=$CONF"; exit 0; fi
    echo "not running"; exit 1
    ;;
  start) ;;
  *) echo "usage: $0 start|stop|status" >&2; exit 64 ;;
esac

for b in munged slurmctld slurmd sbatch sinfo; do
  command -v "$b" >/dev/null 2>&1 ||
    cannot "$b not found (install Debian's slurm-wlm and munge: scripts/setup.sh as root)"
done
[ "$(id -u)" = 0 ] || cannot "slurmd must run as root to start jobs (running as $(id -un))"

if running && SLURM_CONF=$CONF sinfo -h -o %T 2>/dev/null | grep -qE '^(idle|mixed|allocated)'; then
  echo "export SLURM_CONF=$CONF"
  exit 0
fi

# Start afresh: stop what is left of an earlier start.
"$0" stop
mkdir -p "$STATE_DIR"/{state,spool,munge,log}
chmod 700 "$STATE_DIR/munge"
if [ ! -s "$STATE_DIR/munge/munge.key" ]; then
  dd if=/dev/urandom of="$STATE_DIR/munge/munge.key" bs=1024 count=1 status=none
fi
chmod 400 "$STATE_DIR/munge/munge.key"
SOCKET="$STATE_DIR/munge/munge.socket"
munged --force --socket="$SOCKET" --key-file="$STATE_DIR/munge/munge.key" \
  --pid-file="$STATE_DIR/munged.pid" --log-file="$STATE_DIR/log/munged.log" \
  --seed-file="$STATE_DIR/munge/munged.seed" ||
  cannot "munged did not start: $(tail -3 "$STATE_DIR/log/munged.log" 2>/dev/null)"

cpus=$(nproc)
host=$(hostname -s)
# Ports of their own, so a site's Slurm on the default ones is not disturbed.
cat > "$CONF" <<CONF
# Written by scripts/slurm/local-cluster.sh: one node, this machine.
ClusterName=softspin-local
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=16817
SlurmdPort=16818
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$SOCKET
CredType=cred/munge
StateSaveLocation=$STATE_DIR/state
SlurmdSpoolDir=$STATE_DIR/spool
SlurmctldPidFile=$STATE_DIR/slurmctld.pid
SlurmdPidFile=$STATE_DIR/slurmd.pid
SlurmctldLogFile=$STATE_DIR/log/slurmctld.log
SlurmdLogFile=$STATE_DIR/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
SwitchType=switch/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
ReturnToService=2
SlurmctldTimeout=30
SlurmdTimeout=30
InactiveLimit=0
KillWait=5
MinJobAge=300
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus State=UNKNOWN
PartitionName=local Nodes=ALL Default=YES MaxTime=INFINITE State=UP OverSubscribe=NO
CONF

slurmctld -f "$CONF" -i ||
  cannot "slurmctld did not start: $(tail -5 "$STATE_DIR/log/slurmctld.log" 2>/dev/null)"
slurmd -f "$CONF" ||
  cannot "slurmd did not start: $(tail -5 "$STATE_DIR/log/slurmd.log" 2>/dev/null)"

export SLURM_CONF=$CONF
for _ in $(seq 100); do
  state=$(sinfo -h -o %T 2>/dev/null | head -1 || true)
  case "$state" in
    idle*|mixed*|allocated*) echo "export SLURM_CONF=$CONF"; exit 0 ;;
  esac
  sleep 0.2
done
cannot "the node did not become idle (state '${state:-none}'): $(tail -3 "$STATE_DIR/log/slurmd.log" 2>/dev/null)"
