#!/usr/bin/env bash
# The main job on the simulated rig: a short learning campaign on pen 2. For each of
# GENERATIONS generations of 13 candidates: record the trials to MCAP, score them, and let
# CMA-ES write the next plan; then the best trial as a Rerun file and a contact sheet, the
# campaign as a Rerun file, and a report with plots (report/index.md). Usage: scripts/demo.sh [OUT_DIR] [GENERATIONS] (default:
# out/demo, 2). Running it again continues where it stopped.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-out/demo}
GENERATIONS=${2:-2}
scripts/setup.sh
# `--tests` too: the same build as scripts/test.sh's. Building the binaries alone resolves a
# different feature set (tempfile, a dev-dependency, adds rustix features), and cargo would
# then build polars and rerun a second time for the tests.
cargo build --release --workspace --bins --tests
BIN=${CARGO_TARGET_DIR:-target}/release
CAMPAIGN="$OUT/pen2-full"
mkdir -p "$OUT"
[ -f "$CAMPAIGN/state.json" ] || "$BIN/softspin" optimize init --object pen2 --space full --out "$CAMPAIGN"
for ((g = 0; g < GENERATIONS; g++)); do
  GEN=$(printf '%s/gen%03d' "$CAMPAIGN" "$g")
  echo "demo: generation $g"
  "$BIN/softspin-record" run --rig sim --object pen2 --plan "$GEN/plan.json" --out "$GEN/trials" --seed 1
  "$BIN/softspin" score "$GEN/trials" --out "$GEN/scores.parquet" --frames "$GEN/frames.parquet" \
    --cache "$OUT/cache" || true   # failed trials are rows with errors; the step refuses them
  [ -f "$(printf '%s/gen%03d/plan.json' "$CAMPAIGN" $((g + 1)))" ] || "$BIN/softspin" optimize step "$CAMPAIGN"
done
BEST=$(python3 -c "import json,sys; b=json.load(open(sys.argv[1])); print(f\"{b['candidate']} (generation {b['generation']}, reward {b['reward']:.3f})\")" "$CAMPAIGN/best.json")
BEST_ID=$(python3 -c "import json,sys; b=json.load(open(sys.argv[1])); print(b['candidate'], b['generation'])" "$CAMPAIGN/best.json")
read -r ID G <<<"$BEST_ID"
TRIAL=$(printf '%s/gen%03d/trials/%s.mcap' "$CAMPAIGN" "$G" "$ID")
"$BIN/softspin-record" contact-sheet "$TRIAL" --out "$OUT/best-contact-sheet.png"
"$BIN/softspin" viz "$TRIAL" --out "$OUT/best-trial.rrd" --cache "$OUT/cache"
"$BIN/softspin" viz "$CAMPAIGN" --out "$OUT/campaign.rrd" --cache "$OUT/cache"
"$BIN/softspin" report "$CAMPAIGN" --out "$OUT/report"
echo
echo "demo: campaign in $CAMPAIGN; best so far: $BEST"
echo "demo: scores per generation in $CAMPAIGN/gen*/scores.parquet (polars.read_parquet)"
echo "demo: best trial $TRIAL (open in Foxglove); contact sheet $OUT/best-contact-sheet.png"
echo "demo: Rerun: .venv/bin/rerun $OUT/best-trial.rrd   (and $OUT/campaign.rrd; rerun-sdk 0.36.3)"
echo "demo: report with plots: $OUT/report/index.md"
