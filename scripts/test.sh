#!/usr/bin/env bash
# The test command: installs what is missing, builds the binaries the CLI tests run, then runs
# every test of the workspace in release mode (the one profile tests, benchmarks and the demo
# share, so the dependency tree is built once). Ends with one line totalling every test binary.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
# The binaries and the test targets in one build: with `--bins` alone cargo resolves another
# feature set (tempfile, a dev-dependency, adds rustix features) and builds polars and rerun
# twice.
cargo build --release --workspace --bins --tests
log=$(mktemp)
# The tests' own Slurm daemons and device locks, in folders of this run: stopped and removed
# at the end, whatever the end, so nothing this script started is left running.
scratch=$(mktemp -d)
export SOFTSPIN_SLURM_DIR="$scratch/slurm" SOFTSPIN_LOCK_DIR="$scratch/locks"
cleanup() {
  if [ -d "$SOFTSPIN_SLURM_DIR" ]; then
    scripts/slurm/local-cluster.sh stop >/dev/null 2>&1 || true
  fi
  rm -rf "$log" "$scratch"
}
trap cleanup EXIT
status=0
cargo test --release --workspace --lib --bins --tests 2>&1 | tee "$log" || status=$?
awk '/^test result:/ { for (i = 1; i <= NF; i++) { if ($(i+1) ~ /^passed/) p += $i; if ($(i+1) ~ /^failed/) f += $i } }
     END { printf "softspin: %d passed, %d failed\n", p, f }' "$log"
exit "$status"
