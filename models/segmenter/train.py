#!/usr/bin/env python3
"""Trains softspin's small SAM-style pen segmenter and exports it as two ONNX graphs with
SAM 2's "layout A" tensor names (image encoder + mask decoder with mask_input feedback).

Data: trials recorded by the simulated rig (`softspin-record run`), read from their MCAP
files with the `mcap` package: colour frames, ground-truth masks (/sim/object_mask) and marker
pixels (/sim/object_state). Training and validation trials come from disjoint seed ranges
(campaign names `segtrain` and `segval`); the Rust tests use a third range. Half the trials
are recorded with the ideal camera, half with the D435 camera model (`--camera d435`, campaigns
`segtrain-d435`, `segval-d435`), each of those with its own exposure, rolling-shutter readout,
colour-depth offset, light and floor texture, so the model learns masks that hold on blurred,
dim or textured frames without learning one setting; the target is the object at the colour
frame's mid-exposure.

With --masks DIR it trains instead on a mask folder, what `softspin segment TRIALS --out DIR`
writes (a larger model's masks, e.g. SAM 2's, distilled into this one): per trial,
DIR/<trial stem>/segment.json (`trial`: the .mcap file, absolute or relative to that folder;
`frames`, `model`, `width`, `height`), mask_NNN.png (8-bit greyscale at the frame size, 255 =
object, NNN = the index of the colour message on /camera/color/image_raw) and prompts.json
(`points_px`: the first frame's prompt points, frame pixels). Only the trials' colour frames
are read (no /sim/ topics: a lab's trials have none); the marker prompts of the training
samples come from prompts.json (first frame) and from the masks (the others). Validation:
held-out trials recorded as usual (--recorder) and/or a second mask folder (--val-masks).

Run it through `models/segmenter/train.sh`, which makes the venv and builds the recorder.
Writes OUT/encoder.onnx, OUT/decoder.onnx, OUT/metrics.json (validation IoU, Python
onnxruntime propagation), and checks the ONNX graphs against the JAX model.
"""

import argparse
import io
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=true")
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import onnx  # noqa: E402
import onnxruntime as ort  # noqa: E402
import optax  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap_protobuf.decoder import DecoderFactory  # noqa: E402
from onnx import TensorProto, helper, numpy_helper  # noqa: E402

FRAME_W, FRAME_H = 640, 480
IN_W, IN_H = 320, 240  # model input: the frame halved (bilinear at exactly 1/2 = 2x2 mean)
MEAN = np.array([0.485, 0.456, 0.406], np.float32)
STD = np.array([0.229, 0.224, 0.225], np.float32)
EMBED_STRIDE = 8  # image_embed is the input at 1/8
MASK_STRIDE = 2  # masks and mask_input are the input at 1/2 (SAM 2's are at 1/4)
MASK_H, MASK_W = IN_H // MASK_STRIDE, IN_W // MASK_STRIDE
HEAT_SIGMA_PX = 12.0  # prompt heat map width, input pixels
OBJECTS = ["pen1", "pen2", "pen3", "brush", "screwdriver"]
OPSET = 17


# ---------------------------------------------------------------- data


def random_action(rng, obj):
    """An action from the bounds: half uniform, half near the spinning region, so the data
    holds still frames, fast spins and drops."""
    if rng.random() < 0.5:
        s = rng.uniform(-20, 20, 6)
        d = rng.uniform(0, 0.5)
        g = rng.uniform(-40, 40)
    else:
        s = rng.uniform(-5, 5, 6)
        s[0] = rng.uniform(-20, -10)
        s[2] = rng.uniform(10, 20)
        d = rng.uniform(0.1, 0.45)
        centre = {"pen1": 2.0, "pen2": 26.0, "pen3": -6.0, "brush": 10.0, "screwdriver": 12.0}[obj]
        g = float(np.clip(rng.normal(centre, 10.0), -40, 40))
    return {
        "servo_deltas_deg": [round(float(x), 3) for x in s],
        "catch_delay_secs": round(float(d), 4),
        "grasp_offset_mm": round(float(g), 3),
    }


READOUT_MS = None  # `--readout-ms`: every D435 trial's rolling-shutter readout (else drawn)


def random_d435_params(rng):
    """The D435 camera model's settings a lab might meet (`--camera-param`): exposure from a
    bright to a dim room's, readout (one figure with `--readout-ms`: a sensor's own), the
    colour-depth offset up to librealsense's pairing limit, the room's light and the floor's
    texture, so the model learns no one setting."""
    readout_ms = round(float(rng.uniform(4.0, 20.0)), 2)
    return {
        "color_exposure_ms": round(float(rng.uniform(6.0, 33.0)), 2),
        "color_readout_ms": readout_ms if READOUT_MS is None else READOUT_MS,
        "depth_after_color_ms": round(float(rng.uniform(0.0, 16.7)), 2),
        "light_gain": round(float(rng.uniform(0.6, 1.35)), 3),
        "floor_checker_mm": round(float(rng.uniform(8.0, 80.0)), 1),
        "floor_contrast": round(float(rng.uniform(0.0, 2.0)), 3),
    }


def record(recorder, campaign, n_per_object, seed, out_dir, camera="ideal"):
    """Records `n_per_object` random trials of every object; returns the trial paths. With
    `camera` "d435" each trial is recorded on its own with randomised D435 settings."""
    rng = np.random.default_rng(seed)
    paths = []
    for obj in OBJECTS:
        candidates = [
            {"id": f"{obj}-{i:03d}", "action": random_action(rng, obj)}
            for i in range(n_per_object)
        ]
        folder = os.path.join(out_dir, campaign, obj)
        os.makedirs(folder, exist_ok=True)
        # One plan for the ideal camera; one per trial for the D435, each with its settings.
        groups = [(candidates, [])] if camera == "ideal" else [
            ([c], [a for k, v in random_d435_params(rng).items()
                   for a in ("--camera-param", f"{k}={v}")])
            for c in candidates
        ]
        for g, (cands, camera_args) in enumerate(groups):
            plan = {"campaign": campaign, "generation": 0, "object": obj, "space": "full",
                    "candidates": cands}
            plan_path = os.path.join(folder, f"plan-{g:03d}.json")
            with open(plan_path, "w") as f:
                json.dump(plan, f)
            subprocess.run(
                [recorder, "run", "--rig", "sim", "--object", obj, "--plan", plan_path,
                 "--out", folder, "--seed", str(seed), "--camera", camera, *camera_args],
                check=True, stdout=subprocess.DEVNULL,
            )
        paths += [os.path.join(folder, f"{c['id']}.mcap") for c in candidates]
    return paths


def decode_runs(runs, n):
    mask = np.zeros(n, bool)
    pos, value = 0, False
    for r in runs:
        if value:
            mask[pos:pos + r] = True
        pos += r
        value = not value
    return mask


def halve_rgb(rgb):
    """Frame (480, 640, 3) uint8 to the model's input (240, 320, 3): 2x2 mean, float32."""
    return rgb.reshape(IN_H, 2, IN_W, 2, 3).astype(np.float32).mean(axis=(1, 3))


def spin_frames(path):
    """The frames of a trial that turn by more than FAST_DEG_PER_FRAME since the one before."""
    theta = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, _, _, msg in reader.iter_decoded_messages(topics=["/sim/object_state"]):
            theta[msg.frame_index] = msg.theta_z_unwrapped_rad
    return {i for i in theta if i - 1 in theta
            and abs(theta[i] - theta[i - 1]) * 180 / np.pi > FAST_DEG_PER_FRAME}


def read_trial(path, every=1):
    """Colour frames at input size (uint16 sums of 2x2 blocks), full-size masks, marker
    pixels, theta_z and occluded-pixel counts, per frame; the colour camera's rolling-shutter
    readout (ms, from the trial's metadata). With `every` N, every Nth frame and every
    fast-spin frame (few, and the hardest) are kept."""
    colour, masks, markers, theta, occluded = {}, {}, {}, {}, {}
    fast = spin_frames(path) if every > 1 else set()
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        topics = ["/camera/color/image_raw", "/sim/object_mask", "/sim/object_state",
                  "/trial/metadata"]
        readout_ms = 0.0
        index = {"/camera/color/image_raw": 0}
        for _, channel, _, msg in reader.iter_decoded_messages(topics=topics):
            if channel.topic == "/camera/color/image_raw":
                i = index["/camera/color/image_raw"]
                index["/camera/color/image_raw"] += 1
                if i % every == 0 or i in fast:
                    rgb = np.frombuffer(msg.data, np.uint8).reshape(FRAME_H, FRAME_W, 3)
                    colour[i] = rgb.reshape(IN_H, 2, IN_W, 2, 3).astype(np.uint16).sum(axis=(1, 3))
            elif channel.topic == "/trial/metadata":
                # Trials recorded before the field existed: unknown, 0.
                readout_ms = float(getattr(msg, "color_readout_ms", 0.0))
            elif channel.topic == "/sim/object_mask":
                i = msg.frame_index
                if i % every == 0 or i in fast:
                    masks[i] = decode_runs(msg.runs, FRAME_W * FRAME_H).reshape(FRAME_H, FRAME_W)
                    occluded[i] = msg.occluded_pixels
            else:
                i = msg.frame_index
                markers[i] = (msg.red_u_px, msg.red_v_px, msg.green_u_px, msg.green_v_px)
                theta[i] = msg.theta_z_unwrapped_rad
    keys = sorted(set(colour) & set(masks))
    return {
        "rgb_sum": np.stack([colour[k] for k in keys]),
        "mask": np.stack([masks[k] for k in keys]),
        "markers": np.array([markers[k] for k in keys], np.float32),
        "theta": np.array([theta[k] for k in keys], np.float64),
        "occluded": np.array([occluded[k] for k in keys], np.int64),
        "frame": np.array(keys),
        "readout_ms": readout_ms,
    }


def normalise(rgb_mean):
    return ((rgb_mean / 255.0 - MEAN) / STD).transpose(2, 0, 1).astype(np.float32)


# ---------------------------------------------------------------- mask folders (--masks)


class DataError(Exception):
    """A mask folder, trial or file that cannot be used; main prints the message (which names
    the file and what is wrong) and exits, without a traceback."""


COLOUR_TOPIC = "/camera/color/image_raw"
MARKER_QUANTILES = (0.03, 0.08)  # the sim's markers sit about 5% of a mask's pixels from each end


def pillow():
    """Pillow's Image module, imported only where a mask folder or a compressed frame needs it."""
    try:
        from PIL import Image
    except ImportError:
        raise DataError("Pillow is needed to read mask folders and compressed frames "
                        "(pip install -r models/segmenter/requirements.txt)") from None
    return Image


def decode_colour(schema, msg, where):
    """One colour message as a (480, 640, 3) uint8 RGB frame: `foxglove.RawImage` (`rgb8`,
    `bgr8`) or `foxglove.CompressedImage` (`png`, `jpeg`, decoded by Pillow)."""
    if schema == "foxglove.RawImage":
        if (msg.width, msg.height) != (FRAME_W, FRAME_H):
            raise DataError(f"{where}: a {msg.width}x{msg.height} frame, expected {FRAME_W}x{FRAME_H}")
        if msg.encoding not in ("rgb8", "bgr8"):
            raise DataError(f"{where}: colour encoding {msg.encoding!r}, expected rgb8 or bgr8")
        step = msg.step or FRAME_W * 3
        buf = np.frombuffer(msg.data, np.uint8)
        if step < FRAME_W * 3 or buf.size < step * FRAME_H:
            raise DataError(f"{where}: {buf.size} bytes of image data with step {step}, too few "
                            f"for a {FRAME_W}x{FRAME_H} rgb8 frame")
        rgb = buf[:step * FRAME_H].reshape(FRAME_H, step)[:, :FRAME_W * 3].reshape(FRAME_H, FRAME_W, 3)
        return rgb[:, :, ::-1] if msg.encoding == "bgr8" else rgb
    if schema == "foxglove.CompressedImage":
        try:
            img = pillow().open(io.BytesIO(msg.data))
            img.load()
        except DataError:
            raise
        except Exception as e:  # noqa: BLE001  (Pillow raises several kinds)
            raise DataError(f"{where}: cannot decode the {msg.format or 'compressed'} frame: {e}") from None
        if img.size != (FRAME_W, FRAME_H):
            raise DataError(f"{where}: a {img.size[0]}x{img.size[1]} frame, expected {FRAME_W}x{FRAME_H}")
        return np.asarray(img.convert("RGB"))
    raise DataError(f"{where}: colour messages of schema {schema!r}; this script reads "
                    "foxglove.RawImage (rgb8, bgr8) and foxglove.CompressedImage (png, jpeg)")


def read_colour(path, frames):
    """The colour frames of a trial whose indices are in `frames` (index = position of the
    message on /camera/color/image_raw, from 0), at input size as uint16 sums of 2x2 blocks like
    read_trial's; reads no other topic. Returns ({index: frame}, number of colour frames)."""
    colour, n = {}, 0
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for schema, _, _, msg in reader.iter_decoded_messages(topics=[COLOUR_TOPIC]):
                if n in frames:
                    rgb = decode_colour(schema.name if schema else None, msg, f"{path}, frame {n}")
                    colour[n] = rgb.reshape(IN_H, 2, IN_W, 2, 3).astype(np.uint16).sum(axis=(1, 3))
                n += 1
    except DataError:
        raise
    except OSError as e:
        raise DataError(f"{path}: cannot read the trial: {e.strerror or e}") from None
    except Exception as e:  # noqa: BLE001  (mcap and protobuf raise several kinds)
        raise DataError(f"{path}: cannot read the trial as MCAP: {type(e).__name__}: {e}") from None
    if n == 0:
        raise DataError(f"{path}: no colour frames on {COLOUR_TOPIC}")
    return colour, n


def read_mask_png(path):
    """A mask PNG (8-bit greyscale at the frame size, 255 = object) as a (480, 640) bool array."""
    try:
        img = pillow().open(path)
        img.load()
    except DataError:
        raise
    except Exception as e:  # noqa: BLE001
        raise DataError(f"{path}: cannot read the mask PNG: {e}") from None
    if img.size != (FRAME_W, FRAME_H):
        raise DataError(f"{path}: a {img.size[0]}x{img.size[1]} mask, expected {FRAME_W}x{FRAME_H} "
                        "(the frame size)")
    if img.mode not in ("L", "1"):
        raise DataError(f"{path}: a PNG of mode {img.mode}, expected 8-bit greyscale")
    return np.asarray(img.convert("L")) >= 128


def read_json(path, what):
    """A JSON object from `path`; a DataError naming the file if it is unreadable or not one."""
    try:
        with open(path) as f:
            value = json.load(f)
    except OSError as e:
        raise DataError(f"{path}: cannot read the {what}: {e.strerror or e}") from None
    except ValueError as e:
        raise DataError(f"{path}: the {what} is not valid JSON: {e}") from None
    if not isinstance(value, dict):
        raise DataError(f"{path}: the {what} is not a JSON object")
    return value


def read_prompts(path):
    """prompts.json's `points_px` as a (P, 2) float32 array (frame pixels); None if absent."""
    if not os.path.exists(path):
        return None
    pts = read_json(path, "prompts file").get("points_px")
    try:
        arr = np.array(pts, np.float32)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.ndim != 2 or arr.shape[0] == 0 or arr.shape[1] != 2 or not np.isfinite(arr).all():
        raise DataError(f"{path}: \"points_px\" must be a non-empty list of [u, v] pixel pairs")
    return arr


def principal_axis(mask):
    """A mask's pixel centres (N, 2), their order along the mask's principal axis (indices,
    by projection on it) and the axis angle (radians); None for an empty mask."""
    ys, xs = np.nonzero(mask)
    if len(ys) == 0:
        return None
    p = np.stack([xs + 0.5, ys + 0.5], axis=1)
    d = p - p.mean(axis=0)
    _, vecs = np.linalg.eigh(d.T @ d)
    axis = vecs[:, 1]
    proj = d @ axis
    return p, np.argsort(proj, kind="stable"), float(np.arctan2(axis[1], axis[0]))


def mask_markers(mask):
    """Two marker-like prompt points (u1, v1, u2, v2, frame pixels) derived from a mask, for the
    marker-prompt samples where a trial has no /sim/ marker pixels: near the object's two ends
    along its principal axis, where the sim's markers sit (the mean of the pixels between 3% and
    8% of the mask from each end). None for an empty mask."""
    ax = principal_axis(mask)
    if ax is None:
        return None
    p, order, _ = ax
    n = len(order)
    lo, hi = int(MARKER_QUANTILES[0] * n), int(MARKER_QUANTILES[1] * n)
    hi = max(hi, lo + 1)
    a = p[order[lo:hi]].mean(axis=0)
    b = p[order[n - hi:n - lo]].mean(axis=0)
    return (a[0], a[1], b[0], b[1])


def mask_theta(masks):
    """Per-frame in-plane angle of the masks' principal axis, unwrapped (radians; a mask is
    symmetric, so modulo pi before unwrapping), the previous value held through empty masks:
    what stands for the sim's theta_z when telling fast-spin frames of a mask folder."""
    angles, last = [], 0.0
    for m in masks:
        ax = principal_axis(m) if m.sum() >= 4 * MIN_MASK_PX else None  # frame pixels
        last = ax[2] if ax is not None else last
        angles.append(last)
    return np.unwrap(2.0 * np.array(angles, np.float64)) / 2.0


def fill_markers(markers, where):
    """Markers of empty masks taken from the nearest earlier frame with the object (the first
    such frame's for leading ones); a (n, 4) float32 array."""
    known = [i for i, m in enumerate(markers) if m is not None]
    if not known:
        raise DataError(f"{where}: no mask holds the object")
    out, last = [], markers[known[0]]
    for m in markers:
        last = m if m is not None else last
        out.append(last)
    return np.array(out, np.float32)


def read_mask_trial(folder, every=1):
    """One trial of a mask folder (`softspin segment --out`'s DIR/<trial stem>/): colour
    frames from the trial it names (segment.json's `trial`), masks from mask_NNN.png, marker-like
    prompts from prompts.json (frame 0) and the masks (other frames); the keys of read_trial
    except theta (derived from the masks) and occluded (unknown). None when the folder has no
    segment.json (unfinished)."""
    seg_path = os.path.join(folder, "segment.json")
    if not os.path.exists(seg_path):
        return None
    meta = read_json(seg_path, "segment.json")
    trial = meta.get("trial")
    if not isinstance(trial, str) or not trial:
        raise DataError(f"{seg_path}: no \"trial\" (the path of the trial's .mcap file)")
    size = (meta.get("width"), meta.get("height"))
    if size != (None, None) and size != (FRAME_W, FRAME_H):
        raise DataError(f"{seg_path}: masks of {size[0]}x{size[1]}, expected {FRAME_W}x{FRAME_H}")
    trial_path = trial if os.path.isabs(trial) else os.path.normpath(os.path.join(folder, trial))
    files = {}
    try:
        names = os.listdir(folder)
    except OSError as e:
        raise DataError(f"{folder}: cannot read the folder: {e.strerror or e}") from None
    for name in names:
        stem, ext = os.path.splitext(name)
        if ext == ".png" and stem.startswith("mask_") and stem[5:].isdigit():
            files[int(stem[5:])] = os.path.join(folder, name)
    if not files:
        raise DataError(f"{folder}: segment.json but no mask_NNN.png")
    wanted = sorted(i for i in files if i % every == 0)
    try:
        colour, n_colour = read_colour(trial_path, set(wanted))
    except DataError as e:
        raise DataError(f"{e} (the trial named by {seg_path})") from None
    missing = [i for i in wanted if i not in colour]
    if missing:
        raise DataError(f"{files[missing[0]]}: frame {missing[0]} is not in {trial_path} "
                        f"({n_colour} colour frames)")
    masks = np.stack([read_mask_png(files[i]) for i in wanted])
    markers = [mask_markers(m) for m in masks]
    prompt = read_prompts(os.path.join(folder, "prompts.json"))
    if prompt is not None and wanted[0] == 0 and len(prompt) == 2:
        markers[0] = tuple(prompt.reshape(-1))
    markers = fill_markers(markers, folder)
    return {
        "rgb_sum": np.stack([colour[i] for i in wanted]),
        "mask": masks,
        "markers": markers,
        "prompt": prompt if prompt is not None else markers[0].reshape(2, 2),
        "theta": mask_theta(masks),
        "frame": np.array(wanted),
        "trial": trial_path,
        "model": str(meta.get("model", "")),
        "declared_frames": meta.get("frames"),
        "mask_files": len(files),
    }


def read_mask_folder(path, every, log):
    """Every finished trial of a mask folder (subfolders with a segment.json, in name order;
    unfinished ones skipped with a note), or the one trial of a folder with its own
    segment.json (`softspin segment` of a single trial). A DataError if the folder is missing
    or has none."""
    if not os.path.isdir(path):
        raise DataError(f"{path}: no such mask folder" if not os.path.exists(path)
                        else f"{path}: not a folder (a mask folder has one subfolder per trial)")
    try:
        names = sorted(os.listdir(path))
    except OSError as e:
        raise DataError(f"{path}: cannot read the mask folder: {e.strerror or e}") from None
    if "segment.json" in names:
        return [read_mask_trial(path, every)]
    trials = []
    for name in names:
        folder = os.path.join(path, name)
        if not os.path.isdir(folder):
            continue
        t = read_mask_trial(folder, every)
        if t is None:
            log(f"{folder}: no segment.json (unfinished), skipped")
            continue
        if isinstance(t["declared_frames"], int) and t["declared_frames"] != t["mask_files"]:
            log(f"{folder}: segment.json says {t['declared_frames']} masks, the folder holds "
                f"{t['mask_files']}; using those")
        trials.append(t)
    if not trials:
        raise DataError(f"{path}: no usable trial (no subfolder with a segment.json)")
    return trials


# ---------------------------------------------------------------- model (JAX)

ENC = [  # name, in, out, stride, dilation
    ("e1", 3, 16, 2, 1),  # high_res_feats_0, 1/2
    ("e2", 16, 24, 2, 1),  # high_res_feats_1, 1/4
    ("e3", 24, 32, 2, 1),
    ("e4", 32, 32, 1, 1),
    ("e5", 32, 32, 1, 2),  # image_embed, 1/8
]
F0_C, F1_C = 16, 24
DEC = [  # name, in, out, kernel, dilation
    ("d1", 36, 32, 3, 1),
    ("d2", 32, 32, 3, 2),
    ("d3", 32, 8, 1, 1),
    ("d4", F1_C + 8 + 1, 16, 3, 1),
    ("d5", F0_C + 16, 8, 1, 1),
    ("d6", 8, 1, 1, 1),
    ("iou", 32, 1, 1, 1),
]


def init_params(seed):
    key = jax.random.PRNGKey(seed)
    params = {}
    layers = [(n, i, o, 3) for n, i, o, _, _ in ENC] + [(n, i, o, k) for n, i, o, k, _ in DEC]
    for name, cin, cout, k in layers:
        key, sub = jax.random.split(key)
        fan_in = cin * k * k
        params[name] = {
            "w": jax.random.normal(sub, (cout, cin, k, k), jnp.float32) * np.sqrt(2.0 / fan_in),
            "b": jnp.zeros((cout,), jnp.float32),
        }
    return params


def conv(p, x, stride=1, dilation=1):
    k = p["w"].shape[-1]
    pad = dilation * (k // 2)
    y = jax.lax.conv_general_dilated(
        x, p["w"], (stride, stride), ((pad, pad), (pad, pad)),
        rhs_dilation=(dilation, dilation), dimension_numbers=("NCHW", "OIHW", "NCHW"))
    return y + p["b"][None, :, None, None]


def encoder(params, image):
    x = jax.nn.relu(conv(params["e1"], image, 2))
    f0 = x
    x = jax.nn.relu(conv(params["e2"], x, 2))
    f1 = x
    x = jax.nn.relu(conv(params["e3"], x, 2))
    x = jax.nn.relu(conv(params["e4"], x))
    x = jax.nn.relu(conv(params["e5"], x, 1, 2))
    return x, f0, f1


def pool(x, k, kind):
    init = -jnp.inf if kind == "max" else 0.0
    op = jax.lax.max if kind == "max" else jax.lax.add
    y = jax.lax.reduce_window(x, init, op, (1, 1, k, k), (1, 1, k, k), "VALID")
    return y if kind == "max" else y / (k * k)


def up(x, k):
    return jnp.repeat(jnp.repeat(x, k, axis=2), k, axis=3)


def up2_bilinear(x):
    """2x bilinear upsampling with half-pixel centres and clamped edges (what the Rust
    segmenter and `upsample_logits` do), so the loss sees the mask users get."""
    def axis(v, ax):
        n = v.shape[ax]
        prev = jnp.take(v, jnp.clip(jnp.arange(n) - 1, 0, n - 1), axis=ax)
        nxt = jnp.take(v, jnp.clip(jnp.arange(n) + 1, 0, n - 1), axis=ax)
        even = 0.75 * v + 0.25 * prev
        odd = 0.75 * v + 0.25 * nxt
        out = jnp.stack([even, odd], axis=ax + 1)
        shape = list(v.shape)
        shape[ax] = 2 * n
        return out.reshape(shape)
    return axis(axis(x, 2), 3)


def prompt_heat(coords, labels, h, w, offset_xy=(0.0, 0.0)):
    """Foreground and background heat maps at the embedding's grid: a Gaussian per point,
    summed over points of each label (label -1 is padding)."""
    gx = (jnp.arange(w, dtype=jnp.float32) + 0.5) * EMBED_STRIDE + offset_xy[0]
    gy = (jnp.arange(h, dtype=jnp.float32) + 0.5) * EMBED_STRIDE + offset_xy[1]
    px = coords[:, :, 0][:, :, None, None]
    py = coords[:, :, 1][:, :, None, None]
    d2 = (gx[None, None, None, :] - px) ** 2 + (gy[None, None, :, None] - py) ** 2
    g = jnp.exp(d2 * (-0.5 / HEAT_SIGMA_PX ** 2))
    fg = (labels == 1).astype(jnp.float32)[:, :, None, None]
    bg = (labels == 0).astype(jnp.float32)[:, :, None, None]
    return jnp.sum(g * fg, axis=1, keepdims=True), jnp.sum(g * bg, axis=1, keepdims=True)


def decoder(params, embed, f0, f1, coords, labels, mask_input, has_mask, offset_xy=(0.0, 0.0)):
    h, w = embed.shape[2], embed.shape[3]
    fg, bg = prompt_heat(coords, labels, h, w, offset_xy)
    s = jax.nn.sigmoid(mask_input) * has_mask[:, None, None, None]
    mmax = pool(s, EMBED_STRIDE // MASK_STRIDE, "max")
    mavg = pool(s, EMBED_STRIDE // MASK_STRIDE, "avg")
    x = jnp.concatenate([embed, fg, bg, mmax, mavg], axis=1)
    x = jax.nn.relu(conv(params["d1"], x))
    x = jax.nn.relu(conv(params["d2"], x, 1, 2))
    iou = jax.nn.sigmoid(conv(params["iou"], jnp.mean(x, axis=(2, 3), keepdims=True)))
    x = up(conv(params["d3"], x), 2)
    x = jnp.concatenate([f1, x, pool(s, 2, "max")], axis=1)
    x = jax.nn.relu(conv(params["d4"], x))
    x = jnp.concatenate([f0, up(x, 2)], axis=1)
    x = jax.nn.relu(conv(params["d5"], x))
    masks = conv(params["d6"], x)
    return masks, iou.reshape(-1, 1)


# ---------------------------------------------------------------- training


def fast_frames(t):
    """Indices of a trial's frames that turn faster than FAST_DEG_PER_FRAME per camera frame
    (the frames kept may be every Nth: the turn is divided by the frames between)."""
    if len(t["frame"]) < 2:
        return np.zeros(0, np.int64)
    dframe = np.maximum(np.diff(t["frame"], prepend=t["frame"][0] - 1), 1)
    dtheta = np.abs(np.diff(t["theta"], prepend=t["theta"][0])) * 180 / np.pi / dframe
    return np.nonzero(dtheta > FAST_DEG_PER_FRAME)[0]


def sample_batch(rng, data, batch, crop_h, crop_w, fast_share=0.0, fast=None):
    """Crops with prompts in one of three modes: marker prompt (first frame), propagation
    from an earlier frame's mask, re-prompt from points inside an earlier mask. A share
    `fast_share` of them is drawn from the fast-spin frames (`fast`: (trial, frame) pairs),
    which are few (about 5%) and, blurred by a long exposure, the hardest."""
    imgs, tgts, coords, labels, minputs, has = [], [], [], [], [], []
    offsets = []
    n_trials = len(data)
    for _ in range(batch):
        if fast_share > 0 and fast and rng.random() < fast_share:
            ti, i = fast[int(rng.integers(len(fast)))]
            t, i = data[ti], int(i)
        else:
            t = data[rng.integers(n_trials)]
            i = int(rng.integers(len(t["frame"])))
        soft = t["soft"][i]
        mode = rng.random()
        if mode < 0.3:
            m = t["markers"][i] / 2.0 + rng.normal(0, 1.5, 4)
            pts = np.array([[m[0], m[1]], [m[2], m[3]]], np.float32)
            lab = np.array([1, 1], np.float32)
            prev = np.zeros((MASK_H, MASK_W), np.float32)
            hm = 0.0
        else:
            k = int(rng.choice([1, 1, 1, 2, 3, 5]))
            j = max(i - k, 0)
            prev_soft = t["soft"][j].reshape(MASK_H, MASK_STRIDE, MASK_W, MASK_STRIDE).mean(axis=(1, 3))
            scale = rng.uniform(2.0, 10.0)
            prev = (prev_soft * 2.0 - 1.0) * scale + rng.normal(0, 1.0, prev_soft.shape)
            hm = 1.0
            if mode < 0.85 or prev_soft.max() < 0.5:
                pts = np.zeros((2, 2), np.float32)
                lab = np.array([-1, -1], np.float32)
            else:
                # At least half covered, as the test above (a mean of exactly 0.5 counts).
                ys, xs = np.nonzero(prev_soft >= 0.5)
                pick = rng.integers(len(ys), size=2)
                pts = (np.stack([xs[pick] + 0.5, ys[pick] + 0.5], axis=1) * MASK_STRIDE).astype(np.float32)
                lab = np.array([1, 1], np.float32)
        # A crop centred near the object most of the time.
        ys, xs = np.nonzero(soft > 0.5)
        if len(ys) > 0 and rng.random() < 0.8:
            c = rng.integers(len(ys))
            cy, cx = ys[c] + rng.integers(-crop_h // 3, crop_h // 3 + 1), xs[c] + rng.integers(-crop_w // 3, crop_w // 3 + 1)
        else:
            cy, cx = rng.integers(IN_H), rng.integers(IN_W)
        y0 = int(np.clip((cy - crop_h // 2) // 8 * 8, 0, IN_H - crop_h))
        x0 = int(np.clip((cx - crop_w // 2) // 8 * 8, 0, IN_W - crop_w))
        img = normalise(t["rgb_sum"][i].astype(np.float32) / 4.0)
        imgs.append(img[:, y0:y0 + crop_h, x0:x0 + crop_w])
        tgts.append(soft[None, y0:y0 + crop_h, x0:x0 + crop_w])
        my0, mx0, mh, mw = (v // MASK_STRIDE for v in (y0, x0, crop_h, crop_w))
        minputs.append(prev[None, my0:my0 + mh, mx0:mx0 + mw].astype(np.float32))
        coords.append(pts)
        labels.append(lab)
        has.append(hm)
        offsets.append((x0, y0))
    return (np.stack(imgs), np.stack(tgts).astype(np.float32), np.stack(coords),
            np.stack(labels), np.stack(minputs), np.array(has, np.float32),
            np.array(offsets, np.float32))


def make_loss(crop_h, crop_w):
    def single(params, img, tgt, pts, lab, minput, hm, off):
        embed, f0, f1 = encoder(params, img[None])
        logits, iou = decoder(params, embed, f0, f1, pts[None], lab[None], minput[None],
                              hm[None], (off[0], off[1]))
        logits = up2_bilinear(logits)
        p = jax.nn.sigmoid(logits[0, 0])
        t = tgt[0]
        bce = jnp.mean(optax.sigmoid_binary_cross_entropy(logits[0, 0], t))
        inter = jnp.sum(p * t)
        dice = 1.0 - (2.0 * inter + 1.0) / (jnp.sum(p) + jnp.sum(t) + 1.0)
        hard = (logits[0, 0] > 0).astype(jnp.float32)
        tb = (t > 0.5).astype(jnp.float32)
        true_iou = (jnp.sum(hard * tb) + 1.0) / (jnp.sum(jnp.maximum(hard, tb)) + 1.0)
        iou_loss = (iou[0, 0] - jax.lax.stop_gradient(true_iou)) ** 2
        return bce + 0.5 * dice + 0.1 * iou_loss

    def loss(params, batch):
        img, tgt, pts, lab, minput, hm, off = batch
        return jnp.mean(jax.vmap(single, in_axes=(None, 0, 0, 0, 0, 0, 0, 0))(
            params, img, tgt, pts, lab, minput, hm, off))

    return loss


def train(data, steps, batch, seed, log, fast_share=0.0):
    rng = np.random.default_rng(seed)
    fast = [(ti, i) for ti, t in enumerate(data) for i in fast_frames(t)]
    log(f"{len(fast)} fast-spin training frames, {fast_share:.0%} of each batch drawn from them")
    params = init_params(seed)
    crop_h, crop_w = 128, 160
    schedule = optax.cosine_onecycle_schedule(steps, 3e-3, pct_start=0.1)
    opt = optax.adamw(schedule, weight_decay=1e-4)
    state = opt.init(params)
    loss_fn = make_loss(crop_h, crop_w)

    @jax.jit
    def step(params, state, batch):
        value, grads = jax.value_and_grad(loss_fn)(params, batch)
        updates, state = opt.update(grads, state, params)
        return optax.apply_updates(params, updates), state, value

    t0 = time.time()
    for s in range(steps):
        b = sample_batch(rng, data, batch, crop_h, crop_w, fast_share, fast)
        params, state, value = step(params, state, b)
        if s % 100 == 0 or s == steps - 1:
            log(f"step {s:5d}/{steps} loss {float(value):.4f} ({time.time() - t0:.0f} s)")
    return params


# ---------------------------------------------------------------- ONNX export


D4_IN_PADDED = F1_C + 8 + 8  # d4's input with m_max2 repeated 8 times (7 of them weighted 0)


def export(params, out_dir):
    """Writes encoder.onnx and decoder.onnx with SAM 2's layout A tensor names, for any input
    size that is a multiple of 8 (the segmenter encodes a crop around the object; the whole
    frame halved is 320x240). Two changes from the JAX model's form, equal in value, let ONNX
    Runtime's blocked (NCHWc) convolutions take every layer: d4's input channels padded from 33
    to 40 (m_max2 repeated; the extra weights are zeros), and d5's 1x1 convolution of
    concat(f0, up(d4)) split into conv(f0) + up(conv(d4)) (a 1x1 convolution commutes with
    nearest upsampling), so it needs no concatenation at the mask's size."""
    def conv_node(nodes, inits, name, x, y, stride=1, dilation=1, w=None, b=None):
        w = np.asarray(params[name]["w"]) if w is None else w
        b = np.asarray(params[name]["b"]) if b is None else b
        k = w.shape[-1]
        pad = dilation * (k // 2)
        inits += [numpy_helper.from_array(w.astype(np.float32), f"{name}.weight"),
                  numpy_helper.from_array(b.astype(np.float32), f"{name}.bias")]
        nodes.append(helper.make_node(
            "Conv", [x, f"{name}.weight", f"{name}.bias"], [y], name=name,
            kernel_shape=[k, k], strides=[stride, stride], dilations=[dilation, dilation],
            pads=[pad, pad, pad, pad]))

    dims = lambda c, k: [1, c, f"height_{k}", f"width_{k}"]  # noqa: E731  (input at 1/k)

    # Encoder.
    nodes, inits = [], []
    x = "image"
    outs = {"e1": "high_res_feats_0", "e2": "high_res_feats_1", "e5": "image_embed"}
    for name, _, _, stride, dil in ENC:
        conv_node(nodes, inits, name, x, f"{name}.conv", stride, dil)
        y = outs.get(name, f"{name}.relu")
        nodes.append(helper.make_node("Relu", [f"{name}.conv"], [y]))
        x = y
    enc = helper.make_graph(
        nodes, "softspin_seg_encoder",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, dims(3, 1))],
        [helper.make_tensor_value_info("high_res_feats_0", TensorProto.FLOAT, dims(F0_C, 2)),
         helper.make_tensor_value_info("high_res_feats_1", TensorProto.FLOAT, dims(F1_C, 4)),
         helper.make_tensor_value_info("image_embed", TensorProto.FLOAT, dims(32, 8))],
        inits)

    # Decoder.
    nodes, inits = [], []
    c = lambda name, arr: inits.append(numpy_helper.from_array(np.asarray(arr), name))  # noqa: E731
    c("idx0", np.array([0], np.int64))
    c("idx1", np.array([1], np.int64))
    c("idx2s", np.array(2, np.int64))
    c("idx3s", np.array(3, np.int64))
    c("axes_23", np.array([2, 3], np.int64))
    c("neg_half_inv_sigma2", np.array(-0.5 / HEAT_SIGMA_PX ** 2, np.float32))
    c("one", np.array(1.0, np.float32))
    c("zero", np.array(0.0, np.float32))
    c("half", np.array(0.5, np.float32))
    c("embed_stride", np.array(float(EMBED_STRIDE), np.float32))
    c("axis1", np.array([1], np.int64))
    c("up2", np.array([1, 1, 2, 2], np.float32))
    c("hm_shape", np.array([-1, 1, 1, 1], np.int64))
    c("iou_shape", np.array([-1, 1], np.int64))
    c("row_shape", np.array([1, 1, 1, -1], np.int64))
    c("col_shape", np.array([1, 1, -1, 1], np.int64))
    c("x8_shape", np.array([1, 8, 1, 1], np.int64))
    n = helper.make_node
    # The embedding grid's cell centres, input pixels, from its size: (i + 0.5) * 8.
    nodes += [
        n("Shape", ["image_embed"], ["embed_shape"]),
        n("Gather", ["embed_shape", "idx3s"], ["embed_w_i"], axis=0),
        n("Gather", ["embed_shape", "idx2s"], ["embed_h_i"], axis=0),
        n("Cast", ["embed_w_i"], ["embed_w_f"], to=TensorProto.FLOAT),
        n("Cast", ["embed_h_i"], ["embed_h_f"], to=TensorProto.FLOAT),
        n("Range", ["zero", "embed_w_f", "one"], ["cells_x"]),
        n("Range", ["zero", "embed_h_f", "one"], ["cells_y"]),
        n("Add", ["cells_x", "half"], ["cells_x_c"]),
        n("Add", ["cells_y", "half"], ["cells_y_c"]),
        n("Mul", ["cells_x_c", "embed_stride"], ["grid_x1"]),
        n("Mul", ["cells_y_c", "embed_stride"], ["grid_y1"]),
        n("Reshape", ["grid_x1", "row_shape"], ["grid_x"]),
        n("Reshape", ["grid_y1", "col_shape"], ["grid_y"]),
    ]
    # Point coordinates [N, P, 2] -> px, py [N, P, 1, 1].
    nodes += [
        n("Gather", ["point_coords", "idx0"], ["px3"], axis=2),
        n("Gather", ["point_coords", "idx1"], ["py3"], axis=2),
        n("Unsqueeze", ["px3", "axes_3"], ["px"]),
        n("Unsqueeze", ["py3", "axes_3"], ["py"]),
        n("Sub", ["grid_x", "px"], ["dx"]),
        n("Sub", ["grid_y", "py"], ["dy"]),
        n("Mul", ["dx", "dx"], ["dx2"]),
        n("Mul", ["dy", "dy"], ["dy2"]),
        n("Add", ["dx2", "dy2"], ["d2"]),
        n("Mul", ["d2", "neg_half_inv_sigma2"], ["d2s"]),
        n("Exp", ["d2s"], ["gauss"]),
        n("Equal", ["point_labels", "one"], ["is_fg_b"]),
        n("Equal", ["point_labels", "zero"], ["is_bg_b"]),
        n("Cast", ["is_fg_b"], ["is_fg2"], to=TensorProto.FLOAT),
        n("Cast", ["is_bg_b"], ["is_bg2"], to=TensorProto.FLOAT),
        n("Unsqueeze", ["is_fg2", "axes_23"], ["is_fg"]),
        n("Unsqueeze", ["is_bg2", "axes_23"], ["is_bg"]),
        n("Mul", ["gauss", "is_fg"], ["g_fg"]),
        n("Mul", ["gauss", "is_bg"], ["g_bg"]),
        n("ReduceSum", ["g_fg", "axis1"], ["heat_fg"], keepdims=1),
        n("ReduceSum", ["g_bg", "axis1"], ["heat_bg"], keepdims=1),
        # Previous mask: sigmoid, gated by has_mask_input, pooled to the grids.
        n("Sigmoid", ["mask_input"], ["m_sig"]),
        n("Reshape", ["has_mask_input", "hm_shape"], ["hm4"]),
        n("Mul", ["m_sig", "hm4"], ["m_gated"]),
        n("MaxPool", ["m_gated"], ["m_max8"], kernel_shape=[4, 4], strides=[4, 4]),
        n("AveragePool", ["m_gated"], ["m_avg8"], kernel_shape=[4, 4], strides=[4, 4]),
        n("MaxPool", ["m_gated"], ["m_max2"], kernel_shape=[2, 2], strides=[2, 2]),
        n("Concat", ["image_embed", "heat_fg", "heat_bg", "m_max8", "m_avg8"], ["x0"], axis=1),
    ]
    c("axes_3", np.array([3], np.int64))
    conv_node(nodes, inits, "d1", "x0", "d1.conv")
    nodes.append(n("Relu", ["d1.conv"], ["d1.relu"]))
    conv_node(nodes, inits, "d2", "d1.relu", "d2.conv", 1, 2)
    nodes.append(n("Relu", ["d2.conv"], ["d2.relu"]))
    nodes.append(n("GlobalAveragePool", ["d2.relu"], ["gap"]))
    conv_node(nodes, inits, "iou", "gap", "iou.conv")
    nodes += [n("Sigmoid", ["iou.conv"], ["iou.sig"]),
              n("Reshape", ["iou.sig", "iou_shape"], ["iou_predictions"])]
    conv_node(nodes, inits, "d3", "d2.relu", "d3.conv")
    nodes.append(n("Resize", ["d3.conv", "", "up2"], ["d3.up"], mode="nearest",
                   coordinate_transformation_mode="asymmetric", nearest_mode="floor"))
    nodes.append(n("Expand", ["m_max2", "x8_shape"], ["m_max2_x8"]))
    nodes.append(n("Concat", ["high_res_feats_1", "d3.up", "m_max2_x8"], ["x1"], axis=1))
    w4 = np.asarray(params["d4"]["w"])
    w4_padded = np.zeros((w4.shape[0], D4_IN_PADDED) + w4.shape[2:], np.float32)
    w4_padded[:, :w4.shape[1]] = w4
    conv_node(nodes, inits, "d4", "x1", "d4.conv", w=w4_padded)
    nodes.append(n("Relu", ["d4.conv"], ["d4.relu"]))
    # d5 on concat(f0, up(d4.relu)) = d5_f0(f0) + up(d5_d4(d4.relu)).
    w5, b5 = np.asarray(params["d5"]["w"]), np.asarray(params["d5"]["b"])
    conv_node(nodes, inits, "d5_f0", "high_res_feats_0", "d5_f0.conv",
              w=w5[:, :F0_C], b=b5)
    conv_node(nodes, inits, "d5_d4", "d4.relu", "d5_d4.conv",
              w=w5[:, F0_C:], b=np.zeros_like(b5))
    nodes.append(n("Resize", ["d5_d4.conv", "", "up2"], ["d5_d4.up"], mode="nearest",
                   coordinate_transformation_mode="asymmetric", nearest_mode="floor"))
    nodes.append(n("Add", ["d5_f0.conv", "d5_d4.up"], ["d5.conv"]))
    nodes.append(n("Relu", ["d5.conv"], ["d5.relu"]))
    conv_node(nodes, inits, "d6", "d5.relu", "masks")
    dec = helper.make_graph(
        nodes, "softspin_seg_decoder",
        [helper.make_tensor_value_info("image_embed", TensorProto.FLOAT, dims(32, 8)),
         helper.make_tensor_value_info("high_res_feats_0", TensorProto.FLOAT, dims(F0_C, 2)),
         helper.make_tensor_value_info("high_res_feats_1", TensorProto.FLOAT, dims(F1_C, 4)),
         helper.make_tensor_value_info("point_coords", TensorProto.FLOAT, [1, "num_points", 2]),
         helper.make_tensor_value_info("point_labels", TensorProto.FLOAT, [1, "num_points"]),
         helper.make_tensor_value_info("mask_input", TensorProto.FLOAT, dims(1, 2)),
         helper.make_tensor_value_info("has_mask_input", TensorProto.FLOAT, [1])],
        [helper.make_tensor_value_info("masks", TensorProto.FLOAT, dims(1, 2)),
         helper.make_tensor_value_info("iou_predictions", TensorProto.FLOAT, [1, 1])],
        inits)
    paths = {}
    for graph, fname in [(enc, "encoder.onnx"), (dec, "decoder.onnx")]:
        model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)],
                                  producer_name="softspin models/segmenter/train.py")
        model.ir_version = 8
        onnx.checker.check_model(model, full_check=True)
        path = os.path.join(out_dir, fname)
        tmp = path + ".tmp"
        with open(tmp, "wb") as f:
            f.write(model.SerializeToString())
        os.replace(tmp, path)
        paths[fname] = path
    return paths


def params_from_onnx(model_dir):
    """The trained weights read back from a previous export's graphs (their initialisers), so
    a change of the export alone (`--reexport-from`) keeps the model bit for bit."""
    params = {}
    for fname in ("encoder.onnx", "decoder.onnx"):
        for t in onnx.load(os.path.join(model_dir, fname)).graph.initializer:
            name, _, kind = t.name.rpartition(".")
            if kind in ("weight", "bias"):
                params.setdefault(name, {})["w" if kind == "weight" else "b"] = numpy_helper.to_array(t)
    if "d5_f0" in params:  # a split export: joined back into the JAX form
        params["d5"] = {"w": np.concatenate([params["d5_f0"]["w"], params["d5_d4"]["w"]], axis=1),
                        "b": params["d5_f0"]["b"]}
        del params["d5_f0"], params["d5_d4"]
    want = {n for n, *_ in ENC} | {n for n, *_ in DEC}
    if set(params) != want:
        sys.exit(f"train.py: {model_dir} holds layers {sorted(params)}, expected {sorted(want)}")
    d4_in = [i for n, i, *_ in DEC if n == "d4"][0]
    params["d4"]["w"] = params["d4"]["w"][:, :d4_in]
    return {k: {"w": jnp.asarray(v["w"]), "b": jnp.asarray(v["b"])} for k, v in params.items()}


MANIFEST = """# softspin's shipped segmenter: a small SAM-style model with SAM 2's two-graph layout and
# tensor names, trained on the simulated rig's frames. Regenerate with
# models/segmenter/train.sh (this file, both graphs and metrics.json are its output).
name = "softspin-seg-small-v6"

[preprocess]
mean = [0.485, 0.456, 0.406]
std = [0.229, 0.224, 0.225]

[encoder]
file = "encoder.onnx"
sha256 = "{enc}"
image = "image"

[decoder]
file = "decoder.onnx"
sha256 = "{dec}"
point_coords = "point_coords"
point_labels = "point_labels"
mask_input = "mask_input"
has_mask_input = "has_mask_input"
masks = "masks"
iou_predictions = "iou_predictions"

[[features]]
encoder_output = "image_embed"
decoder_input = "image_embed"

[[features]]
encoder_output = "high_res_feats_0"
decoder_input = "high_res_feats_0"

[[features]]
encoder_output = "high_res_feats_1"
decoder_input = "high_res_feats_1"

# The graphs take any input size that is a multiple of 8: the segmenter encodes a crop that
# follows the object (the last mask's box with a margin) at half the frame's resolution,
# rather than the whole frame.
[region_of_interest]
frame_scale = 0.5
input_multiple = 8
mask_stride = 2
"""


def sha256(path):
    import hashlib
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


DISTILLED_HEADER = """# A lab's own segmenter: softspin's small SAM-style model (SAM 2's two-graph layout and
# tensor names) trained by models/segmenter/train.sh --masks on a mask folder's masks
# (made by {teachers}). Its output: this file, both graphs and metrics.json.
name = "softspin-seg-small-v6-distilled"
"""


def write_manifest(out_dir, teachers=None):
    """softspin-seg.toml with both graphs' SHA-256; `teachers` (the mask folder's model ids)
    marks a model trained on a mask folder, with its own name and header."""
    text = MANIFEST.format(enc=sha256(os.path.join(out_dir, "encoder.onnx")),
                           dec=sha256(os.path.join(out_dir, "decoder.onnx")))
    if teachers is not None:
        body = text.split('name = "softspin-seg-small-v6"\n', 1)[1]
        names = ", ".join(teachers).replace("\n", " ") or "an unnamed model"
        text = DISTILLED_HEADER.format(teachers=names) + body
    path = os.path.join(out_dir, "softspin-seg.toml")
    with open(path + ".tmp", "w") as f:
        f.write(text)
    os.replace(path + ".tmp", path)


# ---------------------------------------------------------------- evaluation


class OnnxSegmenter:
    """The propagation loop the Rust segmenter runs, on Python onnxruntime."""

    def __init__(self, out_dir):
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 2
        self.enc = ort.InferenceSession(os.path.join(out_dir, "encoder.onnx"), opts)
        self.dec = ort.InferenceSession(os.path.join(out_dir, "decoder.onnx"), opts)

    def run(self, img, pts, lab, minput, has):
        e, f0, f1 = self.enc.run(["image_embed", "high_res_feats_0", "high_res_feats_1"],
                                 {"image": img[None]})
        masks, iou = self.dec.run(["masks", "iou_predictions"], {
            "image_embed": e, "high_res_feats_0": f0, "high_res_feats_1": f1,
            "point_coords": pts[None].astype(np.float32),
            "point_labels": lab[None].astype(np.float32),
            "mask_input": minput, "has_mask_input": np.array([has], np.float32)})
        return masks, iou


def upsample_logits(logits):
    """Low-resolution logits to the frame (480, 640) by bilinear interpolation with half-pixel
    centres, as the Rust segmenter does."""
    h, w = logits.shape
    ys = (np.arange(FRAME_H) + 0.5) * h / FRAME_H - 0.5
    xs = (np.arange(FRAME_W) + 0.5) * w / FRAME_W - 0.5
    y0 = np.clip(np.floor(ys).astype(int), 0, h - 1)
    x0 = np.clip(np.floor(xs).astype(int), 0, w - 1)
    y1 = np.clip(y0 + 1, 0, h - 1)
    x1 = np.clip(x0 + 1, 0, w - 1)
    fy = np.clip(ys - y0, 0, 1)[:, None]
    fx = np.clip(xs - x0, 0, 1)[None, :]
    a = logits[y0][:, x0] * (1 - fx) + logits[y0][:, x1] * fx
    b = logits[y1][:, x0] * (1 - fx) + logits[y1][:, x1] * fx
    return a * (1 - fy) + b * fy


MIN_MASK_PX = 40  # a propagated mask smaller than this (input pixels) counts as lost

# ---------------------------------------------------------------- rolling shutter
# A rolling shutter exposes row v at readout * ((v + 0.5) / H - 0.5) after the frame's
# mid-exposure, so a spinning object is skewed: each row shows it at the row's own time. The
# model learns what each row saw (a target it can see); the segmenter then turns the mask
# back to the frame's mid-exposure with the object's motion estimated from the masks before
# it. The same arithmetic as `analysis/src/segment/rolling_shutter.rs`.

FPS = 30.0
MIN_MOTION_PX = 160  # masks smaller than this (frame pixels) give no motion estimate
UNSKEW_MIN_PX = 0.25  # below this largest displacement a mask is left as it is


def row_time_s(v, readout_ms):
    """Seconds from the frame's mid-exposure to row v's (pixel rows, centres at v + 0.5)."""
    return readout_ms * 1e-3 * (v / FRAME_H - 0.5)


def mask_pose(mask):
    """(centroid u, centroid v, principal-axis angle in (-pi/2, pi/2]) of a full-size mask,
    pixel centres; None when it has fewer than MIN_MOTION_PX pixels."""
    ys, xs = np.nonzero(mask)
    if len(xs) < MIN_MOTION_PX:
        return None
    u, v = xs + 0.5, ys + 0.5
    cu, cv = u.mean(), v.mean()
    du, dv = u - cu, v - cv
    suu, svv, suv = (du * du).mean(), (dv * dv).mean(), (du * dv).mean()
    return float(cu), float(cv), float(0.5 * np.arctan2(2.0 * suv, suu - svv))


def motion_between(before, after, dt_s):
    """(omega rad/s, u px/s, v px/s) from two mask poses dt_s apart; the axis angle is known
    modulo pi, so the turn between them is taken within +-90 degrees."""
    turn = (after[2] - before[2] + np.pi / 2) % np.pi - np.pi / 2
    return turn / dt_s, (after[0] - before[0]) / dt_s, (after[1] - before[1]) / dt_s


def _skew_box(mask, motion, centre, readout_ms):
    """The box (v0, v1, u0, u1) a skew of `mask` can reach, or None when no pixel moves by
    UNSKEW_MIN_PX."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0 or readout_ms <= 0:
        return None
    omega, vu, vv = motion
    r = np.hypot(np.maximum(np.abs(xs.min() - centre[0]), np.abs(xs.max() + 1 - centre[0])),
                 np.maximum(np.abs(ys.min() - centre[1]), np.abs(ys.max() + 1 - centre[1])))
    reach = (abs(omega) * r + np.hypot(vu, vv)) * readout_ms * 1e-3 / 2
    if reach < UNSKEW_MIN_PX:
        return None
    m = int(np.ceil(reach)) + 2
    return (max(ys.min() - m, 0), min(ys.max() + 1 + m, FRAME_H),
            max(xs.min() - m, 0), min(xs.max() + 1 + m, FRAME_W))


def _sample(mask, pu, pv):
    iu, iv = np.floor(pu).astype(np.int64), np.floor(pv).astype(np.int64)
    ok = (iu >= 0) & (iu < FRAME_W) & (iv >= 0) & (iv < FRAME_H)
    out = np.zeros(pu.shape, bool)
    out[ok] = mask[iv[ok], iu[ok]]
    return out


def skew_mask(mask, motion, centre, readout_ms):
    """The object at the frame's mid-exposure (`mask`) as the rows saw it: row v at its own
    time, the object turned by omega * dt about `centre` and moved by velocity * dt."""
    box = _skew_box(mask, motion, centre, readout_ms)
    if box is None:
        return mask
    v0, v1, u0, u1 = box
    vv, uu = np.mgrid[v0:v1, u0:u1].astype(np.float64) + 0.5
    dt = row_time_s(vv, readout_ms)
    a = -motion[0] * dt
    du, dv = uu - centre[0] - motion[1] * dt, vv - centre[1] - motion[2] * dt
    qu = centre[0] + np.cos(a) * du - np.sin(a) * dv
    qv = centre[1] + np.sin(a) * du + np.cos(a) * dv
    out = mask.copy()
    out[v0:v1, u0:u1] = _sample(mask, qu, qv)
    return out


def unskew_mask(mask, motion, centre, readout_ms):
    """The inverse of skew_mask: what the rows saw back to the frame's mid-exposure (each
    pixel's source row found in two fixed-point steps)."""
    box = _skew_box(mask, motion, centre, readout_ms)
    if box is None:
        return mask
    v0, v1, u0, u1 = box
    qv, qu = np.mgrid[v0:v1, u0:u1].astype(np.float64) + 0.5
    du, dv = qu - centre[0], qv - centre[1]
    pv = qv
    for _ in range(2):
        dt = row_time_s(pv, readout_ms)
        a = motion[0] * dt
        pu = centre[0] + motion[1] * dt + np.cos(a) * du - np.sin(a) * dv
        pv = centre[1] + motion[2] * dt + np.sin(a) * du + np.cos(a) * dv
    out = mask.copy()
    out[v0:v1, u0:u1] = _sample(mask, pu, pv)
    return out


def row_time_targets(t):
    """A trial's true masks as its rolling shutter's rows saw them (the training target of a
    D435 trial): the truth's turn from theta_z and its centroid's motion, central
    differences over the frames kept."""
    if t["readout_ms"] <= 0:
        return t["mask"]
    frames, n = t["frame"], len(t["frame"])
    poses = [mask_pose(m) for m in t["mask"]]
    out = []
    for i in range(n):
        lo, hi = max(i - 1, 0), min(i + 1, n - 1)
        if hi == lo or poses[i] is None or poses[lo] is None or poses[hi] is None:
            out.append(t["mask"][i])
            continue
        dt_s = (frames[hi] - frames[lo]) / FPS
        omega = (t["theta"][hi] - t["theta"][lo]) / dt_s
        vel = ((poses[hi][0] - poses[lo][0]) / dt_s, (poses[hi][1] - poses[lo][1]) / dt_s)
        out.append(skew_mask(t["mask"][i], (omega, *vel), poses[i][:2], t["readout_ms"]))
    return np.stack(out)


class Unskew:
    """The segmenter's rolling-shutter correction over a trial's frames, as the Rust loop
    does it: the motion from the last two raw masks, backward difference."""

    def __init__(self, readout_ms):
        self.readout_ms = readout_ms
        self.last = None  # (frame number, pose) of the last raw mask

    def __call__(self, raw, frame):
        """The mask at mid-exposure for `raw` (what the rows saw) at frame number `frame`."""
        pose = mask_pose(raw)
        prev, self.last = self.last, (None if pose is None else (frame, pose))
        if self.readout_ms <= 0 or pose is None or prev is None:
            return raw
        motion = motion_between(prev[1], pose, (frame - prev[0]) / FPS)
        return unskew_mask(raw, motion, pose[:2], self.readout_ms)


def first_prompt(t):
    """The first frame's prompt points at input size, (P, 2) float32: the marker centres, or a
    mask folder's prompts.json points."""
    if "prompt" in t:
        return (t["prompt"] / 2.0).astype(np.float32)
    m = t["markers"][0] / 2.0
    return np.array([[m[0], m[1]], [m[2], m[3]]], np.float32)


def propagate_trial(seg, t):
    """Prompts frame 0 with the marker centres, propagates with mask_input, re-prompts from
    the last good mask when lost. Returns per-frame full-size masks at the frame's
    mid-exposure (turned back from what a rolling shutter's rows saw, `Unskew`)."""
    out = []
    prev, last_good = None, None
    unskew = Unskew(t.get("readout_ms", 0.0))
    for i in range(len(t["frame"])):
        img = normalise(t["rgb_sum"][i].astype(np.float32) / 4.0)
        if i == 0:
            pts = first_prompt(t)
            logits, _ = seg.run(img, pts, np.ones(len(pts), np.float32),
                                np.zeros((1, 1, MASK_H, MASK_W), np.float32), 0.0)
        else:
            pts = np.zeros((2, 2), np.float32)
            logits, _ = seg.run(img, pts, np.array([-1, -1], np.float32), prev, 1.0)
            if (logits[0, 0] > 0).sum() < MIN_MASK_PX and last_good is not None:
                ys, xs = np.nonzero(last_good[0, 0] > 0)
                order = np.argsort(xs + ys * 1e-3)
                pick = [order[len(order) // 4], order[3 * len(order) // 4]]
                pts = (np.stack([xs[pick] + 0.5, ys[pick] + 0.5], 1) * MASK_STRIDE).astype(np.float32)
                logits, _ = seg.run(img, pts, np.array([1, 1], np.float32), last_good, 1.0)
        prev = logits
        if (logits[0, 0] > 0).sum() >= MIN_MASK_PX:
            last_good = logits
        out.append(unskew(upsample_logits(logits[0, 0]) > 0, int(t["frame"][i])))
    return out


def iou(a, b):
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else np.logical_and(a, b).sum() / union


FAST_DEG_PER_FRAME = 8.0  # |d theta_z| above this between frames (240 deg/s): a fast spin
OCCLUDED_FRACTION = 0.05  # at least this share of the object hidden: an occluded frame


def evaluate(out_dir, trials):
    """Mean IoU of the propagation loop over frames with the object in view, all of them, fast
    spins and occluded frames (a mask folder's trials have no occluded-pixel counts: none)."""
    seg = OnnxSegmenter(out_dir)
    ious = {"all": [], "fast_spin": [], "occluded": []}
    for t in trials:
        masks = propagate_trial(seg, t)
        dtheta = np.abs(np.diff(t["theta"], prepend=t["theta"][0])) * 180 / np.pi
        occluded = t.get("occluded")
        for i, m in enumerate(masks):
            gt = t["mask"][i]
            visible = gt.sum()
            if visible == 0:
                continue
            v = iou(m, gt)
            ious["all"].append(v)
            if dtheta[i] > FAST_DEG_PER_FRAME:
                ious["fast_spin"].append(v)
            if occluded is not None and occluded[i] >= OCCLUDED_FRACTION * (visible + occluded[i]):
                ious["occluded"].append(v)
    return {k: {"mean_iou": float(np.mean(v)) if v else None, "frames": len(v)}
            for k, v in ious.items()}


def check_export_sizes(params, out_dir, sizes=((240, 320), (144, 208), (64, 96))):
    """Max |ONNX - JAX| over the decoder's logits and IoU on random frames of each input size
    (the whole frame halved, and crops): the graphs are exact at every size."""
    seg = OnnxSegmenter(out_dir)
    rng = np.random.default_rng(0)
    worst = 0.0
    for h, w in sizes:
        img = rng.normal(0, 1, (3, h, w)).astype(np.float32)
        pts = np.array([[w * 0.3, h * 0.4], [w * 0.6, h * 0.5]], np.float32)
        lab = np.array([1, 0], np.float32)
        prev = rng.normal(0, 3, (1, 1, h // MASK_STRIDE, w // MASK_STRIDE)).astype(np.float32)
        got, got_iou = seg.run(img, pts, lab, prev, 1.0)
        e, f0, f1 = encoder(params, jnp.asarray(img[None]))
        want, want_iou = decoder(params, e, f0, f1, jnp.asarray(pts[None]), jnp.asarray(lab[None]),
                                 jnp.asarray(prev), jnp.asarray([1.0]))
        worst = max(worst, float(np.abs(got - np.asarray(want)).max()),
                    float(np.abs(got_iou - np.asarray(want_iou)).max()))
    return worst


def check_export(params, out_dir, t):
    """Max |ONNX - JAX| over the decoder's logits on one prompted frame."""
    seg = OnnxSegmenter(out_dir)
    img = normalise(t["rgb_sum"][0].astype(np.float32) / 4.0)
    m = t["markers"][0] / 2.0
    pts = np.array([[m[0], m[1]], [m[2], m[3]]], np.float32)
    lab = np.array([1, 1], np.float32)
    prev = np.random.default_rng(0).normal(0, 3, (1, 1, MASK_H, MASK_W)).astype(np.float32)
    got, got_iou = seg.run(img, pts, lab, prev, 1.0)
    e, f0, f1 = encoder(params, jnp.asarray(img[None]))
    want, want_iou = decoder(params, e, f0, f1, jnp.asarray(pts[None]), jnp.asarray(lab[None]),
                             jnp.asarray(prev), jnp.asarray([1.0]))
    return float(max(np.abs(got - np.asarray(want)).max(), np.abs(got_iou - np.asarray(want_iou)).max()))


# ---------------------------------------------------------------- main


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--recorder", help="path to the softspin-record binary")
    ap.add_argument("--reexport-from", metavar="DIR",
                    help="no training: read the trained weights from DIR's encoder.onnx and "
                         "decoder.onnx and write them with this script's export (a change of "
                         "the graphs' form only; checked against the JAX model at several "
                         "input sizes, metrics.json kept with the check added)")
    ap.add_argument("--masks", metavar="DIR",
                    help="train on a mask folder (`softspin segment TRIALS --out DIR`: "
                         "DIR/<trial>/segment.json, mask_NNN.png, prompts.json) instead of "
                         "recorded trials: the trials' colour frames and the folder's masks, no "
                         "/sim/ topics. Validation: --recorder (held-out recorded trials and "
                         "their ground truth) and/or --val-masks")
    ap.add_argument("--val-masks", metavar="DIR",
                    help="with --masks: also validate on a second mask folder, against its masks")
    ap.add_argument("--out", required=True, help="folder for encoder.onnx, decoder.onnx, metrics.json")
    ap.add_argument("--work", help="scratch folder for recorded trials (default: a temporary one)")
    ap.add_argument("--train-per-object", type=int, default=8,
                    help="training trials per object with the ideal camera")
    ap.add_argument("--d435-per-object", type=int, default=16,
                    help="training trials per object with the D435 camera model, each with "
                         "randomised exposure, readout, colour-depth offset, light and floor")
    ap.add_argument("--val-per-object", type=int, default=2,
                    help="validation trials per object with each camera")
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--fast-share", type=float, default=0.3,
                    help="share of each batch drawn from fast-spin frames (over 8 degrees a frame)")
    ap.add_argument("--readout-ms", type=float,
                    help="every D435 trial's rolling-shutter readout, ms (a sensor's own figure; "
                         "drawn from 4 to 20 ms without it)")
    ap.add_argument("--batch", type=int, default=12)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--every", type=int, default=2, help="use every Nth training frame")
    args = ap.parse_args()
    log = lambda m: print(f"train.py: {m}", flush=True)  # noqa: E731
    global READOUT_MS
    READOUT_MS = args.readout_ms
    os.makedirs(args.out, exist_ok=True)
    if args.reexport_from:
        reexport(args.reexport_from, args.out, log)
        return
    if args.val_masks and not args.masks:
        ap.error("--val-masks goes with --masks")
    if args.masks and not (args.recorder or args.val_masks):
        ap.error("--masks needs validation trials: --recorder (records held-out trials with "
                 "ground truth) or --val-masks DIR (a second mask folder)")
    if not args.recorder and not args.masks:
        ap.error("--recorder is needed to record the training trials")
    try:
        run(args, log)
    except DataError as e:
        sys.exit(f"train.py: {e}")


def to_training(t):
    """A read trial as training data: its masks at input size as soft (2x2 mean) targets, as
    the rows of its rolling shutter saw them."""
    t["soft"] = row_time_targets(t).reshape(-1, IN_H, 2, IN_W, 2).mean(axis=(2, 4)).astype(np.float32)
    del t["mask"]
    return t


def run(args, log):
    """Reads or records the data, trains, exports, checks, writes the manifest and metrics."""
    work_ctx = tempfile.TemporaryDirectory() if args.work is None else None
    work = args.work or work_ctx.name
    # Training trials: seed 1000 + seed; validation: seed 2000 + seed (disjoint rig seeds
    # and campaign names). The Rust tests use seeds >= 7_000_000.
    if args.masks:
        log(f"reading the mask folder {args.masks}")
        data = [to_training(t) for t in read_mask_folder(args.masks, args.every, log)]
        log(f"{len(data)} training trials (masks by {', '.join(teacher_ids(data)) or '?'})")
        val_masks = read_mask_folder(args.val_masks, 1, log) if args.val_masks else []
    else:
        log("recording training trials")
        train_paths = record(args.recorder, "segtrain", args.train_per_object, 1000 + args.seed, work)
        if args.d435_per_object:
            log("recording D435 training trials")
            train_paths += record(args.recorder, "segtrain-d435", args.d435_per_object,
                                  3000 + args.seed, work, camera="d435")
    val_paths, val_d435_paths = [], []
    if args.recorder:
        log("recording validation trials")
        val_paths = record(args.recorder, "segval", args.val_per_object, 2000 + args.seed, work)
        if args.d435_per_object:
            val_d435_paths = record(args.recorder, "segval-d435", args.val_per_object,
                                    4000 + args.seed, work, camera="d435")
    if not args.masks:
        log(f"reading {len(train_paths)} training trials")
        data = [to_training(read_trial(p, args.every)) for p in train_paths]
        val_masks = []
    val = [read_trial(p) for p in val_paths]
    train_frames = sum(len(t["frame"]) for t in data)
    log(f"training on {train_frames} frames")
    params = train(data, args.steps, args.batch, args.seed, log, args.fast_share)
    export(params, args.out)
    diff = max(check_export(params, args.out, (val or val_masks)[0]),
               check_export_sizes(params, args.out))
    log(f"ONNX vs JAX max |difference|: {diff:.2e}")
    if diff > 1e-4:
        sys.exit(f"train.py: exported graphs differ from the JAX model by {diff}")
    write_manifest(args.out, teacher_ids(data) if args.masks else None)
    metrics = evaluate(args.out, val) if val else {}
    if val_d435_paths:
        metrics["d435"] = evaluate(args.out, [read_trial(p) for p in val_d435_paths])
        metrics["d435_val_trials"] = len(val_d435_paths)
    if val_masks:
        # Against the second mask folder's masks: fast spins from the masks' axis, no
        # occluded-pixel counts. The headline numbers when no trial was recorded.
        m = evaluate(args.out, val_masks)
        if val:
            metrics["val_masks_iou"] = m
        else:
            metrics.update(m)
    metrics["onnx_vs_jax_max_abs_diff"] = diff
    skip = {"recorder", "out", "work", "masks", "val_masks"}
    if args.masks:
        metrics["masks"] = args.masks
        metrics["teacher_models"] = teacher_ids(data)
        metrics["train_trials"] = len(data)
        metrics["train_frames"] = train_frames
        metrics["validation"] = (
            "recorded held-out trials against their ground truth" if val else
            "the val_masks folder against its masks (fast_spin from the masks' principal axis, "
            "no occluded-pixel counts)")
        if args.val_masks:
            metrics["val_masks"] = args.val_masks
            metrics["val_masks_trials"] = len(val_masks)
        skip.add("train_per_object")
        skip.add("d435_per_object")
        if not val:
            skip.add("val_per_object")
    else:
        metrics["train_trials"] = len(train_paths)
    if val:
        metrics["val_trials"] = len(val_paths)
    metrics["args"] = {k: v for k, v in vars(args).items() if k not in skip}
    log(json.dumps(metrics))
    tmp = os.path.join(args.out, "metrics.json.tmp")
    with open(tmp, "w") as f:
        json.dump(metrics, f, indent=2)
        f.write("\n")
    os.replace(tmp, os.path.join(args.out, "metrics.json"))


def teacher_ids(trials):
    """The model ids of a mask folder's trials (segment.json's `model`), sorted, unique."""
    return sorted({t["model"] for t in trials if t.get("model")})


def reexport(src, out_dir, log):
    params = params_from_onnx(src)
    metrics_path = os.path.join(src, "metrics.json")
    with open(metrics_path) as f:
        metrics = json.load(f)
    export(params, out_dir)
    diff = check_export_sizes(params, out_dir)
    log(f"re-exported {src}: ONNX vs JAX max |difference| over input sizes: {diff:.2e}")
    if diff > 1e-4:
        sys.exit(f"train.py: re-exported graphs differ from the JAX model by {diff}")
    write_manifest(out_dir)
    metrics["onnx_vs_jax_max_abs_diff_any_size"] = diff
    metrics["reexported"] = ("weights of the previous export, graphs of this script's export: "
                             "any input size, NCHWc-friendly d4 and d5")
    tmp = os.path.join(out_dir, "metrics.json.tmp")
    with open(tmp, "w") as f:
        json.dump(metrics, f, indent=2)
        f.write("\n")
    os.replace(tmp, os.path.join(out_dir, "metrics.json"))


if __name__ == "__main__":
    main()
