"""Repeats the Rust segmenter's decoder calls with Python onnxruntime and compares the logits.

Usage: check_logits.py TRIAL.mcap DUMP_DIR MANIFEST.toml
DUMP_DIR is what `softspin segment TRIAL --out DUMP_DIR --logits` wrote: calls.json and
logits_NNN.npy. This script preprocesses the trial's colour frames itself (cut to the call's
window when there is one, bilinear resize with half-pixel centres to the encoder's input, then
the manifest's normalisation; for graphs of any input size, cut to each call's crop, with the
previous logits cut the same way), runs the graphs named in the manifest with the layout's
tensor names and element types, and prints one JSON line with the largest absolute
difference; it exits 1 when that exceeds 1e-4.

For the image layouts (samexporter, onnxruntime, ibai) each decoder call is repeated with the
previous logits Rust fed back. For video4 the whole of SAM 2's memory loop is run here on its
own (the prompted frame's memory, the six most recent, sixteen object pointers, temporal codes
in SAM 2's order): the memories it attends to at each frame must be the ones calls.json says
Rust fed, and the logits must agree.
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

# The layouts' default tensor names (analysis/src/segment/manifest.rs).
DECODER_DEFAULTS = {
    "samexporter": {"mask_input": "mask_input", "has_mask_input": "has_mask_input",
                    "masks": "masks", "iou_predictions": "iou_predictions"},
    "onnxruntime": {"mask_input": "input_masks", "has_mask_input": "has_input_masks",
                    "orig_im_size": "original_image_size", "masks": "masks",
                    "iou_predictions": "iou_predictions", "low_res_masks": "low_res_masks"},
    "ibai": {"mask_input": "mask_input", "has_mask_input": "has_mask_input",
             "orig_im_size": "orig_im_size", "masks": "masks", "iou_predictions": "iou_predictions"},
    "video4": {"masks": "pred_mask"},
}
FEATURES = {
    "samexporter": [("image_embed",) * 2, ("high_res_feats_0",) * 2, ("high_res_feats_1",) * 2],
    "ibai": [("image_embed",) * 2, ("high_res_feats_0",) * 2, ("high_res_feats_1",) * 2],
    "onnxruntime": [("image_features_0",) * 2, ("image_features_1",) * 2,
                    ("image_embeddings",) * 2],
    "video4": [("high_res_features1", "high_res_feats_0"),
               ("high_res_features2", "high_res_feats_1")],
}
NP_TYPES = {"tensor(float)": np.float32, "tensor(int32)": np.int32, "tensor(int64)": np.int64}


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


class Graphs:
    """The manifest's graphs, names resolved as softspin resolves them."""

    def __init__(self, manifest_path):
        with open(manifest_path, "rb") as f:
            m = tomllib.load(f)
        base = os.path.dirname(manifest_path)
        self.layout = m.get("layout", "samexporter")
        self.mean = np.array(m.get("preprocess", {}).get("mean", [0.485, 0.456, 0.406]), np.float32)
        self.std = np.array(m.get("preprocess", {}).get("std", [0.229, 0.224, 0.225]), np.float32)
        so = ort.SessionOptions()
        so.intra_op_num_threads = 1
        session = lambda table: ort.InferenceSession(os.path.join(base, m[table]["file"]), so)  # noqa: E731
        self.enc = session("encoder")
        self.dec = session("decoder")
        e = m["encoder"]
        self.image = e.get("image", "input" if self.layout == "video4" else "image")
        self.d = {"point_coords": "point_coords", "point_labels": "point_labels",
                  **DECODER_DEFAULTS[self.layout],
                  **{k: v for k, v in m["decoder"].items() if k not in ("file", "sha256")}}
        if "features" in m:
            self.features = [(f["encoder_output"], f["decoder_input"]) for f in m["features"]]
        else:
            self.features = FEATURES[self.layout]
        self.roi = m.get("region_of_interest")
        self.dec_types = {i.name: NP_TYPES.get(i.type, np.float32) for i in self.dec.get_inputs()}
        if self.layout == "video4":
            self.attn = session("memory_attention")
            self.mem = session("memory_encoder")
            a, me = m["memory_attention"], m["memory_encoder"]
            self.raw = e.get("raw_feat", "image_embeddings")
            self.vision = e.get("vision_feat", "current_vision_feat")
            self.vision_pos = e.get("vision_pos_embed", "vision_pos_embed")
            self.dec_embed = m["decoder"].get("image_embed", "image_embed")
            self.obj_ptr = m["decoder"].get("obj_ptr", "obj_ptr")
            self.attn_in = [a.get(k, k) for k in ("current_vision_feat", "current_vision_pos_embed",
                                                  "memory_0", "memory_1", "memory_pos_embed")]
            self.fused = a.get("fused_feat", "fused_feat")
            self.mem_in = [me.get(k, k) for k in ("mask_for_mem", "pix_feat")]
            self.mem_out = [me.get(k, k) for k in ("maskmem_features", "maskmem_pos_enc",
                                                   "temporal_code")]

    def input_size(self, call, frame_w, frame_h):
        """The encoder's input (w, h) and the mask stride for the image segmented."""
        if self.roi is None:
            _, _, in_h, in_w = self.enc.get_inputs()[0].shape
            return in_w, in_h, None
        k, s = self.roi["input_multiple"], self.roi["frame_scale"]
        if call.get("window") is None and self.roi.get("input_size"):
            w, h = self.roi["input_size"]
            return w, h, self.roi["mask_stride"]
        return int(frame_w * s) // k * k, int(frame_h * s) // k * k, self.roi["mask_stride"]

    def preprocess(self, image, in_w, in_h):
        rgb = bilinear(image.astype(np.float32), in_h, in_w)
        return ((rgb / 255.0 - self.mean) / self.std).transpose(2, 0, 1)[None].astype(np.float32)

    def typed(self, name, values):
        return np.asarray(values).astype(self.dec_types.get(name, np.float32))


def frames_of(trial, wanted):
    frames = {}
    with open(trial, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        i = 0
        for _, _, _, msg in reader.iter_decoded_messages(topics=["/camera/color/image_raw"]):
            if i in wanted:
                frames[i] = np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.width, 3)
            i += 1
    return frames


def windowed(frame, call):
    w = call.get("window")
    if w is None:
        return frame
    return frame[w["y"]:w["y"] + w["h"], w["x"]:w["x"] + w["w"]]


def check_image_layout(g, calls, frames, dump):
    worst, crops = 0.0, 0
    for c in calls:
        image = windowed(frames[c["frame"]], c)
        in_w, in_h, stride = g.input_size(c, image.shape[1], image.shape[0])
        x = g.preprocess(image, in_w, in_h)
        cx, cy, cw, ch = (c["crop"][k] for k in ("x", "y", "w", "h"))
        x = np.ascontiguousarray(x[:, :, cy:cy + ch, cx:cx + cw])
        outs = g.enc.run([o for o, _ in g.features], {g.image: x})
        feeds = {d: o for (_, d), o in zip(g.features, outs)}
        mask_shape = [i.shape for i in g.dec.get_inputs() if i.name == g.d["mask_input"]][0]
        if stride is None:
            cells = (slice(None), slice(None))
            shape = mask_shape[2:]
        else:
            cells = (slice(cy // stride, (cy + ch) // stride), slice(cx // stride, (cx + cw) // stride))
            shape = [ch // stride, cw // stride]
        if c["mask_input_from"] is None:
            mask_input = np.zeros([1, 1, *shape], np.float32)
            has = 0.0
        else:
            prev = np.load(os.path.join(dump, f"logits_{c['mask_input_from']:03d}.npy"))
            mask_input = np.ascontiguousarray(prev[cells][None, None]).astype(np.float32)
            has = 1.0
        d = g.d
        feeds[d["point_coords"]] = np.array(c["points"], np.float32)[None]
        feeds[d["point_labels"]] = g.typed(d["point_labels"], [c["labels"]])
        feeds[d["mask_input"]] = mask_input
        feeds[d["has_mask_input"]] = g.typed(d["has_mask_input"], [has])
        if "orig_im_size" in d:
            feeds[d["orig_im_size"]] = g.typed(d["orig_im_size"], [image.shape[0], image.shape[1]])
        logits_name = d.get("low_res_masks", d["masks"])
        masks, iou = g.dec.run([logits_name, d["iou_predictions"]], feeds)
        best = int(np.argmax(iou[0])) if masks.shape[1] > 1 else 0
        got = masks[0, best]
        if got.shape != tuple(shape):
            # Masks at the original size: resampled to the feedback grid, as softspin does.
            got = bilinear(got[:, :, None], shape[0], shape[1])[:, :, 0]
        rust = np.load(os.path.join(dump, f"logits_{c['frame']:03d}.npy"))[cells]
        worst = max(worst, float(np.abs(got - rust).max()))
        crops += not (cx == 0 and cy == 0 and cw == in_w and ch == in_h)
    return {"calls": len(calls), "cropped_calls": crops, "max_abs_diff": worst}


def check_video(g, calls, frames, dump):
    """SAM 2's memory loop, on its own, against Rust's calls and logits."""
    prompted, recent, pointers, code = None, [], [], None
    worst, bank_mismatches = 0.0, []
    for c in calls:
        image = windowed(frames[c["frame"]], c)
        _, _, in_h, in_w = g.enc.get_inputs()[0].shape
        x = g.preprocess(image, in_w, in_h)
        names = [o for o, _ in g.features] + [g.raw, g.vision, g.vision_pos]
        outs = dict(zip(names, g.enc.run(names, {g.image: x})))
        feeds = {d: outs[o] for o, d in g.features}
        f = c["frame"]
        if prompted is None:
            embed = outs[g.vision]
        else:
            num_maskmem = code.shape[0]
            selected = [(prompted, num_maskmem - 1)]
            selected += [(m, min(max(f - m["frame"], 1), num_maskmem - 1) - 1) for m in reversed(recent)]
            ptrs = [prompted["frame"]] + [p for p, _ in pointers]
            ptr_values = [prompted["ptr"]] + [v for _, v in pointers]
            want = {"frames": [m["frame"] for m, _ in selected],
                    "temporal_codes": [t for _, t in selected], "pointers": ptrs}
            got = {k: c["memory"][k] for k in want}
            if got != want:
                bank_mismatches.append({"frame": f, "rust": got, "python": want})
            memory_1 = np.concatenate([m["features"] for m, _ in selected], 0)
            pos = [m["pos"] + code[t].reshape(1, 1, -1) for m, t in selected]
            tokens = ptr_values[0].size // code.shape[-1]
            pos.append(np.zeros((tokens * len(ptrs), 1, code.shape[-1]), np.float32))
            memory_pos = np.concatenate(pos, 0).astype(np.float32)
            a = g.attn_in
            (embed,) = g.attn.run([g.fused], {
                a[0]: outs[g.vision], a[1]: outs[g.vision_pos],
                a[2]: np.concatenate(ptr_values, 0).astype(np.float32),
                a[3]: memory_1, a[4]: memory_pos})
        d = g.d
        feeds[g.dec_embed] = embed
        feeds[d["point_coords"]] = np.array(c["points"], np.float32)[None]
        feeds[d["point_labels"]] = g.typed(d["point_labels"], [c["labels"]])
        logits, ptr = g.dec.run([d["masks"], g.obj_ptr], feeds)
        logits = logits[0, 0]
        rust = np.load(os.path.join(dump, f"logits_{f:03d}.npy"))
        worst = max(worst, float(np.abs(logits - rust).max()))
        # The memory encoder gets the logits upsampled to its mask size (SAM 2's high-res
        # logits; the graph applies the sigmoid, scale and bias).
        mh, mw = [i.shape for i in g.mem.get_inputs() if i.name == g.mem_in[0]][0][2:]
        high = bilinear(logits[:, :, None].astype(np.float32), mh, mw)[:, :, 0][None, None]
        feats, pos_enc, tcode = g.mem.run(g.mem_out, {g.mem_in[0]: high, g.mem_in[1]: outs[g.raw]})
        memory = {"frame": f, "features": feats, "pos": pos_enc, "ptr": ptr}
        if prompted is None:
            prompted, code = memory, tcode
        else:
            recent = ([memory] + recent)[:code.shape[0] - 1]
            pointers = ([(f, ptr)] + pointers)[:15]
    return {"calls": len(calls), "cropped_calls": 0, "max_abs_diff": worst,
            "bank_mismatches": bank_mismatches[:3]}


def main(trial, dump, manifest_path):
    g = Graphs(manifest_path)
    with open(os.path.join(dump, "calls.json")) as f:
        calls = json.load(f)
    frames = frames_of(trial, {c["frame"] for c in calls})
    if g.layout == "video4":
        result = check_video(g, calls, frames, dump)
    else:
        result = check_image_layout(g, calls, frames, dump)
    result["layout"] = g.layout
    print(json.dumps(result))
    if result["max_abs_diff"] > TOLERANCE or result.get("bank_mismatches"):
        print(f"check_logits.py: Rust and Python differ: {result}", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main(*sys.argv[1:4])
