#!/bin/bash
#SBATCH --job-name=cuniform-shard
#SBATCH --cpus-per-task=1
#SBATCH --time=01:00:00
# One shard of an experiment per array task:
#   sbatch --array=1-N array.sh N EXPERIMENT OUT [EXPERIMENT OPTIONS...]
# The shard count N is an argument, not SLURM_ARRAY_TASK_COUNT, so that a single failed task
# can be resubmitted alone (sbatch --array=K array.sh N ...) and still run shard K/N. A task
# that was killed resumes from the rows its journal (OUT/rows-shard-K-of-N.journal.jsonl) holds.
# CUNIFORM names the binary (default: target/release/cuniform of the submit directory).
set -euo pipefail
shards=$1 experiment=$2 out=$3
shift 3
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}
exec "${CUNIFORM:-target/release/cuniform}" experiment "$experiment" \
    --shard "${SLURM_ARRAY_TASK_ID}/${shards}" --out "$out" "$@"
