"""Opens softspin's score tables with Python polars and checks the columns a user relies on.
Usage: read_tables.py SCORES.parquet FRAMES.parquet. Prints a JSON summary."""

import json
import sys

import polars as pl

TRIAL_COLUMNS = ["trial_id", "path", "object", "campaign", "generation", "candidate",
                 "s0_deg", "s1_deg", "s2_deg", "s3_deg", "s4_deg", "s5_deg",
                 "catch_delay_secs", "grasp_offset_mm", "r_rot_turns", "p_fall", "reward",
                 "success", "frame_count", "error"]
FRAME_COLUMNS = ["trial_id", "frame", "time_secs", "points", "held", "theta_x_rad",
                 "theta_y_rad", "theta_z_rad", "theta_z_unwrapped_rad"]

trials = pl.read_parquet(sys.argv[1])
frames = pl.read_parquet(sys.argv[2])
missing = [c for c in TRIAL_COLUMNS if c not in trials.columns] + \
          [c for c in FRAME_COLUMNS if c not in frames.columns]
if missing:
    sys.exit(f"missing columns: {missing}")
print(json.dumps({
    "trials": trials.height,
    "frames": frames.height,
    "success": trials["success"].to_list(),
    "reward": trials["reward"].to_list(),
    "frames_per_trial": frames.group_by("trial_id").len().sort("trial_id")["len"].to_list(),
    "dtypes": {c: str(t) for c, t in zip(trials.columns, trials.dtypes)},
}))
