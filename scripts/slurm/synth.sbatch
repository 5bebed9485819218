#!/bin/bash
# Spread `hairtool synth` over a Slurm job array: each array task takes a deterministic
# share (--shard I/N) of the collection; finished tuples are skipped on requeue (resume), so
# `--requeue` and preemption lose nothing. After the array, merge the shard manifests:
#
#   sbatch --array=0-99 scripts/slurm/synth.sbatch /data/difflocks /data/synth
#   sbatch --dependency=afterok:<array job id> --wrap "hairtool manifest /data/synth"
#
#SBATCH --job-name=hairtool-synth
#SBATCH --cpus-per-task=8
#SBATCH --mem=8G
#SBATCH --time=12:00:00
#SBATCH --requeue
#SBATCH --output=logs/synth-%A_%a.out
set -euo pipefail
IN=${1:?usage: sbatch --array=0-N synth.sbatch INPUT_DIR OUT_DIR [CONFIG]}
OUT=${2:?usage: sbatch --array=0-N synth.sbatch INPUT_DIR OUT_DIR [CONFIG]}
CONFIG=${3:-configs/synth.toml}
HAIRTOOL=${HAIRTOOL:-hairtool}
COUNT=${SLURM_ARRAY_TASK_COUNT:?run as a job array (--array=0-N)}
INDEX=$(( SLURM_ARRAY_TASK_ID - ${SLURM_ARRAY_TASK_MIN:-0} ))
mkdir -p logs
# One hairstyle uses every core of the task; two at once overlap the single-threaded union.
"$HAIRTOOL" synth "$IN" --out "$OUT" --config "$CONFIG" \
  --shard "$INDEX/$COUNT" --jobs 2 ${BUST:+--bust "$BUST"}
