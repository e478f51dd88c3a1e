#!/usr/bin/env bash
# The test command: installs what is missing, builds the binaries the CLI tests run, then runs
# every test of the workspace in release mode (the one profile tests, benchmarks and the demo
# share, so the dependency tree is built once).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cargo build --release --workspace --bins
cargo test --release --workspace
