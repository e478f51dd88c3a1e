#!/usr/bin/env bash
# One object's full optimisation over many seeds on the real loop scored from the ground truth
# (`--score seen`), each chosen action evaluated on 100 trials, to compare search settings with
# less evaluation noise than Table I's 10 trials (docs/learning-loop.md, "Findings").
#
#   scripts/search-study.sh OUT OBJECT FIRST LAST [softspin campaign options...]
#   scripts/search-study.sh /tmp/nar08 pen1 1 80 --narrow-at-first-success 0.8
#
# Each seed S runs `softspin campaign` as `softspin table1 --seed S` runs its full-OBJECT
# campaign (the same trials), then `softspin eval` on 100 trials from seed S+10000. The
# summary (tests/python/search_study.py) prints, per block of 40 seeds (1-40, 41-80, ...), the seeds whose
# first 10 evaluation trials pass the bar (9/10; the screwdriver 5/10) and the expected
# number from each action's 100-trial rate.
set -euo pipefail
if [[ $# -lt 4 ]]; then
  sed -n '2,12p' "$0" >&2
  exit 2
fi
out=$1 obj=$2 first=$3 last=$4
shift 4
root=$(cd "$(dirname "$0")/.." && pwd)
bin=${SOFTSPIN:-$root/target/release/softspin}
python=${PYTHON:-$root/.venv/bin/python}
[[ -x $bin ]] || { echo "error: $bin not built; run scripts/test.sh or cargo build --release" >&2; exit 1; }
mkdir -p "$out"
for s in $(seq "$first" "$last"); do
  d=$out/seed-$s/full-$obj
  log=$out/seed-$s.log
  if ! "$bin" campaign --object "$obj" --generations 9 --confirm --score seen --seed "$s" \
      --out "$d" --keep-trials none "$@" >"$log" 2>&1; then
    echo "seed $s: campaign failed, see $log" >&2
    continue
  fi
  "$bin" eval --object "$obj" --action chosen --campaign "$d" --score seen \
    --seed $((s + 10000)) --trials 100 --keep-trials none >>"$log" 2>&1 \
    || echo "seed $s: evaluation failed, see $log" >&2
done
"$python" "$root/tests/python/search_study.py" "$out" "$obj"
