#!/usr/bin/env python3
"""The AHRS heading error of a simulated campaign, the truth for the heading bias a map run
estimates (`mapping.calibration.heading_bias` of its run report): the yaw of every 20th
sensor_msgs/Imu orientation minus the true base_link yaw of the simulator's
<name>_trajectory.tum at the same stamp; mean, min and max, degrees. It includes the IMU's
mounting yaw, which the graph's heading bias also takes up.

    python3 -m venv /tmp/fx && /tmp/fx/bin/pip install -r scripts/fixtures-requirements.txt
    /tmp/fx/bin/python scripts/ahrs_heading_error.py CAMPAIGN.mcap CAMPAIGN_trajectory.tum
"""
import sys, math, bisect
from mcap_ros2.reader import read_ros2_messages
mcap_path, tum = sys.argv[1], sys.argv[2]
gt = []
for l in open(tum):
    if l.startswith('#') or not l.strip(): continue
    t, x, y, z, qx, qy, qz, qw = map(float, l.split()[:8])
    gt.append((t, math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))))
ts = [g[0] for g in gt]
errs = []
n = 0
for m in read_ros2_messages(mcap_path, topics=None):
    if m.channel.message_encoding != 'cdr' or m.schema.name != 'sensor_msgs/msg/Imu': continue
    n += 1
    if n % 20: continue
    msg = m.ros_msg
    if msg.orientation_covariance[0] < 0: continue
    q = msg.orientation
    yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
    t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
    i = bisect.bisect_left(ts, t)
    if 0 < i < len(ts):
        errs.append(math.degrees((yaw - gt[i][1] + math.pi) % (2 * math.pi) - math.pi))
print(f"{mcap_path.split('/')[-1]}: {len(errs)} samples, AHRS heading error mean {sum(errs)/len(errs):+.2f}°, min {min(errs):+.2f}°, max {max(errs):+.2f}°")
