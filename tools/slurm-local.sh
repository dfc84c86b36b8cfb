#!/bin/bash
# Run the cluster recipe of docs/cluster.md for real, on a one-node Slurm cluster on this
# machine: installs Slurm and munge if missing (Debian packages, needs root), starts munged,
# slurmctld and slurmd with a minimal slurm.conf in a temporary folder, builds the release
# binary once, and then
#   1. runs the experiment unsharded (the reference rows),
#   2. submits tools/slurm/array.sh as a SHARDS-task job array plus tools/slurm/merge.sh as a
#      job depending on it (afterok), waits, and checks the merged rows.json against the
#      reference,
#   3. submits the array again, kills one task's process with SIGKILL mid-run (after its
#      journal holds a row), shows that the dependent merge never starts and that a merge by
#      hand refuses the incomplete shard set, resubmits that one task (it resumes from its
#      journal), merges after it, and checks the merged rows again.
# The daemons it started are stopped at the end, whatever happens.
#
# "Equal" means byte-identical rows.json apart from the two wall-clock fields of each row
# (control_median_ms, control_max_ms: measured, so they differ between any two runs) and the
# `shard` label ("1/1" vs "merged").
#
# Usage: tools/slurm-local.sh [EXPERIMENT [EXPERIMENT OPTIONS...]]   (default: barn --quick)
# Environment: SHARDS (default 4), KILL_TASK (the task to kill, default 1), KEEP=1 keeps the
# work folder after a successful run (it is always kept after a failure).
set -euo pipefail

root=$(cd "$(dirname "$0")/.." && pwd)
experiment=${1:-barn}
[ $# -gt 0 ] && shift
opts=("$@")
[ ${#opts[@]} -gt 0 ] || opts=(--quick)
shards=${SHARDS:-4}
kill_task=${KILL_TASK:-1}
t0=$(date +%s)
log() { printf '[slurm-local %4ds] %s\n' $(($(date +%s) - t0)) "$*"; }
die() {
    log "FAIL: $*"
    exit 1
}

[ "$(id -u)" = 0 ] || die "run as root (the daemons and the package install need it)"

# --- 1. packages -----------------------------------------------------------------------
need=()
command -v munged >/dev/null || need+=(munge)
command -v slurmctld >/dev/null || need+=(slurmctld)
command -v slurmd >/dev/null || need+=(slurmd)
command -v sbatch >/dev/null || need+=(slurm-client)
if [ ${#need[@]} -gt 0 ]; then
    log "installing ${need[*]}"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi
log "slurm $(slurmctld -V | awk '{print $2}'), $(munged -V | awk '{print $1}')"

# --- 2. the release binary, built once ------------------------------------------------------
log "building the release binary"
(cd "$root" && cargo build --release --quiet --bin cuniform)
export CUNIFORM=${CARGO_TARGET_DIR:-$root/target}/release/cuniform
[ -x "$CUNIFORM" ] || die "no binary at $CUNIFORM"

# --- 3. a one-node cluster on localhost -----------------------------------------------------
W=$(mktemp -d /tmp/cuniform-slurm.XXXXXX)
chmod 755 "$W" # munged wants its socket's folders searchable by all
mkdir -p "$W/state" "$W/spool" "$W/log"
started=()
cleanup() {
    local rc=$?
    set +e
    if [ -n "${SLURM_CONF:-}" ] && [ -S "$W/munge.socket" ]; then
        squeue -h -o %A 2>/dev/null | xargs -r scancel 2>/dev/null
    fi
    for d in slurmd slurmctld munged; do
        [ -f "$W/$d.pid" ] || continue
        local pid
        pid=$(cat "$W/$d.pid")
        kill "$pid" 2>/dev/null
        for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    done
    [ ${#started[@]} -gt 0 ] && log "stopped ${started[*]}"
    if [ $rc = 0 ] && [ "${KEEP:-0}" != 1 ]; then
        rm -rf "$W"
    else
        log "work folder kept: $W"
    fi
    log "total $(($(date +%s) - t0)) s, exit $rc"
}
trap cleanup EXIT

mungekey -c -k "$W/munge.key" >/dev/null
munged --socket="$W/munge.socket" --key-file="$W/munge.key" --pid-file="$W/munged.pid" \
    --log-file="$W/log/munged.log" --seed-file="$W/munged.seed"
started+=(munged)

node=$(hostname -s)
cat >"$W/slurm.conf" <<EOF
ClusterName=cuniform-local
SlurmctldHost=$node(127.0.0.1)
SlurmctldPort=16817
SlurmdPort=16818
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$W/munge.socket
StateSaveLocation=$W/state
SlurmdSpoolDir=$W/spool
SlurmctldPidFile=$W/slurmctld.pid
SlurmdPidFile=$W/slurmd.pid
SlurmctldLogFile=$W/log/slurmctld.log
SlurmdLogFile=$W/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
ReturnToService=2
MinJobAge=3600
KillWait=5
NodeName=$node NodeAddr=127.0.0.1 CPUs=$(nproc) State=UNKNOWN
PartitionName=local Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF=$W/slurm.conf
slurmctld -f "$SLURM_CONF"
started+=(slurmctld)
slurmd -f "$SLURM_CONF"
started+=(slurmd)
for _ in $(seq 100); do
    [ "$(sinfo -h -o %T 2>/dev/null)" = idle ] && break
    sleep 0.3
done
[ "$(sinfo -h -o %T)" = idle ] || die "the node did not come up: $(sinfo 2>&1)"
log "cluster up: node $node, $(nproc) CPUs, config $SLURM_CONF"

# --- helpers ---------------------------------------------------------------------------
# Wait until no task of job $1 is pending or running (the job ids given), at most $2 s.
wait_done() {
    local end=$(($(date +%s) + $2))
    while [ -n "$(squeue -h -j "$1" -t PD,R,CG 2>/dev/null)" ]; do
        [ "$(date +%s)" -lt $end ] || die "job $1 still running after $2 s"
        sleep 1
    done
}
# The states of job $1's tasks, one per line ("1 COMPLETED").
states() {
    scontrol show job -o "$1" | sed -E 's/.*ArrayTaskId=([0-9]+).*JobState=([A-Z_]+).*/\1 \2/; t; s/.*JobState=([A-Z_]+).*/- \1/'
}
all_completed() {
    local bad
    bad=$(states "$1" | grep -v ' COMPLETED$' || true)
    [ -z "$bad" ] || die "job $1 did not complete: $bad (logs: $W/slurm-*.out)"
}
# rows.json without the wall-clock fields and the shard label.
untimed() {
    sed -E 's/("control_(median|max)_ms": )[^,]*/\1T/; s/("shard": )"[^"]*"/\1S/' "$1"
}
same_rows() {
    local n
    n=$(grep -c '"seed"' "$2" || true)
    [ "$n" -gt 0 ] || die "$2 has no rows"
    cmp -s <(untimed "$1") <(untimed "$2") ||
        die "$2 differs from $1: $(diff <(untimed "$1") <(untimed "$2") | head -20)"
    log "$2: $n rows, byte-identical to the unsharded run apart from the wall-clock fields"
}
submit_array() { # OUT TASKS -> job id
    sbatch --parsable --array="$2" --output="$W/slurm-%A_%a.out" \
        "$root/tools/slurm/array.sh" "$shards" "$experiment" "$1" "${opts[@]}"
}
submit_merge() { # OUT MERGED DEPENDENCY -> job id
    sbatch --parsable --dependency=afterok:"$3" --output="$W/slurm-%j.out" \
        "$root/tools/slurm/merge.sh" "$1" "$2"
}

# --- 4. the unsharded reference ---------------------------------------------------------------
log "unsharded run: cuniform experiment $experiment ${opts[*]}"
ts=$(date +%s)
"$CUNIFORM" experiment "$experiment" "${opts[@]}" --out "$W/full" >"$W/full.log" 2>&1 ||
    die "the unsharded run failed: $(tail -5 "$W/full.log")"
log "unsharded run took $(($(date +%s) - ts)) s, $(grep -c '"seed"' "$W/full/rows.json") rows"

# --- 5. the array job and its dependent merge -----------------------------------------------
ts=$(date +%s)
a=$(submit_array "$W/shards" "1-$shards")
m=$(submit_merge "$W/shards" "$W/merged" "$a")
log "submitted array job $a (tasks 1-$shards) and merge job $m (afterok:$a)"
wait_done "$a,$m" 1800
all_completed "$a"
all_completed "$m"
log "array + merge took $(($(date +%s) - ts)) s"
same_rows "$W/full/rows.json" "$W/merged/rows.json"

# --- 6. one task killed mid-run, then resubmitted --------------------------------------------
ts=$(date +%s)
a=$(submit_array "$W/shards2" "1-$shards")
m=$(submit_merge "$W/shards2" "$W/merged2" "$a")
log "submitted array job $a and merge job $m; killing task $kill_task once its journal has a row"
journal=$W/shards2/rows-shard-$kill_task-of-$shards.journal.jsonl
end=$(($(date +%s) + 600))
while [ ! -f "$journal" ] || [ "$(wc -l <"$journal")" -lt 2 ]; do
    [ "$(date +%s)" -lt $end ] || die "task $kill_task wrote no row in 600 s"
    [ -f "$W/shards2/rows-shard-$kill_task-of-$shards.json" ] &&
        die "task $kill_task finished before it could be killed: use a longer experiment"
    sleep 0.2
done
task_job=$(squeue -h -j "${a}_$kill_task" -o %A)
[ -n "$task_job" ] || die "task $kill_task is not running"
pids=$(scontrol listpids "$task_job" 2>/dev/null | awk 'NR > 1 && $1 ~ /^[0-9]+$/ {print $1}')
victim=
for p in $pids; do
    [ "$(cat /proc/"$p"/comm 2>/dev/null)" = cuniform ] && victim=$p
done
[ -n "$victim" ] || die "no cuniform process in job $task_job (pids: $pids)"
kill -9 "$victim"
cp "$journal" "$W/journal-at-kill.jsonl"
kept=$(($(wc -l <"$W/journal-at-kill.jsonl") - 1))
log "killed task ${a}_$kill_task (job $task_job, pid $victim) with SIGKILL; its journal holds $kept row(s)"
wait_done "$a" 1800
log "array job $a tasks: $(states "$a" | tr '\n' ' ')"
states "$a" | grep -q "^$kill_task COMPLETED$" && die "the killed task reports COMPLETED"
sleep 2
reason=$(scontrol show job -o "$m" | sed -E 's/.*JobState=([A-Z_]+).*Reason=([^ ]+).*/\1 (\2)/')
log "merge job $m: $reason"
case $reason in PENDING*) ;; *) die "the merge job did not wait: $reason" ;; esac
[ -e "$W/merged2/rows.json" ] && die "a merge ran despite the failed task"
if "$CUNIFORM" report merge "$W/shards2" --out "$W/merged2-by-hand" >"$W/by-hand.log" 2>&1; then
    die "report merge accepted the incomplete shard set"
else
    log "report merge by hand: exit $?: $(grep -m1 error "$W/by-hand.log")"
fi
scancel "$m"
b=$(submit_array "$W/shards2" "$kill_task")
m=$(submit_merge "$W/shards2" "$W/merged2" "$b")
log "resubmitted task $kill_task as job $b, merge job $m (afterok:$b)"
wait_done "$b,$m" 1800
all_completed "$b"
all_completed "$m"
resumed=$(grep -m1 "^resuming" "$W/slurm-${b}_$kill_task.out" || true)
[ -n "$resumed" ] || die "the resubmitted task did not resume from its journal"
log "task log: $resumed"
# The journalled rows were kept as they were (their wall-clock fields too), not run again.
shard_file=$W/shards2/rows-shard-$kill_task-of-$shards.json
[ ! -e "$journal" ] || die "the journal was not removed after the shard was written"
for v in $(grep -o '"control_median_ms":[^,]*' "$W/journal-at-kill.jsonl" | cut -d: -f2); do
    grep -q "\"control_median_ms\": $v," "$shard_file" ||
        die "journalled row (control_median_ms $v) is not in $shard_file: it was run again"
done
log "the $kept journalled row(s) are in the shard file unchanged (same wall-clock figures)"
log "kill + resubmit + merge took $(($(date +%s) - ts)) s"
same_rows "$W/full/rows.json" "$W/merged2/rows.json"
log "resumed shard: $shard_file"
log "OK"
