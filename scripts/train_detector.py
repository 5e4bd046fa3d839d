"""Trains, exports and measures vinept's default detector (called by scripts/train_detector).

Train YOLOv8n-seg from its architecture file on the simulator's dataset (resuming an interrupted
run from last.pt), export the best weights to ONNX, then measure box and mask mAP50 per class on
each season's test split and write the model card. With --interim, the last checkpoint as it
stands, without training (the card says how far the training had got).
"""
import argparse
import csv
import datetime
import json
import os
import shutil
import subprocess
from pathlib import Path

import cv2
import numpy as np

import ultralytics.utils.torch_utils as torch_utils
from ultralytics import YOLO

# ultralytics trains on cpu_count() - 1 threads, one thread on a 2-core machine: use them all.
torch_utils.NUM_THREADS = os.cpu_count()

SEASONS = ["february", "march", "august", "september"]


def train(args):
    run = Path(args.runs) / "vinept"
    last = run / "weights" / "last.pt"
    done = 0
    if (run / "results.csv").exists():
        with open(run / "results.csv") as f:
            done = sum(1 for _ in csv.DictReader(f))
    if last.exists() and done < args.epochs:
        print(f"resuming {last} after {done} of {args.epochs} epochs", flush=True)
        YOLO(str(last)).train(resume=True)
    elif not last.exists():
        # From the architecture file (no pretrained weights exist here), or fine-tuning --init.
        YOLO(args.init or "yolov8n-seg.yaml").train(
            data=str(Path(args.data) / "data.yaml"), epochs=args.epochs, imgsz=args.imgsz, batch=args.batch,
            workers=2, device="cpu", pretrained=bool(args.init), plots=False, seed=0, deterministic=True,
            project=args.runs, name="vinept", exist_ok=True, patience=0,
        )
    return run / "weights" / "best.pt"


def season_lists(data):
    """One text file per season listing its test images, for per-season validation."""
    lists = {}
    for season in SEASONS:
        images = sorted(str(p) for p in (Path(data) / "images" / "test").glob(f"{season}_*.jpg"))
        if images:
            path = Path(data) / f"test_{season}.txt"
            path.write_text("\n".join(images) + "\n")
            yaml = Path(data) / f"test_{season}.yaml"
            yaml.write_text(f"path: {Path(data).resolve()}\ntrain: images/train\nval: test_{season}.txt\nnames:\n  0: trunk\n  1: pole\n")
            lists[season] = (yaml, len(images))
    return lists


def rle(mask):
    """Uncompressed COCO RLE of a boolean mask: column-major runs, starting with a run of 0."""
    flat = mask.T.reshape(-1).astype(np.int8)
    bounds = np.concatenate([[0], np.flatnonzero(np.diff(flat)) + 1, [flat.size]])
    counts = np.diff(bounds).tolist()
    return {"size": list(mask.shape), "counts": ([0] + counts) if flat[0] else counts}


def coco_files(model, images, labels, imgsz, out):
    """The test images' labels as COCO ground truth and ultralytics' predictions (val's conf,
    IoU and max_det; masks at image resolution) as COCO results, for `vinept eval coco`."""
    entries, annotations, results = [], [], []
    for k, image in enumerate(images):
        h, w = cv2.imread(str(image)).shape[:2]
        entries.append({"id": k, "file_name": image.name, "width": w, "height": h})
        for line in (labels / f"{image.stem}.txt").read_text().splitlines():
            cls, *xy = line.split()
            p = np.array(xy, dtype=float).reshape(-1, 2) * [w, h]
            (x0, y0), (x1, y1) = p.min(0), p.max(0)
            annotations.append({"id": len(annotations) + 1, "image_id": k, "category_id": int(cls) + 1, "iscrowd": 0,
                                "segmentation": [p.reshape(-1).tolist()], "bbox": [x0, y0, x1 - x0, y1 - y0], "area": (x1 - x0) * (y1 - y0)})
        r = model.predict(str(image), imgsz=imgsz, conf=0.001, iou=0.7, max_det=300, retina_masks=True, device="cpu", verbose=False)[0]
        if r.masks is not None:
            for b, c, score, m in zip(r.boxes.xyxy.numpy(), r.boxes.cls.numpy(), r.boxes.conf.numpy(), r.masks.data.numpy()):
                results.append({"image_id": k, "category_id": int(c) + 1, "score": float(score),
                                "bbox": [float(b[0]), float(b[1]), float(b[2] - b[0]), float(b[3] - b[1])], "segmentation": rle(m > 0.5)})
    categories = [{"id": 1, "name": "trunk"}, {"id": 2, "name": "pole"}]
    (out / "ground_truth.json").write_text(json.dumps({"images": entries, "annotations": annotations, "categories": categories}))
    (out / "results.json").write_text(json.dumps(results))


def measure(best, data, imgsz, vinept):
    """Box and mask AP50 per season and class: ultralytics' val (masks compared at a quarter of
    the input's resolution), and COCO's at image resolution (vinept eval coco, as pycocotools)."""
    rows = []
    model = YOLO(str(best))
    for season, (yaml, n) in season_lists(data).items():
        m = model.val(data=str(yaml), imgsz=imgsz, batch=8, device="cpu", plots=False, verbose=False, split="val")
        out = Path(data) / f"coco_{season}"
        out.mkdir(exist_ok=True)
        images = sorted((Path(data) / "images" / "test").glob(f"{season}_*.jpg"))
        coco_files(model, images, Path(data) / "labels" / "test", imgsz, out)
        coco = json.loads(subprocess.run([vinept, "eval", "coco", str(out / "results.json"), "--gt", str(out / "ground_truth.json"), "--json"],
                                         check=True, capture_output=True, text=True).stdout)
        for i, name in model.names.items():
            rows.append((season, n, name, m.box.class_result(i)[2], m.seg.class_result(i)[2], coco["bbox"]["per_class"][name]["ap50"], coco["segm"]["per_class"][name]["ap50"]))
    return rows


def main():
    p = argparse.ArgumentParser()
    for k in ["data", "runs", "onnx", "card", "vinept"]:
        p.add_argument(f"--{k}", required=True)
    for k, v in [("epochs", 40), ("imgsz", 480), ("batch", 16)]:
        p.add_argument(f"--{k}", type=int, default=v)
    p.add_argument("--init", help="weights to fine-tune instead of training from the architecture file")
    p.add_argument("--interim", action="store_true")
    args = p.parse_args()
    if args.interim:
        # A copy: the running training rewrites last.pt at each epoch's end.
        best = Path(args.runs) / "vinept" / "weights" / "interim.pt"
        shutil.copyfile(Path(args.runs) / "vinept" / "weights" / "last.pt", best)
    else:
        best = train(args)
    # Export at the camera's aspect: 640 × 480 letterboxed to the training scale.
    h = (args.imgsz * 3 // 4 + 31) // 32 * 32
    exported = YOLO(str(best)).export(format="onnx", imgsz=[h, args.imgsz], simplify=True, opset=17, device="cpu")
    Path(args.onnx).parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(exported, args.onnx)
    rows = measure(best, args.data, args.imgsz, args.vinept)
    with open(Path(args.runs) / "vinept" / "results.csv") as f:
        epochs = sum(1 for _ in csv.DictReader(f))
    stage = f"an interim checkpoint: the last of {epochs} of {args.epochs} epochs, training continuing" if args.interim else f"{epochs} epochs"
    if args.init:
        stage += f" fine-tuning `{Path(args.init).parent.parent.parent.name}/{Path(args.init).name}`, an earlier training of this script"
    counts = {s: len(list((Path(args.data) / "images" / s).glob("*.jpg"))) for s in ["train", "val", "test"]}
    table = "\n".join(f"| {s} | {n} | {c} | {b:.3f} | {m:.3f} | {cb:.3f} | {cm:.3f} |" for s, n, c, b, m, cb, cm in rows)
    Path(args.card).write_text(f"""# vinept-yolov8n-seg

vinept's default detector: YOLOv8n-seg (ultralytics `yolov8n-seg.yaml`, trained from scratch: no
pretrained weights) segmenting vine trunks (class 0) and support poles (class 1).

- Data: the simulator's four seasonal campaigns (`campaigns/{{february,march,august,september}}.toml`),
  one camera frame in {Path(args.data).name.removeprefix('seasons-every').split('-')[0]} exported with `vinept simulate --export-yolo`
  (dataset `{Path(args.data).name}`; labelled: ≥ 100 visible pixels and ≥ 50 % of the silhouette, its default rule):
  {counts['train']} train / {counts['val']} val / {counts['test']} test images (640 × 480), split by one-second blocks.
- Training: {stage}, at imgsz {args.imgsz}, batch {args.batch}, CPU, ultralytics defaults otherwise
  (mosaic, HSV and flip augmentation), seed 0; `scripts/train_detector` reproduces it.
- Export: ONNX opset 17, input {h} × {args.imgsz} (the camera image letterboxed), outputs
  `output0` [1, 38, N] (box, 2 class scores, 32 mask coefficients) and `output1` [1, 32, {h // 4}, {args.imgsz // 4}] protos.
- Measured ({datetime.date.today()}), mAP50 on each season's test split, twice: by ultralytics'
  val (its masks compared at a quarter of the input's resolution) and by COCO's rules at image
  resolution (`vinept eval coco`, which agrees with pycocotools), on ultralytics' predictions with
  val's settings (conf 0.001, IoU 0.7, 300 detections):

| season | test images | class | box mAP50 (val) | mask mAP50 (val) | box mAP50 (COCO) | mask mAP50 (COCO) |
|---|---|---|---|---|---|---|
{table}

Synthetic images only: fine-tune on your own vineyard before trusting it in the field, and pass
your model with `--model`.
""")
    print(Path(args.card).read_text())


if __name__ == "__main__":
    main()
