#!/bin/bash
#SBATCH --job-name=cuniform-merge
#SBATCH --cpus-per-task=1
#SBATCH --time=00:10:00
# Merge the shards once every array task has succeeded:
#   sbatch --dependency=afterok:<array job id> merge.sh OUT MERGED
# `report merge` refuses an incomplete or inconsistent shard set (exit 2).
set -euo pipefail
exec "${CUNIFORM:-target/release/cuniform}" report merge "$1" --out "$2"
