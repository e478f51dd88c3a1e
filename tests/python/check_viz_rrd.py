"""Reads a `softspin viz` recording back with rerun-sdk and checks it against the scoring
tables; prints what it found as JSON and exits non-zero on the first mismatch.

    check_viz_rrd.py trial RRD SCORES.parquet FRAMES.parquet
        entity paths, frames and images, and every plotted estimate against the tables
        (theta_z, unwrapped theta_z, points, held: equal values at equal frames; the running
        reward, r_rot and p_fall end at the trial's values).
    check_viz_rrd.py campaign RRD CAMPAIGN_DIR
        candidate rewards per generation against genNNN/scores.parquet, the CMA-ES history,
        and the best trial's recording.
    check_viz_rrd.py live RRD CAMPAIGN_DIR
        a live view's file (CAMPAIGN/live.rrd): one trial recording per scored trial, whose
        unwrapped theta_z equals genNNN/frames.parquet and whose running reward, r_rot and
        p_fall end at genNNN/scores.parquet's values; the campaign recording's candidate
        rewards per generation.
"""

import json
import math
import sys
from pathlib import Path

import polars as pl
import pyarrow as pa
from rerun.experimental import RrdReader

TRIAL_ENTITIES = [
    "/world/camera",
    "/world/camera/image",
    "/world/camera/image/rgb",
    "/world/camera/image/depth",
    "/world/camera/image/mask",
    "/world/camera/image/markers",
    "/world/camera/points/segmented",
    "/world/camera/points/kept",
    "/world/camera/fingertip_box",
    "/world/camera/axis",
    "/world/arm",
    "/plots/theta_z_rad/estimate",
    "/plots/theta_z_unwrapped_rad/estimate",
    "/plots/points/kept",
    "/plots/held/estimate",
    "/plots/reward/running",
    "/plots/reward/r_rot_turns",
    "/plots/reward/p_fall",
    "/trial/phase",
    "/trial/summary",
]
TRUTH_ENTITIES = [
    "/world/camera/image/truth_mask",
    "/world/camera/image/truth_markers",
    "/world/camera/truth_axis",
    "/plots/theta_z_unwrapped_rad/truth",
    "/plots/held/truth",
]


def fail(message):
    print(message, file=sys.stderr)
    sys.exit(1)


TIMELINES = ["frame", "time", "generation"]
# Series plotted per scored frame, on both the frame and the time timelines.
PLOTS_AT_FRAMES = [
    "/plots/theta_z_rad/estimate",
    "/plots/theta_z_unwrapped_rad/estimate",
    "/plots/points/kept",
    "/plots/held/estimate",
    "/plots/reward/running",
]
# Components whose values are read; the others are only checked for presence.
VALUES = ["Scalars:scalars"]


def rows_by_entity(reader, store):
    """entity path -> list of (timeline values, component values) rows; timelines as integers
    (frame index, nanoseconds, generation), components other than VALUES as True."""
    out = {}
    for chunk in reader.stream(store=store).to_chunks():
        batch = chunk.to_record_batch()
        names = batch.schema.names
        timelines = [n for n in TIMELINES if n in chunk.timeline_names and n in names]
        components = [n for n in names if ":" in n]
        data = {n: batch.column(n).cast(pa.int64()).to_pylist() for n in timelines}
        for n in components:
            col = batch.column(n)
            data[n] = col.to_pylist() if n in VALUES else col.is_valid().to_pylist()
        rows = out.setdefault(chunk.entity_path, [])
        for i in range(batch.num_rows):
            times = {n: data[n][i] for n in timelines}
            comps = {n: data[n][i] for n in components if data[n][i] not in (None, False)}
            rows.append((times, comps))
    return out


def series(rows, entity):
    """frame -> scalar of a plotted series (one value per row)."""
    out = {}
    for times, comps in rows.get(entity, []):
        if "Scalars:scalars" in comps and "frame" in times:
            values = comps["Scalars:scalars"]
            if len(values) != 1:
                fail(f"{entity}: {len(values)} values at frame {times['frame']}")
            out[times["frame"]] = values[0]
    return out


def equal_series(name, got, want):
    if set(got) != set(want):
        fail(f"{name}: frames {sorted(set(got) ^ set(want))[:10]} differ between rrd and table")
    for f, w in want.items():
        if got[f] != w:
            fail(f"{name}: frame {f}: rrd {got[f]!r}, table {w!r}")
    return len(want)


def recordings(reader, app_id):
    return [s for s in reader.recordings() if s.application_id == app_id]


def check_trial_rows(rows, name):
    missing = [e for e in TRIAL_ENTITIES if e not in rows]
    if missing:
        fail(f"{name}: entities missing: {missing}")
    # Colour is JPEG (EncodedImage:blob); raw pixels (Image:buffer) in files from before.
    rgb = [
        t
        for t, c in rows["/world/camera/image/rgb"]
        if "EncodedImage:blob" in c or "Image:buffer" in c
    ]
    frames = sorted({t["frame"] for t in rgb})
    if frames != list(range(len(frames))):
        fail(f"{name}: colour frames are not 0..n-1: {frames[:5]}...")
    return rgb, frames


def check_plot_times(rows, times, name):
    """Every plotted value sits at its own frame's time (`times`: frame -> ns, of the frames
    whose images were logged)."""
    for entity in PLOTS_AT_FRAMES:
        for t, _ in rows.get(entity, []):
            f = t.get("frame")
            if f in times and t.get("time") != times[f]:
                fail(
                    f"{name} {entity}: frame {f} plotted at {t.get('time')} ns, the frame's "
                    f"time is {times[f]} ns"
                )


def check_trial(rrd, scores_path, frames_path):
    reader = RrdReader(rrd)
    stores = recordings(reader, "softspin_trial")
    if len(stores) != 1:
        fail(f"{rrd}: {len(stores)} softspin_trial recordings, expected 1")
    rows = rows_by_entity(reader, stores[0])
    rgb, frames = check_trial_rows(rows, rrd)
    has_truth = all(e in rows for e in TRUTH_ENTITIES)

    scores = pl.read_parquet(scores_path)
    table = pl.read_parquet(frames_path).sort("frame")
    if scores.height != 1 or scores["error"][0] is not None:
        fail(f"{scores_path}: expected one scored trial")
    # Scoring starts at the prompt frame (the first whose markers are seen).
    prompt = int(scores["prompt_frame"][0])
    if table.height != len(frames) - prompt:
        fail(f"{rrd}: {len(frames)} frames from prompt frame {prompt}, {frames_path} has {table.height}")
    # Frame times: the rrd's `time` timeline is the table's time_secs.
    times = {t["frame"]: t["time"] for t in rgb}
    for f, secs in zip(table["frame"], table["time_secs"]):
        if abs(times[f] * 1e-9 - secs) > 1e-9:
            fail(f"frame {f}: time {times[f]} ns in the rrd, {secs} s in the table")
    check_plot_times(rows, times, rrd)

    def column(name, cast=float):
        return {
            f: cast(v) for f, v in zip(table["frame"], table[name]) if v is not None
        }

    n_theta = equal_series(
        "theta_z_rad", series(rows, "/plots/theta_z_rad/estimate"), column("theta_z_rad")
    )
    equal_series(
        "theta_z_unwrapped_rad",
        series(rows, "/plots/theta_z_unwrapped_rad/estimate"),
        column("theta_z_unwrapped_rad"),
    )
    equal_series("points", series(rows, "/plots/points/kept"), column("points"))
    equal_series(
        "held",
        series(rows, "/plots/held/estimate"),
        column("held", lambda b: 1.0 if b else 0.0),
    )
    last = len(frames) - 1
    for entity, col in [
        ("/plots/reward/running", "reward"),
        ("/plots/reward/r_rot_turns", "r_rot_turns"),
        ("/plots/reward/p_fall", "p_fall"),
    ]:
        got = series(rows, entity)
        if len(got) != table.height:
            fail(f"{entity}: {len(got)} values for {table.height} scored frames")
        if not math.isclose(got[last], scores[col][0], rel_tol=0, abs_tol=0):
            fail(f"{entity}: last value {got[last]!r}, {scores_path} {col} {scores[col][0]!r}")
    blueprints = [b for b in reader.blueprints() if b.application_id == "softspin_trial"]
    return {
        "frames": len(frames),
        "images": len(rgb),
        "theta_z_compared": n_theta,
        "reward": scores["reward"][0],
        "success": bool(scores["success"][0]),
        "has_truth": has_truth,
        "has_blueprint": bool(blueprints),
        "prompt_frame": prompt,
        "entities": len(rows),
    }


def check_campaign(rrd, camp):
    reader = RrdReader(rrd)
    stores = recordings(reader, "softspin_campaign")
    if len(stores) != 1:
        fail(f"{rrd}: {len(stores)} softspin_campaign recordings, expected 1")
    rows = rows_by_entity(reader, stores[0])
    for e in ["/campaign/reward/candidates", "/campaign/cmaes/sigma", "/campaign/summary"]:
        if e not in rows:
            fail(f"{rrd}: entity {e} missing")
    candidates = 0
    generations = 0
    for times, comps in rows["/campaign/reward/candidates"]:
        if "Scalars:scalars" not in comps:
            continue
        g = times["generation"]
        table = pl.read_parquet(Path(camp) / f"gen{g:03d}" / "scores.parquet")
        want = sorted(table["reward"].to_list())
        got = sorted(comps["Scalars:scalars"])
        if got != want:
            fail(f"generation {g}: rewards {got} in the rrd, {want} in its scores.parquet")
        best = series_at(rows, "/campaign/reward/best", g)
        if best != max(want):
            fail(f"generation {g}: best {best}, table max {max(want)}")
        candidates += len(got)
        generations += 1
    sigma = [c for _, c in rows["/campaign/cmaes/sigma"] if "Scalars:scalars" in c]
    means = {e for e in rows if e.startswith("/campaign/cmaes/mean/")}
    trials = recordings(reader, "softspin_trial")
    best_frames = None
    if trials:
        trows = rows_by_entity(reader, trials[0])
        _, frames = check_trial_rows(trows, f"{rrd} (best trial)")
        best_frames = len(frames)
    return {
        "generations": generations,
        "candidates": candidates,
        "sigma_points": len(sigma),
        "mean_parameters": len(means),
        "recordings": len(reader.recordings()),
        "best_trial_frames": best_frames,
    }


def series_at(rows, entity, generation):
    for times, comps in rows.get(entity, []):
        if times.get("generation") == generation and "Scalars:scalars" in comps:
            return comps["Scalars:scalars"][0]
    return None


def check_live(rrd, camp):
    reader = RrdReader(rrd)
    camp = Path(camp)
    trials = recordings(reader, "softspin_trial")
    by_candidate = {}
    for store in trials:
        # Recording ids end with the trial's file name (CANDIDATE.mcap).
        by_candidate[str(store.recording_id)] = store
    compared = 0
    generations = sorted(camp.glob("gen*/scores.parquet"))
    if not generations:
        fail(f"{camp}: no scored generation")
    expected = 0
    for scores_path in generations:
        scores = pl.read_parquet(scores_path)
        frames = pl.read_parquet(scores_path.with_name("frames.parquet"))
        for row in scores.iter_rows(named=True):
            if row["error"] is not None:
                continue
            name = f"{row['candidate']}.mcap"
            stores = [s for rid, s in by_candidate.items() if rid.endswith("--" + name)]
            if not stores and not (scores_path.parent / "trials" / name).exists():
                # No file to show: never recorded (--score seen), or pruned before it was sent.
                continue
            expected += 1
            if len(stores) != 1:
                fail(f"{rrd}: {len(stores)} recordings of trial {name}, expected 1")
            rows = rows_by_entity(reader, stores[0])
            missing = [e for e in TRIAL_ENTITIES if e not in rows]
            if missing:
                fail(f"{name}: entities missing: {missing}")
            rgb = [t for t, c in rows["/world/camera/image/rgb"] if "EncodedImage:blob" in c]
            check_plot_times(rows, {t["frame"]: t["time"] for t in rgb}, name)
            table = frames.filter(pl.col("trial_id") == row["trial_id"]).sort("frame")
            want = {
                f: float(v)
                for f, v in zip(table["frame"], table["theta_z_unwrapped_rad"])
                if v is not None
            }
            equal_series(
                f"{name} theta_z_unwrapped_rad",
                series(rows, "/plots/theta_z_unwrapped_rad/estimate"),
                want,
            )
            for entity, col in [
                ("/plots/reward/running", "reward"),
                ("/plots/reward/r_rot_turns", "r_rot_turns"),
                ("/plots/reward/p_fall", "p_fall"),
            ]:
                got = series(rows, entity)
                if not got:
                    fail(f"{name}: {entity} missing")
                last = got[max(got)]
                if not math.isclose(last, row[col], rel_tol=0, abs_tol=0):
                    fail(f"{name}: {entity} ends at {last!r}, {scores_path} {col} {row[col]!r}")
            compared += 1
    camps = recordings(reader, "softspin_campaign")
    if not camps:
        fail(f"{rrd}: no softspin_campaign recording")
    sent = 0
    for store in camps:
        rows = rows_by_entity(reader, store)
        sent += len(rows.get("/campaign/reward/candidates", []))
    return {
        "trial_recordings": len(trials),
        "trials_compared": compared,
        "trials_scored": expected,
        "campaign_recordings": len(camps),
        "generations_sent": sent,
    }


def main():
    if len(sys.argv) == 4 and sys.argv[1] == "live":
        out = check_live(*sys.argv[2:])
        print(json.dumps(out))
        return
    if len(sys.argv) == 5 and sys.argv[1] == "trial":
        out = check_trial(*sys.argv[2:])
    elif len(sys.argv) == 4 and sys.argv[1] == "campaign":
        out = check_campaign(*sys.argv[2:])
    else:
        fail(__doc__)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
