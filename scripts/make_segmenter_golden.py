#!/usr/bin/env python3
"""Writes what ultralytics itself predicts with a YOLOv8-seg ONNX model on a few images, so that
tests/library/segmenter_agreement.rs can check vinept's decoding (src/perception/segmenter.rs: letterbox,
confidence filter, NMS, masks) against the reference implementation on the very same model file
and onnxruntime version.

    YOLO_OFFLINE=1 YOLO_CONFIG_DIR=~/.cache/vinept/ultralytics ~/.cache/vinept/train-venv/bin/python \
        scripts/make_segmenter_golden.py [--model models/vinept-yolov8n-seg.onnx] \
        [--images DIR] [--scale 0.5] [--per-season 1] [--out tests/fixtures/segmenter]

Images are picked from the test split of the dataset `scripts/train_detector` exports (one per
season by default) and stored as PNG: JPEG decoders differ by a few grey levels (cv2's
libjpeg-turbo and the `image` crate's zune-jpeg disagree on ≈ 1 % of the bytes of our frames, by
≤ 3), PNG pixels are the same everywhere. `--scale 0.5` stores them at 320 × 240 to keep the
fixture small; the letterbox then scales them up by 1.5, which exercises the mapping back to the
image as much as the full size does. For the full cross-check, write all test images at scale 1
to a scratch folder and point VINEPT_SEGMENTER_GOLDEN at its golden.json.

Recorded per image, for ultralytics' default predict (conf 0.25, IoU 0.7, retina_masks off): each
detection's class, confidence, box in image pixels and its mask in image pixels as ultralytics
maps it there (ops.scale_masks, bilinear, > 0.5), run-length coded row-major (alternating runs
of 0 and 1, starting with 0). The model's sha256 is stored, so a stale golden is recognised.
"""
import argparse
import hashlib
import json
import os
from pathlib import Path

os.environ.setdefault("YOLO_OFFLINE", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from ultralytics import YOLO  # noqa: E402
from ultralytics.utils import ops  # noqa: E402

CONF, IOU = 0.25, 0.7


def run_lengths(mask):
    flat = mask.reshape(-1).astype(np.uint8)
    changes = np.flatnonzero(np.diff(np.concatenate([[0], flat, [1 - flat[-1]]])))
    return np.diff(np.concatenate([[0], changes])).tolist()


def main():
    root = Path(__file__).resolve().parent.parent
    cache = Path(os.environ.get("VINEPT_CACHE", Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "vinept"))
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default=str(root / "models/vinept-yolov8n-seg.onnx"))
    # The newest dataset scripts/train_detector exported (its images do not depend on the labelling).
    datasets = sorted((cache / "datasets").glob("seasons-every40*/images/test"), key=lambda p: p.stat().st_mtime)
    ap.add_argument("--images", default=str(datasets[-1]) if datasets else None, required=not datasets)
    ap.add_argument("--scale", type=float, default=0.5)
    ap.add_argument("--per-season", type=int, default=1, help="images per season (0: all)")
    ap.add_argument("--out", default=str(root / "tests/fixtures/segmenter"))
    args = ap.parse_args()

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    by_season = {}
    for f in sorted(Path(args.images).glob("*.jpg")):
        by_season.setdefault(f.stem.rsplit("_", 1)[0], []).append(f)
    # The middle images of each season's test split: past the traverse's start, inside a row.
    picked = []
    for files in by_season.values():
        n = len(files) if args.per_season == 0 else args.per_season
        start = max(0, (len(files) - n) // 2)
        picked += files[start:start + n]

    model = YOLO(args.model, task="segment")
    golden = {
        "model_sha256": hashlib.sha256(Path(args.model).read_bytes()).hexdigest(),
        "model": Path(args.model).name,
        "confidence": CONF,
        "iou": IOU,
        "images": [],
    }
    for f in picked:
        image = cv2.imread(str(f))
        if args.scale != 1.0:
            image = cv2.resize(image, None, fx=args.scale, fy=args.scale, interpolation=cv2.INTER_AREA)
        png = out / f"{f.stem}.png"
        cv2.imwrite(str(png), image)
        image = cv2.imread(str(png))  # what the test reads, exactly
        result = model.predict(image, conf=CONF, iou=IOU, device="cpu", verbose=False)[0]
        h, w = image.shape[:2]
        detections = []
        if result.masks is not None:
            masks = ops.scale_masks(result.masks.data[None].float(), (h, w))[0] > 0.5
            for box, cls, conf, mask in zip(result.boxes.xyxy.tolist(), result.boxes.cls.tolist(), result.boxes.conf.tolist(), masks.numpy()):
                detections.append({"class": int(cls), "confidence": conf, "bbox": box, "mask_runs": run_lengths(mask)})
        golden["images"].append({"file": png.name, "width": w, "height": h, "detections": detections})
        print(f"{png.name}: {w}×{h}, {len(detections)} detections")
    (out / "golden.json").write_text(json.dumps(golden, indent=None, separators=(",", ":")) + "\n")
    print(f"wrote {out / 'golden.json'}")


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
