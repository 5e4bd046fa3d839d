#!/usr/bin/env python3
"""The camera rotation a map run can see on a simulated campaign, from its truth sidecar.

`vinept eval calibration` sets the estimated mount rotation beside the mount's own error
(R_true R_nominalᵀ). What the graph sees is more: the true rays of the pixels, through the true
lens (principal point, focal length) and in the frame whose roll and pitch the misaligned IMU
gives, against the rays of the nominal mount and lens. This fits the small rotation (base_link's
axes, degrees) between the two, by least squares over a grid of pixels, and prints it beside the
mount's own. Yaw is left as base_link's: the graph's heading does not come from the IMU's yaw.

    python3 -m venv /tmp/ev && /tmp/ev/bin/pip install --require-hashes -r scripts/eval-requirements.txt
    /tmp/ev/bin/python scripts/camera_rotation_seen.py CAMPAIGN_truth.json...
"""
import json, sys, numpy as np
from scipy.spatial.transform import Rotation as R

def opt_in_link():
    # camera_link → optical frame: roll −90°, yaw −90° (the ROS convention).
    return R.from_euler('xyz', [-np.pi / 2, 0, -np.pi / 2])


def mount(m):
    # The sidecar's roll, pitch, yaw: extrinsic x, y, z (nalgebra's from_euler_angles).
    return R.from_euler('xyz', m['rpy'])


for path in sys.argv[1:]:
    t = json.load(open(path))
    kn, kt = t['intrinsics_nominal'], t['intrinsics_true']
    rn = mount(t['camera_mount_nominal']) * opt_in_link()
    rt = mount(t['camera_mount_true']) * opt_in_link()
    imu = R.from_euler('xyz', [t['imu_rotation_true'][0], t['imu_rotation_true'][1], 0.0])
    us, vs = np.meshgrid(np.linspace(20, 620, 13), np.linspace(20, 460, 10))
    A, b = [], []
    for u, v in zip(us.ravel(), vs.ravel()):
        dn = rn.apply([(u - kn['cx']) / kn['fx'], (v - kn['cy']) / kn['fy'], 1.0]); dn /= np.linalg.norm(dn)
        dt = (imu.inv() * rt).apply([(u - kt['cx']) / kt['fx'], (v - kt['cy']) / kt['fy'], 1.0]); dt /= np.linalg.norm(dt)
        # dt ≈ dn + φ × dn  →  -[dn]× φ = dt - dn
        A.append(-np.array([[0, -dn[2], dn[1]], [dn[2], 0, -dn[0]], [-dn[1], dn[0], 0]])); b.append(dt - dn)
    phi = np.linalg.lstsq(np.vstack(A), np.concatenate(b), rcond=None)[0]
    m = (mount(t['camera_mount_true']) * mount(t['camera_mount_nominal']).inv()).as_rotvec()
    print(f"{t['campaign']}: mount alone roll {np.degrees(m[0]):+.2f} pitch {np.degrees(m[1]):+.2f} yaw {np.degrees(m[2]):+.2f}; seen by the graph roll {np.degrees(phi[0]):+.2f} pitch {np.degrees(phi[1]):+.2f} yaw {np.degrees(phi[2]):+.2f} (deg)")
