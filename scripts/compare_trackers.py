#!/usr/bin/env python3
"""vinept's BoT-SORT (src/perception/tracker.rs) against ultralytics' own, on the same detections
of real campaigns, scored by TrackEval on the simulator's ground truth.

`vinept eval perception CAMPAIGN… --export --out DIR` writes, besides the COCO and MOTChallenge
files, DIR/export/tracker_input/<campaign>.json: per frame the detections vinept's tracker was
given (above θ_conf, in its order, with the track id vinept gave each) and the global motion
compensation warp it used. This script hands the same detections and the same warps to
ultralytics' BOTSORT (botsort.yaml with vinept's thresholds, ReID off; GMC.apply replaced by the
recorded warp, as scripts/make_tracking_golden.py does), and reports per sequence and class:

  * id agreement: of the detections either tracker tracked, the share both tracked with ids that
    correspond one-to-one (the id correspondence maximising agreement, found with lap);
  * HOTA / AssA / DetA of both, from TrackEval (scripts/check_perception_metrics.py --hota, run
    with the eval environment's python) on the same ground truth. Both write the matched
    detection's box, so DetA differs only where one tracker leaves a detection untracked.

    compare_trackers.py DIR/export [--out OUT] [--eval-python PY]

writes OUT (default DIR/export/ultralytics)/mot/<campaign>_<class>/{gt,tracker}.txt and
OUT/comparison.json, and prints a Markdown table. Runs in the training environment of
scripts/train_detector (ultralytics and lap):

    YOLO_OFFLINE=1 YOLO_CONFIG_DIR=~/.cache/vinept/ultralytics \\
        ~/.cache/vinept/train-venv/bin/python scripts/compare_trackers.py DIR/export
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np

os.environ.setdefault("YOLO_OFFLINE", "1")
try:
    import lap
except ImportError:
    sys.exit("lap is not importable: see the docstring of this script")

import ultralytics  # noqa: E402
from ultralytics.trackers import bot_sort  # noqa: E402
from ultralytics.utils import IterableSimpleNamespace, YAML  # noqa: E402
from ultralytics.utils.checks import check_yaml  # noqa: E402

from make_tracking_golden import Detections  # noqa: E402  (the part of ultralytics' Boxes trackers use)

OPTIONS = ("track_high_thresh", "track_low_thresh", "new_track_thresh", "track_buffer", "match_thresh", "fuse_score")


def run_ultralytics(recording):
    """Ultralytics' track id per frame and detection index ({index: id}), on vinept's input."""
    cfg = YAML.load(check_yaml("botsort.yaml"))
    options = recording["tracker"]["options"]
    cfg.update({k: options[k] for k in OPTIONS})
    cfg["gmc_method"] = "none"
    cfg["with_reid"] = False
    tracker = bot_sort.BOTSORT(IterableSimpleNamespace(**cfg))
    # vinept's recorded warp (identity where it had none) replaces the image-based estimate.
    state = {}
    tracker.gmc.method = "given"
    tracker.gmc.apply = lambda img, dets: state["warp"]
    image = np.zeros((2, 2, 3), dtype=np.uint8)
    out = []
    for frame in recording["frames"]:
        state["warp"] = np.asarray(frame["warp"], dtype=np.float64) if frame["warp"] is not None else np.eye(2, 3)
        d = frame["detections"]
        dets = Detections([x["bbox"] for x in d], [x["score"] for x in d], [x["class_index"] for x in d])
        rows = np.asarray(tracker.update(dets, image), dtype=np.float64).reshape(-1, 8)
        out.append({int(r[7]): int(r[4]) for r in rows})
    return out


def mot_rows(frames, ids_of):
    """MOTChallenge rows per class as vinept's export writes them (the matched detection's box)."""
    rows = {}
    for number, (frame, ids) in enumerate(zip(frames, ids_of), start=1):
        for index, track in sorted(ids.items()):
            x0, y0, x1, y1 = (float(np.float32(v)) for v in frame["detections"][index]["bbox"])
            cls = frame["detections"][index]["class"]
            rows.setdefault(cls, []).append(f"{number},{track},{x0!r},{y0!r},{x1 - x0!r},{y1 - y0!r},1,1,1\n")
    return rows


def id_agreement(ours, theirs, frames, cls):
    """(detections tracked by either, by both with corresponding ids) over one class."""
    pairs, either = Counter(), 0
    for frame, a, b in zip(frames, ours, theirs):
        for index, det in enumerate(frame["detections"]):
            if det["class"] != cls or (index not in a and index not in b):
                continue
            either += 1
            if index in a and index in b:
                pairs[(a[index], b[index])] += 1
    if not pairs:
        return either, 0
    left = sorted({p[0] for p in pairs})
    right = sorted({p[1] for p in pairs})
    cost = np.zeros((len(left), len(right)))
    for (x, y), n in pairs.items():
        cost[left.index(x), right.index(y)] = -n
    _, x, _ = lap.lapjv(cost, extend_cost=True)
    agreed = sum(-cost[i, j] for i, j in enumerate(x) if j >= 0)
    return either, int(agreed)


def hota(python, folder):
    script = Path(__file__).resolve().parent / "check_perception_metrics.py"
    done = subprocess.run([python, str(script), "--hota", str(folder)], check=True, capture_output=True, text=True)
    return json.loads(done.stdout)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("export", type=Path, help="the export folder of `vinept eval perception --export`")
    parser.add_argument("--out", type=Path, help="default: EXPORT/ultralytics")
    parser.add_argument("--eval-python", default=os.path.expanduser("~/.cache/vinept/eval-venv/bin/python"), help="python of the environment with TrackEval")
    args = parser.parse_args()
    out = args.out or args.export / "ultralytics"
    inputs = sorted((args.export / "tracker_input").glob("*.json"))
    if not inputs:
        sys.exit(f"{args.export}/tracker_input/ has no files: rerun `vinept eval perception --export`")
    agreement = {}
    for path in inputs:
        recording = json.loads(path.read_text())
        name, frames = recording["sequence"], recording["frames"]
        if recording["tracker"].get("frames_without_ground_truth"):
            sys.exit(f"{path}: the tracker also ran on frames without ground truth, which were not recorded")
        ours = [{i: d["track_id"] for i, d in enumerate(f["detections"]) if d["track_id"] is not None} for f in frames]
        theirs = run_ultralytics(recording)
        for cls, rows in mot_rows(frames, theirs).items():
            folder = out / "mot" / f"{name}_{cls}"
            folder.mkdir(parents=True, exist_ok=True)
            shutil.copy(args.export / "mot" / f"{name}_{cls}" / "gt.txt", folder / "gt.txt")
            (folder / "tracker.txt").write_text("".join(rows))
        for cls in ("trunk", "pole"):
            agreement[f"{name}_{cls}"] = id_agreement(ours, theirs, frames, cls)
        print(f"{name}: {len(frames)} frames, {sum(len(f['detections']) for f in frames)} detections", file=sys.stderr)
    # A class ultralytics never tracked in a sequence still needs its (empty) tracker file.
    for gt in (args.export / "mot").glob("*/gt.txt"):
        folder = out / "mot" / gt.parent.name
        if not (folder / "tracker.txt").exists():
            folder.mkdir(parents=True, exist_ok=True)
            shutil.copy(gt, folder / "gt.txt")
            (folder / "tracker.txt").write_text("")
    vinept, ultra = hota(args.eval_python, args.export), hota(args.eval_python, out)
    lines = ["| sequence | tracked detections | same ids | HOTA vinept / ultralytics | AssA | DetA |", "|---|---:|---:|---:|---:|---:|"]
    for seq in sorted(vinept["sequences"]):
        a, b = vinept["sequences"][seq], ultra["sequences"][seq]
        either, agreed = agreement.get(seq, (0, 0))
        share = f"{100 * agreed / either:.1f} %" if either else "–"
        lines.append(f"| {seq} | {either} | {share} | {100 * a['HOTA']:.2f} / {100 * b['HOTA']:.2f} | {100 * a['AssA']:.2f} / {100 * b['AssA']:.2f} | {100 * a['DetA']:.2f} / {100 * b['DetA']:.2f} |")
    for cls in sorted(vinept["overall"]):
        a, b = vinept["overall"][cls], ultra["overall"][cls]
        either = sum(v[0] for k, v in agreement.items() if k.endswith("_" + cls))
        agreed = sum(v[1] for k, v in agreement.items() if k.endswith("_" + cls))
        share = f"{100 * agreed / either:.1f} %" if either else "–"
        lines.append(f"| overall {cls} | {either} | {share} | {100 * a['HOTA']:.2f} / {100 * b['HOTA']:.2f} | {100 * a['AssA']:.2f} / {100 * b['AssA']:.2f} | {100 * a['DetA']:.2f} / {100 * b['DetA']:.2f} |")
    table = "\n".join(lines)
    comparison = {"ultralytics": ultralytics.__version__, "lap": lap.__version__, "id_agreement": {k: {"tracked": v[0], "same_ids": v[1]} for k, v in agreement.items()}, "vinept": vinept, "ultralytics_botsort": ultra}
    (out / "comparison.json").write_text(json.dumps(comparison, indent=1) + "\n")
    print(table)
    print(f"wrote {out}/mot and {out}/comparison.json", file=sys.stderr)


if __name__ == "__main__":
    main()
