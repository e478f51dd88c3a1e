"""Compares camera-scored trials with the ground truth of the same trials: for every scored
trial of the given campaign folders (camera-scored `softspin campaign` or `table1` output; the
trial files need not be kept), it reruns the trial's physics on its own trial seed
(`softspin-record-bench ground-truth`, seed = trial_seed(campaign seed, plan, candidate)) and
prints, per object, how the old mirror's reward (rotation until the drop minus the fraction
of the trial after it) and the seen reward (the camera's modelled from the ground truth,
recorder/sim/src/seen.rs) differ from the camera's, and whether the labels agree.

Usage: .venv/bin/python tests/python/seen_vs_camera.py CAMPAIGN_DIR...
Development aid (docs/learning-loop.md, "Findings")."""

import glob
import json
import os
import subprocess
import sys
from collections import defaultdict

import numpy as np
import polars as pl

BENCH = "target/release/softspin-record-bench"
MASK = (1 << 64) - 1


def mix64(z):
    """schemas/src/rng.rs: the SplitMix64 finaliser."""
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
    return z ^ (z >> 31)


def derive_seed(seed, parts):
    """schemas/src/rng.rs: FNV-1a over the parts, each ended by a zero byte, then mixed."""
    h = 0xCBF29CE484222325 ^ seed
    for p in parts:
        for b in list(p.encode()) + [0]:
            h = ((h ^ b) * 0x100000001B3) & MASK
    return mix64(h)


def pairs(campaign):
    """(object, camera row, ground-truth row) for every scored trial of the campaign."""
    settings = json.load(open(os.path.join(campaign, "campaign.json")))
    if settings.get("scoring", "camera") != "camera":
        sys.exit(f"{campaign} was not scored from the camera")
    obj = settings["object"]
    plans = glob.glob(f"{campaign}/gen*/plan.json") + glob.glob(f"{campaign}/confirm/**/plan.json",
                                                                   recursive=True)
    for plan_path in sorted(plans):
        folder = os.path.dirname(plan_path)
        scores_path = os.path.join(folder, "scores.parquet")
        if not os.path.exists(scores_path):
            continue
        plan = json.load(open(plan_path))
        scores = {r["trial_id"]: r for r in pl.read_parquet(scores_path).to_dicts()}
        lines = [json.dumps({"action": c["action"],
                             "seed": derive_seed(settings["seed"],
                                                 [plan["campaign"], str(plan["generation"]), c["id"]])})
                 for c in plan["candidates"]]
        # The campaign's camera (an empty or missing name: the ideal camera).
        camera = settings.get("camera") or "ideal"
        out = subprocess.run([BENCH, "ground-truth", obj, "0", "--camera", camera],
                             input="\n".join(lines) + "\n",
                             capture_output=True, text=True, check=True).stdout.splitlines()
        for c, truth in zip(plan["candidates"], out):
            cam = scores.get(f"{plan['campaign']}/{c['id']}")
            if cam is not None and cam["reward"] is not None:
                yield obj, cam, json.loads(truth)


def main():
    by_object = defaultdict(list)
    for campaign in sys.argv[1:]:
        for obj, cam, truth in pairs(campaign):
            by_object[obj].append((cam, truth))
    print("| object | trials | labels agree | old mirror - camera: mean, sd, max | "
          "seen - camera: mean, sd, max, over 0.1 |")
    print("|---|---|---|---|---|")
    for obj, rows in sorted(by_object.items()):
        cam = np.array([c["reward"] for c, _ in rows])
        old = np.array([t["reward"] for _, t in rows]) - cam
        seen = np.array([t["seen_reward"] for _, t in rows]) - cam
        agree = sum(c["success"] == t["success"] for c, t in rows)
        print(f"| {obj} | {len(rows)} | {agree} | {old.mean():+.3f}, {old.std():.3f}, "
              f"{abs(old).max():.2f} | {seen.mean():+.3f}, {seen.std():.3f}, "
              f"{abs(seen).max():.2f}, {(abs(seen) > 0.1).sum()} |")


if __name__ == "__main__":
    main()
