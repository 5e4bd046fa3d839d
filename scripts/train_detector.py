"""Trains, exports and measures vinept's default detector (called by scripts/train_detector).

Train YOLOv8n-seg from its architecture file on the simulator's dataset (resuming an interrupted
run from last.pt), export the best weights to ONNX, then measure box and mask mAP50 per class on
each season's test split and write the model card. With --interim, the last checkpoint as it
stands, without training (the card says how far the training had got).
"""
import argparse
import csv
import datetime
import shutil
from pathlib import Path

import os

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


def measure(best, data, imgsz):
    rows = []
    model = YOLO(str(best))
    for season, (yaml, n) in season_lists(data).items():
        m = model.val(data=str(yaml), imgsz=imgsz, batch=8, device="cpu", plots=False, verbose=False, split="val")
        for i, name in model.names.items():
            rows.append((season, n, name, m.box.class_result(i)[2], m.seg.class_result(i)[2]))
    return rows


def main():
    p = argparse.ArgumentParser()
    for k in ["data", "runs", "onnx", "card"]:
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
    rows = measure(best, args.data, args.imgsz)
    with open(Path(args.runs) / "vinept" / "results.csv") as f:
        epochs = sum(1 for _ in csv.DictReader(f))
    stage = f"an interim checkpoint: the last of {epochs} of {args.epochs} epochs, training continuing" if args.interim else f"{epochs} epochs"
    if args.init:
        stage += f" fine-tuning `{Path(args.init).parent.parent.parent.name}/{Path(args.init).name}`, an earlier training of this script"
    counts = {s: len(list((Path(args.data) / "images" / s).glob("*.jpg"))) for s in ["train", "val", "test"]}
    table = "\n".join(f"| {s} | {n} | {c} | {b:.3f} | {m:.3f} |" for s, n, c, b, m in rows)
    Path(args.card).write_text(f"""# vinept-yolov8n-seg

vinept's default detector: YOLOv8n-seg (ultralytics `yolov8n-seg.yaml`, trained from scratch: no
pretrained weights) segmenting vine trunks (class 0) and support poles (class 1).

- Data: the simulator's four seasonal campaigns (`campaigns/{{february,march,august,september}}.toml`),
  one camera frame in {Path(args.data).name.removeprefix('seasons-every').split('-')[0]} exported with `vinept simulate --export-yolo`
  (dataset `{Path(args.data).name}`; labelled: ≥ 100 visible pixels and ≥ 30 % of the silhouette, its default rule):
  {counts['train']} train / {counts['val']} val / {counts['test']} test images (640 × 480), split by one-second blocks.
- Training: {stage}, at imgsz {args.imgsz}, batch {args.batch}, CPU, ultralytics defaults otherwise
  (mosaic, HSV and flip augmentation), seed 0; `scripts/train_detector` reproduces it.
- Export: ONNX opset 17, input {h} × {args.imgsz} (the camera image letterboxed), outputs
  `output0` [1, 38, N] (box, 2 class scores, 32 mask coefficients) and `output1` [1, 32, {h // 4}, {args.imgsz // 4}] protos.
- Measured ({datetime.date.today()}), mAP50 on each season's test split:

| season | test images | class | box mAP50 | mask mAP50 |
|---|---|---|---|---|
{table}

Synthetic images only: fine-tune on your own vineyard before trusting it in the field, and pass
your model with `--model`.
""")
    print(Path(args.card).read_text())


if __name__ == "__main__":
    main()
