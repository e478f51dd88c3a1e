"""Writes a RealSense recording with Intel's own SDK (pyrealsense2: a software device and its
recorder) from a softspin trial's colour and depth frames, so the RealSense camera code can be
tested through librealsense's pipeline and playback without a camera.

usage: realsense_recording.py TRIAL.mcap OUT.db3 [--dark-start GAIN FRAMES]

The device has a depth sensor (z16, depth units 0.001 m) and a colour sensor (rgb8), both at
the trial's size and intrinsics, identity extrinsics between them, 30 fps; frame i carries
frame number i and hardware timestamp i / 30 s. Every colour frame carries the metadata a
RealSense's auto exposure gives it (auto exposure on, its actual exposure in microseconds).
With --dark-start, the first FRAMES colour frames are under-exposed as auto exposure gives them
while it settles: frame i at GAIN + (1 - GAIN) * i / FRAMES, its exposure as short. Prints one
JSON line: frames written and the intrinsics."""

import json
import sys
import time

import numpy as np
import pyrealsense2 as rs
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def read_trial(path):
    colour, depth, k = [], [], None
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, proto in reader.iter_decoded_messages(
            topics=["/camera/color/image_raw", "/camera/depth/image_raw", "/camera/calibration"]
        ):
            if channel.topic == "/camera/color/image_raw":
                colour.append(np.frombuffer(proto.data, np.uint8).reshape(proto.height, proto.width, 3))
            elif channel.topic == "/camera/depth/image_raw":
                depth.append(np.frombuffer(proto.data, np.uint16).reshape(proto.height, proto.width))
            elif k is None:
                k = (proto.width, proto.height, list(proto.K))
    return colour, depth, k


SETTLED_EXPOSURE_US = 20000


def main(trial, out, dark_gain=None, dark_frames=0):
    colour, depth, (w, h, K) = read_trial(trial)
    if not colour or len(colour) != len(depth):
        sys.exit(f"realsense_recording.py: {trial}: {len(colour)} colour, {len(depth)} depth frames")
    intr = rs.intrinsics()
    intr.width, intr.height = w, h
    intr.fx, intr.fy, intr.ppx, intr.ppy = K[0], K[4], K[2], K[5]
    intr.model = rs.distortion.none
    intr.coeffs = [0.0] * 5

    dev = rs.software_device()
    dev.register_info(rs.camera_info.name, "softspin software camera")
    dev.register_info(rs.camera_info.serial_number, "000000000001")
    dev.register_info(rs.camera_info.firmware_version, "0.0.0.1")
    depth_sensor = dev.add_sensor("Stereo Module")
    colour_sensor = dev.add_sensor("RGB Camera")

    def stream(kind, uid, bpp, fmt):
        s = rs.video_stream()
        s.type, s.index, s.uid = kind, 0, uid
        s.width, s.height, s.fps, s.bpp, s.fmt = w, h, 30, bpp, fmt
        s.intrinsics = intr
        return s

    dp = depth_sensor.add_video_stream(stream(rs.stream.depth, 0, 2, rs.format.z16))
    cp = colour_sensor.add_video_stream(stream(rs.stream.color, 1, 3, rs.format.rgb8))
    depth_sensor.add_read_only_option(rs.option.depth_units, 0.001)
    ext = rs.extrinsics()
    ext.rotation = [1, 0, 0, 0, 1, 0, 0, 0, 1]
    ext.translation = [0, 0, 0]
    dp.register_extrinsics_to(cp, ext)
    dev.create_matcher(rs.matchers.default)

    recorder = rs.recorder(out, dev)
    depth_sensor.open(dp)
    colour_sensor.open(cp)
    depth_sensor.start(lambda f: None)
    colour_sensor.start(lambda f: None)
    start = time.monotonic()
    for i, (c, d) in enumerate(zip(colour, depth)):
        t_ms = i * 1000.0 / 30.0
        gain = 1.0
        if dark_gain is not None and i < dark_frames:
            gain = dark_gain + (1.0 - dark_gain) * i / dark_frames
            c = np.round(c.astype(np.float64) * gain).astype(np.uint8)
        colour_sensor.set_metadata(rs.frame_metadata_value.auto_exposure, 1)
        colour_sensor.set_metadata(
            rs.frame_metadata_value.actual_exposure, int(round(SETTLED_EXPOSURE_US * gain))
        )
        for sensor, profile, pixels, bpp in (
            (depth_sensor, dp, d, 2),
            (colour_sensor, cp, c, 3),
        ):
            f = rs.software_video_frame()
            f.pixels = np.ascontiguousarray(pixels).tobytes()
            f.bpp, f.stride = bpp, w * bpp
            f.timestamp = t_ms
            f.domain = rs.timestamp_domain.hardware_clock
            f.frame_number = i
            f.profile = profile.as_video_stream_profile()
            sensor.on_video_frame(f)
        # At the camera's rate: playback keeps the recording's timing.
        wait = start + (i + 1) / 30.0 - time.monotonic()
        if wait > 0:
            time.sleep(wait)
    depth_sensor.stop()
    colour_sensor.stop()
    depth_sensor.close()
    colour_sensor.close()
    del recorder
    print(json.dumps({"frames": len(colour), "fx": K[0], "fy": K[4], "cx": K[2], "cy": K[5]}))


if __name__ == "__main__":
    args = sys.argv[1:]
    if len(args) == 2:
        main(args[0], args[1])
    elif len(args) == 5 and args[2] == "--dark-start":
        main(args[0], args[1], float(args[3]), int(args[4]))
    else:
        sys.exit("usage: realsense_recording.py TRIAL.mcap OUT.db3 [--dark-start GAIN FRAMES]")
