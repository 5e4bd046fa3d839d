#!/usr/bin/env python3
"""Writes tests/fixtures/botsort_golden.json: a deterministic synthetic detection sequence and the
tracks ultralytics' own BoT-SORT (botsort.yaml, ReID off) outputs for it, frame by frame, so that
tests/library/tracking.rs can check src/perception/tracker.rs against the reference implementation.

Two sequences are written:
  * "static": a fixed camera, GMC off (gmc_method: none), the configuration of the brief;
  * "moving": a panning, slightly rotating and zooming camera. Ultralytics' GMC estimates the
    frame-to-frame affine warp from the images; here the warp the sequence was made with is
    handed to the tracker instead (GMC.apply replaced), so that the motion-compensation step
    (multi_gmc) is checked without any image.

Both contain: ~8 objects of 2 classes moving at constant velocity plus noise, missed detections,
low-score detections (0.1 < s < 0.25, the second association), objects entering and leaving, a
pair crossing, an occlusion long enough to lose and re-find a track, a track that outlives
track_buffer, spurious detections (unconfirmed tracks removed), a class flip, a zero-width box
and an empty frame.

Needs the training environment of scripts/train_detector (ultralytics and lap, pinned in
scripts/train-requirements.txt):

    YOLO_OFFLINE=1 YOLO_CONFIG_DIR=~/.cache/vinept/ultralytics \
        ~/.cache/vinept/train-venv/bin/python scripts/make_tracking_golden.py
"""
import json
import os
import sys
from pathlib import Path

import numpy as np

os.environ.setdefault("YOLO_OFFLINE", "1")
try:
    import lap  # noqa: F401  (ultralytics would otherwise try to pip-install it)
except ImportError:
    sys.exit("lap is not importable: see the docstring of this script")

import ultralytics  # noqa: E402
from ultralytics.trackers import bot_sort  # noqa: E402
from ultralytics.trackers.utils import stracks  # noqa: E402
from ultralytics.utils import IterableSimpleNamespace, YAML  # noqa: E402
from ultralytics.utils.checks import check_yaml  # noqa: E402
from ultralytics.utils.ops import xyxy2xywh  # noqa: E402

OUT = Path(__file__).resolve().parent.parent / "tests" / "fixtures" / "botsort_golden.json"
FRAMES = 60
WIDTH, HEIGHT = 1280.0, 720.0


class Detections:
    """The part of ultralytics' Boxes (after .cpu().numpy()) that the trackers use."""

    def __init__(self, xyxy, conf, cls):
        self.xyxy = np.asarray(xyxy, dtype=np.float32).reshape(-1, 4)
        self.conf = np.asarray(conf, dtype=np.float32).reshape(-1)
        self.cls = np.asarray(cls, dtype=np.float32).reshape(-1)

    @property
    def xywh(self):
        return xyxy2xywh(self.xyxy)  # as Boxes.xywh: float32 arithmetic

    def __len__(self):
        return len(self.conf)

    def __getitem__(self, index):
        return Detections(self.xyxy[index], self.conf[index], self.cls[index])


def q(values, step):
    """Quantised so that JSON carries the float32 values exactly and briefly."""
    return np.round(np.asarray(values, dtype=np.float64) / step) * step


def world_objects():
    """(class, first frame, last frame, centre at frame 1, velocity px/frame, w, h) per object."""
    return [
        # two trunks and poles drifting left, as seen from a robot driving along a row
        (0, 1, 60, (900.0, 400.0), (-6.0, 0.3), 60.0, 180.0),
        (1, 1, 60, (1100.0, 360.0), (-6.5, 0.0), 28.0, 260.0),
        (0, 1, 22, (300.0, 420.0), (-7.0, 0.5), 70.0, 160.0),  # leaves the image, later removed
        (1, 5, 60, (1350.0, 380.0), (-6.2, -0.2), 30.0, 240.0),  # enters from the right
        # the crossing pair: same row, opposite directions, cross around frame 30
        (0, 1, 60, (400.0, 500.0), (8.0, 0.0), 80.0, 150.0),
        (0, 1, 60, (880.0, 510.0), (-8.0, 0.0), 80.0, 150.0),
        # occluded frames 24..31: lost, then re-found
        (1, 1, 60, (640.0, 250.0), (2.0, 1.0), 40.0, 200.0),
        (0, 12, 60, (-20.0, 600.0), (5.0, -0.5), 90.0, 110.0),  # enters from the left
        # at rest; unseen frames 30..32, then seen 35 px off (a new track starts) and drifting back
        # onto the lost track: the tracked/lost duplicate is resolved in favour of the older track
        (1, 1, 60, (200.0, 200.0), (0.0, 0.0), 50.0, 120.0),
    ]


def camera(moving):
    """The per-frame warp (previous image → this image) of the camera, and its cumulative product."""
    if not moving:
        step = np.eye(3)
    else:
        theta, scale = 0.002, 1.002
        c, s = scale * np.cos(theta), scale * np.sin(theta)
        step = np.array([[c, -s, -4.0], [s, c, 1.5], [0.0, 0.0, 1.0]])
    total = np.eye(3)
    for _ in range(FRAMES):
        total = step @ total
        yield step, total.copy()


def make_sequence(rng, moving):
    objs = world_objects()
    frames = []
    for t, (step, total) in enumerate(camera(moving), start=1):
        rows = []
        for k, (cls, first, last, c0, v, w, h) in enumerate(objs):
            if not first <= t <= last:
                continue
            if k == 6 and 24 <= t <= 31:
                continue  # occluded
            if k == 8 and 30 <= t <= 32:
                continue
            if rng.random() < 0.07 and not (k == 8 and 28 <= t <= 50):
                continue  # missed
            cx, cy = c0[0] + v[0] * (t - 1), c0[1] + v[1] * (t - 1)
            if k == 8 and t >= 33:
                cx += max(0, 35 - 5 * max(0, t - 36))
            cx, cy = cx + rng.normal(0, 1.5), cy + rng.normal(0, 1.5)
            ww, hh = w * (1 + rng.normal(0, 0.02)), h * (1 + rng.normal(0, 0.02))
            corners = np.array([[cx - ww / 2, cy - hh / 2, 1], [cx + ww / 2, cy - hh / 2, 1], [cx - ww / 2, cy + hh / 2, 1], [cx + ww / 2, cy + hh / 2, 1]])
            img = corners @ total[:2].T
            x0, y0 = img.min(axis=0)
            x1, y1 = img.max(axis=0)
            x0, x1 = max(x0, 0.0), min(x1, WIDTH)
            y0, y1 = max(y0, 0.0), min(y1, HEIGHT)
            if x1 - x0 < 4 or y1 - y0 < 4:
                continue  # outside the image
            r = rng.random()
            score = rng.uniform(0.11, 0.24) if r < 0.12 else rng.uniform(0.3, 0.95)
            c = 1 - cls if (k == 0 and t in (33, 34)) else cls  # the detector confuses the class
            rows.append((x0, y0, x1, y1, score, c))
        if t in (9, 40):  # spurious high-score detections: unconfirmed tracks, removed next frame
            rows.append((100.0 + 10 * t, 80.0, 150.0 + 10 * t, 200.0, 0.6, 1))
        if t in (15, 16, 17):  # spurious low-score ones (match nothing, never start a track)
            rows.append((1000.0, 60.0, 1040.0, 140.0, 0.15, 0))
        if t == 20:  # a degenerate box: dropped before association
            rows.append((500.0, 100.0, 500.0, 180.0, 0.9, 0))
        if t == 45:
            rows = []  # nothing detected at all
        order = rng.permutation(len(rows))  # detectors do not sort by object
        rows = [rows[i] for i in order]
        xyxy = q([r[:4] for r in rows], 1 / 16).reshape(-1, 4)
        conf = q([r[4] for r in rows], 1 / 256)
        cls = np.array([r[5] for r in rows], dtype=np.float64)
        frames.append({"xyxy": xyxy, "conf": conf, "cls": cls, "warp": step[:2].copy()})
    return frames


counts = {}


def count(name):
    counts[name] = counts.get(name, 0) + 1


def instrument():
    """Counts how often the interesting branches of the reference run, to show the sequence exercises them."""
    re_activate, mark_removed = bot_sort.BOTrack.re_activate, bot_sort.BOTrack.mark_removed
    remove_duplicates = stracks.remove_duplicate_stracks

    def counted_re_activate(self, *a, **k):
        count("re_activate")
        return re_activate(self, *a, **k)

    def counted_mark_removed(self):
        count("removed_unconfirmed" if not self.is_activated else "removed")
        return mark_removed(self)

    def counted_remove_duplicates(a, b, *args, **kw):
        ra, rb = remove_duplicates(a, b, *args, **kw)
        if len(ra) + len(rb) < len(a) + len(b):
            count("duplicates_removed")
        return ra, rb

    bot_sort.BOTrack.re_activate = counted_re_activate
    bot_sort.BOTrack.mark_removed = counted_mark_removed
    stracks.remove_duplicate_stracks = counted_remove_duplicates


def f32(v):
    """The shortest decimal that reads back as the same float32."""
    return float(repr(np.float32(v)).removeprefix("np.float32(").removesuffix(")"))


def run(frames, moving):
    cfg = YAML.load(check_yaml("botsort.yaml"))
    cfg["gmc_method"] = "none"
    args = IterableSimpleNamespace(**cfg)
    tracker = bot_sort.BOTSORT(args)
    assert tracker.encoder is None and tracker.gmc.method is None
    image = None
    if moving:
        # Hand the known warp to the GMC step instead of estimating it from images.
        state = {}
        tracker.gmc.method = "given"
        tracker.gmc.apply = lambda img, dets: state["warp"]
        image = np.zeros((2, 2, 3), dtype=np.uint8)
    out = []
    for f in frames:
        if moving:
            state["warp"] = f["warp"]
        dets = Detections(f["xyxy"], f["conf"], f["cls"])
        tracks = tracker.update(dets, image)
        rows = []
        for r in np.asarray(tracks, dtype=np.float32).reshape(-1, 8):
            rows.append([f32(x) for x in r[:4]] + [int(r[4]), f32(r[5]), int(r[6]), int(r[7])])
            count("output_rows")
            if r[5] < args.track_high_thresh:
                count("rows_matched_in_second_association")
        out.append(rows)
    return out, args


def main():
    rng = np.random.default_rng(20240611)
    instrument()
    sequences, branches = [], {}
    for name, moving in (("static", False), ("moving", True)):
        frames = make_sequence(rng, moving)
        counts.clear()
        tracks, args = run(frames, moving)
        branches[name] = dict(sorted(counts.items()))
        seq = []
        for f, rows in zip(frames, tracks):
            dets = [[float(x) for x in b] + [float(s), int(c)] for b, s, c in zip(f["xyxy"], f["conf"], f["cls"])]
            seq.append({"motion": [[float(x) for x in r] for r in f["warp"]] if moving else None, "detections": dets, "tracks": rows})
        sequences.append((name, seq))
        print(f"{name}: {len(seq)} frames, {sum(len(f['detections']) for f in seq)} detections, {sum(len(f['tracks']) for f in seq)} output rows, {len({r[4] for f in seq for r in f['tracks']})} track ids")
    options = {k: getattr(args, k) for k in ("track_high_thresh", "track_low_thresh", "new_track_thresh", "track_buffer", "match_thresh", "fuse_score")}
    print("reference branches taken:", branches)

    # One frame per line: small, and diffs stay readable.
    lines = ["{", f'  "generator": "scripts/make_tracking_golden.py",', f'  "ultralytics": "{ultralytics.__version__}",', f'  "lap": "{lap.__version__}",']
    lines.append(f'  "numpy": "{np.__version__}",')
    lines.append(f'  "options": {json.dumps(options)},')
    lines.append(f'  "branches": {json.dumps(branches)},')
    lines.append('  "sequences": [')
    for si, (name, seq) in enumerate(sequences):
        lines.append(f'    {{"name": "{name}", "frames": [')
        for fi, frame in enumerate(seq):
            sep = "," if fi + 1 < len(seq) else ""
            lines.append("      " + json.dumps(frame, separators=(",", ":")) + sep)
        lines.append("    ]}" + ("," if si + 1 < len(sequences) else ""))
    lines.append("  ]")
    lines.append("}")
    OUT.write_text("\n".join(lines) + "\n")
    print(f"wrote {OUT} ({OUT.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
