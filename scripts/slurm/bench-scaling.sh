#!/usr/bin/env bash
# Scaling of `softspin score` as a Slurm array on the local one-node cluster
# (scripts/slurm/local-cluster.sh): the same trials scored by arrays of 1, 2 and 4 tasks,
# each from an empty mask cache (so every task runs the model), and by one plain process for
# reference. Prints wall time, wall time per trial and CPU-seconds per trial, checks the
# merged tables are the same bytes, and estimates a 100-node cluster from the per-trial cost.
#
#   scripts/slurm/bench-scaling.sh [OUT_DIR] [TRIALS]     # defaults: /tmp/softspin-bench 16
#
# Needs the release binaries (cargo build --release --bins; BIN_DIR to use others) and, for
# the arrays, Slurm (see local-cluster.sh). Timings are only meaningful on a quiet machine.
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT=$(pwd)
OUT=${1:-/tmp/softspin-bench}
N=${2:-16}
BIN_DIR=${BIN_DIR:-${CARGO_TARGET_DIR:-$ROOT/target}/release}
CPUS=$(nproc)
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)

eval "$(scripts/slurm/local-cluster.sh start)"

trials="$OUT/trials"
if [ "$(ls "$trials"/*.mcap 2>/dev/null | wc -l)" -lt "$N" ]; then
  echo "recording $N trials into $trials" >&2
  "$BIN_DIR/softspin-record" init-plan --object pen1 --campaign bench --trials "$N" --out "$OUT/plan.json"
  "$BIN_DIR/softspin-record" run --object pen1 --plan "$OUT/plan.json" --out "$trials" --seed 5 >/dev/null
fi

now() { date +%s.%N; }
elapsed() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.1f", b - a }'; }

declare -a rows
# Reference: one process, all CPUs, no Slurm.
rm -rf "$OUT/plain"; mkdir -p "$OUT/plain"
t0=$(now)
"$BIN_DIR/softspin" score "$trials" --out "$OUT/plain/scores.parquet" --cache "$OUT/plain/cache" \
  --jobs "$CPUS" --no-shard 2> "$OUT/plain/log"
t1=$(now)
wall=$(elapsed "$t0" "$t1")
rows+=("plain process (--jobs $CPUS)|1|$CPUS|$wall|$(awk -v w="$wall" -v n="$N" 'BEGIN{printf "%.2f", w/n}')|$(awk -v w="$wall" -v c="$CPUS" -v n="$N" 'BEGIN{printf "%.2f", w*c/n}')")
plain_sha=$(sha256sum "$OUT/plain/scores.parquet" | cut -d' ' -f1)

for tasks in 1 2 4; do
  cpt=$(( CPUS / tasks )); [ "$cpt" -ge 1 ] || cpt=1
  run="$OUT/array-$tasks"
  rm -rf "$run"; mkdir -p "$run"
  t0=$(now)
  sbatch --wait --quiet --array=0-$((tasks - 1)) --cpus-per-task="$cpt" --chdir="$ROOT" \
    --output="$run/log-%a.out" \
    --export=ALL,SOFTSPIN_BIN="$BIN_DIR/softspin",SOFTSPIN_TRIALS="$trials",SOFTSPIN_OUT="$run/out/scores.parquet",SOFTSPIN_CACHE="$run/cache" \
    scripts/slurm/score-array.sbatch
  t1=$(now)
  wall=$(elapsed "$t0" "$t1")
  # CPU-seconds per trial: each task's own time times its CPUs, summed, over the trials.
  busy=$(cat "$run"/log-*.out | sed -n 's/.*ended with exit code 0 after \([0-9.]*\) s.*/\1/p' |
    awk -v c="$cpt" '{ s += $1 * c } END { printf "%.1f", s }')
  "$BIN_DIR/softspin" merge "$run/merged.parquet" "$run/out" 2>/dev/null
  sha=$(sha256sum "$run/merged.parquet" | cut -d' ' -f1)
  same=$([ "$sha" = "$plain_sha" ] && echo same || echo DIFFERENT)
  rows+=("array of $tasks task(s) x $cpt CPU ($same table)|$tasks|$cpt|$wall|$(awk -v w="$wall" -v n="$N" 'BEGIN{printf "%.2f", w/n}')|$(awk -v b="$busy" -v n="$N" 'BEGIN{printf "%.2f", b/n}')")
done

echo
echo "softspin score, $N trials on $(hostname) ($CPUS CPUs), $(date -u +%FT%TZ)"
printf '%-48s %6s %8s %8s %14s %16s\n' "run" "tasks" "CPU/task" "wall s" "wall s/trial" "CPU s/trial"
for r in "${rows[@]}"; do
  IFS='|' read -r name tasks cpt wall per cpu <<< "$r"
  printf '%-48s %6s %8s %8s %14s %16s\n' "$name" "$tasks" "$cpt" "$wall" "$per" "$cpu"
done
best=$(printf '%s\n' "${rows[@]}" | awk -F'|' 'NR > 1 { print $6 }' | sort -n | head -1)
echo
awk -v c="$best" -v cpus="$CPUS" 'BEGIN {
  per_node = cpus / c * 3600
  printf "estimate: at %.2f CPU-s per trial, one %d-CPU node scores %.0f trials/hour;\n", c, cpus, per_node
  printf "          100 such nodes about %.0f trials/hour (%.1f trials/s), if the shared filesystem\n", 100 * per_node, 100 * per_node / 3600
  printf "          keeps up (each trial is read once, ~85 MB for a simulated one, and its cache entry written once).\n"
}'
