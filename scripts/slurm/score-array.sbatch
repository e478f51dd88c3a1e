#!/usr/bin/env bash
# Scores a folder of trials as a Slurm array job: task I of N scores shard I/N of the trial
# list into its own tables beside SOFTSPIN_OUT (scores.shard-000I-of-000N.parquet), with the
# mask cache on a filesystem every node shares. Afterwards: softspin merge OUT SHARD_FOLDER.
#
#   SOFTSPIN_TRIALS=/shared/trials SOFTSPIN_OUT=/shared/scores/scores.parquet \
#     sbatch --array=0-15 scripts/slurm/score-array.sbatch
#
# Settings (environment variables, passed on by sbatch; the #SBATCH lines below are defaults
# that sbatch's own options override):
#   SOFTSPIN_TRIALS       trial files or folders, space separated (required)
#   SOFTSPIN_OUT          the per-trial table (required); shards go beside it
#   SOFTSPIN_FRAMES       the per-frame table (optional); its shards likewise
#   SOFTSPIN_CACHE        the shared mask cache (default: .softspin-cache in the submit folder)
#   SOFTSPIN_CONFIG       scoring settings TOML (optional; every task must get the same)
#   SOFTSPIN_MODEL        model manifest of your own ONNX export (default: the shipped model)
#   SOFTSPIN_DEVICE       cpu (default) or cuda (with --gpus-per-task=1 and a GPU build of
#                         ONNX Runtime)
#   ORT_DYLIB_PATH        the ONNX Runtime library (default: the project's .venv wheel)
#   SOFTSPIN_BIN          the softspin binary (default: softspin on PATH, else
#                         target/release/softspin in the submit folder)
#   SOFTSPIN_SHARD_COUNT  the number of shards; needed when resubmitting only some tasks
#                         (sbatch --array=3,7 ... with SOFTSPIN_SHARD_COUNT=16), since the
#                         array's own task count is then that of the resubmission
#   SOFTSPIN_EXTRA        more `softspin score` options, space separated (e.g. --allow-damaged)
#
# The task's --jobs is its CPUs (--cpus-per-task). Its exit code is softspin's: 1 when a trial
# failed (listed in the log and as a row with its error) or the task could not run. A task
# whose shard is already finished (same trials, settings and model) exits at once.
#SBATCH --job-name=softspin-score
#SBATCH --array=0-15
#SBATCH --cpus-per-task=2
#SBATCH --output=slurm-score-%A_%a.out
##SBATCH --gpus-per-task=1     # with SOFTSPIN_DEVICE=cuda
set -euo pipefail

: "${SOFTSPIN_TRIALS:?set SOFTSPIN_TRIALS to the trial files or folders}"
: "${SOFTSPIN_OUT:?set SOFTSPIN_OUT to the per-trial table (shards are written beside it)}"
: "${SLURM_ARRAY_TASK_ID:?submit this script as an array job: sbatch --array=0-N ...}"

bin=${SOFTSPIN_BIN:-}
if [ -z "$bin" ]; then
  if command -v softspin >/dev/null 2>&1; then
    bin=softspin
  else
    bin="${SLURM_SUBMIT_DIR:-.}/target/release/softspin"
  fi
fi

args=(score)
read -r -a trials <<< "$SOFTSPIN_TRIALS"
args+=("${trials[@]}" --out "$SOFTSPIN_OUT")
[ -n "${SOFTSPIN_FRAMES:-}" ] && args+=(--frames "$SOFTSPIN_FRAMES")
args+=(--cache "${SOFTSPIN_CACHE:-${SLURM_SUBMIT_DIR:-.}/.softspin-cache}")
args+=(--jobs "${SLURM_CPUS_PER_TASK:-1}")
[ -n "${SOFTSPIN_CONFIG:-}" ] && args+=(--config "$SOFTSPIN_CONFIG")
[ -n "${SOFTSPIN_MODEL:-}" ] && args+=(--model "$SOFTSPIN_MODEL")
args+=(--device "${SOFTSPIN_DEVICE:-cpu}")
if [ -n "${SOFTSPIN_EXTRA:-}" ]; then
  read -r -a extra <<< "$SOFTSPIN_EXTRA"
  args+=("${extra[@]}")
fi

echo "softspin score task ${SLURM_ARRAY_JOB_ID:-?}_${SLURM_ARRAY_TASK_ID} on $(hostname) with ${SLURM_CPUS_PER_TASK:-1} CPU(s): $bin ${args[*]}" >&2
start=$(date +%s.%N)
status=0
"$bin" "${args[@]}" || status=$?
echo "task ${SLURM_ARRAY_TASK_ID} ended with exit code $status after $(awk -v a="$start" -v b="$(date +%s.%N)" 'BEGIN { printf "%.2f", b - a }') s" >&2
exit "$status"
