#!/usr/bin/env python3
"""Golden fixtures for `vinept::perception::motion` (BoT-SORT's sparse-optical-flow GMC).

One simulator frame is shrunk to 400×300 and re-rendered under a known chain of similarity warps
(cv2.warpAffine, bilinear), each render cropped to its centre 320×240 so that no border enters the
crop. The grayscale crops are written as PNGs; the JSON records, per consecutive pair, the true
warp (previous crop pixels → current crop pixels) and the warp that ultralytics' own
`GMC(method="sparseOptFlow", downscale=2)` (OpenCV) estimates on the same frames, plus OpenCV's
corners and LK tracks for the first pair (downscaled coordinates) for finer comparisons.

Run with the training environment of scripts/train_detector, offline and with its own config dir:
    YOLO_OFFLINE=1 YOLO_CONFIG_DIR=~/.cache/vinept/ultralytics ~/.cache/vinept/train-venv/bin/python scripts/make_motion_golden.py
"""

import json
import math
from pathlib import Path

import cv2
import numpy as np
from ultralytics.trackers.utils.gmc import GMC

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "tests" / "fixtures" / "motion"
SRC = Path("/root/.cache/vinept/datasets/seasons-every40/images/train/august_000000.jpg")
BIG = (400, 300)
CROP = (320, 240)
OFF = ((BIG[0] - CROP[0]) // 2, (BIG[1] - CROP[1]) // 2)

# Cumulative similarity warps of the big image: (rotation °, scale, tx, ty) about the big image's centre.
STEPS = [(0.0, 1.0, 0.0, 0.0), (0.6, 1.0, 3.3, -1.7), (0.2, 1.01, 7.8, -0.9), (-0.5, 0.995, 5.1, 2.6)]


def similarity(deg, s, tx, ty):
    c = (BIG[0] / 2.0, BIG[1] / 2.0)
    m = cv2.getRotationMatrix2D(c, deg, s)
    m[:, 2] += (tx, ty)
    return np.vstack([m, [0, 0, 1]])


def to_crop(m):
    """A big-image warp as a crop-coordinate warp: p' = A p + (A o + t − o)."""
    o = np.array([OFF[0], OFF[1], 0.0])
    t = np.eye(3)
    t[:2, 2] = -o[:2]
    return (t @ m @ np.linalg.inv(t))[:2]


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    big = cv2.resize(cv2.cvtColor(cv2.imread(str(SRC)), cv2.COLOR_BGR2GRAY), BIG, interpolation=cv2.INTER_AREA)
    frames, mats = [], []
    for k, (deg, s, tx, ty) in enumerate(STEPS):
        m = similarity(deg, s, tx, ty)
        w = cv2.warpAffine(big, m[:2], BIG, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
        crop = w[OFF[1] : OFF[1] + CROP[1], OFF[0] : OFF[0] + CROP[0]].copy()
        name = f"frame{k}.png"
        cv2.imwrite(str(OUT / name), crop)
        frames.append(name)
        mats.append(m)

    gmc = GMC(method="sparseOptFlow", downscale=2)
    pairs = []
    for k, name in enumerate(frames):
        gray = cv2.imread(str(OUT / name), cv2.IMREAD_GRAYSCALE)
        h = gmc.apply(cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR))
        if k == 0:
            assert np.allclose(h, np.eye(2, 3))
            continue
        truth = to_crop(mats[k] @ np.linalg.inv(mats[k - 1]))
        pairs.append({"prev": frames[k - 1], "cur": name, "true": truth.tolist(), "opencv": np.asarray(h).tolist()})

    # OpenCV's intermediate results for the first pair, in downscaled coordinates.
    g0, g1 = (cv2.imread(str(OUT / f), cv2.IMREAD_GRAYSCALE) for f in frames[:2])
    small = [cv2.resize(g, (CROP[0] // 2, CROP[1] // 2)) for g in (g0, g1)]
    corners = cv2.goodFeaturesToTrack(small[0], mask=None, **gmc.feature_params)
    tracked, status, _ = cv2.calcOpticalFlowPyrLK(small[0], small[1], corners, None)
    doc = {
        "source": f"{SRC.name}, INTER_AREA to {BIG[0]}x{BIG[1]}, warpAffine, centre crop {CROP[0]}x{CROP[1]} at {OFF}",
        "opencv_version": cv2.__version__,
        "feature_params": gmc.feature_params,
        "downscale": 2,
        "pairs": pairs,
        "first_pair_corners": corners.reshape(-1, 2).tolist(),
        "first_pair_tracked": tracked.reshape(-1, 2).tolist(),
        "first_pair_status": status.ravel().astype(int).tolist(),
    }
    (OUT / "golden.json").write_text(json.dumps(doc, indent=1) + "\n")
    for p in pairs:
        t, o = np.array(p["true"]), np.array(p["opencv"])
        rot = lambda m: math.degrees(math.atan2(m[1][0], m[0][0]))
        print(p["cur"], "opencv-true: dt", (o - t)[:, 2], "drot°", rot(o) - rot(t), "dA", np.abs(o - t)[:, :2].max())


if __name__ == "__main__":
    main()
