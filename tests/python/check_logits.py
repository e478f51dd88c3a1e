"""Repeats the Rust segmenter's decoder calls with Python onnxruntime and compares the logits.

Usage: check_logits.py TRIAL.mcap DUMP_DIR MANIFEST.toml
DUMP_DIR is what `softspin segment TRIAL --out DUMP_DIR --logits` wrote: calls.json and
logits_NNN.npy. This script preprocesses the trial's colour frames itself (bilinear resize with
half-pixel centres, then the manifest's normalisation; for graphs of any input size, cut to each
call's region of interest, with the previous whole-frame logits cut the same way), runs the
encoder and decoder named in the manifest, and prints one JSON line with the largest absolute difference; it exits 1 when
that exceeds 1e-4.
"""

import json
import os
import sys
import tomllib

import numpy as np
import onnxruntime as ort
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

TOLERANCE = 1e-4


def bilinear(img, out_h, out_w):
    """(H, W, C) float32 to (out_h, out_w, C): half-pixel centres, edges clamped."""
    h, w = img.shape[:2]

    def taps(d, s):
        x = np.maximum((np.arange(d) + 0.5) * s / d - 0.5, 0.0)
        x0 = np.minimum(np.floor(x).astype(int), s - 1)
        x1 = np.minimum(x0 + 1, s - 1)
        return x0, x1, np.clip(x - x0, 0.0, 1.0).astype(np.float32)

    y0, y1, fy = taps(out_h, h)
    x0, x1, fx = taps(out_w, w)
    fx = fx[None, :, None]
    fy = fy[:, None, None]
    a = img[y0][:, x0] * (1 - fx) + img[y0][:, x1] * fx
    b = img[y1][:, x0] * (1 - fx) + img[y1][:, x1] * fx
    return (a * (1 - fy) + b * fy).astype(np.float32)


def main(trial, dump, manifest_path):
    with open(manifest_path, "rb") as f:
        manifest = tomllib.load(f)
    base = os.path.dirname(manifest_path)
    mean = np.array(manifest["preprocess"]["mean"], np.float32)
    std = np.array(manifest["preprocess"]["std"], np.float32)
    enc = ort.InferenceSession(os.path.join(base, manifest["encoder"]["file"]))
    dec = ort.InferenceSession(os.path.join(base, manifest["decoder"]["file"]))
    image_name = manifest["encoder"].get("image", "image")
    d = manifest["decoder"]
    roi = manifest.get("region_of_interest")
    with open(os.path.join(dump, "calls.json")) as f:
        calls = json.load(f)
    wanted = {c["frame"] for c in calls}
    frames = {}
    with open(trial, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        i = 0
        for _, _, _, msg in reader.iter_decoded_messages(topics=["/camera/color/image_raw"]):
            if i in wanted:
                frames[i] = np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.width, 3)
            i += 1
    worst, crops = 0.0, 0
    for c in calls:
        frame = frames[c["frame"]]
        if roi is None:
            _, _, in_h, in_w = enc.get_inputs()[0].shape
            stride = 1
        else:
            # Graphs of any input size: the frame at frame_scale, cut to the call's crop.
            k = roi["input_multiple"]
            in_w = int(frame.shape[1] * roi["frame_scale"]) // k * k
            in_h = int(frame.shape[0] * roi["frame_scale"]) // k * k
            stride = roi["mask_stride"]
        rgb = bilinear(frame.astype(np.float32), in_h, in_w)
        x = ((rgb / 255.0 - mean) / std).transpose(2, 0, 1)[None].astype(np.float32)
        cx, cy, cw, ch = (c["crop"][k] for k in ("x", "y", "w", "h"))
        x = np.ascontiguousarray(x[:, :, cy:cy + ch, cx:cx + cw])
        outs = enc.run([f["encoder_output"] for f in manifest["features"]], {image_name: x})
        feeds = {f["decoder_input"]: o for f, o in zip(manifest["features"], outs)}
        # The crop on the mask grid: Rust keeps whole-frame logits and feeds their crop.
        cells = (slice(cy // stride, (cy + ch) // stride), slice(cx // stride, (cx + cw) // stride))
        if roi is None:
            cells = (slice(None), slice(None))
        if c["mask_input_from"] is None:
            mask_shape = [i.shape for i in dec.get_inputs() if i.name == d["mask_input"]][0]
            shape = mask_shape[2:] if roi is None else [ch // stride, cw // stride]
            mask_input = np.zeros([1, 1, *shape], np.float32)
            has = 0.0
        else:
            prev = np.load(os.path.join(dump, f"logits_{c['mask_input_from']:03d}.npy"))
            mask_input = np.ascontiguousarray(prev[cells][None, None]).astype(np.float32)
            has = 1.0
        feeds[d["point_coords"]] = np.array(c["points"], np.float32)[None]
        feeds[d["point_labels"]] = np.array(c["labels"], np.float32)[None]
        feeds[d["mask_input"]] = mask_input
        feeds[d["has_mask_input"]] = np.array([has], np.float32)
        masks, iou = dec.run([d["masks"], d["iou_predictions"]], feeds)
        best = int(np.argmax(iou[0])) if masks.shape[1] > 1 else 0
        rust = np.load(os.path.join(dump, f"logits_{c['frame']:03d}.npy"))[cells]
        worst = max(worst, float(np.abs(masks[0, best] - rust).max()))
        crops += not (cx == 0 and cy == 0 and cw == in_w and ch == in_h)
    print(json.dumps({"calls": len(calls), "cropped_calls": crops, "max_abs_diff": worst}))
    if worst > TOLERANCE:
        print(f"check_logits.py: Rust and Python logits differ by {worst} > {TOLERANCE}", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main(*sys.argv[1:4])
