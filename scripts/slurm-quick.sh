#!/usr/bin/env bash
# Run an experiment's profile as a Slurm job array on a single-node Slurm
# set up on this machine, then merge the shards and write the report: the
# README's Slurm recipe, for real. Needs root (it installs Debian's
# slurm-wlm and munge and starts their daemons); not part of CI.
#
# It never touches a machine's own Slurm: it refuses to run where a Slurm
# configuration exists (/etc/slurm/slurm.conf, or $SLURM_CONF) or a Slurm
# daemon already runs, and writes its configuration, state and logs under
# OUT_DIR/slurm, pointing SLURM_CONF there for the daemons and commands.
# On a real cluster, submit the job script below with its own sbatch.
#
#   scripts/slurm-quick.sh [EXPERIMENT] [PROFILE] [SHARDS] [OUT_DIR]
#   (defaults: fig3a quick 2 slurm-run)
set -euo pipefail
experiment=${1:-fig3a}
profile=${2:-quick}
shards=${3:-2}
out=$(realpath -m "${4:-slurm-run}")
repo=$(cd "$(dirname "$0")/.." && pwd)

for conf in /etc/slurm/slurm.conf /etc/slurm-llnl/slurm.conf ${SLURM_CONF:+"$SLURM_CONF"}; do
    if [ -e "$conf" ]; then
        echo "error: a Slurm configuration exists at $conf; this script only sets up its own" >&2
        echo "single-node Slurm on a machine without one (submit the job array to your cluster instead)" >&2
        exit 1
    fi
done
if pgrep -x slurmctld >/dev/null || pgrep -x slurmd >/dev/null; then
    echo "error: a Slurm daemon is already running; this script will not start a second one" >&2
    exit 1
fi

echo "== build rbms"
(cd "$repo" && cargo build --release --locked -p rbms)
rbms="$repo/target/release/rbms"

echo "== install and start munge and Slurm (single node)"
if ! command -v slurmctld >/dev/null; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge >/dev/null
fi
mkdir -p /etc/munge /var/log/munge /var/lib/munge /run/munge
[ -s /etc/munge/munge.key ] || dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
chown -R munge:munge /etc/munge /var/log/munge /var/lib/munge /run/munge 2>/dev/null || true
chmod 0400 /etc/munge/munge.key
pgrep -x munged >/dev/null || munged --force

host=$(hostname -s)
cpus=$(nproc)
mem=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 1024 ))
slurm="$out/slurm"
mkdir -p "$slurm/spool/slurmctld" "$slurm/spool/slurmd" "$slurm/log"
export SLURM_CONF="$slurm/slurm.conf"
cat > "$SLURM_CONF" <<CONF
ClusterName=rbms
SlurmctldHost=$host
SlurmUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
StateSaveLocation=$slurm/spool/slurmctld
SlurmdSpoolDir=$slurm/spool/slurmd
SlurmctldPidFile=$slurm/slurmctld.pid
SlurmdPidFile=$slurm/slurmd.pid
SlurmctldLogFile=$slurm/log/slurmctld.log
SlurmdLogFile=$slurm/log/slurmd.log
NodeName=$host CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=main Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
slurmctld
slurmd
for _ in $(seq 30); do
    sinfo -h -o %T 2>/dev/null | grep -qE '^(idle|mixed|allocated)' && break
    sleep 1
done
sinfo

echo "== submit $experiment/$profile as an array of $shards shards"
mkdir -p "$out"
cd "$out"
cat > job.sh <<JOB
#!/bin/bash
#SBATCH --array=0-$((shards - 1))
#SBATCH --cpus-per-task=$(( cpus / shards > 0 ? cpus / shards : 1 ))
#SBATCH --output=shard-%a.log
export RAYON_NUM_THREADS=\$SLURM_CPUS_PER_TASK
"$rbms" experiment run $experiment --profile $profile \\
    --shard \${SLURM_ARRAY_TASK_ID}/$shards --store shard-\${SLURM_ARRAY_TASK_ID}.db --quiet
JOB
started=$(date +%s)
sbatch --wait job.sh
echo "array finished in $(( $(date +%s) - started )) s"
sacct -X -n -o JobID,State,ExitCode,Elapsed 2>/dev/null || squeue

echo "== merge and report"
rm -f all.db
"$rbms" experiment merge shard-*.db --into all.db
"$rbms" experiment report "$experiment" --profile "$profile" --store all.db --out report
