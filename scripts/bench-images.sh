#!/usr/bin/env bash
# Benchmark of `--images jpeg` against raw trials: records N simulated
# trials (varied actions around pen 1's spin, so both labels occur) raw, converts them to
# jpeg (`softspin convert`: the recorder's encoder on the same pixels; with PNG=1 also png),
# scores the sets with the shipped segmenter, and prints the sizes, the largest reward
# difference and the label mismatches against raw.
#
#   scripts/bench-images.sh [OUT_DIR] [N] [JPEG_QUALITY]     (defaults: /tmp/bench-images 50 85)
#
# Binaries from target/release (or $SOFTSPIN_BIN_DIR); Python from .venv. Resumable: finished
# trials, conversions and score tables are kept.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
out="${1:-/tmp/bench-images}"
n="${2:-50}"
q="${3:-85}"
bin="${SOFTSPIN_BIN_DIR:-$root/target/release}"
py="$root/.venv/bin/python"
# ONNX Runtime from the venv's wheel, wherever the binaries and the output are.
if [ -z "${ORT_DYLIB_PATH:-}" ]; then
  ORT_DYLIB_PATH="$(ls "$root"/.venv/lib/python*/site-packages/onnxruntime/capi/libonnxruntime.so* 2>/dev/null | head -1)"
  export ORT_DYLIB_PATH
fi
mkdir -p "$out"

"$py" - "$out/plan.json" "$n" <<'EOF'
import json, random, sys
path, n = sys.argv[1], int(sys.argv[2])
rng = random.Random(18)
cands = []
for i in range(n):
    s = [rng.uniform(-20, -10), rng.uniform(-2, 2), 14 + rng.uniform(-6, 6),
         rng.uniform(-2, 2), rng.uniform(-2, 2), 0.0]
    cands.append({"id": f"c{i:03d}", "action": {
        "servo_deltas_deg": [round(v, 2) for v in s],
        "catch_delay_secs": round(rng.uniform(0.25, 0.5), 3),
        "grasp_offset_mm": round(rng.uniform(-8, 8), 2)}})
json.dump({"campaign": "bench-images", "generation": 0, "object": "pen1", "space": "full",
           "candidates": cands}, open(path, "w"), indent=1)
EOF

t0=$(date +%s)
"$bin/softspin-record" run --rig sim --object pen1 --plan "$out/plan.json" --out "$out/raw" --seed 18 >/dev/null
t1=$(date +%s)
"$bin/softspin" convert "$out/raw" --images jpeg --jpeg-quality "$q" --out "$out/jpeg" 2>/dev/null
t2=$(date +%s)
modes="raw jpeg"
if [ "${PNG:-0}" = 1 ]; then
  "$bin/softspin" convert "$out/raw" --images png --out "$out/png" 2>/dev/null
  modes="raw jpeg png"
fi
t3=$(date +%s)
for mode in $modes; do
  [ -f "$out/$mode.parquet" ] || "$bin/softspin" score "$out/$mode" --out "$out/$mode.parquet" \
      --cache "$out/cache" --jobs 2 2>/dev/null
done
t4=$(date +%s)
echo "bench-images: $n trials; record raw $((t1 - t0)) s, convert jpeg $((t2 - t1)) s, png $((t3 - t2)) s, score $((t4 - t3)) s (other work on the machine makes these noisy)" | tee "$out/timing.txt"

"$py" - "$out" "$q" <<'EOF'
import os, sys
import polars as pl
out, q = sys.argv[1], sys.argv[2]
def sizes(mode):
    d = os.path.join(out, mode)
    return [os.path.getsize(os.path.join(d, f)) for f in sorted(os.listdir(d)) if f.endswith(".mcap")]
raw = pl.read_parquet(f"{out}/raw.parquet").sort("candidate")
for mode in [m for m in ["jpeg", "png"] if os.path.exists(f"{out}/{m}.parquet")]:
    s = sizes(mode)
    other = pl.read_parquet(f"{out}/{mode}.parquet").sort("candidate")
    j = raw.join(other, on="candidate", suffix="_x")
    failed = j.filter(pl.col("error").is_not_null() | pl.col("error_x").is_not_null()).height
    ok = j.filter(pl.col("error").is_null() & pl.col("error_x").is_null())
    diff = (ok["reward"] - ok["reward_x"]).abs()
    mism = ok.filter(pl.col("success") != pl.col("success_x")).height
    label = f"jpeg q{q}" if mode == "jpeg" else mode
    print(f"bench-images: {label:8} mean trial {sum(s)/len(s)/1e6:6.1f} MB (raw {sum(sizes('raw'))/len(s)/1e6:.1f} MB, {sum(sizes('raw'))/sum(s):.1f}x smaller); "
          f"{ok.height} scored, {failed} failed; reward |diff| max {diff.max():.5f} mean {diff.mean():.5f} turn; "
          f"labels differ {mism}; successes raw {ok['success'].sum()} {label} {ok['success_x'].sum()}")
EOF
