#!/usr/bin/env python3
"""Writes tests/fixtures/hostile/: small campaigns (3 s of a rover driving east at 1 m/s, with
RGB-D at 5 Hz, IMU/AHRS at 100 Hz, RTK fixes at 5 Hz, a magnetometer and /tf_static), each with
one thing a careless recorder or a broken driver gets wrong (issue 21), written with the Python
`mcap` and `mcap-ros2-support` packages, not with vinept. `base.mcap` has nothing wrong.
Beside them `bomb_12000.png`, a PNG bomb for `vinept detect`.

Run with the pinned tools (scripts/fixtures-requirements.txt):
    python3 -m venv /tmp/fx && /tmp/fx/bin/pip install -r scripts/fixtures-requirements.txt
    /tmp/fx/bin/python scripts/make_hostile_fixtures.py
"""

import copy
import math
import struct
import zlib
from pathlib import Path

from make_fixtures import ROS2, header, quat, vec, write_mcap

OUT = Path(__file__).resolve().parent.parent / "tests" / "fixtures" / "hostile"
T0 = 1_700_000_000_000_000_000
LAT0, LON0, ALT0 = 44.5, 11.35, 40.0
W, H = 32, 24
COLOR, DEPTH, INFO = "/camera/color/image_raw", "/camera/aligned_depth_to_color/image_raw", "/camera/color/camera_info"
IMU, FIX, MAG, TF = "/imu/data", "/fix", "/imu/mag", "/tf_static"
OPTICAL = "camera_color_optical_frame"


def png(width, height, level=9):
    """A grey 8-bit PNG of zeros (zlib by hand: a bomb of 64 Mpx compresses to ~60 kB)."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    raw = zlib.compress(b"\0" * ((width + 1) * height), level)
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", raw) + chunk(b"IEND", b"")


def campaign():
    """(topic, type, log time, fields): the rover's 3 s, every sensor consistent with the others."""
    out = []
    r_earth = 6_378_137.0
    for k in range(300):  # IMU 100 Hz, received 2 ms late
        t = T0 + k * 10_000_000
        out.append((IMU, "sensor_msgs/msg/Imu", t + 2_000_000, {
            "header": header(t, "imu_link"), "orientation": quat(0.0, 0.0, 0.0, 1.0),
            "orientation_covariance": [1e-4, 0, 0, 0, 1e-4, 0, 0, 0, 1e-4],
            # Per-sample variances as a 3DM-GX5-25 driver fills them (density² × 100 Hz).
            "angular_velocity": vec(0.0, 0.0, 0.0), "angular_velocity_covariance": [7.6e-7, 0, 0, 0, 7.6e-7, 0, 0, 0, 7.6e-7],
            "linear_acceleration": vec(0.0, 0.0, 9.81), "linear_acceleration_covariance": [9.6e-5, 0, 0, 0, 9.6e-5, 0, 0, 0, 9.6e-5]}))
    for k in range(15):  # RTK fixes 5 Hz, along east at 1 m/s
        t = T0 + k * 200_000_000
        east = 1.0 * k * 0.2
        out.append((FIX, "sensor_msgs/msg/NavSatFix", t + 60_000_000, {
            "header": header(t, "gps_link"), "status": {"status": 2, "service": 1},
            "latitude": LAT0, "longitude": LON0 + math.degrees(east / (r_earth * math.cos(math.radians(LAT0)))),
            "altitude": ALT0, "position_covariance": [4e-4, 0, 0, 0, 4e-4, 0, 0, 0, 1e-3], "position_covariance_type": 2}))
    for k in range(30):  # magnetometer 10 Hz: the Earth's field, the body facing east
        t = T0 + k * 100_000_000
        out.append((MAG, "sensor_msgs/msg/MagneticField", t + 2_000_000, {
            "header": header(t, "imu_link"), "magnetic_field": vec(0.0, 23e-6, -42e-6), "magnetic_field_covariance": [0.0] * 9}))
    for k in range(15):  # RGB-D 5 Hz, depth registered to colour
        t = T0 + k * 200_000_000 + 5_000_000
        out.append((COLOR, "sensor_msgs/msg/Image", t + 30_000_000, {
            "header": header(t, OPTICAL), "height": H, "width": W, "encoding": "rgb8", "is_bigendian": 0, "step": 3 * W,
            "data": [(x * 7 + y * 3) % 256 for y in range(H) for x in range(W) for _ in range(3)]}))
        out.append((DEPTH, "sensor_msgs/msg/Image", t + 31_000_000, {
            "header": header(t, OPTICAL), "height": H, "width": W, "encoding": "16UC1", "is_bigendian": 0, "step": 2 * W,
            "data": list(struct.pack(f"<{W * H}H", *([2000] * (W * H))))}))
        out.append((INFO, "sensor_msgs/msg/CameraInfo", t + 30_000_000, {
            "header": header(t, OPTICAL), "height": H, "width": W, "distortion_model": "plumb_bob", "d": [0.0] * 5,
            "k": [30.0, 0.0, 15.5, 0.0, 30.0, 11.5, 0.0, 0.0, 1.0], "r": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
            "p": [30.0, 0.0, 15.5, 0.0, 0.0, 30.0, 11.5, 0.0, 0.0, 0.0, 1.0, 0.0],
            "binning_x": 0, "binning_y": 0, "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}}))
    # Camera looking right of the direction of travel; optical axes z forward, x right, y down.
    s = math.sqrt(0.5)
    out.append((TF, "tf2_msgs/msg/TFMessage", T0, {"transforms": [
        {"header": header(T0, "base_link"), "child_frame_id": OPTICAL,
         "transform": {"translation": vec(0.3, 0.0, 0.5), "rotation": quat(-s, 0.0, 0.0, s)}},
        {"header": header(T0, "base_link"), "child_frame_id": "imu_link",
         "transform": {"translation": vec(0.0, 0.0, 0.2), "rotation": quat(0.0, 0.0, 0.0, 1.0)}},
        {"header": header(T0, "base_link"), "child_frame_id": "gps_link",
         "transform": {"translation": vec(-0.2, 0.0, 0.8), "rotation": quat(0.0, 0.0, 0.0, 1.0)}}]}))
    return sorted(out, key=lambda m: m[2])


def mutate(msgs, topic, change):
    """A copy of the campaign with `change(fields, k)` applied to the k-th message of `topic`."""
    out, k = [], 0
    for t, typ, log, fields in msgs:
        fields = copy.deepcopy(fields)
        if t == topic:
            change(fields, k)
            k += 1
        out.append((t, typ, log, fields))
    return out


def set_fields(**values):
    def change(fields, _):
        fields.update(values)
    return change


def zero_stamps(msgs):
    out = []
    for t, typ, log, fields in msgs:
        fields = copy.deepcopy(fields)
        if "header" in fields:
            fields["header"]["stamp"] = {"sec": 0, "nanosec": 0}
        out.append((t, typ, log, fields))
    return out


def compressed(msgs, bomb_at):
    """The colour stream as PNG CompressedImage, frame `bomb_at` a 64 Mpx bomb."""
    out = []
    k = 0
    for t, typ, log, fields in msgs:
        if t == COLOR:
            data = png(8000, 8000) if k == bomb_at else png(W, H, 6)
            fields = {"header": fields["header"], "format": "png", "data": list(data)}
            out.append((COLOR + "/compressed", "sensor_msgs/msg/CompressedImage", log, fields))
            k += 1
        else:
            out.append((t, typ, log, fields))
    return out


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    base = campaign()
    nan = float("nan")

    def tf_nan(fields, _):
        fields["transforms"][0]["transform"]["translation"]["x"] = nan

    cases = {
        "base": base,
        "image_bomb_header": mutate(base, COLOR, set_fields(width=100_000, height=100_000, step=300_000)),
        "image_zero_size": mutate(base, COLOR, set_fields(width=0, height=0, step=0, data=[])),
        "color_yuv422": mutate(base, COLOR, set_fields(encoding="yuv422")),
        "depth_other_size": mutate(base, DEPTH, set_fields(width=W // 2, height=H // 2, step=W,
                                                           data=list(struct.pack(f"<{W * H // 4}H", *([2000] * (W * H // 4)))))),
        "camera_info_other_size": mutate(base, INFO, set_fields(width=640, height=480)),
        "camera_info_zeros": mutate(base, INFO, set_fields(k=[0.0] * 9, p=[0.0] * 12)),
        "stamps_zero": zero_stamps(base),
        "imu_quaternion_not_unit": mutate(base, IMU, set_fields(orientation=quat(0.0, 0.0, 0.0, 2.0))),
        "imu_acceleration_huge": mutate(base, IMU, lambda f, k: f["linear_acceleration"].update(x=1e300) if k % 10 == 5 else None),
        "magnetometer_nan": mutate(base, MAG, set_fields(magnetic_field=vec(nan, nan, nan))),
        "tf_static_missing": [m for m in base if m[0] != TF],
        "tf_static_nan": mutate(base, TF, tf_nan),
        "gnss_latitude_91": mutate(base, FIX, set_fields(latitude=91.0)),
        "png_bomb": compressed(base, bomb_at=7),
        "gnss_no_covariance": mutate(base, FIX, set_fields(position_covariance=[0.0] * 9, position_covariance_type=0)),
        "imu_no_covariance": mutate(base, IMU, set_fields(angular_velocity_covariance=[0.0] * 9, linear_acceleration_covariance=[0.0] * 9)),
        # A 1 km spike, and three 5 m jumps, all reported as RTK fixed with 2 cm σ.
        "gnss_spike": mutate(base, FIX, lambda f, k: f.update(longitude=f["longitude"] + 0.0126) if k == 7 else None),
        "gnss_jumps": mutate(base, FIX, lambda f, k: f.update(latitude=f["latitude"] + 4.5e-5) if k in (5, 9, 11) else None),
    }
    for name, msgs in cases.items():
        write_mcap(OUT / f"{name}.mcap", msgs)
    # An image file for `vinept detect`: 12000 × 12000 (432 MB as RGB) in 140 kB.
    (OUT / "bomb_12000.png").write_bytes(png(12000, 12000))
    print(f"wrote {len(cases)} campaigns and a PNG bomb into {OUT}")


if __name__ == "__main__":
    main()
