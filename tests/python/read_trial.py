"""Reads a softspin trial with the Python `mcap` package and `mcap-protobuf-support` only
(no project code) and checks what a user relies on. Prints one JSON summary line; exits
non-zero with a message on the first problem."""

import json
import sys

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

EXPECTED = {
    "/camera/color/image_raw": "foxglove.RawImage",
    "/camera/depth/image_raw": "foxglove.RawImage",
    "/camera/calibration": "foxglove.CameraCalibration",
    "/tf": "foxglove.FrameTransform",
    "/arm/pose": "foxglove.PoseInFrame",
    "/hand/servo_command": "softspin.ServoCommand",
    "/hand/servo_state": "softspin.ServoState",
    "/trial/phase": "softspin.PhaseEvent",
    "/trial/metadata": "softspin.TrialMetadata",
    "/sim/object_state": "softspin.sim.ObjectState",
    "/sim/object_mask": "softspin.sim.ObjectMask",
    "/sim/outcome": "softspin.sim.TrialOutcome",
}


def fail(msg):
    print(f"read_trial.py: {msg}", file=sys.stderr)
    sys.exit(1)


def main(path, real):
    """`real`: a trial of a real rig: every topic above but `/sim/*`, and none of those."""
    expected = {t: v for t, v in EXPECTED.items() if not (real and t.startswith("/sim/"))}
    counts = {}
    summary = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        s = reader.get_summary()
        if s is None:
            fail(f"{path}: no summary section")
        channels = {c.topic: s.schemas[c.schema_id].name for c in s.channels.values()}
        if real and any(t.startswith("/sim/") for t in channels):
            fail(f"{path}: a real rig's trial with ground-truth topics {sorted(channels)}")
        for topic, schema in expected.items():
            if channels.get(topic) != schema:
                fail(f"{path}: topic {topic} has schema {channels.get(topic)}, want {schema}")
        for c in s.channels.values():
            if c.message_encoding != "protobuf":
                fail(f"{c.topic}: message encoding {c.message_encoding}")
            if s.schemas[c.schema_id].encoding != "protobuf":
                fail(f"{c.topic}: schema encoding {s.schemas[c.schema_id].encoding}")
        last_meta = None
        depth_lags = set()
        for schema, channel, message, proto in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/camera/color/image_raw":
                if (proto.width, proto.height, proto.encoding, proto.step) != (640, 480, "rgb8", 1920):
                    fail(f"colour image {proto.width}x{proto.height} {proto.encoding} step {proto.step}")
                if len(proto.data) != 640 * 480 * 3:
                    fail(f"colour image data length {len(proto.data)}")
            elif channel.topic == "/camera/depth/image_raw":
                if (proto.width, proto.height, proto.encoding, proto.step) != (640, 480, "16UC1", 1280):
                    fail(f"depth image {proto.width}x{proto.height} {proto.encoding} step {proto.step}")
                if len(proto.data) != 640 * 480 * 2:
                    fail(f"depth image data length {len(proto.data)}")
            elif channel.topic == "/camera/calibration":
                if len(proto.K) != 9 or proto.K[0] <= 0:
                    fail(f"calibration K {list(proto.K)}")
            elif channel.topic == "/trial/metadata":
                last_meta = proto
            elif channel.topic == "/sim/object_state":
                # When depth was seen, after the colour frame's mid-exposure (0 for a camera
                # whose colour and depth are simultaneous).
                lag = (proto.depth_timestamp.seconds - proto.timestamp.seconds) * 10**9 + (
                    proto.depth_timestamp.nanos - proto.timestamp.nanos
                )
                depth_lags.add(lag)
        for topic in expected:
            if counts.get(topic, 0) == 0:
                fail(f"{path}: no messages on {topic}")
        if last_meta is None or not last_meta.complete:
            fail("the last /trial/metadata message is not the complete one")
        a = last_meta.action
        summary = {
            "counts": counts,
            "object": last_meta.object,
            "campaign": last_meta.campaign,
            "candidate_id": last_meta.candidate_id,
            "seed": last_meta.seed,
            "frame_count": last_meta.frame_count,
            "dropped_frames": last_meta.dropped_frames,
            "rig": last_meta.rig,
            "camera_model": last_meta.camera_model,
            "color_readout_ms": last_meta.color_readout_ms,
            "depth_after_color_ns": depth_lags.pop() if len(depth_lags) == 1 else sorted(depth_lags),
            "action": {
                "servo_deltas_deg": list(a.servo_deltas_deg),
                "catch_delay_secs": a.catch_delay_secs,
                "grasp_offset_mm": a.grasp_offset_mm,
            },
            "metadata_records": [m.name for m in reader.iter_metadata()],
        }
    print(json.dumps(summary))


if __name__ == "__main__":
    args = sys.argv[1:]
    real = "--real" in args
    args = [a for a in args if a != "--real"]
    if len(args) != 1:
        fail("usage: read_trial.py [--real] TRIAL.mcap")
    main(args[0], real)
