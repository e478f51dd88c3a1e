#!/usr/bin/env bash
# Regenerates docs/cli.md, the command-line reference, from the binaries' clap definitions
# (their hidden `help-markdown` subcommand), through the test that checks it.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --workspace --bins --tests
SOFTSPIN_WRITE_CLI_REFERENCE=1 cargo test --release --workspace --lib --bins --tests -- \
  --exact cli_reference::the_committed_cli_reference_is_what_the_binaries_generate
echo "wrote docs/cli.md"
