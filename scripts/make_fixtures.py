#!/usr/bin/env python3
"""Writes the campaign-reader fixtures in tests/fixtures/ with other tools than vinept:

* rosbag2 (sqlite3 storage), rosbag2 (mcap storage), a split rosbag2 (two .db3 files) and a ROS1
  bag, all with the Python `rosbags` package;
* a standalone MCAP with the `mcap` and `mcap-ros2-support` packages, holding one big-endian CDR
  message too;
* expected.json: every message's topic, log time and fields as written, for the Rust tests.

Run with the pinned tools (scripts/fixtures-requirements.txt):
    python3 -m venv /tmp/fx && /tmp/fx/bin/pip install -r scripts/fixtures-requirements.txt
    /tmp/fx/bin/python scripts/make_fixtures.py
"""

import json
import shutil
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer as McapRawWriter
from mcap_ros2.writer import Writer as McapRos2Writer
from rosbags.rosbag1 import Writer as Bag1Writer
from rosbags.rosbag2 import StoragePlugin, Writer as Bag2Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

OUT = Path(__file__).resolve().parent.parent / "tests" / "fixtures"
ROS2 = get_typestore(Stores.ROS2_HUMBLE)
ROS1 = get_typestore(Stores.ROS1_NOETIC)
# Noetic's store lacks tf2_msgs; its definition is one line.
ROS1.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))

T0 = 1_700_000_000_000_000_000  # log time of the first message, ns


def stamp(ns):
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def header(ns, frame):
    return {"stamp": stamp(ns), "frame_id": frame}


def vec(x, y, z):
    return {"x": x, "y": y, "z": z}


def quat(x, y, z, w):
    return {"x": x, "y": y, "z": z, "w": w}


def messages():
    """(topic, type, log time, fields) in ROS 2 field names; every number exact in binary."""
    out = []
    rgb_step = 4 * 3 + 2  # two bytes of row padding
    rgb = [(r * 50 + c * 10 + ch) % 256 if c < 4 * 3 else 0xEE for r in range(3) for c in range(rgb_step) for ch in [0]]
    depth_mm = np.array([[500, 1000, 0, 65535], [1500, 2000, 2500, 3000], [7, 8, 9, 10]], dtype="<u2").tobytes()
    depth_m = np.array([[0.5, 1.25, 0.0, 8.0], [1.5, 2.0, 2.5, 3.0], [0.25, 0.75, 1.0, 4.5]], dtype="<f4").tobytes()
    for i in range(3):
        t = T0 + i * 100_000_000
        out.append(("/camera/color/image_raw", "sensor_msgs/msg/Image", t + 1_000,
                    {"header": header(t, "camera_color_optical_frame"), "height": 3, "width": 4, "encoding": "rgb8",
                     "is_bigendian": 0, "step": rgb_step, "data": [(b + i) % 256 for b in rgb]}))
        out.append(("/camera/aligned_depth_to_color/image_raw", "sensor_msgs/msg/Image", t + 2_000,
                    {"header": header(t + 3_000_000, "camera_color_optical_frame"), "height": 3, "width": 4,
                     "encoding": "16UC1", "is_bigendian": 0, "step": 8, "data": list(depth_mm)}))
    out.append(("/camera/depth/float", "sensor_msgs/msg/Image", T0 + 5_000,
                {"header": header(T0, "camera_depth_optical_frame"), "height": 3, "width": 4, "encoding": "32FC1",
                 "is_bigendian": 0, "step": 16, "data": list(depth_m)}))
    out.append(("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo", T0 + 6_000,
                {"header": header(T0, "camera_color_optical_frame"), "height": 3, "width": 4,
                 "distortion_model": "plumb_bob", "d": [0.125, -0.25, 0.001953125, 0.0, 0.0],
                 "k": [615.5, 0.0, 320.25, 0.0, 615.75, 240.5, 0.0, 0.0, 1.0],
                 "r": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                 "p": [615.5, 0.0, 320.25, 0.0, 0.0, 615.75, 240.5, 0.0, 0.0, 0.0, 1.0, 0.0],
                 "binning_x": 0, "binning_y": 0,
                 "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}}))
    for i in range(5):
        t = T0 + i * 10_000_000
        out.append(("/imu/data", "sensor_msgs/msg/Imu", t + 500,
                    {"header": header(t, "imu_link"), "orientation": quat(0.0, 0.0, 0.5, 0.75),
                     "orientation_covariance": [-1.0] + [0.0] * 8,
                     "angular_velocity": vec(0.001, -0.002, 0.25 * i),
                     "angular_velocity_covariance": [1e-6, 0, 0, 0, 1e-6, 0, 0, 0, 1e-6],
                     "linear_acceleration": vec(0.125, -0.0625, 9.8125),
                     "linear_acceleration_covariance": [1e-4, 0, 0, 0, 1e-4, 0, 0, 0, 1e-4]}))
    for i, status in enumerate([-1, 0, 1, 2]):
        t = T0 + i * 200_000_000
        out.append(("/fix", "sensor_msgs/msg/NavSatFix", t + 700,
                    {"header": header(t, "gps_link"), "status": {"status": status, "service": 1 | 8},
                     "latitude": 44.5 + i * 1e-6, "longitude": 11.25 - i * 1e-6, "altitude": 42.5,
                     "position_covariance": [0.0004, 0.0, 0.0, 0.0, 0.0004, 0.0, 0.0, 0.0, 0.0016],
                     "position_covariance_type": 2}))
    out.append(("/imu/mag", "sensor_msgs/msg/MagneticField", T0 + 800,
                {"header": header(T0, "imu_link"), "magnetic_field": vec(2.25e-5, -1e-6, -4.0e-5),
                 "magnetic_field_covariance": [0.0] * 9}))
    out.append(("/tf_static", "tf2_msgs/msg/TFMessage", T0 + 100,
                {"transforms": [
                    {"header": header(T0, "base_link"), "child_frame_id": "camera_link",
                     "transform": {"translation": vec(0.35, 0.0, 0.5), "rotation": quat(0.0, 0.0, 0.0, 1.0)}},
                    {"header": header(T0, "base_link"), "child_frame_id": "gps_link",
                     "transform": {"translation": vec(-0.25, 0.0, 0.75), "rotation": quat(0.0, 0.0, 0.0, 1.0)}}]}))
    out.append(("/odom", "nav_msgs/msg/Odometry", T0 + 900,
                {"header": header(T0, "odom"), "child_frame_id": "base_link",
                 "pose": {"pose": {"position": vec(1.5, -2.0, 0.0), "orientation": quat(0.0, 0.0, 0.0, 1.0)},
                          "covariance": [0.01 * (k % 7) for k in range(36)]},
                 "twist": {"twist": {"linear": vec(0.75, 0.0, 0.0), "angular": vec(0.0, 0.0, 0.125)},
                           "covariance": [0.5 * (k % 3) for k in range(36)]}}))
    out.append(("/pose", "geometry_msgs/msg/PoseStamped", T0 + 950,
                {"header": header(T0, "map"), "pose": {"position": vec(3.0, 4.0, 5.0), "orientation": quat(0.5, 0.5, 0.5, 0.5)}}))
    return sorted(out, key=lambda m: m[2])


def build(store, typename, value):
    """A rosbags message of `typename` from ROS 2-named fields (ROS1 names differ in case only,
    and its Header has a seq)."""
    cls = store.types[typename]
    _, fields = store.fielddefs[typename]
    kwargs = {}
    for name, (node, spec) in fields:
        if name == "seq" and typename == "std_msgs/msg/Header":
            kwargs[name] = 0
            continue
        v = value[name] if name in value else value[name.lower()]
        kwargs[name] = convert(store, node, spec, v)
    return cls(**kwargs)


DTYPES = {"uint8": np.uint8, "int8": np.int8, "uint16": np.uint16, "int16": np.int16, "uint32": np.uint32,
          "int32": np.int32, "uint64": np.uint64, "int64": np.int64, "float32": np.float32, "float64": np.float64}


def convert(store, node, spec, v):
    node = int(node)
    if node == 1:  # base type
        return v
    if node == 2:  # nested message
        return build(store, spec, v)
    (inner_node, inner_spec), _ = spec  # array or sequence
    if int(inner_node) == 1 and inner_spec[0] in DTYPES:
        return np.array(v, dtype=DTYPES[inner_spec[0]])
    return [convert(store, inner_node, inner_spec, x) for x in v]


def write_rosbag2(path, plugin, msgs):
    if path.exists():
        shutil.rmtree(path)
    with Bag2Writer(path, version=8, storage_plugin=plugin) as w:
        conns = {}
        for topic, typ, t, value in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=ROS2)
            w.write(conns[topic], t, bytes(ROS2.serialize_cdr(build(ROS2, typ, value), typ)))


def write_split_rosbag2(path, msgs):
    """Two sqlite3 bags joined under one metadata.yaml, as `ros2 bag record --max-bag-duration` does."""
    if path.exists():
        shutil.rmtree(path)
    path.mkdir()
    half = len(msgs) // 2
    tmp = path / "tmp"
    metas = []
    for i, part in enumerate([msgs[:half], msgs[half:]]):
        write_rosbag2(tmp / str(i), StoragePlugin.SQLITE3, part)
        db = next((tmp / str(i)).glob("*.db3"))
        shutil.move(db, path / f"split_{i}.db3")
        metas.append((tmp / str(i) / "metadata.yaml").read_text())
    # The second bag's metadata, with both files listed.
    text = metas[1].replace("relative_file_paths:\n  - 1.db3", "relative_file_paths:\n  - split_0.db3\n  - split_1.db3")
    assert "split_0.db3" in text, text
    (path / "metadata.yaml").write_text(text)
    shutil.rmtree(tmp)


def write_ros1(path, msgs, compression=None):
    """A ROS1 bag as `rosbag record` writes it; compressed ones in small chunks, so several."""
    path.unlink(missing_ok=True)
    w = Bag1Writer(path)
    if compression is not None:
        w.set_compression(compression)
        w.chunk_threshold = 4096
    with w:
        conns = {}
        for topic, typ, t, value in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=ROS1)
            w.write(conns[topic], t, bytes(ROS1.serialize_ros1(build(ROS1, typ, value), typ)))


def write_mcap(path, msgs, compression=CompressionType.ZSTD):
    """A standalone MCAP as Foxglove tools write it (small chunks, so several of them)."""
    with open(path, "wb") as f:
        w = McapRos2Writer(f, chunk_size=4096, compression=compression, enable_crcs=True)
        schemas = {}
        for topic, typ, t, value in msgs:
            if typ not in schemas:
                text, _ = ROS2.generate_msgdef(typ, ros_version=2)
                schemas[typ] = w.register_msgdef(typ, text)
            # mcap-ros2-support serialises plain dicts with its own CDR encoder.
            w.write_message(topic, schemas[typ], value, log_time=t, publish_time=t)
        w.finish()


def write_big_endian_mcap(path, topic, typ, t, value):
    with open(path, "wb") as f:
        w = McapRawWriter(f)
        w.start(profile="ros2", library="vinept fixtures")
        text, _ = ROS2.generate_msgdef(typ, ros_version=2)
        schema = w.register_schema(name=typ, encoding="ros2msg", data=text.encode())
        channel = w.register_channel(topic=topic, message_encoding="cdr", schema_id=schema)
        data = bytes(ROS2.serialize_cdr(build(ROS2, typ, value), typ, little_endian=False))
        w.add_message(channel_id=channel, log_time=t, publish_time=t, data=data)
        w.finish()


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    msgs = messages()
    write_rosbag2(OUT / "rosbag2_sqlite", StoragePlugin.SQLITE3, msgs)
    write_rosbag2(OUT / "rosbag2_mcap", StoragePlugin.MCAP, msgs)
    write_split_rosbag2(OUT / "rosbag2_split", msgs)
    write_ros1(OUT / "campaign.bag", msgs)
    write_ros1(OUT / "campaign_bz2.bag", msgs, Bag1Writer.CompressionFormat.BZ2)
    write_ros1(OUT / "campaign_lz4.bag", msgs, Bag1Writer.CompressionFormat.LZ4)
    write_mcap(OUT / "campaign.mcap", msgs)
    write_mcap(OUT / "uncompressed.mcap", msgs, CompressionType.NONE)
    imu = next(m for m in msgs if m[1] == "sensor_msgs/msg/Imu")
    write_big_endian_mcap(OUT / "big_endian.mcap", *imu)
    expected = [{"topic": topic, "type": typ, "log_time": t, "message": value} for topic, typ, t, value in msgs]
    (OUT / "expected.json").write_text(json.dumps(expected, indent=1) + "\n")
    print(f"wrote {len(msgs)} messages per fixture into {OUT}")


if __name__ == "__main__":
    main()
