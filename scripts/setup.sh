#!/usr/bin/env bash
# Installs what softspin's build, tests and demo need on a fresh Debian machine. Idempotent:
# it skips what is already there. Python tools go into ./.venv (interoperability tests).
set -euo pipefail
cd "$(dirname "$0")/.."

need_apt=()
command -v cc >/dev/null 2>&1 || need_apt+=(build-essential)
command -v pkg-config >/dev/null 2>&1 || need_apt+=(pkg-config)
python3 -c 'import venv, ensurepip' >/dev/null 2>&1 || need_apt+=(python3-venv)
# The opencv crate binds Debian's OpenCV through libclang.
pkg-config --exists opencv4 2>/dev/null || need_apt+=(libopencv-dev)
[ -n "$(ls /usr/lib/llvm-*/lib/libclang.so* 2>/dev/null)" ] || need_apt+=(libclang-dev)
command -v clang >/dev/null 2>&1 || need_apt+=(clang)
# `softspin export lerobot` encodes through ffmpeg (Debian's links SVT-AV1, x264, x265).
command -v ffmpeg >/dev/null 2>&1 || need_apt+=(ffmpeg)
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "setup: installing ${need_apt[*]} with apt-get"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq "${need_apt[@]}"
fi

# A one-node Slurm for the cluster tests (tests/integration/slurm_cli.rs start it with
# scripts/slurm/local-cluster.sh, configured in /tmp, never /etc): Debian's slurm-wlm and munge,
# about 10 MB. Only as root (slurmd must be root); SOFTSPIN_SKIP_SLURM=1 leaves them out, and
# without them those tests skip, saying why.
if [ "$(id -u)" = 0 ] && [ -z "${SOFTSPIN_SKIP_SLURM:-}" ] && command -v apt-get >/dev/null 2>&1 &&
  ! { command -v sbatch && command -v slurmd && command -v munged; } >/dev/null 2>&1; then
  echo "setup: installing slurm-wlm and munge with apt-get (SOFTSPIN_SKIP_SLURM=1 to skip)"
  export DEBIAN_FRONTEND=noninteractive
  { apt-get update -qq && apt-get install -y -qq --no-install-recommends slurm-wlm munge; } ||
    echo "setup: could not install slurm-wlm and munge; the Slurm tests will skip" >&2
fi

if ! command -v cargo >/dev/null 2>&1; then
  echo "setup: cargo not found; install the Rust toolchain (rustup) first" >&2
  exit 1
fi

# Python venv for the interoperability tests (the `mcap` package reads our trial files).
VENV=.venv
REQ=scripts/requirements.txt
STAMP="$VENV/.requirements.sha256"
want=$(sha256sum "$REQ" | cut -d' ' -f1)
if [ ! -x "$VENV/bin/python" ]; then
  echo "setup: creating $VENV"
  python3 -m venv "$VENV"
fi
if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$want" ]; then
  echo "setup: installing Python packages from $REQ"
  "$VENV/bin/python" -m pip install -q --disable-pip-version-check -r "$REQ"
  echo "$want" > "$STAMP"
fi
echo "setup: ok"
