"""Draws one frame of two simulated trials side by side (colour, depth, true mask): the same
trial recorded with `--camera ideal` and `--camera d435`. Reads the trial files with the
`mcap` package only.

    .venv/bin/python scripts/camera-models-picture.py IDEAL.mcap D435.mcap FRAME OUT.png
"""

import sys

import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from PIL import Image, ImageDraw


def frame(path, index):
    """Colour (HxWx3), depth in mm (HxW) and the true mask (HxW bool) of frame `index`."""
    colour = depth = mask = None
    seen = {"/camera/color/image_raw": 0, "/camera/depth/image_raw": 0}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, proto in reader.iter_decoded_messages(
            topics=["/camera/color/image_raw", "/camera/depth/image_raw", "/sim/object_mask"]
        ):
            t = channel.topic
            if t == "/sim/object_mask":
                if proto.frame_index == index:
                    flat = np.zeros(proto.width * proto.height, bool)
                    pos, on = 0, False
                    for run in proto.runs:
                        flat[pos : pos + run] = on
                        pos += run
                        on = not on
                    mask = flat.reshape(proto.height, proto.width)
                continue
            if seen[t] == index:
                if t.endswith("color/image_raw"):
                    colour = np.frombuffer(proto.data, np.uint8).reshape(proto.height, proto.width, 3)
                else:
                    depth = np.frombuffer(proto.data, "<u2").reshape(proto.height, proto.width)
            seen[t] += 1
    if colour is None or depth is None or mask is None:
        sys.exit(f"{path}: no frame {index}")
    return colour, depth, mask


def depth_rgb(depth_mm):
    """Depth from 300 to 560 mm on a grey ramp, near bright; invalid (0) in red."""
    z = depth_mm.astype(np.float64)
    g = np.clip((560.0 - z) / 260.0, 0.0, 1.0) * 235 + 20
    out = np.stack([g, g, g], -1).astype(np.uint8)
    out[depth_mm == 0] = (200, 30, 30)
    return out


def main(ideal, d435, index, out):
    rows = []
    for label, path in (("ideal", ideal), ("d435", d435)):
        c, d, m = frame(path, index)
        mask_rgb = np.where(m[..., None], c, (c * 0.25).astype(np.uint8))
        rows.append((label, [c, depth_rgb(d), mask_rgb]))
    h, w = rows[0][1][0].shape[:2]
    canvas = Image.new("RGB", (3 * w, 2 * h + 2 * 22), (255, 255, 255))
    draw = ImageDraw.Draw(canvas)
    for r, (label, images) in enumerate(rows):
        y = r * (h + 22)
        for k, (img, what) in enumerate(zip(images, ("colour", "depth aligned to colour", "true mask"))):
            draw.text((k * w + 6, y + 5), f"{label}: {what}", fill=(0, 0, 0))
            canvas.paste(Image.fromarray(np.ascontiguousarray(img)), (k * w, y + 22))
    canvas.save(out)


if __name__ == "__main__":
    if len(sys.argv) != 5:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4])
