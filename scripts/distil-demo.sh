#!/usr/bin/env bash
# Rehearses distilling a big segmenter into the shipped architecture on simulated trials, the
# simulator's ground-truth masks standing in for SAM 2's: records 8 random trials per object
# (rig seeds from 3001, disjoint from train.sh's ideal-camera training and validation seeds and
# the tests'; train.sh's D435 training trials share them, seen by another camera),
# writes their masks with `softspin segment --truth` (what `softspin segment --model SAM2.toml`
# writes on a lab's own trials), trains with `models/segmenter/train.sh OUT --masks` and
# validates on held-out trials against their ground truth (OUT/metrics.json). About 12
# minutes on 2 cores. Usage: scripts/distil-demo.sh OUT_DIR [WORK_DIR] [train.py flags].
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
out="${1:?usage: scripts/distil-demo.sh OUT_DIR [WORK_DIR] [train.py flags]}"
work="${2:-$out/work}"
shift $(( $# >= 2 ? 2 : 1 ))
target="${CARGO_TARGET_DIR:-$root/target}"
venv="${TRAIN_VENV:-$root/.venv-train}"
for b in softspin softspin-record; do
  if [ ! -x "$target/release/$b" ]; then
    echo "distil-demo.sh: $target/release/$b not built (cargo build --release --workspace --bins)" >&2
    exit 2
  fi
done
mkdir -p "$work"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
"$venv/bin/python" -m pip install -q --disable-pip-version-check -r "$root/models/segmenter/requirements.txt"
echo "distil-demo.sh: recording trials into $work/trials"
(cd "$root/models/segmenter" && "$venv/bin/python" -c "
import sys, train
train.record(sys.argv[1], 'distil', 8, 3001, sys.argv[2])
" "$target/release/softspin-record" "$work/trials")
echo "distil-demo.sh: ground-truth masks into $work/masks"
"$target/release/softspin" segment "$work/trials" --truth --out "$work/masks" --jobs 2
echo "distil-demo.sh: training into $out"
exec "$root/models/segmenter/train.sh" "$out" --masks "$work/masks" \
  --recorder "$target/release/softspin-record" "$@"
