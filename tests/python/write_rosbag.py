"""Writes a softspin trial's frames as a ROS 2 bag (rosbag2, MCAP storage, CDR) with the
`rosbags` package: a writer independent of softspin's, laid out as realsense-ros records.

    write_rosbag.py TRIAL.mcap OUT_BAG_DIR [--colour bgr8|rgb8|jpeg|png]
                    [--depth 16UC1|32FC1|compressedDepth|ENCODING] [--namespace single|double]
                    [--no-camera-info] [--depth-offset-ms MS] [--drop-depth N,...]
                    [--joints] [--jitter-frame N --jitter-ms MS]

Colour and depth are stamped at the trial's frame times (plus 1.7e9 s, as a driver stamps
from the epoch); depth is stamped `--depth-offset-ms` later (3 ms by default) so pairing has to
find the nearest stamp. `--depth` with another encoding writes the 16-bit depth labelled so
(to test that it is refused naming it). `--joints` also writes the trial's servo positions
and goals as `sensor_msgs/msg/JointState` on `/joint_states` and `/joint_goals` (names
m1a_deg..m3b_deg, degrees, at the trial's times). `--jitter-frame N` stamps frame N's colour
and depth `--jitter-ms` later (frames off the 1/fps grid). Prints a JSON line: topics and
counts.
"""

import argparse
import io
import json
import sys
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from PIL import Image as PilImage
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

EPOCH_NS = 1_700_000_000 * 1_000_000_000


def read_trial(path):
    """Colour (rgb8), depth (mm) frames with their times, and the calibration."""
    color, depth, calib = {}, {}, None
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, msg in reader.iter_decoded_messages(
            topics=["/camera/color/image_raw", "/camera/depth/image_raw", "/camera/calibration"]
        ):
            if channel.topic == "/camera/calibration":
                calib = calib or msg
            elif channel.topic == "/camera/color/image_raw":
                color[message.log_time] = msg
            else:
                depth[message.log_time] = msg
    times = sorted(set(color) & set(depth))
    return times, color, depth, calib


def read_servos(path):
    """The trial's servo positions and its goals (each command's targets held until the next
    sets them), as (time, six values) lists."""
    states, goals, current = [], [], {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _s, channel, message, msg in reader.iter_decoded_messages(
            topics=["/hand/servo_state", "/hand/servo_command"]
        ):
            if channel.topic == "/hand/servo_state":
                pos = {s.servo_id: s.position_deg for s in msg.servos}
                states.append((message.log_time, [pos[i] for i in range(6)]))
            else:
                current.update({g.servo_id: g.target_deg for g in msg.targets})
                if len(current) == 6:
                    goals.append((message.log_time, [current[i] for i in range(6)]))
    return states, goals


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("trial")
    ap.add_argument("out")
    ap.add_argument("--colour", default="bgr8")
    ap.add_argument("--depth", default="16UC1")
    ap.add_argument("--namespace", default="double", choices=["single", "double"])
    ap.add_argument("--no-camera-info", action="store_true")
    ap.add_argument("--depth-offset-ms", type=float, default=3.0)
    ap.add_argument("--jpeg-quality", type=int, default=90)
    ap.add_argument("--drop-depth", default="", help="frame indices whose depth is left out")
    ap.add_argument("--joints", action="store_true")
    ap.add_argument("--jitter-frame", type=int, default=-1)
    ap.add_argument("--jitter-ms", type=float, default=0.0)
    a = ap.parse_args()

    times, color, depth, calib = read_trial(a.trial)
    if not times or calib is None:
        sys.exit(f"{a.trial}: no frames or no calibration")
    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Image, Compressed = T["sensor_msgs/msg/Image"], T["sensor_msgs/msg/CompressedImage"]
    Info, Roi = T["sensor_msgs/msg/CameraInfo"], T["sensor_msgs/msg/RegionOfInterest"]

    ns = "/camera/camera" if a.namespace == "double" else "/camera"
    compressed_colour = a.colour in ("jpeg", "png")
    compressed_depth = a.depth == "compressedDepth"
    colour_topic = f"{ns}/color/image_raw" + ("/compressed" if compressed_colour else "")
    depth_topic = f"{ns}/aligned_depth_to_color/image_raw" + (
        "/compressedDepth" if compressed_depth else ""
    )
    info_topic = f"{ns}/color/camera_info"

    def header(t_ns, frame):
        return Header(stamp=Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000), frame_id=frame)

    w, h = calib.width, calib.height
    counts = {}
    with Writer(Path(a.out), version=9, storage_plugin=StoragePlugin.MCAP) as bag:
        ctype = Compressed.__msgtype__ if compressed_colour else Image.__msgtype__
        dtype = Compressed.__msgtype__ if compressed_depth else Image.__msgtype__
        c_conn = bag.add_connection(colour_topic, ctype, typestore=ts)
        d_conn = bag.add_connection(depth_topic, dtype, typestore=ts)
        i_conn = None if a.no_camera_info else bag.add_connection(info_topic, Info.__msgtype__, typestore=ts)

        def write(conn, t, msg):
            bag.write(conn, t, ts.serialize_cdr(msg, msg.__msgtype__))
            counts[conn.topic] = counts.get(conn.topic, 0) + 1

        drop = {int(i) for i in a.drop_depth.split(",") if i}
        if a.joints:
            JointState = T["sensor_msgs/msg/JointState"]
            names = ["m1a_deg", "m1b_deg", "m2a_deg", "m2b_deg", "m3a_deg", "m3b_deg"]
            s_conn = bag.add_connection("/joint_states", JointState.__msgtype__, typestore=ts)
            g_conn = bag.add_connection("/joint_goals", JointState.__msgtype__, typestore=ts)
            states, goals = read_servos(a.trial)
            for conn, samples in ((s_conn, states), (g_conn, goals)):
                for t, values in samples:
                    tj = EPOCH_NS + t
                    write(conn, tj, JointState(header=header(tj, "hand"), name=names,
                                               position=np.array(values, dtype=np.float64),
                                               velocity=np.zeros(0), effort=np.zeros(0)))
        for index, t in enumerate(times):
            tc = EPOCH_NS + t
            if index == a.jitter_frame:
                tc += int(a.jitter_ms * 1e6)
            td = tc + int(a.depth_offset_ms * 1e6)
            rgb = np.frombuffer(color[t].data, dtype=np.uint8).reshape(h, w, 3)
            mm = np.frombuffer(depth[t].data, dtype="<u2").reshape(h, w)
            if i_conn is not None:
                k = np.array(calib.K, dtype=np.float64)
                p = np.array(calib.P, dtype=np.float64)
                write(i_conn, tc, Info(
                    header=header(tc, "camera_color_optical_frame"), height=h, width=w,
                    distortion_model="plumb_bob", d=np.zeros(5), k=k,
                    r=np.eye(3).reshape(9), p=p, binning_x=0, binning_y=0,
                    roi=Roi(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)))
            if compressed_colour:
                buf = io.BytesIO()
                img = PilImage.fromarray(np.ascontiguousarray(rgb))
                if a.colour == "jpeg":
                    img.save(buf, format="JPEG", quality=a.jpeg_quality)
                    fmt = "rgb8; jpeg compressed bgr8"
                else:
                    img.save(buf, format="PNG")
                    fmt = "rgb8; png compressed bgr8"
                write(c_conn, tc, Compressed(header=header(tc, "camera_color_optical_frame"),
                                             format=fmt, data=np.frombuffer(buf.getvalue(), dtype=np.uint8)))
            else:
                px = rgb[:, :, ::-1] if a.colour == "bgr8" else rgb
                write(c_conn, tc, Image(header=header(tc, "camera_color_optical_frame"), height=h, width=w,
                                        encoding=a.colour, is_bigendian=0, step=w * 3,
                                        data=np.ascontiguousarray(px).reshape(-1)))
            dframe = "camera_color_optical_frame"
            if index in drop:
                continue
            if compressed_depth:
                buf = io.BytesIO()
                PilImage.fromarray(np.ascontiguousarray(mm.astype(np.uint16))).save(buf, format="PNG")
                # compressed_depth_image_transport's ConfigHeader: format (PNG = 1), two
                # quantisation floats (unused for 16UC1), then the PNG.
                cfg = np.array([1], dtype="<i4").tobytes() + np.zeros(2, dtype="<f4").tobytes()
                data = np.frombuffer(cfg + buf.getvalue(), dtype=np.uint8)
                write(d_conn, td, Compressed(header=header(td, dframe),
                                             format="16UC1; compressedDepth png", data=data))
            elif a.depth == "32FC1":
                m = (mm.astype(np.float32) / 1000.0).astype("<f4")
                m[mm == 0] = np.nan
                write(d_conn, td, Image(header=header(td, dframe), height=h, width=w, encoding="32FC1",
                                        is_bigendian=0, step=w * 4,
                                        data=np.frombuffer(m.tobytes(), dtype=np.uint8)))
            else:
                write(d_conn, td, Image(header=header(td, dframe), height=h, width=w, encoding=a.depth,
                                        is_bigendian=0, step=w * 2,
                                        data=np.frombuffer(mm.astype("<u2").tobytes(), dtype=np.uint8)))
    files = sorted(str(p) for p in Path(a.out).glob("*.mcap"))
    print(json.dumps({"files": files, "counts": counts}))


if __name__ == "__main__":
    main()
