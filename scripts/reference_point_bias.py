#!/usr/bin/env python3
"""How far each observation's reference point lies from the true axis of its landmark, in the
camera frame, on a simulated campaign: the check of `[perception] surface_to_axis`.

Each observation of an `observations.csv` (`vinept perceive` or `vinept localize`) is placed with
what the mapper is never told, from the campaign's truth sidecar and trajectory: the true pose at
the true capture time (the stamp less the camera latency), the true mount and lens, the true depth
scale. It is paired with the nearest true landmark axis of its class (within 0.4 m), taken at the
point's height. The error is reported in the camera frame of the depth's capture time (the depth
is `depth_offset_s` off the colour), by class and by depth metre: z along the line of sight,
negative in front of the axis, and x across it. The paper's point lies on the face the camera
sees, √3/2 · r in front of the axis.

    python3 -m venv /tmp/ev && /tmp/ev/bin/pip install --require-hashes -r scripts/eval-requirements.txt
    /tmp/ev/bin/python scripts/reference_point_bias.py CAMPAIGN_truth.json CAMPAIGN_trajectory.tum observations.csv...
"""
import bisect, csv, json, math, sys
import numpy as np


def quaternion_matrix(x, y, z, w):
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def euler_matrix(roll, pitch, yaw):
    """nalgebra's from_euler_angles: Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (f(a) for a in (roll, pitch, yaw) for f in (math.cos, math.sin))
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def main(truth_path, trajectory_path, observation_paths):
    truth = json.load(open(truth_path))
    lines = open(trajectory_path).read().splitlines()
    lat0, lon0, alt0 = (float(x) for x in lines[0].split(':')[1].split())
    # The trajectory's frame (the first fix's ENU) into the layout's (the datum's): a few metres
    # apart, so a shift is enough.
    datum, earth = truth['datum'], 6378137.0
    shift = np.array([math.radians(lon0 - datum['lon']) * earth * math.cos(math.radians(datum['lat'])),
                      math.radians(lat0 - datum['lat']) * earth, alt0 - datum['alt']])
    stamps, positions, rotations = [], [], []
    for line in lines[1:]:
        v = [float(x) for x in line.split()]
        stamps.append(v[0])
        positions.append(np.array(v[1:4]) + shift)
        rotations.append(quaternion_matrix(*v[4:8]))
    mount = truth['camera_mount_true']
    mount_rotation = euler_matrix(*mount['rpy']) @ euler_matrix(-math.pi / 2, 0, -math.pi / 2)
    mount_translation = np.array(mount['translation'])

    def camera(t):
        i = min(max(bisect.bisect_left(stamps, t), 1), len(stamps) - 1)
        a = (t - stamps[i - 1]) / (stamps[i] - stamps[i - 1])
        p = positions[i - 1] * (1 - a) + positions[i] * a
        r = rotations[i] if a > 0.5 else rotations[i - 1]
        return r @ mount_translation + p, r @ mount_rotation

    lens, nominal = truth['intrinsics_true'], truth['intrinsics_nominal']
    latency, depth_offset = truth['timing']['camera_latency_s'], truth['timing']['depth_offset_s']
    axes = [(l['class'], np.array(l['base_enu']), np.array(l['top_enu'])) for l in truth['landmarks']]
    for path in observation_paths:
        errors = {}
        for o in csv.DictReader(l for l in open(path) if not l.startswith('#')):
            t = int(o['stamp_ns']) * 1e-9 - latency
            colour_at, colour_rotation = camera(t)
            depth_at, depth_rotation = camera(t + depth_offset)
            x, y, z = float(o['x']), float(o['y']), float(o['z'])
            u, v = x / z * nominal['fx'] + nominal['cx'], y / z * nominal['fy'] + nominal['cy']
            measured = np.array([(u - lens['cx']) / lens['fx'], (v - lens['cy']) / lens['fy'], 1.0]) * z / truth['depth_scale']
            world = colour_at + colour_rotation @ measured
            best = None
            for cls, base, top in axes:
                if cls != o['class']:
                    continue
                axis = (top - base) / np.linalg.norm(top - base)
                at = base + axis * (world[2] - base[2]) / axis[2]
                d = math.hypot(*(world[:2] - at[:2]))
                if best is None or d < best[0]:
                    best = (d, at)
            if best[0] > 0.4:
                continue
            in_colour = colour_rotation.T @ (best[1] - colour_at)
            in_depth = depth_rotation.T @ (best[1] - depth_at)
            error = measured - in_colour / in_colour[2] * in_depth[2]
            for key in (o['class'], f"{o['class']} {int(in_depth[2])}–{int(in_depth[2]) + 1} m"):
                errors.setdefault(key, []).append(error)
        print(path)
        for key in sorted(errors):
            e = np.array(errors[key])
            print(f"  {key:14s} n {len(e):5d}  z mean {e[:, 2].mean():+.4f} median {np.median(e[:, 2]):+.4f}  x mean {e[:, 0].mean():+.4f} m")


if __name__ == '__main__':
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2], sys.argv[3:])
