#!/usr/bin/env bash
# A single-node Slurm cluster on this machine, for `make test-slurm`: installs Debian's
# slurm-wlm and munge when missing (needs root and apt), writes a minimal slurm.conf for
# this host, starts munged, slurmctld and slurmd, and waits until the node is idle.
# Idempotent: a running cluster is left as it is.
set -euo pipefail

need=()
command -v sbatch >/dev/null || need+=(slurm-wlm)
command -v munged >/dev/null || need+=(munge)
if ((${#need[@]})); then
  echo "slurm-localhost: installing ${need[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -q >/dev/null
  apt-get install -y -q "${need[@]}" >/dev/null
fi

if sinfo -h -o %T 2>/dev/null | grep -q idle; then
  echo "slurm-localhost: already running"; exit 0
fi

host=$(hostname -s)
cpus=$(nproc)
mem=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 1024 ))
mkdir -p /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm /run/munge /var/lib/munge /var/log/munge
cat > /etc/slurm/slurm.conf <<CONF
# Written by darl's scripts/slurm-localhost.sh: one node, this host.
ClusterName=darl-local
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
MpiDefault=none
KillWait=30
NodeName=$host CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
# No cgroup.conf: 22.05 autodetects the cgroup version (it has no "disabled" plugin).
rm -f /etc/slurm/cgroup.conf

if [ ! -s /etc/munge/munge.key ]; then
  dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key status=none
fi
chown -R munge:munge /etc/munge /run/munge /var/lib/munge /var/log/munge 2>/dev/null || true
chmod 0400 /etc/munge/munge.key
# Daemons are detached from this shell's stdin/stdout/stderr (setsid, /dev/null): a caller
# that waits for its pipes to close (CI, make) must not wait for them.
daemon() { setsid "$@" </dev/null >/dev/null 2>&1 || true; }
pgrep -x munged >/dev/null || daemon su -s /bin/sh munge -c /usr/sbin/munged
pgrep -x munged >/dev/null || daemon /usr/sbin/munged --force
pgrep -x slurmctld >/dev/null || daemon /usr/sbin/slurmctld
pgrep -x slurmd >/dev/null || daemon /usr/sbin/slurmd
for _ in $(seq 60); do
  if sinfo -h -o %T 2>/dev/null | grep -qE 'idle|mixed'; then
    echo "slurm-localhost: node $host idle ($cpus CPUs)"; exit 0
  fi
  scontrol update nodename="$host" state=resume >/dev/null 2>&1 || true
  sleep 1
done
echo "slurm-localhost: the node did not come up; see /var/log/slurm/" >&2
sinfo >&2 || true
tail -20 /var/log/slurm/slurmctld.log /var/log/slurm/slurmd.log >&2 || true
exit 1
