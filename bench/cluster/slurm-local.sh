#!/usr/bin/env bash
# A single-node Slurm on localhost for the sharded-study test (issue 19): munged, slurmctld and
# slurmd started by hand from Debian's packages (slurmctld slurmd slurm-client munge), state in
# a folder of its own. Needs root (the daemons and the test run as root on CI machines).
#
#   eval "$(bench/cluster/slurm-local.sh start)"   # prints `export SLURM_CONF=...` on success
#   bench/cluster/slurm-local.sh stop
#
# Exits 0 with nothing on stdout (and a reason on stderr) when Slurm cannot start here, so a
# caller can skip the test instead of failing.
set -uo pipefail
D=${GRAINBREAK_SLURM_DIR:-/tmp/grainbreak-slurm}
cmd=${1:-start}

skip() { echo "slurm-local: $*; the Slurm test will skip" >&2; exit 0; }

if [ "$cmd" = stop ]; then
  for p in slurmd slurmctld; do [ -f "$D/$p.pid" ] && kill "$(cat "$D/$p.pid")" 2>/dev/null; done
  exit 0
fi

[ "$(id -u)" = 0 ] || skip "not root"
for b in munged slurmctld slurmd sbatch squeue sinfo; do
  command -v "$b" >/dev/null 2>&1 || skip "$b not installed (apt-get install slurmctld slurmd slurm-client munge)"
done
mkdir -p "$D/state" "$D/spool" "$D/log"
CPUS=$(nproc)
MEM=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 / 2 ))
cat > "$D/slurm.conf" <<CONF
ClusterName=grainbreak-test
SlurmctldHost=localhost
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
StateSaveLocation=$D/state
SlurmdSpoolDir=$D/spool
SlurmctldPidFile=$D/slurmctld.pid
SlurmdPidFile=$D/slurmd.pid
SlurmctldLogFile=$D/log/slurmctld.log
SlurmdLogFile=$D/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
ReturnToService=2
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SlurmctldPort=6817
SlurmdPort=6818
NodeName=localhost NodeHostname=localhost CPUs=$CPUS RealMemory=$MEM State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF=$D/slurm.conf

# munge: a key, its folders, the daemon.
if ! pgrep -x munged >/dev/null; then
  mkdir -p /etc/munge /var/lib/munge /var/log/munge /run/munge
  [ -s /etc/munge/munge.key ] || { dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 2>/dev/null; }
  chmod 400 /etc/munge/munge.key
  chown -R root:root /etc/munge /var/lib/munge /var/log/munge /run/munge 2>/dev/null
  munged --force >/dev/null 2>&1 || skip "munged did not start"
fi

if ! pgrep -x slurmctld >/dev/null; then
  slurmctld -f "$SLURM_CONF" -i >/dev/null 2>&1 || skip "slurmctld did not start (see $D/log/slurmctld.log)"
fi
if ! pgrep -x slurmd >/dev/null; then
  slurmd -f "$SLURM_CONF" -N localhost >/dev/null 2>&1 || skip "slurmd did not start (see $D/log/slurmd.log)"
fi
for _ in $(seq 1 60); do
  state=$(sinfo -h -N -o "%T" 2>/dev/null | head -1)
  case "$state" in idle*|mixed*|allocated*) echo "export SLURM_CONF=$SLURM_CONF"; exit 0 ;; esac
  sleep 1
done
skip "the node did not become idle in 60 s (state: ${state:-none}; see $D/log)"
