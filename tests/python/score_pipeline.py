"""The scoring pipeline written the way a researcher would in Python: the `mcap` package,
OpenCV, ONNX Runtime and numpy, the whole frame resized to the model's input (SAM 2's
predictors stretch it to 1024x1024), mask feedback, PCA. It is the baseline `softspin-bench score` compares `softspin score` against, on the same
graphs and trials, and a test checks it scores like softspin (so the comparison is between two
pipelines doing the same work).

Usage: score_pipeline.py MANIFEST.toml THREADS TRIAL.mcap [TRIAL.mcap ...]
Prints one JSON line: frames, seconds (reading, segmenting and scoring, after the sessions are
made), frames_per_s, and per trial r_rot, p_fall, success and the frames with an estimate.
"""

import json
import math
import os
import sys
import time
import tomllib

import cv2
import numpy as np
import onnxruntime as ort
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

# softspin's defaults (analysis/src/score/config.rs): lambda, n, the success threshold, the box.
LAMBDA, N_POINTS, SUCCESS_TURNS = 1.0, 500, 0.9
BOX_MIN = np.array([-0.2, -0.2, 0.38])
BOX_MAX = np.array([0.2, 0.2, 0.46])
MIN_MASK_PX = 40


def chroma(rgb, channel):
    rgb = rgb.astype(np.int32)
    c = rgb[:, :, channel]
    others = (rgb.sum(axis=2) - c) // 2
    return np.clip(2 * (c - others) - 40, 0, 255).astype(np.uint8)


def find_marker(rgb, channel):
    c = chroma(rgb, channel)
    blurred = cv2.GaussianBlur(c, (5, 5), 1.2)
    circles = cv2.HoughCircles(blurred, cv2.HOUGH_GRADIENT, 1.0, 20.0, param1=80.0,
                               param2=8.0, minRadius=3, maxRadius=40)
    best = None
    if circles is None:
        return None
    h, w = c.shape
    yy, xx = np.mgrid[0:h, 0:w]
    for x, y, r in circles[0]:
        inside = (xx - int(x)) ** 2 + (yy - int(y)) ** 2 <= r * r
        mean = c[inside].mean() if inside.any() else 0.0
        if mean > 60.0 and (best is None or mean > best[0]):
            best = (mean, (x + 0.5, y + 0.5))
    return None if best is None else best[1]


def marker_class(rgb):
    r, g, b = (rgb[..., i].astype(np.int32) for i in range(3))
    red = (r > 120) & (r > 2 * g) & (r > 2 * b)
    green = (g > 110) & (g > 2 * r) & (g > 2 * b)
    return red, green


class Model:
    def __init__(self, manifest_path, threads):
        with open(manifest_path, "rb") as f:
            m = tomllib.load(f)
        base = os.path.dirname(manifest_path)
        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        so.inter_op_num_threads = 1
        providers = ["CPUExecutionProvider"]
        self.enc = ort.InferenceSession(os.path.join(base, m["encoder"]["file"]), so,
                                        providers=providers)
        self.dec = ort.InferenceSession(os.path.join(base, m["decoder"]["file"]), so,
                                        providers=providers)
        pre = m.get("preprocess", {})
        self.mean = np.array(pre.get("mean", [0.485, 0.456, 0.406]), np.float32)
        self.std = np.array(pre.get("std", [0.229, 0.224, 0.225]), np.float32)
        self.image = m["encoder"].get("image", "image")
        # samexporter's names unless the manifest gives others (the layout softspin ships).
        self.d = {"point_coords": "point_coords", "point_labels": "point_labels",
                  "mask_input": "mask_input", "has_mask_input": "has_mask_input",
                  "masks": "masks", "iou_predictions": "iou_predictions", **m["decoder"]}
        if m.get("layout", "samexporter") != "samexporter":
            sys.exit(f"score_pipeline.py: layout {m['layout']} is not supported here")
        default = [("image_embed",) * 2, ("high_res_feats_0",) * 2, ("high_res_feats_1",) * 2]
        self.features = [(f["encoder_output"], f["decoder_input"]) for f in m["features"]] \
            if "features" in m else default
        self.image_shape = self.enc.get_inputs()[0].shape
        self.mask_shape = [i.shape for i in self.dec.get_inputs()
                           if i.name == self.d["mask_input"]][0]
        self.roi = m.get("region_of_interest")

    def fit(self, w, h):
        """The model's input and mask sizes for w x h frames: the graph's, or for graphs of
        any input size the frame at the manifest's frame_scale."""
        if isinstance(self.image_shape[2], int):
            self.in_h, self.in_w = self.image_shape[2:]
            self.mask_h, self.mask_w = self.mask_shape[2:]
        elif self.roi.get("input_size"):
            # Graphs of any size made for one (SAM 2's 1024): the whole frame resized to it.
            self.in_w, self.in_h = self.roi["input_size"]
            st = self.roi["mask_stride"]
            self.mask_w, self.mask_h = self.in_w // st, self.in_h // st
        else:
            s, k = self.roi["frame_scale"], self.roi["input_multiple"]
            self.in_w, self.in_h = int(w * s) // k * k, int(h * s) // k * k
            st = self.roi["mask_stride"]
            self.mask_w, self.mask_h = self.in_w // st, self.in_h // st

    def encode(self, rgb):
        img = cv2.resize(rgb, (self.in_w, self.in_h), interpolation=cv2.INTER_LINEAR)
        img = (img.astype(np.float32) / 255.0 - self.mean) / self.std
        out = self.enc.run(None, {self.image: img.transpose(2, 0, 1)[None]})
        names = [o.name for o in self.enc.get_outputs()]
        by_name = dict(zip(names, out))
        return {dec_in: by_name[enc_out] for enc_out, dec_in in self.features}

    def decode(self, feats, points, mask_input):
        pts = points if points else [((0.0, 0.0), -1.0)]
        feed = dict(feats)
        feed[self.d["point_coords"]] = np.array([[p for p, _ in pts]], np.float32)
        feed[self.d["point_labels"]] = np.array([[l for _, l in pts]], np.float32)
        if mask_input is None:
            feed[self.d["mask_input"]] = np.zeros((1, 1, self.mask_h, self.mask_w), np.float32)
            feed[self.d["has_mask_input"]] = np.zeros(1, np.float32)
        else:
            feed[self.d["mask_input"]] = mask_input[None, None]
            feed[self.d["has_mask_input"]] = np.ones(1, np.float32)
        masks, iou = self.dec.run([self.d["masks"], self.d["iou_predictions"]], feed)
        return masks[0, int(np.argmax(iou[0]))]


def points_inside(logits, sx, sy):
    ys, xs = np.nonzero(logits > 0)
    order = np.lexsort((ys, xs))
    n = len(order)
    return [(((xs[order[i]] + 0.5) * sx, (ys[order[i]] + 0.5) * sy), 1.0)
            for i in (n // 4, 3 * n // 4)]


def frames(path):
    """(time_s, rgb, depth_mm, K) per frame, colour and depth paired by index."""
    color, depth, k = {}, {}, None
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        topics = ["/camera/color/image_raw", "/camera/depth/image_raw", "/camera/calibration"]
        for _, channel, message, proto in reader.iter_decoded_messages(topics=topics):
            if channel.topic == "/camera/calibration":
                k = proto
            elif channel.topic == "/camera/color/image_raw":
                color[message.log_time] = np.frombuffer(proto.data, np.uint8).reshape(
                    proto.height, proto.width, 3)
            else:
                depth[message.log_time] = np.frombuffer(proto.data, np.uint16).reshape(
                    proto.height, proto.width)
            both = set(color) & set(depth)
            for t in sorted(both):
                yield t, color.pop(t), depth.pop(t), k


def score(path, model):
    last, unwrapped, r_rot, not_held, n, estimated = None, 0.0, 0.0, 0, 0, 0
    logits, good, held = None, None, False
    red_dir = None
    for _, rgb, depth, k in frames(path):
        h, w = depth.shape
        if logits is None:
            model.fit(w, h)
        sx, sy = model.in_w / w, model.in_h / h
        feats = model.encode(rgb)
        if logits is None:
            prompts = [p for p in (find_marker(rgb, 0), find_marker(rgb, 1)) if p is not None]
            out = model.decode(feats, [((x * sx, y * sy), 1.0) for x, y in prompts], None)
        else:
            out = model.decode(feats, [], logits)
            if (out > 0).sum() < MIN_MASK_PX and good is not None:
                out = model.decode(feats, points_inside(good, model.in_w / model.mask_w,
                                                        model.in_h / model.mask_h), good)
        logits = out
        if (out > 0).sum() >= MIN_MASK_PX:
            good = out
        mask = cv2.resize(out, (w, h), interpolation=cv2.INTER_LINEAR) > 0
        n += 1
        # Masked depth to camera-frame points, kept inside the fingertip box.
        mv, mu = np.nonzero(mask)
        d_mm = depth[mv, mu]
        valid = d_mm > 0
        vs, us = mv[valid], mu[valid]
        z = d_mm[valid] * 1e-3
        fx, fy, cx, cy = k.K[0], k.K[4], k.K[2], k.K[5]
        pts = np.stack([(us + 0.5 - cx) * z / fx, (vs + 0.5 - cy) * z / fy, z], axis=1)
        keep = np.all((pts >= BOX_MIN) & (pts <= BOX_MAX), axis=1)
        pts = pts[keep]
        held = len(pts) > N_POINTS
        not_held += not held
        if len(pts) < 3:
            continue
        centroid = pts.mean(axis=0)
        _, vecs = np.linalg.eigh(np.cov((pts - centroid).T))
        d = vecs[:, -1]
        # Orient red -> green with the marker pixels inside the mask.
        red, green = marker_class(rgb[mv, mu])
        score_sign = 0.0
        c_px = np.array([fx * centroid[0] / centroid[2] + cx, fy * centroid[1] / centroid[2] + cy])
        img_dir = np.array([d[0] - d[2] * centroid[0] / centroid[2],
                            d[1] - d[2] * centroid[1] / centroid[2]])
        for sel, sign in ((red, -1.0), (green, 1.0)):
            ys, xs = mv[sel], mu[sel]
            if len(xs) >= 12:
                p = np.array([xs.mean() + 0.5, ys.mean() + 0.5])
                score_sign += sign * float((p - c_px) @ img_dir)
        if score_sign == 0.0:
            score_sign = 1.0 if red_dir is None else float(red_dir @ d)
        if score_sign < 0:
            d = -d
        red_dir = d
        theta = math.atan2(d[1], d[0])
        estimated += 1
        if last is not None:
            step = (theta - last + math.pi) % (2 * math.pi) - math.pi
            unwrapped += step
            if held:
                r_rot += step
        last = theta
    turns = r_rot / (2 * math.pi)
    p_fall = not_held / max(n, 1)
    return n, {"r_rot": turns, "p_fall": p_fall, "reward": turns - LAMBDA * p_fall,
               "success": bool(held and turns >= SUCCESS_TURNS), "estimated": estimated}


def main(manifest, threads, trials):
    model = Model(manifest, threads)
    started = time.perf_counter()
    total, out = 0, {}
    for t in trials:
        n, terms = score(t, model)
        total += n
        out[os.path.basename(t)] = terms
    secs = time.perf_counter() - started
    print(json.dumps({"frames": total, "seconds": secs, "frames_per_s": total / secs,
                      "threads": threads, "trials": out}))


if __name__ == "__main__":
    if len(sys.argv) < 4:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3:])
