#!/usr/bin/env python3
"""Full-size stand-ins for the public SAM 2 ONNX export layouts (tests and benchmarks only).

For each layout this writes graphs with that exporter's exact tensor names, element types and
shapes, and a softspin manifest `model.toml`. The weights are simple or random (fixed seeds):
the graphs do not segment anything; they turn the prompt points into Gaussian blobs, carry a
mask fed back (`mask_input`, or video4's memory bank) from frame to frame, and spend about the
compute of a small SAM 2 encoder on the image. See README.md next to this file.

    make_standins.py OUT_DIR [--layouts samexporter,onnxruntime,ibai,video4,samexporter-any-size]

Writes OUT_DIR/<layout>/{*.onnx,model.toml}; deterministic (the same bytes on every run),
idempotent (unchanged files are left alone) and atomic (temporary file, then rename).
Needs only numpy and onnx.
"""

import argparse
import os
import sys
import zlib

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OPSET = 17
LAYOUTS = ["samexporter", "onnxruntime", "ibai", "video4", "samexporter-any-size"]

# Encoder depth (3x3 convolutions per level), tuned for ~100-200 ms per 1024x1024 call with
# onnxruntime on 2 CPU threads.
N_CONV_256 = 2  # 32 channels at 1/4
N_CONV_128 = 2  # 64 channels at 1/8
N_BLOCKS_64 = 3  # bottleneck blocks (256 -> 64 -> 64 -> 256) at 1/16

# Prompt and mask behaviour (logits on the 1/4 grid).
SIGMA = 40.0  # Gaussian blob around each point, in input pixels
HEAT_GAIN = 10.0  # logit gain of a point's blob (label 1: +, label 0: -)
POINT_BIAS = -4.0  # bias when points are given and no mask is: blob radius ~1.35 sigma
MASK_GAIN, MASK_SCALE = 8.0, 4.0  # fed-back mask: MASK_GAIN * tanh(mask_input / MASK_SCALE)
FEATURE_GAIN = 1.0  # the image features' (learned) term: FEATURE_GAIN * tanh(f)
CANDIDATE_OFFSETS = [-2.0, 0.0, 2.0]  # samexporter's 3 candidates: tighter, main, looser
IOU_BIAS = [0.8, 2.0, 0.4]  # the main candidate always scores highest

# video4 memory: a 64-d position code whose dot products peak sharply at equal positions
# (16 frequencies per axis, picked so that any other position of a 64x64 grid scores <= 20 of
# 32), so the memory attention copies each memory token to the query at its own position.
CODE_FREQS = np.pi * np.array(
    [0.6583, 0.4036, 0.5602, 0.7349, 0.9104, 0.4985, 0.5858, 0.5302,
     0.5361, 0.9741, 0.6315, 0.8761, 0.4473, 0.6499, 0.6539, 0.7545])
QUERY_GAIN = 16.0  # query = QUERY_GAIN * (position code + features), scaled 1/sqrt(64)
MEM_READ = 3.0  # decoder logits from memory: MASK_GAIN * tanh(MEM_READ * fused[:, 0])


def rng_for(name):
    """A generator seeded by the weight's name, so that weights do not depend on build order."""
    return np.random.default_rng(zlib.crc32(name.encode()))


class Graph:
    """A small onnx.helper wrapper: nodes, initializers and unique value names."""

    def __init__(self, name):
        self.name = name
        self.nodes, self.inits, self.inputs, self.outputs = [], [], [], []
        self.n = 0

    def fresh(self, base):
        self.n += 1
        return f"{base}_{self.n}"

    def input(self, name, elem, shape):
        self.inputs.append(helper.make_tensor_value_info(name, elem, shape))
        return name

    def output(self, value, name, elem, shape):
        self.op("Identity", [value], out=name)
        self.outputs.append(helper.make_tensor_value_info(name, elem, shape))

    def init(self, name, arr):
        self.inits.append(numpy_helper.from_array(np.array(arr, order="C"), name))
        return name

    def const(self, values, dtype=np.float32):
        return self.init(self.fresh("c"), np.array(values, dtype=dtype))

    def op(self, kind, inputs, out=None, **attrs):
        out = out or self.fresh(kind.lower())
        self.nodes.append(helper.make_node(kind, inputs, [out], name=self.fresh("n_" + kind), **attrs))
        return out

    # --- layers -----------------------------------------------------------------------
    def conv(self, x, name, cin, cout, k, stride=1, gain=np.sqrt(2.0), zero_out=(), quiet=(),
             bias=True):
        w = rng_for(name + ".w").standard_normal((cout, cin, k, k)).astype(np.float32)
        w *= gain / np.sqrt(cin * k * k)
        b = (rng_for(name + ".b").standard_normal(cout) * 0.01).astype(np.float32)
        for c in zero_out:
            w[c] = 0
            b[c] = 0
        for c in quiet:  # low-variance output channels
            w[c] *= 0.02
            b[c] *= 0.02
        ins = [x, self.init(name + ".weight", w)] + ([self.init(name + ".bias", b)] if bias else [])
        pad = (k - 1) // 2 if stride == 1 else 0
        return self.op("Conv", ins, kernel_shape=[k, k], strides=[stride, stride], pads=[pad] * 4)

    def relu(self, x):
        return self.op("Relu", [x])

    def add(self, a, b):
        return self.op("Add", [a, b])

    def mul(self, a, b):
        return self.op("Mul", [a, b])

    def scale(self, x, s):
        return self.op("Mul", [x, self.const(s)])

    def upsample(self, x, factor):
        # Bilinear, half-pixel centres (PyTorch's align_corners=False).
        return self.op("Resize", [x, "", self.const([1, 1, factor, factor])], mode="linear",
                       coordinate_transformation_mode="half_pixel")

    def shape_dim(self, x, axis):
        """Dim `axis` of x's run-time shape, as an int64 scalar tensor of shape [1]."""
        return self.op("Shape", [x], start=axis, end=axis + 1)

    def model(self):
        graph = helper.make_graph(self.nodes, self.name, self.inputs, self.outputs, self.inits)
        m = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)],
                              producer_name="softspin-sam2-standins", producer_version="1")
        m.ir_version = 8
        onnx.checker.check_model(m, full_check=True)
        return m


F32, I32, BOOL = TensorProto.FLOAT, TensorProto.INT32, TensorProto.BOOL


# --- encoder ------------------------------------------------------------------------------
def encoder_body(g, image):
    """image [1,3,H,W] -> (hr0 [1,32,H/4,W/4], hr1 [1,64,H/8,W/8], raw [1,256,H/16,W/16]).

    Fully convolutional. Channel 0 of `raw` is zero (video4's memory writes the mask there) and
    channels 1..63 are small (they share the memory attention's query space with the position
    code)."""
    x = g.relu(g.conv(image, "enc.patch_embed", 3, 32, 4, stride=4))
    for i in range(N_CONV_256):
        x = g.relu(g.conv(x, f"enc.s0.{i}", 32, 32, 3))
    hr0 = g.conv(x, "enc.conv_s0", 32, 32, 1, gain=1.0)
    x = g.relu(g.conv(x, "enc.down1", 32, 64, 2, stride=2))
    for i in range(N_CONV_128):
        x = g.relu(g.conv(x, f"enc.s1.{i}", 64, 64, 3))
    hr1 = g.conv(x, "enc.conv_s1", 64, 64, 1, gain=1.0)
    x = g.relu(g.conv(x, "enc.down2", 64, 256, 2, stride=2))
    for i in range(N_BLOCKS_64):
        y = g.relu(g.conv(x, f"enc.s2.{i}.a", 256, 64, 1))
        y = g.relu(g.conv(y, f"enc.s2.{i}.b", 64, 64, 3))
        y = g.conv(y, f"enc.s2.{i}.c", 64, 256, 1, gain=0.5)
        x = g.add(x, y)
    raw = g.conv(x, "enc.neck", 256, 256, 1, gain=0.5, zero_out=[0], quiet=range(1, 64))
    return hr0, hr1, raw


def no_mem_embed():
    v = (rng_for("no_mem_embed").standard_normal(256) * 0.02).astype(np.float32)
    v[0] = 0  # keeps the mask channel clean
    return v.reshape(1, 256, 1, 1)


def build_encoder(hw, out_names, video=False):
    """SAM 2 image encoder stand-in. hw: (H, W) ints, or symbolic names."""
    g = Graph("image_encoder")
    H, W = hw
    image = g.input("input" if video else "image", F32, [1, 3, H, W])
    hr0, hr1, raw = encoder_body(g, image)
    d = lambda v, k: v // k if isinstance(v, int) else f"{v}/{k}"
    shapes = {
        "hr0": [1, 32, d(H, 4), d(W, 4)],
        "hr1": [1, 64, d(H, 8), d(W, 8)],
        "embed": [1, 256, d(H, 16), d(W, 16)],
    }
    with_nomem = g.add(raw, g.init("no_mem_embed", no_mem_embed()))
    if not video:
        n_hr0, n_hr1, n_embed = out_names
        g.output(hr0, n_hr0, F32, shapes["hr0"])
        g.output(hr1, n_hr1, F32, shapes["hr1"])
        g.output(with_nomem, n_embed, F32, shapes["embed"])
    else:
        g.output(raw, "image_embeddings", F32, shapes["embed"])
        g.output(hr0, "high_res_features1", F32, shapes["hr0"])
        g.output(hr1, "high_res_features2", F32, shapes["hr1"])
        g.output(with_nomem, "current_vision_feat", F32, shapes["embed"])
        pos = vision_pos_code(g, 64, 64)  # [4096, 256]
        g.output(g.op("Unsqueeze", [pos, g.const([1], np.int64)]), "vision_pos_embed", F32,
                 [4096, 1, 256])
    return g.model()


def grid_code(g, h, w, freqs):
    """[h*w, 4*len(freqs)] sin/cos code of each token t = y*w + x, built in the graph."""
    t = g.op("Range", [g.const(0, np.int64), g.const(h * w, np.int64), g.const(1, np.int64)])
    x = g.op("Cast", [g.op("Mod", [t, g.const(w, np.int64)])], to=F32)
    y = g.op("Cast", [g.op("Div", [t, g.const(w, np.int64)])], to=F32)
    fr = g.const(np.asarray(freqs, np.float32).reshape(1, -1))
    col = lambda v: g.op("Unsqueeze", [v, g.const([1], np.int64)])
    ax, ay = g.mul(col(x), fr), g.mul(col(y), fr)
    parts = [g.op("Sin", [ax]), g.op("Cos", [ax]), g.op("Sin", [ay]), g.op("Cos", [ay])]
    return g.op("Concat", parts, axis=1)


def memory_pos_code(g):
    return grid_code(g, 64, 64, CODE_FREQS)  # [4096, 64]


def vision_pos_code(g, h, w):
    # The memory code in dims 0..63, smooth sines (like SAM 2's) in the other 192.
    smooth = 2 * np.pi / 128 * 2.0 ** (np.arange(48) / 8.0)
    return g.op("Concat", [memory_pos_code(g), grid_code(g, h, w, smooth)], axis=1)


# --- decoder ------------------------------------------------------------------------------
def prompt_heat(g, coords, labels, grid_like, stride):
    """Gaussian blobs of the points on the grid of `grid_like` ([*,*,h,w], cell = `stride`
    input pixels): sum of label-weighted blobs [N,1,h,w], and [N,1,1,1] 1 where a point
    with label 0 or 1 is given. A padding point (0,0)/-1 is appended, as SAM 2 does, so P may
    be 0. coords are input pixels (+0.5, as SAM 2's prompt encoder does)."""
    n = g.shape_dim(coords, 0)
    pad_c = g.op("Expand", [g.const(np.zeros((1, 1, 2), np.float32)),
                            g.op("Concat", [n, g.const([1, 2], np.int64)], axis=0)])
    pad_l = g.op("Expand", [g.const(np.full((1, 1), -1, np.float32)),
                            g.op("Concat", [n, g.const([1], np.int64)], axis=0)])
    coords = g.op("Concat", [coords, pad_c], axis=1)
    labels = g.op("Concat", [labels, pad_l], axis=1)
    coords = g.add(coords, g.const(0.5))
    # weight: +1 for label 1, -1 for label 0, 0 for anything else (padding, box corners)
    pos = g.op("Cast", [g.op("Equal", [labels, g.const(1.0)])], to=F32)
    neg = g.op("Cast", [g.op("Equal", [labels, g.const(0.0)])], to=F32)
    wgt = g.op("Sub", [pos, neg])  # [N,P]
    given = g.op("Clip", [g.op("ReduceSum", [g.add(pos, neg), g.const([1], np.int64)],
                               keepdims=1), g.const(0.0), g.const(1.0)])  # [N,1]
    given = g.op("Unsqueeze", [given, g.const([2, 3], np.int64)])  # [N,1,1,1]

    def axis_centres(axis):
        size = g.op("Squeeze", [g.shape_dim(grid_like, axis), g.const([0], np.int64)])
        r = g.op("Cast", [g.op("Range", [g.const(0, np.int64), size, g.const(1, np.int64)])],
                 to=F32)
        return g.scale(g.add(r, g.const(0.5)), float(stride))  # [h] or [w]

    xs = g.op("Reshape", [axis_centres(3), g.const([1, 1, 1, -1], np.int64)])
    ys = g.op("Reshape", [axis_centres(2), g.const([1, 1, -1, 1], np.int64)])
    comp = lambda i: g.op("Unsqueeze", [
        g.op("Gather", [coords, g.const(i, np.int64)], axis=2), g.const([2, 3], np.int64)])
    dx, dy = g.op("Sub", [xs, comp(0)]), g.op("Sub", [ys, comp(1)])  # [N,P,1,w], [N,P,h,1]
    d2 = g.add(g.mul(dx, dx), g.mul(dy, dy))  # [N,P,h,w]
    blob = g.op("Exp", [g.scale(d2, -1.0 / (2 * SIGMA * SIGMA))])
    wgt4 = g.op("Unsqueeze", [wgt, g.const([2, 3], np.int64)])
    heat = g.op("ReduceSum", [g.mul(blob, wgt4), g.const([1], np.int64)], keepdims=1)
    return heat, given


def decoder_features(g, embed, hr0, hr1, mask=None, has4=None):
    """The learned part: convolutions over the image features (and the downsampled mask).
    Returns f [N,1,H/4,W/4] (unbounded; used as tanh(f)) and pooled [N,32]."""
    e = g.relu(g.conv(embed, "dec.embed", 256, 32, 3))
    if mask is not None:
        m = g.op("Tanh", [g.scale(mask, 1.0 / MASK_SCALE)])
        m = g.relu(g.conv(m, "dec.mask_down", 1, 32, 4, stride=4))
        e = g.add(e, g.mul(m, has4))
    e = g.relu(g.conv(e, "dec.mix64", 32, 32, 3))
    pooled = g.op("Flatten", [g.op("GlobalAveragePool", [e])], axis=1)
    u = g.relu(g.add(g.upsample(e, 2), g.conv(hr1, "dec.hr1", 64, 32, 1)))
    u = g.relu(g.conv(u, "dec.mix128", 32, 32, 3))
    u = g.relu(g.add(g.upsample(u, 2), g.conv(hr0, "dec.hr0", 32, 32, 1)))
    u = g.relu(g.conv(u, "dec.mix256", 32, 16, 3))
    f = g.conv(u, "dec.out", 16, 1, 1, gain=1.0)
    # centred per image (zero spatial mean), so that the term does not grow or shrink masks
    f = g.op("Sub", [f, g.op("ReduceMean", [f], axes=[2, 3], keepdims=1)])
    return f, pooled


def mask_logits(g, embed, hr0, hr1, coords, labels, mask=None, has=None):
    """Main low-resolution logits [N,1,H/4,W/4] (not clamped) and pooled features."""
    has4 = None
    if has is not None:
        has4 = g.op("Reshape", [has, g.const([-1, 1, 1, 1], np.int64)])
    heat, given = prompt_heat(g, coords, labels, hr0, 4)
    f, pooled = decoder_features(g, embed, hr0, hr1, mask, has4)
    logits = g.add(g.scale(heat, HEAT_GAIN), g.scale(g.op("Tanh", [f]), FEATURE_GAIN))
    bias = g.scale(given, POINT_BIAS)
    if mask is not None:
        fed = g.scale(g.op("Tanh", [g.scale(mask, 1.0 / MASK_SCALE)]), MASK_GAIN)
        logits = g.add(logits, g.mul(fed, has4))
        bias = g.mul(bias, g.op("Sub", [g.const(1.0), has4]))
    return g.add(logits, bias), pooled


def iou_head(g, pooled, k):
    w = (rng_for("dec.iou.w").standard_normal((32, 3)) / np.sqrt(32)).astype(np.float32)
    s = g.op("Tanh", [g.op("MatMul", [pooled, g.init("dec.iou.weight", w[:, :k])])])
    return g.op("Sigmoid", [g.add(g.scale(s, 0.3), g.const(np.array(IOU_BIAS[:k] if k == 3 else [IOU_BIAS[1]], np.float32)))])


def clamp32(g, x):
    return g.op("Clip", [x, g.const(-32.0), g.const(32.0)])


def build_decoder_samexporter(hw, ibai=False):
    g = Graph("decoder")
    H, W = hw
    d = lambda v, k: v // k if isinstance(v, int) else f"{v}/{k}"
    embed = g.input("image_embed", F32, [1, 256, d(H, 16), d(W, 16)])
    hr0 = g.input("high_res_feats_0", F32, [1, 32, d(H, 4), d(W, 4)])
    hr1 = g.input("high_res_feats_1", F32, [1, 64, d(H, 8), d(W, 8)])
    coords = g.input("point_coords", F32, ["num_labels", "num_points", 2])
    labels = g.input("point_labels", F32, ["num_labels", "num_points"])
    mask = g.input("mask_input", F32, ["num_labels", 1, d(H, 4), d(W, 4)])
    has = g.input("has_mask_input", F32, ["num_labels"])
    logits, pooled = mask_logits(g, embed, hr0, hr1, coords, labels, mask, has)
    if not ibai:
        cands = [g.add(logits, g.const(o)) for o in CANDIDATE_OFFSETS]
        g.output(clamp32(g, g.op("Concat", cands, axis=1)), "masks", F32,
                 ["num_labels", 3, d(H, 4), d(W, 4)])
        g.output(iou_head(g, pooled, 3), "iou_predictions", F32, ["num_labels", 3])
    else:
        size = g.input("orig_im_size", I32, [2])
        sizes = g.op("Concat", [g.op("Shape", [logits], start=0, end=2),
                                g.op("Cast", [size], to=TensorProto.INT64)], axis=0)
        up = g.op("Resize", [clamp32(g, logits), "", "", sizes], mode="linear",
                  coordinate_transformation_mode="half_pixel")
        g.output(up, "masks", F32, [1, 1, "orig_im_h", "orig_im_w"])
        g.output(iou_head(g, pooled, 1), "iou_predictions", F32, [1, 1])
    return g.model()


def build_decoder_onnxruntime():
    g = Graph("image_decoder")
    hr0 = g.input("image_features_0", F32, [1, 32, 256, 256])
    hr1 = g.input("image_features_1", F32, [1, 64, 128, 128])
    embed = g.input("image_embeddings", F32, [1, 256, 64, 64])
    coords = g.input("point_coords", F32, ["num_labels", "num_points", 2])
    labels = g.input("point_labels", I32, ["num_labels", "num_points"])
    mask = g.input("input_masks", F32, ["num_labels", 1, 256, 256])
    has = g.input("has_input_masks", F32, ["num_labels"])
    size = g.input("original_image_size", I32, [2])
    labels_f = g.op("Cast", [labels], to=F32)
    logits, pooled = mask_logits(g, embed, hr0, hr1, coords, labels_f, mask, has)
    sizes = g.op("Concat", [g.op("Shape", [logits], start=0, end=2),
                            g.op("Cast", [size], to=TensorProto.INT64)], axis=0)
    up = g.op("Resize", [logits, "", "", sizes], mode="linear",
              coordinate_transformation_mode="half_pixel")
    g.output(g.op("Greater", [up, g.const(0.0)]), "masks", BOOL,
             ["num_labels", 1, "original_image_height", "original_image_width"])
    g.output(iou_head(g, pooled, 1), "iou_predictions", F32, ["num_labels", 1])
    g.output(clamp32(g, logits), "low_res_masks", F32, ["num_labels", 1, 256, 256])
    return g.model()


def build_decoder_video4():
    g = Graph("image_decoder")
    coords = g.input("point_coords", F32, ["num_labels", "num_points", 2])
    labels = g.input("point_labels", F32, ["num_labels", "num_points"])
    embed = g.input("image_embed", F32, [1, 256, 64, 64])
    hr0 = g.input("high_res_feats_0", F32, [1, 32, 256, 256])
    hr1 = g.input("high_res_feats_1", F32, [1, 64, 128, 128])
    logits, pooled = mask_logits(g, embed, hr0, hr1, coords, labels)
    # The memory's mask, written into channel 0 by the memory attention (0 on a first frame).
    mem = g.op("Slice", [embed, g.const([0], np.int64), g.const([1], np.int64),
                         g.const([1], np.int64)])
    mem = g.scale(g.op("Tanh", [g.scale(g.upsample(mem, 4), MEM_READ)]), MASK_GAIN)
    logits = g.add(logits, mem)
    g.output(logits, "pred_mask", F32, [1, 1, 256, 256])
    hi = g.op("Sigmoid", [g.upsample(logits, 4)])
    g.output(g.add(g.scale(hi, 20.0), g.const(-10.0)), "mask_for_mem", F32, [1, 1, 1024, 1024])
    w = (rng_for("dec.obj_ptr").standard_normal((32, 256)) / np.sqrt(32)).astype(np.float32)
    ptr = g.op("Tanh", [g.op("MatMul", [pooled, g.init("dec.obj_ptr.weight", w)])])
    g.output(g.scale(ptr, 0.5), "obj_ptr", F32, [1, 256])
    return g.model()


# --- video4 memory ------------------------------------------------------------------------
def build_memory_attention():
    g = Graph("memory_attention")
    curr = g.input("current_vision_feat", F32, [1, 256, 64, 64])
    cpos = g.input("current_vision_pos_embed", F32, [4096, 1, 256])
    m0 = g.input("memory_0", F32, ["num_object_ptrs", 256])
    m1 = g.input("memory_1", F32, ["num_mem_frames", 64, 64, 64])
    mpos = g.input("memory_pos_embed", F32, ["buff_size", 1, 64])
    i64 = lambda v: g.const(v, np.int64)
    feat = g.op("Sub", [curr, g.init("no_mem_embed", no_mem_embed())])
    tokens = g.op("Transpose", [g.op("Reshape", [feat, i64([256, 4096])])], perm=[1, 0])
    q_in = g.add(tokens, g.op("Reshape", [cpos, i64([4096, 256])]))  # [4096,256]
    r = rng_for("attn.noise")
    wq = np.zeros((256, 64), np.float32)
    wq[:64, :64] = np.eye(64) * QUERY_GAIN
    wq += r.standard_normal((256, 64)).astype(np.float32) * 0.02
    wk = np.eye(64, dtype=np.float32) + r.standard_normal((64, 64)).astype(np.float32) * 0.01
    wv = np.eye(64, dtype=np.float32) + r.standard_normal((64, 64)).astype(np.float32) * 0.01
    wv[1:, 0] = 0
    wv[0, 0] = 1  # value channel 0 = the memory's mask, exactly
    wo = r.standard_normal((64, 256)).astype(np.float32) * 0.05
    wo[:, 0] = 0
    wo[0, 0] = 1  # fused channel 0 = attended mask
    # memory_1 [T,64,64,64] -> [T*4096, 64] frame-major; memory_0 [N,256] -> [4N, 64]
    mem1 = g.op("Reshape", [g.op("Transpose", [g.op("Reshape", [m1, i64([-1, 64, 4096])])],
                                 perm=[0, 2, 1]), i64([-1, 64])])
    mem0 = g.op("Reshape", [m0, i64([-1, 64])])
    mem = g.op("Concat", [mem1, mem0], axis=0)  # [S,64]
    k_in = g.add(mem, g.op("Reshape", [mpos, i64([-1, 64])]))
    q = g.op("MatMul", [q_in, g.init("attn.q_proj", wq)])  # [4096,64]
    k = g.op("MatMul", [k_in, g.init("attn.k_proj", wk)])  # [S,64]
    v = g.op("MatMul", [mem, g.init("attn.v_proj", wv)])  # [S,64]
    att = g.op("MatMul", [q, g.op("Transpose", [k], perm=[1, 0])])  # [4096,S]
    att = g.op("Softmax", [g.scale(att, 1.0 / 8.0)], axis=1)
    out = g.op("MatMul", [g.op("MatMul", [att, v]), g.init("attn.out_proj", wo)])  # [4096,256]
    out = g.op("Reshape", [g.op("Transpose", [out], perm=[1, 0]), i64([1, 256, 64, 64])])
    g.output(g.add(feat, out), "fused_feat", F32, [1, 256, 64, 64])
    return g.model()


def build_memory_encoder():
    g = Graph("memory_encoder")
    mask = g.input("mask_for_mem", F32, [1, 1, 1024, 1024])
    pix = g.input("pix_feat", F32, [1, 256, 64, 64])
    # SAM 2.1's _encode_new_memory (binarize off): sigmoid * 20 - 10, again, as pagarcia's does
    m = g.add(g.scale(g.op("Sigmoid", [mask]), 20.0), g.const(-10.0))
    m = g.scale(g.op("AveragePool", [m], kernel_shape=[16, 16], strides=[16, 16]), 0.1)
    x = g.relu(g.conv(pix, "memenc.in", 256, 64, 1))
    x = g.add(x, g.conv(m, "memenc.mask", 1, 64, 1, gain=0.3))
    x = g.relu(g.conv(x, "memenc.fuse0", 64, 64, 3))
    x = g.conv(x, "memenc.fuse1", 64, 63, 3, gain=0.1)
    g.output(g.op("Concat", [m, x], axis=1), "maskmem_features", F32, [1, 64, 64, 64])
    pos = g.op("Unsqueeze", [memory_pos_code(g), g.const([1], np.int64)])
    g.output(pos, "maskmem_pos_enc", F32, [4096, 1, 64])
    tc = (rng_for("maskmem_tpos_enc").standard_normal((7, 1, 1, 64)) * 0.02).astype(np.float32)
    g.output(g.init("maskmem_tpos_enc", tc), "temporal_code", F32, [7, 1, 1, 64])
    return g.model()


# --- layouts ------------------------------------------------------------------------------
def layout_files(layout):
    """[(file name, model or text)] for one layout."""
    fixed = (1024, 1024)
    if layout == "samexporter":
        return [
            ("encoder.onnx", build_encoder(fixed, ["high_res_feats_0", "high_res_feats_1",
                                                   "image_embed"])),
            ("decoder.onnx", build_decoder_samexporter(fixed)),
            ("model.toml", 'name = "standin-samexporter"\nlayout = "samexporter"\n\n'
             '[encoder]\nfile = "encoder.onnx"\n\n[decoder]\nfile = "decoder.onnx"\n'),
        ]
    if layout == "samexporter-any-size":
        dyn = ("height", "width")
        return [
            ("encoder.onnx", build_encoder(dyn, ["high_res_feats_0", "high_res_feats_1",
                                                 "image_embed"])),
            ("decoder.onnx", build_decoder_samexporter(dyn)),
            ("model.toml", 'name = "standin-samexporter-any-size"\nlayout = "samexporter"\n\n'
             '[encoder]\nfile = "encoder.onnx"\n\n[decoder]\nfile = "decoder.onnx"\n\n'
             '[region_of_interest]\nframe_scale = 1.0\ninput_multiple = 16\nmask_stride = 4\n'
             'input_size = [1024, 1024]\n'),
        ]
    if layout == "onnxruntime":
        return [
            ("encoder.onnx", build_encoder(fixed, ["image_features_0", "image_features_1",
                                                   "image_embeddings"])),
            ("decoder.onnx", build_decoder_onnxruntime()),
            ("model.toml", 'name = "standin-onnxruntime"\nlayout = "onnxruntime"\n\n'
             '[encoder]\nfile = "encoder.onnx"\n\n[decoder]\nfile = "decoder.onnx"\n'),
        ]
    if layout == "ibai":
        return [
            ("encoder.onnx", build_encoder(fixed, ["high_res_feats_0", "high_res_feats_1",
                                                   "image_embed"])),
            ("decoder.onnx", build_decoder_samexporter(fixed, ibai=True)),
            ("model.toml", 'name = "standin-ibai"\nlayout = "ibai"\n\n'
             '[encoder]\nfile = "encoder.onnx"\n\n[decoder]\nfile = "decoder.onnx"\n'),
        ]
    if layout == "video4":
        return [
            ("image_encoder.onnx", build_encoder(fixed, None, video=True)),
            ("image_decoder.onnx", build_decoder_video4()),
            ("memory_attention.onnx", build_memory_attention()),
            ("memory_encoder.onnx", build_memory_encoder()),
            ("model.toml", 'name = "standin-video4"\nlayout = "video4"\n\n'
             '[encoder]\nfile = "image_encoder.onnx"\nimage = "input"\n\n'
             '[decoder]\nfile = "image_decoder.onnx"\n\n'
             '[memory_attention]\nfile = "memory_attention.onnx"\n\n'
             '[memory_encoder]\nfile = "memory_encoder.onnx"\n'),
        ]
    raise ValueError(f"unknown layout {layout!r}; known: {', '.join(LAYOUTS)}")


HEADER = ("# Stand-in graphs for tests and benchmarks only: simple/random weights, not a real\n"
          "# segmenter. Written by models/sam2-standins/make_standins.py; do not edit.\n")


def write_atomic(path, data):
    """Writes `data` to `path` via a temporary file and a rename; returns what happened."""
    if os.path.exists(path):
        with open(path, "rb") as f:
            if f.read() == data:
                return "unchanged"
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return "wrote"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out_dir")
    ap.add_argument("--layouts", default=",".join(LAYOUTS),
                    help=f"comma-separated, from {','.join(LAYOUTS)} (default all)")
    args = ap.parse_args(argv)
    layouts = [s.strip() for s in args.layouts.split(",") if s.strip()]
    bad = [s for s in layouts if s not in LAYOUTS]
    if bad:
        ap.error(f"unknown layout(s) {', '.join(bad)}; known: {', '.join(LAYOUTS)}")
    for layout in layouts:
        d = os.path.join(args.out_dir, layout)
        os.makedirs(d, exist_ok=True)
        for name, content in layout_files(layout):
            data = (HEADER + content).encode() if isinstance(content, str) else \
                content.SerializeToString()
            path = os.path.join(d, name)
            what = write_atomic(path, data)
            print(f"{what} {path} ({len(data) / 1e6:.2f} MB)" if len(data) > 1e5 else
                  f"{what} {path} ({len(data)} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
