#!/usr/bin/env python3
"""How well a YOLOv8-seg mask can match each label at image resolution, given its prototype grid.

A YOLOv8-seg mask is built on a grid of a quarter of the model's input (120 × 160 cells for a
480 × 640 input, 96 × 120 for 384 × 480) and upsampled to the image. A landmark narrower than a
cell or two (a distant pole: 2–4 px) cannot be drawn on it. This script takes every label of a
dataset split that `vinept simulate --export-yolo` wrote and makes the best mask the grid holds:
the label's share of each cell, upsampled bilinearly to the image as the decoder does, > 0.5.
It then prints, per season and class, the share of labels that this mask matches at IoU ≥ 0.5.

A model's mask AP50 scored at image resolution (COCO's rules, `vinept eval coco`) can hardly rise
above that share, since AP50 is at most the recall at IoU 0.5. ultralytics' val compares masks on
the grid itself and does not meet this ceiling.

    python3 scripts/mask_ceiling.py DATASET [--split test] [--input 384x480 480x640]
"""
import argparse
from pathlib import Path

import cv2
import numpy as np


def ceiling(labels, image_hw, input_hw):
    """Per (season, class): the labels' IoU with their best mask on the input's prototype grid."""
    h, w = image_hw
    # The letterbox scales the image into the input; the grid over the image is a quarter of that.
    gain = min(input_hw[0] / h, input_hw[1] / w)
    grid = (round(w * gain / 4), round(h * gain / 4))  # cv2 sizes are (width, height)
    ious = {}
    for path in sorted(Path(labels).glob("*.txt")):
        season = path.stem.split("_")[0]
        for line in path.read_text().splitlines():
            cls, *xy = line.split()
            mask = np.zeros((h, w), np.uint8)
            # Sub-pixel polygon vertices (3 fractional bits), as the label stores them.
            cv2.fillPoly(mask, [np.round(np.array(xy, float).reshape(-1, 2) * [w, h] * 8).astype(np.int32)], 1, shift=3)
            share = cv2.resize(mask.astype(np.float32), grid, interpolation=cv2.INTER_AREA)
            best = cv2.resize(share, (w, h), interpolation=cv2.INTER_LINEAR) > 0.5
            truth = mask > 0
            ious.setdefault((season, int(cls)), []).append((best & truth).sum() / max((best | truth).sum(), 1))
    return ious


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dataset")
    p.add_argument("--split", default="test")
    p.add_argument("--input", nargs="+", default=["384x480", "480x640"], help="model inputs, HxW")
    p.add_argument("--image", default="480x640", help="camera image, HxW")
    args = p.parse_args()
    names = {0: "trunk", 1: "pole"}
    image_hw = tuple(int(v) for v in args.image.split("x"))
    print("| input | season | class | labels | IoU ≥ 0.5 | median IoU |")
    print("|---|---|---|---:|---:|---:|")
    for spec in args.input:
        input_hw = tuple(int(v) for v in spec.split("x"))
        for (season, cls), v in sorted(ceiling(Path(args.dataset) / "labels" / args.split, image_hw, input_hw).items()):
            v = np.array(v)
            print(f"| {spec} | {season} | {names.get(cls, cls)} | {len(v)} | {(v >= 0.5).mean():.3f} | {np.median(v):.2f} |")


if __name__ == "__main__":
    main()
