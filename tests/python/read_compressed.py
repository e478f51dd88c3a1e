"""Foxglove's convention, checked with other readers than softspin's: the Python `mcap` reader
with `mcap-protobuf-support` decodes the `foxglove.CompressedImage` frames of a `--images png`
(or jpeg) trial, Pillow decodes their `data`, and the pixels are held against the same
trial's raw recording (`foxglove.RawImage`).

    read_compressed.py COMPRESSED.mcap RAW.mcap

Prints JSON: frames, formats, schema names, colour and depth frames equal, the largest colour
difference.
"""

import io
import json
import sys

import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from PIL import Image

COLOR, DEPTH = "/camera/color/image_raw", "/camera/depth/image_raw"


def frames(path):
    out = {COLOR: {}, DEPTH: {}}
    schemas = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, msg in reader.iter_decoded_messages(topics=[COLOR, DEPTH]):
            schemas[channel.topic] = schema.name
            out[channel.topic][message.log_time] = msg
    return out, schemas


def main():
    comp, comp_schemas = frames(sys.argv[1])
    raw, _ = frames(sys.argv[2])
    formats = sorted({m.format for t in (COLOR, DEPTH) for m in comp[t].values()})
    color_equal = depth_equal = True
    max_diff = 0
    for t, m in comp[COLOR].items():
        r = raw[COLOR][t]
        px = np.asarray(Image.open(io.BytesIO(m.data)).convert("RGB"))
        want = np.frombuffer(r.data, dtype=np.uint8).reshape(r.height, r.width, 3)
        d = int(np.abs(px.astype(np.int16) - want.astype(np.int16)).max())
        max_diff = max(max_diff, d)
        color_equal &= d == 0
    for t, m in comp[DEPTH].items():
        r = raw[DEPTH][t]
        img = Image.open(io.BytesIO(m.data))
        mode = img.mode
        px = np.asarray(img).astype(np.uint16)
        want = np.frombuffer(r.data, dtype="<u2").reshape(r.height, r.width)
        depth_equal &= px.shape == want.shape and bool((px == want).all())
    print(json.dumps({
        "color_frames": len(comp[COLOR]),
        "depth_frames": len(comp[DEPTH]),
        "raw_frames": len(raw[COLOR]),
        "schemas": comp_schemas,
        "formats": formats,
        "depth_mode": mode,
        "color_equal": bool(color_equal),
        "depth_equal": bool(depth_equal),
        "color_max_diff": max_diff,
    }))


if __name__ == "__main__":
    main()
