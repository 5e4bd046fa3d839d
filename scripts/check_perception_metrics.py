#!/usr/bin/env python3
"""The perception metrics of vinept (src/eval/perception) against the reference tools:
pycocotools 2.0.11 COCOeval (segm and bbox, AP50 and AP50:95 per category and their mean) and
TrackEval 1.3.0 HOTA (eval_sequence on the data MotChallenge2DBox preprocesses, combine_sequences
per class).

A case folder holds:

    coco/ground_truth.json        COCO ground truth, categories trunk (1) and pole (2)
    coco/results.json             COCO results list
    mot/<name>_<class>/gt.txt     MOTChallenge ground truth of one sequence and class
    mot/<name>_<class>/tracker.txt  the tracker's output for it
    reference.json                the reference tools' numbers (written by this script), or
    metrics.json                  vinept's (written by `vinept eval perception --export`
                                  into DIR/export, or by tests/cli/perception_metrics.rs)

both JSONs as {"detection": {"segm"|"bbox": {"trunk"|"pole"|"all": {"ap50", "ap"}}},
"tracking": {"sequences": {name: scores}, "overall": {class: scores}}}, scores HOTA, DetA, AssA,
LocA, DetRe, DetPr, AssRe, AssPr (means over α), an AP without ground truth null.

    check_perception_metrics.py DIR [--seed N]   generate a seeded case into DIR, with reference.json
    check_perception_metrics.py --check DIR      evaluate DIR's inputs, print the largest difference
                                                 to DIR/metrics.json (exit 1 above 1e-6)
    check_perception_metrics.py --hota DIR       print TrackEval's HOTA of DIR/mot/* as JSON (used by
                                                 scripts/compare_trackers.py)

Environment: python3 -m venv ~/.cache/vinept/eval-venv &&
~/.cache/vinept/eval-venv/bin/pip install --require-hashes -r scripts/eval-requirements.txt
"""

import argparse
import contextlib
import io
import json
import os
import shutil
import sys
import tempfile

import numpy as np
from pycocotools import mask as mask_utils
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

import trackeval

CLASSES = {1: "trunk", 2: "pole"}
SCORES = ["HOTA", "DetA", "AssA", "LocA", "DetRe", "DetPr", "AssRe", "AssPr"]
WIDTH, HEIGHT = 96, 64


# ---------------------------------------------------------------- generation


def blob(rng, box):
    """A mask inside box (x0, y0, x1, y1 whole pixels): a rectangle, an ellipse or a ragged column."""
    x0, y0, x1, y1 = box
    m = np.zeros((HEIGHT, WIDTH), dtype=np.uint8)
    kind = rng.integers(3)
    yy, xx = np.mgrid[y0:y1, x0:x1]
    if kind == 0:
        m[y0:y1, x0:x1] = 1
    elif kind == 1:
        cx, cy, rx, ry = (x0 + x1 - 1) / 2, (y0 + y1 - 1) / 2, max((x1 - x0) / 2, 0.5), max((y1 - y0) / 2, 0.5)
        m[y0:y1, x0:x1] = ((xx - cx) / rx) ** 2 + ((yy - cy) / ry) ** 2 <= 1
    else:
        m[y0:y1, x0:x1] = rng.random((y1 - y0, x1 - x0)) < 0.8
    return m


def clip_box(x0, y0, x1, y1):
    x0, x1 = int(np.clip(x0, 0, WIDTH - 1)), int(np.clip(x1, 1, WIDTH))
    y0, y1 = int(np.clip(y0, 0, HEIGHT - 1)), int(np.clip(y1, 1, HEIGHT))
    return x0, y0, max(x1, x0 + 1), max(y1, y0 + 1)


def tight_box(m):
    ys, xs = np.nonzero(m)
    if len(xs) == 0:
        return [0.0, 0.0, 0.0, 0.0]
    return [float(xs.min()), float(ys.min()), float(xs.max() - xs.min() + 1), float(ys.max() - ys.min() + 1)]


def uncompressed_rle(m):
    flat = m.flatten(order="F")
    counts, value, run = [], 0, 0
    for p in flat:
        if p != value:
            counts.append(run)
            value, run = p, 0
        run += 1
    counts.append(run)
    return {"size": [HEIGHT, WIDTH], "counts": counts}


def generate_coco(rng, folder):
    images, annotations, results = [], [], []
    for image_id in range(1, 19):
        images.append({"id": image_id, "file_name": f"frame_{image_id:04d}.jpg", "width": WIDTH, "height": HEIGHT})
        for category_id in CLASSES:
            for _ in range(rng.integers(0, 5)):
                w, h = int(rng.integers(3, 14)), int(rng.integers(8, 40))
                x0, y0 = int(rng.integers(0, WIDTH - w)), int(rng.integers(0, HEIGHT - h))
                m = blob(rng, (x0, y0, x0 + w, y0 + h))
                if m.sum() == 0:
                    continue
                if rng.random() < 0.2:
                    # A closed polygon (first vertex repeated, as many tools write them).
                    px = [x0 + 0.3, x0 + w - 0.4, x0 + w - 0.2, x0 + 0.1 + rng.random()]
                    py = [y0 + 0.2, y0 + 0.5 * rng.random(), y0 + h - 0.3, y0 + h - 0.1]
                    poly = [float(v) for xy in zip(px, py) for v in xy]
                    segmentation = [poly + poly[:2]]
                    m = mask_utils.decode(mask_utils.merge(mask_utils.frPyObjects(segmentation, HEIGHT, WIDTH)))
                else:
                    segmentation = uncompressed_rle(m)
                annotations.append({
                    "id": len(annotations) + 1, "image_id": image_id, "category_id": category_id, "bbox": tight_box(m),
                    "area": float(m.sum()), "iscrowd": 0, "segmentation": segmentation,
                })
                if rng.random() < 0.8:
                    # A detection of it: shifted, eroded at random, sometimes of the other class, so
                    # that the IoU varies from ≈0.2 to 1.
                    dx, dy = rng.integers(-1, 2), rng.integers(-3, 4)
                    dm = np.roll(np.roll(m, dy, axis=0), dx, axis=1) & (rng.random(m.shape) < rng.uniform(0.75, 1.0))
                    x, y, w_, h_ = tight_box(dm)
                    cls = rng.choice([category_id, 3 - category_id], p=[0.9, 0.1])
                    add_result(rng, results, image_id, cls, dm.astype(np.uint8), (int(x), int(y), int(x + w_), int(y + h_)), 0.3)
            for _ in range(rng.integers(0, 3)):
                w, h = int(rng.integers(3, 14)), int(rng.integers(8, 40))
                x0, y0 = int(rng.integers(0, WIDTH - w)), int(rng.integers(0, HEIGHT - h))
                add_result(rng, results, image_id, category_id, blob(rng, (x0, y0, x0 + w, y0 + h)), (x0, y0, x0 + w, y0 + h), 0.0, 0.7)
    categories = [{"id": i, "name": n, "supercategory": "landmark"} for i, n in CLASSES.items()]
    os.makedirs(os.path.join(folder, "coco"), exist_ok=True)
    with open(os.path.join(folder, "coco", "ground_truth.json"), "w") as f:
        json.dump({"images": images, "categories": categories, "annotations": annotations}, f)
    with open(os.path.join(folder, "coco", "results.json"), "w") as f:
        json.dump(results, f)


def add_result(rng, results, image_id, category_id, m, box, low=0.0, high=1.0):
    if m.sum() == 0:
        return
    # Quarter-pixel boxes: exact in binary, so x + w is the same double everywhere.
    jitter = rng.integers(-2, 3, size=4) / 4
    x0, y0, x1, y1 = box
    bbox = [float(x0 + jitter[0]), float(y0 + jitter[1]), float(x1 - x0 + jitter[2]), float(y1 - y0 + jitter[3])]
    if rng.random() < 0.5:
        rle = mask_utils.encode(np.asfortranarray(m))
        segmentation = {"size": rle["size"], "counts": rle["counts"].decode()}
    else:
        segmentation = uncompressed_rle(m)
    # Two decimals: ties in score, within and across images.
    results.append({"image_id": image_id, "category_id": int(category_id), "bbox": bbox, "score": round(float(rng.uniform(low, high)), 2), "segmentation": segmentation})


def generate_sequence(rng, folder, name, frames=40):
    """Objects passing by with boxes in quarter pixels; the tracker misses some, switches ids, drifts and adds false tracks."""
    objects = []
    for gt_id in range(1, rng.integers(4, 8) + 1):
        start = int(rng.integers(1, frames - 5))
        objects.append((gt_id, start, int(rng.integers(start + 3, frames + 1)), rng.uniform(0, 500), rng.uniform(0, 300), rng.uniform(-6, 6), rng.uniform(20, 60), rng.uniform(60, 180)))
    gt_rows, tracker_rows = [], []
    next_track = 100
    track_of = {}
    for frame in range(1, frames + 1):
        for gt_id, start, end, x, y, vx, w, h in objects:
            if not start <= frame <= end:
                continue
            bx = round((x + vx * (frame - start)) * 4) / 4
            by = round(y * 4) / 4
            gt_rows.append(f"{frame},{gt_id},{bx},{by},{w:.2f},{h:.2f},1,1,1.0")
            if rng.random() < 0.15:
                continue
            if gt_id not in track_of or rng.random() < 0.05:
                track_of[gt_id] = next_track
                next_track += 1
            noise = rng.integers(-16, 17, size=4) / 4
            tracker_rows.append(f"{frame},{track_of[gt_id]},{bx + noise[0]},{by + noise[1]},{max(w + noise[2], 1):.2f},{max(h + noise[3], 1):.2f},{rng.random():.3f},-1,-1")
        if rng.random() < 0.3:
            tracker_rows.append(f"{frame},{next_track},{rng.integers(0, 500)},{rng.integers(0, 300)},40,120,0.3,-1,-1")
            next_track += 1
    seq = os.path.join(folder, "mot", name)
    os.makedirs(seq, exist_ok=True)
    with open(os.path.join(seq, "gt.txt"), "w") as f:
        f.write("\n".join(gt_rows) + "\n")
    with open(os.path.join(seq, "tracker.txt"), "w") as f:
        f.write("\n".join(tracker_rows) + "\n")


# ---------------------------------------------------------------- reference numbers


def coco_metrics(folder):
    out = {}
    with contextlib.redirect_stdout(io.StringIO()):
        gt = COCO(os.path.join(folder, "coco", "ground_truth.json"))
        dt = gt.loadRes(os.path.join(folder, "coco", "results.json"))
        for iou_type in ["segm", "bbox"]:
            e = COCOeval(gt, dt, iou_type)
            e.evaluate()
            e.accumulate()
            e.summarize()
            # precision[T, R, K, A, M]: area 'all' and maxDets 100 are the first and last.
            p = e.eval["precision"][:, :, :, 0, -1]
            per = {}
            for k, cat in enumerate(e.params.catIds):
                has = bool((p[:, :, k] > -1).any())
                per[CLASSES[cat]] = {"ap50": float(np.mean(p[0, :, k])) if has else None, "ap": float(np.mean(p[:, :, k])) if has else None}
            per["all"] = {"ap50": none_if_negative(e.stats[1]), "ap": none_if_negative(e.stats[0])}
            out[iou_type] = per
    return out


def none_if_negative(v):
    return None if v == -1 else float(v)


def hota_metrics(folder):
    """TrackEval's own MOTChallenge reader and preprocessing on a copy laid out as it expects."""
    mot = os.path.join(folder, "mot")
    names = sorted(os.listdir(mot))
    metric = trackeval.metrics.HOTA()
    sequences, per_class = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        gt_root, tr_root = os.path.join(tmp, "gt"), os.path.join(tmp, "trackers")
        os.makedirs(os.path.join(tr_root, "vinept", "data"))
        for name in names:
            rows = [open(os.path.join(mot, name, f)).read().split("\n") for f in ["gt.txt", "tracker.txt"]]
            length = max([int(r.split(",")[0]) for rs in rows for r in rs if r.strip()] + [1])
            os.makedirs(os.path.join(gt_root, name, "gt"))
            shutil.copy(os.path.join(mot, name, "gt.txt"), os.path.join(gt_root, name, "gt", "gt.txt"))
            with open(os.path.join(gt_root, name, "seqinfo.ini"), "w") as f:
                f.write(f"[Sequence]\nname={name}\nseqLength={length}\n")
            shutil.copy(os.path.join(mot, name, "tracker.txt"), os.path.join(tr_root, "vinept", "data", name + ".txt"))
        seqmap = os.path.join(tmp, "seqmap.txt")
        with open(seqmap, "w") as f:
            f.write("name\n" + "\n".join(names) + "\n")
        config = trackeval.datasets.MotChallenge2DBox.get_default_dataset_config()
        config.update({"GT_FOLDER": gt_root, "TRACKERS_FOLDER": tr_root, "SEQMAP_FILE": seqmap, "SKIP_SPLIT_FOL": True, "TRACKERS_TO_EVAL": ["vinept"], "PRINT_CONFIG": False})
        dataset = trackeval.datasets.MotChallenge2DBox(config)
        for name in names:
            data = dataset.get_preprocessed_seq_data(dataset.get_raw_seq_data("vinept", name), "pedestrian")
            res = metric.eval_sequence(data)
            sequences[name] = scores(res)
            per_class.setdefault(name.rsplit("_", 1)[1], {})[name] = res
    overall = {cls: scores(metric.combine_sequences(res)) for cls, res in per_class.items()}
    return {"sequences": sequences, "overall": overall}


def scores(res):
    return {s: float(np.mean(res[s])) for s in SCORES}


def reference(folder):
    return {"detection": coco_metrics(folder), "tracking": hota_metrics(folder)}


def largest_difference(a, b, where=""):
    if isinstance(a, dict):
        if set(a) != set(b):
            raise SystemExit(f"{where or 'top'}: keys {sorted(a)} against {sorted(b)}")
        return max([largest_difference(a[k], b[k], f"{where}.{k}") for k in a] + [(0.0, where)])
    if a is None or b is None:
        return (0.0, where) if a is None and b is None else (float("inf"), where)
    return (abs(a - b), where)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder")
    parser.add_argument("--check", action="store_true", help="compare FOLDER/metrics.json with the reference tools")
    parser.add_argument("--hota", action="store_true", help="print TrackEval's HOTA of FOLDER/mot as JSON")
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    if args.hota:
        print(json.dumps(hota_metrics(args.folder)))
        return
    if args.check:
        with open(os.path.join(args.folder, "metrics.json")) as f:
            ours = json.load(f)
        diff, where = largest_difference(reference(args.folder), ours)
        print(f"largest difference {diff:.3g} at {where}")
        sys.exit(0 if diff <= 1e-6 else 1)
    rng = np.random.default_rng(args.seed)
    generate_coco(rng, args.folder)
    for name in ["north_trunk", "north_pole", "south_trunk", "south_pole"]:
        generate_sequence(rng, args.folder, name)
    with open(os.path.join(args.folder, "reference.json"), "w") as f:
        json.dump(reference(args.folder), f, indent=1)
    print(json.dumps(json.load(open(os.path.join(args.folder, "reference.json")))["detection"]["segm"]["all"]))


if __name__ == "__main__":
    main()
