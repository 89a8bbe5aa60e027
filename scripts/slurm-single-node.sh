#!/usr/bin/env bash
# A single-node Slurm cluster on this machine, for testing `rail experiment --backend
# slurm` for real: munge, slurmctld and slurmd, one node with this host's CPUs and one
# partition. Needs root; installs Debian's slurm-wlm and munge with apt-get if missing.
# Runs the daemons directly (no systemd), so it works in containers and CI.
#
#   scripts/slurm-single-node.sh start   # install if needed, configure, start, wait idle
#   scripts/slurm-single-node.sh stop    # cancel jobs, stop the daemons
#   scripts/slurm-single-node.sh status
set -euo pipefail
cmd=${1:-start}
host=$(hostname -s)
conf_dir=/etc/slurm
conf=$conf_dir/slurm.conf

start() {
  if ! command -v slurmctld > /dev/null || ! command -v munged > /dev/null; then
    apt-get update
    DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends slurm-wlm munge
  fi
  mkdir -p /etc/munge /run/munge /var/lib/munge /var/log/munge /var/spool/slurmctld /var/spool/slurmd \
    /var/log/slurm "$conf_dir"
  if [ ! -s /etc/munge/munge.key ]; then
    dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
  fi
  chown -R munge:munge /etc/munge /run/munge /var/lib/munge /var/log/munge 2> /dev/null || true
  chmod 0400 /etc/munge/munge.key
  chmod 0755 /run/munge
  if ! pgrep -x munged > /dev/null; then
    if id munge > /dev/null 2>&1; then runuser -u munge -- /usr/sbin/munged; else /usr/sbin/munged --force; fi
  fi
  cpus=$(nproc)
  mem=$(awk '/MemTotal/ {print int($2 / 1024 * 0.9)}' /proc/meminfo)
  cat > "$conf" << CONF
ClusterName=rail-local
SlurmctldHost=$host
AuthType=auth/munge
SlurmUser=root
SlurmdUser=root
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
MpiDefault=none
JobCompType=jobcomp/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
NodeName=$host CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=local Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
  # Debian's slurm-wlm reads /etc/slurm; older layouts /etc/slurm-llnl.
  [ -d /etc/slurm-llnl ] && ln -sf "$conf" /etc/slurm-llnl/slurm.conf
  pgrep -x slurmctld > /dev/null || /usr/sbin/slurmctld
  pgrep -x slurmd > /dev/null || /usr/sbin/slurmd
  for _ in $(seq 1 60); do
    if sinfo -h -o '%T' 2> /dev/null | grep -qE '^(idle|mixed|allocated)'; then
      sinfo
      return 0
    fi
    scontrol update nodename="$host" state=resume > /dev/null 2>&1 || true
    sleep 1
  done
  echo "slurm did not come up; logs in /var/log/slurm" >&2
  sinfo >&2 || true
  tail -n 20 /var/log/slurm/slurmctld.log /var/log/slurm/slurmd.log >&2 || true
  return 1
}

stop() {
  scancel --user=root > /dev/null 2>&1 || true
  pkill -x slurmd || true
  pkill -x slurmctld || true
  pkill -x munged || true
}

case "$cmd" in
  start) start ;;
  stop) stop ;;
  status) sinfo && squeue ;;
  *) echo "usage: $0 start|stop|status" >&2; exit 2 ;;
esac
