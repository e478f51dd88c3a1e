"""Checks a LeRobot v3.0 dataset written by `softspin export lerobot` against the trials it
was made from, reading the trials with the `mcap` package (not softspin's reader) and the
dataset with pandas, pyarrow and PyAV (LeRobot's own readers need torch):

- meta/info.json: version, fps, totals, features (names, shapes, video and depth info);
- meta/tasks.parquet read with pandas: the task text is the index, one per object;
- the episodes table: lengths, index ranges, the action (s, d, g) and the reward, r_rot,
  p_fall and label equal to the scores tables given;
- the data table: observation.state and action equal to the trial's servo positions, arm
  pose and goals held at each frame's time; timestamp = frame_index / fps;
- meta/stats.json against numpy over the trials' values and pixels;
- the colour and depth frames of the first and last episode decoded with PyAV at the
  timestamps LeRobot asks for (from_timestamp + frame_index / fps, within 1e-4 s): colour at
  PSNR >= --min-psnr dB, depth dequantised within LeRobot's quantisation step.

A ROS 2 bag made from a trial by write_rosbag.py --joints holds the trial's frames, servo
positions and goals: its dataset is checked against that trial (--stems names the bag's file
stem for the scores and actions tables, --no-arm: a bag has no arm pose).

    check_lerobot.py DATASET --trials T0.mcap T1.mcap ... [--scores scores.parquet ...]
                     [--actions actions.csv] [--no-depth] [--robot-type NAME]

Exits 1 with the failures listed; prints a JSON summary.
"""

import argparse
import bisect
import json
import math
import sys
from pathlib import Path

import av
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

TOL_S = 1e-4
QMAX = 4095
DEPTH_MIN, DEPTH_MAX, SHIFT = 0.01, 10.0, 3.5
SERVOS = ["m1a_deg", "m1b_deg", "m2a_deg", "m2b_deg", "m3a_deg", "m3b_deg"]
ARM = ["arm_x_m", "arm_y_m", "arm_z_m", "arm_qx", "arm_qy", "arm_qz", "arm_qw"]
failures = []


def check(ok, what):
    if not ok:
        failures.append(what)
    return ok


def read_trial(path):
    """Frames (time, rgb, depth), servo states, goals, arm poses and metadata of a trial."""
    color, depth, states, goals, arm, meta, calib = {}, {}, [], [], [], None, None
    with open(path, "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        for _s, ch, m, msg in r.iter_decoded_messages():
            t = m.log_time
            if ch.topic == "/camera/color/image_raw":
                color[t] = msg
            elif ch.topic == "/camera/depth/image_raw":
                depth[t] = msg
            elif ch.topic == "/hand/servo_state":
                pos = {s.servo_id: s.position_deg for s in msg.servos}
                states.append((t, [pos[i] for i in range(6)]))
            elif ch.topic == "/hand/servo_command":
                goals.append((t, {g.servo_id: g.target_deg for g in msg.targets}))
            elif ch.topic == "/arm/pose":
                p, q = msg.pose.position, msg.pose.orientation
                arm.append((t, [p.x, p.y, p.z, q.x, q.y, q.z, q.w]))
            elif ch.topic == "/trial/metadata":
                meta = msg
            elif ch.topic == "/camera/calibration":
                calib = msg
    held, cur = [], {}
    for t, g in goals:
        cur.update(g)
        if len(cur) == 6:
            held.append((t, [cur[i] for i in range(6)]))
    times = sorted(set(color) & set(depth))
    return dict(times=times, color=color, depth=depth, states=states, goals=held, arm=arm,
                meta=meta, w=calib.width, h=calib.height)


def hold(samples, t):
    samples = sorted(samples, key=lambda s: s[0])
    ts = [s[0] for s in samples]
    i = bisect.bisect_right(ts, t) - 1
    return samples[max(i, 0)][1]


def rgb_of(trial, t):
    return np.frombuffer(trial["color"][t].data, np.uint8).reshape(trial["h"], trial["w"], 3)


def mm_of(trial, t):
    return np.frombuffer(trial["depth"][t].data, "<u2").reshape(trial["h"], trial["w"])


def quantise(mm):
    d = mm.astype(np.float64)
    lo, hi = math.log(DEPTH_MIN * 1000 + SHIFT * 1000), math.log(DEPTH_MAX * 1000 + SHIFT * 1000)
    norm = (np.log(d + SHIFT * 1000) - lo) / (hi - lo)
    return np.clip(np.rint(norm * QMAX), 0, QMAX).astype(np.int64)


def dequantise(code):
    lo, hi = math.log(DEPTH_MIN + SHIFT), math.log(DEPTH_MAX + SHIFT)
    m = np.exp(lo + code.astype(np.float64) / QMAX * (hi - lo)) - SHIFT
    return np.clip(m, DEPTH_MIN, DEPTH_MAX) * 1000.0


def decode_at(path, timestamps, depth):
    """LeRobot's PyAV lookup: seek to the key frame before the first time, decode forward,
    take the nearest frame of each time, refuse one farther than 1e-4 s."""
    frames, loaded = [], []
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        c.seek(round(min(timestamps) / s.time_base) - 1, backward=True, any_frame=False, stream=s)
        for fr in c.decode(s):
            if fr.pts is None:
                continue
            ts = float(fr.pts * s.time_base)
            frames.append(fr.to_ndarray(format="gray12le" if depth else "rgb24"))
            loaded.append(ts)
            if ts >= max(timestamps):
                break
    out = []
    for q in timestamps:
        k = int(np.argmin([abs(q - x) for x in loaded]))
        check(abs(q - loaded[k]) <= TOL_S, f"{path}: no frame within 1e-4 s of {q:.6f} (nearest {loaded[k]:.6f})")
        out.append(frames[k])
    return out


def stat_close(got, want, what, rel=1e-5, absolute=1e-6):
    got, want = np.asarray(got, np.float64).ravel(), np.asarray(want, np.float64).ravel()
    check(got.shape == want.shape and np.allclose(got, want, rtol=rel, atol=absolute),
          f"{what}: {got.tolist()} != {want.tolist()}")


def numpy_stats(values):
    v = np.asarray(values, np.float64)
    out = dict(min=v.min(0), max=v.max(0), mean=v.mean(0), std=v.std(0))
    for q, k in [(0.01, "q01"), (0.10, "q10"), (0.50, "q50"), (0.90, "q90"), (0.99, "q99")]:
        out[k] = np.quantile(v, q, axis=0)
    return out


def hist_stats(hist, scale):
    """Statistics of the values a histogram counts, as numpy would give them."""
    vals = np.arange(len(hist), dtype=np.float64)
    n = hist.sum()
    cum = np.cumsum(hist)
    mean = (vals * hist).sum() / n
    out = dict(min=vals[hist > 0][0], max=vals[hist > 0][-1], mean=mean,
               std=math.sqrt(((vals - mean) ** 2 * hist).sum() / n))

    def nth(i):
        return vals[np.searchsorted(cum, i, side="right")]

    for q, k in [(0.01, "q01"), (0.10, "q10"), (0.50, "q50"), (0.90, "q90"), (0.99, "q99")]:
        h = (n - 1) * q
        lo = math.floor(h)
        out[k] = nth(lo) + (h - lo) * (nth(min(lo + 1, n - 1)) - nth(lo))
    return {k: v / scale for k, v in out.items()}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dataset")
    ap.add_argument("--trials", nargs="+", required=True)
    ap.add_argument("--scores", nargs="*", default=[])
    ap.add_argument("--actions")
    ap.add_argument("--stems", nargs="*", help="each episode's file stem in the scores and actions tables (a bag's, when --trials names the trial it was made from)")
    ap.add_argument("--no-arm", action="store_true", help="the dataset's state has no arm pose (a bag)")
    ap.add_argument("--no-depth", action="store_true")
    ap.add_argument("--robot-type", default="softspin_sim")
    ap.add_argument("--min-psnr", type=float, default=35.0)
    a = ap.parse_args()
    root = Path(a.dataset)
    info = json.loads((root / "meta/info.json").read_text())
    trials = [read_trial(t) for t in a.trials]
    fps = info["fps"]
    n_frames = [len(t["times"]) for t in trials]

    # info.json
    check(info["codebase_version"] == "v3.0", "codebase_version")
    check(fps == 30, f"fps {fps}")
    check(info["total_episodes"] == len(trials), "total_episodes")
    check(info["total_frames"] == sum(n_frames), f"total_frames {info['total_frames']} != {sum(n_frames)}")
    check(info["robot_type"] == a.robot_type, f"robot_type {info['robot_type']}")
    check(info["splits"] == {"train": f"0:{len(trials)}"}, "splits")
    feats = info["features"]
    has_arm = bool(trials[0]["arm"]) and not a.no_arm
    stems = a.stems or [Path(p).stem for p in a.trials]
    want_state = SERVOS + (ARM if has_arm else [])
    check(feats["observation.state"]["names"] == want_state, f"state names {feats['observation.state']['names']}")
    check(feats["observation.state"]["shape"] == [len(want_state)], "state shape")
    check(feats["action"]["names"] == SERVOS, "action names")
    h, w = trials[0]["h"], trials[0]["w"]
    col = feats["observation.images.color"]
    check(col["dtype"] == "video" and col["shape"] == [h, w, 3], "colour feature")
    check(col["info"]["video.codec"] == "av1" and col["info"]["video.pix_fmt"] == "yuv420p", "colour codec")
    if a.no_depth:
        check("observation.images.depth" not in feats, "depth left out")
    else:
        d = feats["observation.images.depth"]
        check(d["shape"] == [h, w, 1] and d["info"]["is_depth_map"] is True, "depth feature")
        check(d["info"]["video.pix_fmt"] == "gray12le" and d["info"]["video.codec"] == "hevc", "depth codec")
        check(d["info"]["depth_unit"] == "mm" and d["info"]["video.use_log"] is True, "depth info")
        check((d["info"]["video.depth_min"], d["info"]["video.depth_max"], d["info"]["video.shift"])
              == (DEPTH_MIN, DEPTH_MAX, SHIFT), "depth quantisation")

    # tasks.parquet, through pandas as LeRobot reads it
    tasks = pd.read_parquet(root / "meta/tasks.parquet")
    check(tasks.index.name == "task", f"tasks index name {tasks.index.name}")
    objects = []
    for t in trials:
        o = t["meta"].object if t["meta"] else ""
        objects.append(o)
    if a.actions:
        side = pd.read_csv(a.actions).set_index("file_stem")
        objects = [o or side.loc[st, "object"] for o, st in zip(objects, stems)]
    want_tasks = list(dict.fromkeys(f"spin {o} one full turn" for o in objects))
    check(list(tasks.index) == want_tasks, f"tasks {list(tasks.index)} != {want_tasks}")
    check(list(tasks["task_index"]) == list(range(len(want_tasks))), "task_index")
    check(tasks.iloc[0].name == want_tasks[0], "tasks.iloc[0].name")
    check(info["total_tasks"] == len(want_tasks), "total_tasks")

    # episodes table
    eps = pd.concat([pd.read_parquet(p) for p in sorted((root / "meta/episodes").rglob("*.parquet"))])
    eps = eps.sort_values("episode_index").reset_index(drop=True)
    check(list(eps["length"]) == n_frames, f"lengths {list(eps['length'])} != {n_frames}")
    starts = np.cumsum([0] + n_frames[:-1]).tolist()
    check(list(eps["dataset_from_index"]) == starts, "dataset_from_index")
    check(list(eps["dataset_to_index"]) == [s + n for s, n in zip(starts, n_frames)], "dataset_to_index")
    check([list(x) for x in eps["tasks"]] == [[f"spin {o} one full turn"] for o in objects], "episode tasks")
    rows = {}
    for s in a.scores:
        for _, r in pd.read_parquet(s).iterrows():
            rows[Path(r["path"]).stem] = r
    for k, stem in enumerate(stems):
        e = eps.iloc[k]
        r = rows.get(stem)
        if check(r is not None, f"{stem}: no row in the scores tables"):
            for col in ["reward", "r_rot_turns", "p_fall"]:
                check(abs(e[col] - r[col]) < 1e-12, f"{stem}: {col} {e[col]} != {r[col]}")
            check(bool(e["success"]) == bool(r["success"]), f"{stem}: success")
            for col in [f"s{i}_deg" for i in range(6)] + ["catch_delay_secs", "grasp_offset_mm"]:
                check(abs(e[col] - r[col]) < 1e-12, f"{stem}: {col} {e[col]} != {r[col]}")
            check(e["candidate"] == r["candidate"], f"{stem}: candidate {e['candidate']} != {r['candidate']}")

    # data table
    data = pd.concat([pd.read_parquet(p) for p in sorted((root / "data").rglob("*.parquet"))])
    data = data.sort_values("index").reset_index(drop=True)
    check(list(data["index"]) == list(range(sum(n_frames))), "index")
    all_state, all_action = [], []
    for k, t in enumerate(trials):
        d = data[data["episode_index"] == k]
        check(list(d["frame_index"]) == list(range(n_frames[k])), f"episode {k}: frame_index")
        check(np.allclose(d["timestamp"], np.arange(n_frames[k], dtype=np.float64) / fps, atol=1e-6),
              f"episode {k}: timestamp")
        t0 = t["times"][0]
        for i, tf in enumerate(t["times"]):
            want_s = hold(t["states"], tf) + (hold(t["arm"], tf) if has_arm else [])
            want_a = hold(t["goals"], tf)
            got_s, got_a = d["observation.state"].iloc[i], d["action"].iloc[i]
            check(np.allclose(got_s, np.float32(want_s), atol=1e-6), f"episode {k} frame {i}: state {list(got_s)} != {want_s}")
            check(np.allclose(got_a, np.float32(want_a), atol=1e-6), f"episode {k} frame {i}: action")
            all_state.append(np.float32(want_s))
            all_action.append(np.float32(want_a))
        del t0

    # stats.json
    stats = json.loads((root / "meta/stats.json").read_text())
    for key, values in [("observation.state", all_state), ("action", all_action)]:
        want = numpy_stats(values)
        for s, v in want.items():
            stat_close(stats[key][s], v, f"stats {key} {s}")
        check(stats[key]["count"] == [sum(n_frames)], f"stats {key} count")
    colour_hist = np.zeros((3, 256), np.int64)
    depth_hist = np.zeros(65536, np.int64)
    for t in trials:
        for tf in t["times"]:
            rgb = rgb_of(t, tf)
            for c in range(3):
                colour_hist[c] += np.bincount(rgb[..., c].ravel(), minlength=256)
            depth_hist += np.bincount(mm_of(t, tf).ravel(), minlength=65536)
    for c in range(3):
        want = hist_stats(colour_hist[c], 255.0)
        for s, v in want.items():
            stat_close(stats["observation.images.color"][s][c], [[v]], f"stats colour channel {c} {s}")
    if not a.no_depth:
        want = hist_stats(depth_hist, 1.0)
        for s, v in want.items():
            stat_close(stats["observation.images.depth"][s][0], [[v]], f"stats depth {s}")

    # videos of the first and last episode, where LeRobot looks the frames up
    psnrs, depth_err = [], []
    keys = ["observation.images.color"] + ([] if a.no_depth else ["observation.images.depth"])
    for k in sorted({0, len(trials) - 1}):
        t, e = trials[k], eps.iloc[k]
        for key in keys:
            chunk, fidx = int(e[f"videos/{key}/chunk_index"]), int(e[f"videos/{key}/file_index"])
            path = root / info["video_path"].format(video_key=key, chunk_index=chunk, file_index=fidx)
            start = float(e[f"videos/{key}/from_timestamp"])
            check(abs(float(e[f"videos/{key}/to_timestamp"]) - start - n_frames[k] / fps) < 1e-9,
                  f"episode {k}: {key} to_timestamp")
            queries = [start + i / fps for i in range(n_frames[k])]
            decoded = decode_at(path, queries, key.endswith("depth"))
            for i, img in enumerate(decoded):
                tf = t["times"][i]
                if key.endswith("color"):
                    mse = np.mean((img.astype(np.float64) - rgb_of(t, tf)) ** 2)
                    psnrs.append(99.0 if mse == 0 else 10 * math.log10(255.0 ** 2 / mse))
                else:
                    src = mm_of(t, tf)
                    code = img.astype(np.int64)
                    check(np.abs(code - quantise(src)).max() <= 1, f"episode {k} frame {i}: depth codes")
                    back = dequantise(code)
                    valid = src >= DEPTH_MIN * 1000
                    c = np.clip(code, 1, QMAX - 1)
                    step = dequantise(c + 1) - dequantise(c - 1)
                    err = np.abs(back - src)[valid] - (step[valid] / 2 + 1e-6)
                    depth_err.append(float(err.max()) if err.size else -1.0)
                    check(err.size == 0 or err.max() <= 0, f"episode {k} frame {i}: depth off by more than half a step")
                    check(np.all(back[~valid] == DEPTH_MIN * 1000), f"episode {k} frame {i}: invalid depth")
    min_psnr = min(psnrs)
    check(min_psnr >= a.min_psnr, f"colour PSNR {min_psnr:.2f} dB < {a.min_psnr}")
    print(json.dumps({"episodes": len(trials), "frames": sum(n_frames), "min_psnr_db": round(min_psnr, 2),
                      "mean_psnr_db": round(float(np.mean(psnrs)), 2),
                      "depth_worst_margin_mm": max(depth_err) if depth_err else None,
                      "failures": failures[:20]}))
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
