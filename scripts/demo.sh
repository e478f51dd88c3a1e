#!/usr/bin/env bash
# The main job on the simulated rig: one generation of 13 trials of pen 2 recorded to MCAP,
# and a contact sheet of the first trial. Scoring, CMA-ES and Rerun join this script as their
# issues land. Usage: scripts/demo.sh [OUT_DIR] (default: out/demo).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-out/demo}
scripts/setup.sh
cargo build --release --workspace --bins
REC=target/release/softspin-record
if [ -n "${CARGO_TARGET_DIR:-}" ]; then REC="$CARGO_TARGET_DIR/release/softspin-record"; fi
mkdir -p "$OUT"
[ -f "$OUT/plan.json" ] || "$REC" init-plan --object pen2 --campaign demo --trials 13 --out "$OUT/plan.json"
"$REC" run --rig sim --object pen2 --plan "$OUT/plan.json" --out "$OUT/trials" --seed 1
"$REC" contact-sheet "$OUT/trials/t000.mcap" --out "$OUT/t000-contact-sheet.png"
echo
echo "demo: trials in $OUT/trials (open them in Foxglove, or with Python's mcap package);"
echo "demo: contact sheet of the first trial in $OUT/t000-contact-sheet.png"
