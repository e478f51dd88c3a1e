#!/usr/bin/env python3
"""Checks the stand-ins written by make_standins.py (onnxruntime + numpy only).

    check_standins.py DIR [--layouts ...] [--frames 5] [--threads 2]

(a) prints each graph's inputs and outputs and times one call of each graph;
(b) a propagation sanity check per layout: 2 positive points on frame 0 of random images,
    then 5 frames fed back the exporter's way, printing the mask's pixel count per frame;
(c) samexporter-any-size at 1024x1024 against samexporter (max abs difference), and a run at
    480x480 and 640x480.
"""

import argparse
import os
import sys
import time

import numpy as np
import onnxruntime as ort

LAYOUTS = ["samexporter", "onnxruntime", "ibai", "video4", "samexporter-any-size"]
TY = {"tensor(float)": np.float32, "tensor(int32)": np.int32, "tensor(bool)": np.bool_}


def session(path, threads):
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    return ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])


def describe(name, s):
    print(f"  {name}")
    for kind, values in (("in ", s.get_inputs()), ("out", s.get_outputs())):
        for v in values:
            print(f"    {kind} {v.name:26s} {v.type:14s} {v.shape}")


def timed(s, feeds, reps=3):
    s.run(None, feeds)  # warm-up
    best = 1e9
    for _ in range(reps):
        t = time.perf_counter()
        out = s.run(None, feeds)
        best = min(best, time.perf_counter() - t)
    return out, best * 1e3


def image(rng, h=1024, w=1024):
    mean = np.array([0.485, 0.456, 0.406], np.float32).reshape(1, 3, 1, 1)
    std = np.array([0.229, 0.224, 0.225], np.float32).reshape(1, 3, 1, 1)
    return ((rng.random((1, 3, h, w), dtype=np.float32) - mean) / std).astype(np.float32)


POINTS = np.array([[[400.0, 500.0], [470.0, 540.0]]], np.float32)  # 1024-space pixels


def resize_bilinear(x, h, w):
    """Half-pixel bilinear resize of a 2-D array (numpy; what softspin does to pool back)."""
    H, W = x.shape
    ys = np.clip((np.arange(h) + 0.5) * H / h - 0.5, 0, H - 1)
    xs = np.clip((np.arange(w) + 0.5) * W / w - 0.5, 0, W - 1)
    y0, x0 = np.floor(ys).astype(int), np.floor(xs).astype(int)
    y1, x1 = np.minimum(y0 + 1, H - 1), np.minimum(x0 + 1, W - 1)
    fy, fx = (ys - y0)[:, None], (xs - x0)[None, :]
    a = x[y0][:, x0] * (1 - fx) + x[y0][:, x1] * fx
    b = x[y1][:, x0] * (1 - fx) + x[y1][:, x1] * fx
    return a * (1 - fy) + b * fy


def check_two_graph(layout, d, threads, frames, rng):
    enc = session(os.path.join(d, "encoder.onnx"), threads)
    dec = session(os.path.join(d, "decoder.onnx"), threads)
    describe("encoder.onnx", enc)
    describe("decoder.onnx", dec)
    names_in = [i.name for i in dec.get_inputs()]
    names_out = [o.name for o in dec.get_outputs()]
    enc_out = [o.name for o in enc.get_outputs()]
    orig = (480, 640)

    def decode(feats, coords, labels, mask, has):
        f = dict(zip(enc_out, feats))
        feeds = {}
        for n in names_in:
            if n in f:
                feeds[n] = f[n]
        feeds["point_coords"] = coords
        lab_ty = TY[[i for i in dec.get_inputs() if i.name == "point_labels"][0].type]
        feeds["point_labels"] = labels.astype(lab_ty)
        mname = "input_masks" if layout == "onnxruntime" else "mask_input"
        hname = "has_input_masks" if layout == "onnxruntime" else "has_mask_input"
        feeds[mname] = mask
        feeds[hname] = np.array([has], np.float32)
        for n in ("original_image_size", "orig_im_size"):
            if n in names_in:
                feeds[n] = np.array(orig, np.int32)
        return feeds

    img = image(rng)
    feats, t_enc = timed(enc, {enc.get_inputs()[0].name: img})
    mask = np.zeros((1, 1, 256, 256), np.float32)
    feeds = decode(feats, POINTS, np.ones((1, 2), np.float32), mask, 0.0)
    out, t_dec = timed(dec, feeds)
    print(f"  timing ({threads} threads): encoder {t_enc:.1f} ms, decoder {t_dec:.1f} ms")
    counts = []
    for t in range(frames + 1):
        if t > 0:
            feats = enc.run(None, {enc.get_inputs()[0].name: image(rng)})
        if t == 0:
            feeds = decode(feats, POINTS, np.ones((1, 2), np.float32), mask, 0.0)
        else:  # no points, the last logits fed back
            feeds = decode(feats, np.zeros((1, 0, 2), np.float32), np.zeros((1, 0), np.float32),
                           mask, 1.0)
        out = dict(zip(names_out, dec.run(None, feeds)))
        if layout == "onnxruntime":
            mask = out["low_res_masks"][:, :1]
            full = out["masks"][0, 0]
            counts.append((int((mask > 0).sum()), int(full.sum())))
        elif layout == "ibai":
            full = out["masks"][0, 0]  # original size: pooled back to 256 to feed back
            mask = resize_bilinear(full, 256, 256)[None, None].astype(np.float32)
            counts.append((int((mask > 0).sum()), int((full > 0).sum())))
        else:
            best = int(np.argmax(out["iou_predictions"][0]))
            mask = out["masks"][:, best:best + 1]
            counts.append((int((mask > 0).sum()), best))
    grid = "256x256" if layout != "samexporter-any-size" else "256x256"
    if layout in ("onnxruntime", "ibai"):
        print(f"  propagation: mask pixels per frame (of {grid}; at {orig[1]}x{orig[0]}): "
              + ", ".join(f"{a} ({b})" for a, b in counts))
    else:
        print(f"  propagation: mask pixels per frame (of {grid}; chosen candidate): "
              + ", ".join(f"{a} (#{b})" for a, b in counts))
    return counts


def check_video4(d, threads, frames, rng, use_pointers=True):
    s = {n: session(os.path.join(d, f"{n}.onnx"), threads)
         for n in ("image_encoder", "image_decoder", "memory_attention", "memory_encoder")}
    for n, ses in s.items():
        describe(f"{n}.onnx", ses)
    enc, dec, att, mem = s["image_encoder"], s["image_decoder"], s["memory_attention"], s["memory_encoder"]
    eo = [o.name for o in enc.get_outputs()]
    e, t_enc = timed(enc, {"input": image(rng)})
    e = dict(zip(eo, e))
    dfeeds = {"point_coords": POINTS, "point_labels": np.ones((1, 2), np.float32),
              "image_embed": e["image_embeddings"], "high_res_feats_0": e["high_res_features1"],
              "high_res_feats_1": e["high_res_features2"]}
    dout, t_dec = timed(dec, dfeeds)
    dout = dict(zip([o.name for o in dec.get_outputs()], dout))
    mout, t_mem = timed(mem, {"mask_for_mem": dout["mask_for_mem"], "pix_feat": e["image_embeddings"]})
    T, N = 7, 16
    afeeds = {"current_vision_feat": e["current_vision_feat"],
              "current_vision_pos_embed": e["vision_pos_embed"],
              "memory_0": rng.standard_normal((N, 256)).astype(np.float32) * 0.3,
              "memory_1": np.repeat(mout[0], T, axis=0),
              "memory_pos_embed": np.concatenate(
                  [np.tile(mout[1], (T, 1, 1)), np.zeros((4 * N, 1, 64), np.float32)])}
    _, t_att = timed(att, afeeds, reps=2)
    print(f"  timing ({threads} threads): encoder {t_enc:.1f} ms, decoder {t_dec:.1f} ms, "
          f"memory attention (T={T}, Nptr={N}) {t_att:.1f} ms, memory encoder {t_mem:.1f} ms")

    # pagarcia's loop: frame 0 decoded on the raw embedding with the points; later frames on
    # fused_feat with no points ([1,0,2]); memory encoded from fused_feat on later frames;
    # 1 conditioning + up to 6 recent memories (newest first), temporal code 6, 5, 4, ...
    cond, recent, ptrs = None, [], []
    counts = []
    for t in range(frames + 1):
        e = dict(zip(eo, enc.run(None, {"input": image(rng)})))
        if t == 0:
            embed = e["image_embeddings"]
            coords, labels = POINTS, np.ones((1, 2), np.float32)
        else:
            mems = [cond] + recent
            tc = cond[2]
            pos = [m[1] + tc[6 - i] for i, m in enumerate(mems)]
            n_ptr = len(ptrs) if use_pointers else 0
            afeeds = {"current_vision_feat": e["current_vision_feat"],
                      "current_vision_pos_embed": e["vision_pos_embed"],
                      "memory_0": (np.concatenate(ptrs[:n_ptr]) if n_ptr else
                                   np.zeros((0, 256), np.float32)),
                      "memory_1": np.concatenate([m[0] for m in mems]),
                      "memory_pos_embed": np.concatenate(
                          pos + [np.zeros((4 * n_ptr, 1, 64), np.float32)])}
            embed = att.run(None, afeeds)[0]
            coords, labels = np.zeros((1, 0, 2), np.float32), np.zeros((1, 0), np.float32)
        dout = dict(zip([o.name for o in dec.get_outputs()], dec.run(None, {
            "point_coords": coords, "point_labels": labels, "image_embed": embed,
            "high_res_feats_0": e["high_res_features1"], "high_res_feats_1": e["high_res_features2"]})))
        m = mem.run(None, {"mask_for_mem": dout["mask_for_mem"], "pix_feat": embed})
        if t == 0:
            cond = m
        else:
            recent = ([m] + recent)[:6]
        ptrs = ([dout["obj_ptr"]] + ptrs)[:16]
        counts.append(int((dout["pred_mask"] > 0).sum()))
    print(f"  propagation ({'with' if use_pointers else 'without'} object pointers): pred_mask "
          "pixels per frame (of 256x256): " + ", ".join(map(str, counts)))
    return counts


def check_any_size(d_fixed, d_any, threads, rng):
    ef, df = (session(os.path.join(d_fixed, f), threads) for f in ("encoder.onnx", "decoder.onnx"))
    ea, da = (session(os.path.join(d_any, f), threads) for f in ("encoder.onnx", "decoder.onnx"))
    img = image(rng)
    fo, ao = ef.run(None, {"image": img}), ea.run(None, {"image": img})
    diff_e = max(float(np.abs(a - b).max()) for a, b in zip(fo, ao))
    names = [o.name for o in ef.get_outputs()]

    def dfeeds(feats, h, w, has=0.0, mask=None):
        f = dict(zip(names, feats))
        f.update(point_coords=POINTS * np.array([w / 1024, h / 1024], np.float32),
                 point_labels=np.array([[1.0, 0.0]], np.float32),
                 mask_input=(mask if mask is not None else
                             np.zeros((1, 1, h // 4, w // 4), np.float32)),
                 has_mask_input=np.array([has], np.float32))
        return f

    m = rng.standard_normal((1, 1, 256, 256)).astype(np.float32) * 8
    diff_d = 0.0
    for has, mask in ((0.0, None), (1.0, m)):
        a = df.run(None, dfeeds(fo, 1024, 1024, has, mask))
        b = da.run(None, dfeeds(ao, 1024, 1024, has, mask))
        diff_d = max([diff_d] + [float(np.abs(x - y).max()) for x, y in zip(a, b)])
    print(f"  any-size vs fixed at 1024x1024: encoder max |diff| {diff_e:.2e}, "
          f"decoder max |diff| {diff_d:.2e} -> {'OK' if max(diff_e, diff_d) <= 1e-4 else 'FAIL'}")
    for h, w in ((480, 480), (480, 640)):
        im = image(rng, h, w)
        (feats, te) = timed(ea, {"image": im}, reps=2)
        out, td = timed(da, dfeeds(feats, h, w))
        print(f"  any-size {w}x{h}: encoder outputs {[list(x.shape) for x in feats]}, "
              f"masks {list(out[0].shape)}, {(out[0][0, 1] > 0).sum()} px of the main candidate; "
              f"encoder {te:.1f} ms, decoder {td:.1f} ms")
    return max(diff_e, diff_d)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("dir")
    ap.add_argument("--layouts", default=",".join(LAYOUTS))
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args(argv)
    ok = True
    for layout in a.layouts.split(","):
        print(f"== {layout}")
        rng = np.random.default_rng(7)
        d = os.path.join(a.dir, layout)
        if layout == "video4":
            for ptr in (False, True):
                c = check_video4(d, a.threads, a.frames, np.random.default_rng(7), ptr)
                ok &= all(0 < x < 256 * 256 for x in c)
        else:
            c = check_two_graph(layout, d, a.threads, a.frames, rng)
            ok &= all(0 < x[0] < 256 * 256 for x in c)
        if layout == "samexporter-any-size":
            ok &= check_any_size(os.path.join(a.dir, "samexporter"), d, a.threads, rng) <= 1e-4
    print("ALL OK" if ok else "SOME CHECK FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
