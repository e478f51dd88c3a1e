#!/usr/bin/env bash
# Takes docs/screenshots/live-view.png (the last trial's recording) and
# docs/screenshots/live-campaign.png (the campaign's recording) of the Rerun live view: a real
# Rerun viewer, the venv's (`rerun --headless`: egui_kittest offscreen, software-rendered with
# Mesa's lavapipe; no X server needed), receives `softspin campaign --live` of a small simulated
# campaign as it runs; the Python SDK's ViewerClient.save_screenshot then asks it for the frame.
#
# Needs: target/release/softspin built, the venv (.venv: rerun-sdk, as scripts/setup.sh installs)
# and a Vulkan driver (apt-get install mesa-vulkan-drivers, for lavapipe where there is no GPU).
#   scripts/screenshot-live.sh [OUT_DIR]          # default docs/screenshots
#   CAMPAIGN=DIR scripts/screenshot-live.sh       # `softspin watch` an existing campaign instead
# Environment: PORT (19899), GENERATIONS (6), POPSIZE (4), SEED (1), JOBS (1), MEMORY_LIMIT
# (the viewer's, 4GB), SHOT_TMP (kept: the campaign, its
# live.rrd and the viewer's log; default a fresh /tmp dir, removed at exit).
# About 2 minutes on 2 cores. The viewer's window is 1600x1000; the PNGs are 1600x1000.
set -euo pipefail
cd "$(dirname "$0")/.."
outdir=${1:-docs/screenshots}
mkdir -p "$outdir"
outdir=$(cd "$outdir" && pwd)
port=${PORT:-19899}
url="rerun+http://127.0.0.1:$port/proxy"
if [[ -n ${SHOT_TMP:-} ]]; then
    tmp=$SHOT_TMP keep=1
else
    tmp=$(mktemp -d /tmp/softspin-shot.XXXXXX) keep=0  # removed at exit (the .rrd is ~400 MB)
fi
mkdir -p "$tmp"
py=.venv/bin/python

# The viewer in a session of its own: `.venv/bin/rerun` is a Python shim whose child is the
# viewer, so the whole group is ended at exit.
XDG_RUNTIME_DIR=$tmp setsid .venv/bin/rerun --headless --port "$port" --window-size 1600x1000 \
    --memory-limit "${MEMORY_LIMIT:-4GB}" >"$tmp/viewer.log" 2>&1 &
viewer=$!
trap 'kill -- -$viewer 2>/dev/null || true; ((keep)) || rm -rf "$tmp"' EXIT
for _ in $(seq 60); do
    grep -q "Headless viewer running" "$tmp/viewer.log" && break
    kill -0 "$viewer" 2>/dev/null || { cat "$tmp/viewer.log"; exit 1; }
    sleep 1
done

if [[ -n ${CAMPAIGN:-} ]]; then
    camp=$CAMPAIGN
    target/release/softspin watch "$camp" --live "$url" --save "$tmp/live.rrd"
    rrd=$tmp/live.rrd
else
    camp=$tmp/camp
    target/release/softspin campaign --rig sim --object pen1 --generations "${GENERATIONS:-6}" \
        --popsize "${POPSIZE:-4}" --seed "${SEED:-1}" --jobs "${JOBS:-1}" --out "$camp" --live "$url"
    rrd=$camp/live.rrd
fi
# The campaign recording's id (the same id brings the viewer back to it below).
campaign_id=$( (.venv/bin/rerun rrd print "$rrd" 2>/dev/null || true) |
    grep -m1 -A2 '"softspin_campaign",' | sed -n 's/^ *"\(live-[^"]*\)",$/\1/p' | head -1)
[[ -n $campaign_id ]] || { echo "no softspin_campaign recording in $rrd" >&2; exit 1; }

# Waits for the viewer to take in what was sent, then asks it for a screenshot.
shot() {
    rm -f "$1"
    sleep "${2:-15}"
    "$py" -c 'import sys; from rerun.experimental import ViewerClient
ViewerClient.connect(sys.argv[1]).save_screenshot(sys.argv[2])' "$url" "$1"
    for _ in $(seq 60); do [[ -s $1 ]] && break; sleep 1; done
    [[ -s $1 ]] || { echo "no screenshot $1" >&2; exit 1; }
    echo "wrote $1"
}

# 1. The viewer shows the last recording that arrived: the campaign's last trial, its time
#    cursor at the end, as the live view leaves it.
shot "$outdir/live-view.png"

# 2. The campaign's recording: a blueprint sent with make_active switches the viewer to its
#    application. This one is the viewer's own default layout (auto views, every series apart)
#    with the selection panel collapsed, which would show this client's store info (Python SDK)
#    in place of softspin's.
"$py" - "$url" "$campaign_id" <<'EOF'
import sys
import rerun as rr
import rerun.blueprint as rrb
url, rid = sys.argv[1:]
rec = rr.RecordingStream("softspin_campaign", recording_id=rid)
rec.connect_grpc(url)
rec.send_blueprint(rrb.Blueprint(rrb.SelectionPanel(state="collapsed")), make_active=True, make_default=False)
rec.flush()
EOF
shot "$outdir/live-campaign.png" 10
