#!/usr/bin/env bash
# Regenerates softspin's shipped segmenter (encoder.onnx, decoder.onnx, softspin-seg.toml,
# metrics.json in this folder): makes a fresh venv from requirements.txt, builds the recorder,
# records training and validation trials on the simulated rig and trains. CPU only; about
# 20 minutes on 2 cores. Usage: models/segmenter/train.sh [OUT_DIR] [extra train.py flags];
# `models/segmenter/train.sh DIR --reexport-from models/segmenter` writes the shipped weights
# in this script's graph form without training (seconds); `models/segmenter/train.sh DIR
# --masks MASKS [--val-masks MASKS2]` trains on a mask folder (`softspin segment --out`)
# without building anything (docs/scoring.md, "A lab's own fast model").
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
out="${1:-$here}"
shift || true
venv="${TRAIN_VENV:-$root/.venv-train}"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
"$venv/bin/python" -m pip install -q --disable-pip-version-check -r "$here/requirements.txt"
mkdir -p "$out"
target="${CARGO_TARGET_DIR:-$root/target}"
case " $* " in
  *" --reexport-from "*|*" --reexport-from="*)
    # A change of the graphs' form only: no trials to record.
    exec "$venv/bin/python" "$here/train.py" --out "$out" "$@" ;;
  *" --masks "*|*" --masks="*)
    # Training on a mask folder builds nothing. Validation: --val-masks DIR2 and/or held-out
    # trials recorded by --recorder PATH, else by a softspin-record already built here.
    case " $* " in
      *" --recorder "*|*" --recorder="*|*" --val-masks "*|*" --val-masks="*)
        exec "$venv/bin/python" "$here/train.py" --out "$out" "$@" ;;
    esac
    if [ ! -x "$target/release/softspin-record" ]; then
      echo "train.sh: --masks needs validation: --val-masks DIR2 (a second mask folder)," \
        "--recorder PATH, or a built recorder ($target/release/softspin-record:" \
        "cargo build --release -p softspin-record)" >&2
      exit 2
    fi
    exec "$venv/bin/python" "$here/train.py" --recorder "$target/release/softspin-record" \
      --out "$out" "$@" ;;
esac
(cd "$root" && cargo build --release -q -p softspin-record --bin softspin-record)
exec "$venv/bin/python" "$here/train.py" --recorder "$target/release/softspin-record" --out "$out" "$@"
