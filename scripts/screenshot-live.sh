#!/usr/bin/env bash
# Takes docs/screenshots/live-view.png: a real Rerun viewer (the venv's, software-rendered
# under Xvfb) receiving `softspin watch` of a campaign folder, grabbed with ffmpeg's x11grab.
# Needs Xvfb (apt-get install xvfb) and ffmpeg (scripts/setup.sh installs it).
#   scripts/screenshot-live.sh CAMPAIGN_DIR [OUT.png]
set -euo pipefail
cd "$(dirname "$0")/.."
camp=${1:?usage: scripts/screenshot-live.sh CAMPAIGN_DIR [OUT.png]}
out=${2:-docs/screenshots/live-view.png}
display=:97
port=19897
Xvfb "$display" -screen 0 1600x1000x24 >/dev/null 2>&1 &
xvfb=$!
trap 'kill $viewer $xvfb 2>/dev/null || true' EXIT
sleep 2
DISPLAY=$display .venv/bin/rerun --port "$port" --memory-limit 4GB >/dev/null 2>&1 &
viewer=$!
sleep 15
target/release/softspin watch "$camp" --live "rerun+http://127.0.0.1:$port/proxy"
sleep 20
ffmpeg -loglevel error -y -f x11grab -video_size 1600x1000 -i "$display" -frames:v 1 "$out"
echo "wrote $out"
