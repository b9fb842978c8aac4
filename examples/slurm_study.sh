#!/bin/bash
# A rocksph study on a SLURM cluster: one array task per compile group, then one collect job.
#
#   sbatch --array=0-$((NGROUPS - 1)) examples/slurm_study.sh            # the runs
#   sbatch --dependency=afterok:<array job id> --wrap \
#       "rocksph study $STUDY --out $OUT --collect"                    # summary + figures
#
# NGROUPS: `rocksph study STUDY.toml --list` prints the compile groups (points sharing one
# compile run as one batch in one task: a GPU task vmaps them). Finished points are skipped, so
# a failed or timed-out task is simply resubmitted. From Python, the same in one call:
#   rocksph_jax.studies.cluster.submit_study("examples/studies/flaw_length.toml", "runs/studies/fl",
#                                    executor="slurm", slurm_partition="gpu", gpus_per_node=1)
#
#SBATCH --job-name=rocksph-study
#SBATCH --array=0-3
#SBATCH --cpus-per-task=4
#SBATCH --mem=8G
#SBATCH --time=04:00:00
#SBATCH --output=slurm-%A_%a.out
## on a GPU partition (vmapped batches pay off there):
##SBATCH --partition=gpu
##SBATCH --gres=gpu:1

set -euo pipefail
STUDY=${STUDY:-examples/studies/flaw_length.toml}
OUT=${OUT:-runs/studies/$(basename "$STUDY" .toml)}

# the environment with rocksph_jax installed (edit to your site: module load, conda, venv)
if [ -n "${ROCKSPH_VENV:-}" ]; then source "$ROCKSPH_VENV/bin/activate"; fi

echo "task ${SLURM_ARRAY_TASK_ID:-0} on $(hostname): $STUDY -> $OUT"
rocksph study "$STUDY" --out "$OUT" --group "${SLURM_ARRAY_TASK_ID:-0}" --quiet
