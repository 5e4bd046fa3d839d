"""Trains, exports and measures vinept's default detector (called by scripts/train_detector).

Train YOLOv8n-seg from its architecture file on the simulator's dataset (resuming an interrupted
run from last.pt), export the best weights to ONNX, then measure box and mask mAP50 per class on
each season's test split and write the model card. With --interim, the last checkpoint as it
stands, without training (the card says how far the training had got).
"""
import argparse
import csv
import datetime
import hashlib
import json
import os
import shutil
import subprocess
from pathlib import Path

import cv2
import numpy as np

import ultralytics
import ultralytics.utils.torch_utils as torch_utils
from ultralytics import YOLO

# ultralytics trains on cpu_count() - 1 threads, one thread on a 2-core machine: use them all.
torch_utils.NUM_THREADS = os.cpu_count()

SEASONS = ["february", "march", "august", "september"]
HAND_WRITTEN = "<!-- Written by hand from here on: kept when scripts/train_detector writes the card again. -->"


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
        init = args.init
        if init and init.endswith(".onnx"):
            Path(args.runs).mkdir(parents=True, exist_ok=True)
            init = str(checkpoint_from_onnx(init, args.data, args.imgsz, Path(args.runs) / "init-from-onnx.pt"))
        YOLO(init or "yolov8n-seg.yaml").train(
            data=str(Path(args.data) / "data.yaml"), epochs=args.epochs, imgsz=args.imgsz, batch=args.batch,
            workers=2, device="cpu", pretrained=bool(args.init), plots=False, seed=0, deterministic=True,
            project=args.runs, name="vinept", exist_ok=True, patience=0,
        )
    return run / "weights" / "best.pt"


def rgb_chw(bgr):
    """A cv2 image as the model's input: RGB, channels first, float32 in [0, 1]."""
    return np.ascontiguousarray(bgr[..., ::-1].transpose(2, 0, 1), dtype=np.float32) / 255


def checkpoint_from_onnx(onnx_path, data, imgsz, out):
    """An ultralytics checkpoint with the weights of a YOLOv8n-seg ONNX export, so that a shipped
    model can be fine-tuned when its .pt is gone. The export folded each batch norm into its
    convolution (weights W, bias b); the norm is rebuilt as γ = √(σ² + ε), β = μ + b, with μ and σ²
    the statistics of W·x over training images: the model then equals the export exactly in eval
    mode, and training's batch statistics start where the export's running ones were."""
    import ast
    import onnx
    import onnxruntime
    import torch
    from onnx import numpy_helper
    from ultralytics.data.augment import LetterBox
    from ultralytics.nn.modules import Conv
    from ultralytics.nn.tasks import SegmentationModel

    graph = onnx.load(onnx_path)
    meta = {p.key: p.value for p in graph.metadata_props}
    if not {"names", "imgsz"} <= meta.keys():
        raise SystemExit(f"train_detector: {onnx_path} has no ultralytics metadata (names, imgsz): not an ultralytics export")
    names = ast.literal_eval(meta["names"])
    weights = {i.name: torch.from_numpy(numpy_helper.to_array(i).copy()) for i in graph.graph.initializer}
    model = SegmentationModel("yolov8n-seg.yaml", nc=len(names), verbose=False).eval()
    model.names = names
    normed = {name: m for name, m in model.named_modules() if isinstance(m, Conv) and hasattr(m, "bn")}

    def take(key, like):
        if key not in weights or weights[key].shape != like.shape:
            raise SystemExit(f"train_detector: {onnx_path} is not a yolov8n-seg export with {len(names)} classes: no {key} of shape {tuple(like.shape)}")
        return weights[key]

    with torch.no_grad():
        for name, m in normed.items():
            m.conv.weight.copy_(take(f"{name}.conv.weight", m.conv.weight))
            # Identity norm plus the folded bias: exactly the export while the statistics are taken.
            m.bn.running_mean.zero_()
            m.bn.running_var.fill_(1.0)
            m.bn.weight.fill_(np.sqrt(1.0 + m.bn.eps))
            m.bn.bias.copy_(take(f"{name}.conv.bias", m.bn.bias))
        for key, p in model.state_dict().items():
            if key.rsplit(".", 2)[0] not in normed and p.dtype.is_floating_point:
                p.copy_(take(key, p))

        stats = {name: [0.0, 0.0, 0] for name in normed}

        def record(s):
            def hook(_module, _input, z):
                s[0], s[1], s[2] = s[0] + z.sum((0, 2, 3)), s[1] + (z * z).sum((0, 2, 3)), s[2] + z[:, 0].numel()
            return hook

        hooks = [m.conv.register_forward_hook(record(stats[name])) for name, m in normed.items()]
        letterbox = LetterBox((imgsz, imgsz), auto=False)
        images = sorted((Path(data) / "images" / "train").glob("*.jpg"))[::16]
        for k in range(0, len(images), 8):
            model(torch.from_numpy(np.stack([rgb_chw(letterbox(image=cv2.imread(str(f)))) for f in images[k:k + 8]])))
        for h in hooks:
            h.remove()
        for name, m in normed.items():
            s, ss, n = stats[name]
            mean, var = s / n, (ss / n - (s / n) ** 2).clamp(min=0)
            m.bn.running_mean.copy_(mean)
            m.bn.running_var.copy_(var)
            m.bn.weight.copy_((var + m.bn.eps).sqrt())
            m.bn.bias.add_(mean)

        # The rebuilt model must give the export's outputs on a test image, at the export's input.
        h, w = (int(v) for v in ast.literal_eval(meta["imgsz"]))
        image = LetterBox((h, w), auto=False)(image=cv2.imread(str(sorted((Path(data) / "images" / "test").glob("*.jpg"))[0])))
        x = rgb_chw(image)[None]
        want = onnxruntime.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"]).run(None, {"images": x})
        preds = model(torch.from_numpy(x))
        got = [t.numpy() for t in preds[0]]  # eval mode: ((boxes·scores·coefficients, prototypes), raw)
        err = max(float(np.abs(g - e).max() / (np.abs(e).max() + 1e-9)) for g, e in zip(got, want))
        print(f"{onnx_path}: weights rebuilt, outputs equal the export's to {err:.1e} (relative)", flush=True)
        if err > 1e-4:
            raise SystemExit(f"train_detector: the model rebuilt from {onnx_path} differs from the export by {err:.1e}")
    torch.save({"model": model.half(), "ema": None, "updates": None, "optimizer": None, "epoch": -1, "train_args": {"task": "segment"},
                "date": datetime.datetime.now().isoformat(), "version": ultralytics.__version__}, out)
    return out


def test_sets(data, user):
    """What the model is measured on: each season's test split, one text file listing its images
    for ultralytics' val; for a user's data, its val split."""
    if user:
        images = sorted(p for p in (Path(data) / "images" / "val").iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png"))
        return {"val": (Path(data) / "data.yaml", images, Path(data) / "labels" / "val")}
    sets = {}
    for season in SEASONS:
        images = sorted((Path(data) / "images" / "test").glob(f"{season}_*.jpg"))
        if images:
            path = Path(data) / f"test_{season}.txt"
            path.write_text("\n".join(str(p) for p in images) + "\n")
            yaml = Path(data) / f"test_{season}.yaml"
            yaml.write_text(f"path: {Path(data).resolve()}\ntrain: images/train\nval: test_{season}.txt\nnames:\n  0: trunk\n  1: pole\n")
            sets[season] = (yaml, images, Path(data) / "labels" / "test")
    return sets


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


def measure(best, data, imgsz, vinept, user):
    """Box and mask AP50 per test set and class: ultralytics' val (masks compared at a quarter of
    the input's resolution), and COCO's at image resolution (vinept eval coco, as pycocotools)."""
    rows = []
    model = YOLO(str(best))
    for name_of_set, (yaml, images, labels) in test_sets(data, user).items():
        m = model.val(data=str(yaml), imgsz=imgsz, batch=8, device="cpu", plots=False, verbose=False, split="val")
        out = Path(data) / f"coco_{name_of_set}"
        out.mkdir(exist_ok=True)
        coco_files(model, images, labels, imgsz, out)
        coco = json.loads(subprocess.run([vinept, "eval", "coco", str(out / "results.json"), "--gt", str(out / "ground_truth.json"), "--json"],
                                         check=True, capture_output=True, text=True).stdout)
        for i, name in model.names.items():
            rows.append((name_of_set, len(images), name, m.box.class_result(i)[2], m.seg.class_result(i)[2], coco["bbox"]["per_class"][name]["ap50"], coco["segm"]["per_class"][name]["ap50"]))
    return rows


def main():
    p = argparse.ArgumentParser()
    for k in ["data", "runs", "onnx", "card", "vinept"]:
        p.add_argument(f"--{k}", required=True)
    for k, v in [("epochs", 40), ("imgsz", 480), ("batch", 16)]:
        p.add_argument(f"--{k}", type=int, default=v)
    p.add_argument("--init", help="weights to fine-tune (an ultralytics .pt, or a YOLOv8n-seg ONNX export) instead of training from the architecture file")
    p.add_argument("--interim", action="store_true")
    p.add_argument("--command", default="scripts/train_detector", help="the command line that made this model, for its card")
    p.add_argument("--user-data", help="the user's labelled images the dataset was made from (scripts/user_dataset.py)")
    args = p.parse_args()
    # Before the export may overwrite it: --init can be the very model this run replaces.
    init_sha = hashlib.sha256(Path(args.init).read_bytes()).hexdigest() if args.init else None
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
    rows = measure(best, args.data, args.imgsz, args.vinept, bool(args.user_data))
    with open(Path(args.runs) / "vinept" / "results.csv") as f:
        epochs = sum(1 for _ in csv.DictReader(f))
    stage = f"an interim checkpoint: the last of {epochs} of {args.epochs} epochs, training continuing" if args.interim else f"{epochs} epochs"
    if args.init and args.init.endswith(".onnx"):
        stage += f" fine-tuning the ONNX model `{Path(args.init).name}` of sha256 {init_sha[:8]}… (its weights taken back from the export, batch norms rebuilt)"
    elif args.init:
        stage += f" fine-tuning `{Path(args.init).parent.parent.parent.name}/{Path(args.init).name}`, an earlier training of this script"
    counts = {s: len(list((Path(args.data) / "images" / s).glob("*.*"))) for s in ["train", "val", "test"] if (Path(args.data) / "images" / s).is_dir()}
    if args.user_data:
        data = f"""- Data: the user's labelled images `{args.user_data}` (dataset `{Path(args.data).name}`):
  {counts['train']} train / {counts['val']} val images; measured on the val split."""
    else:
        every, share = Path(args.data).name.removeprefix('seasons-every').split('-')[:2]
        data = f"""- Data: the simulator's four seasonal training campaigns (`campaigns/training/{{february,march,august,september}}_train.toml`,
  layout seeds 56, 35, 42, 63, ideal sensors; no evaluation campaign uses these seeds),
  one camera frame in {every} exported with `vinept simulate --export-yolo --randomise {share.removeprefix('r')}`
  (that share of the images domain-randomised: scenery, colours, light, sky, camera mount and lens, image effects;
  dataset `{Path(args.data).name}`; labelled: ≥ 100 visible pixels and ≥ 50 % of the silhouette, its default rule):
  {counts['train']} train / {counts['val']} val / {counts['test']} test images (640 × 480), split by one-second blocks."""
    table = "\n".join(f"| {s} | {n} | {c} | {b:.3f} | {m:.3f} | {cb:.3f} | {cm:.3f} |" for s, n, c, b, m, cb, cm in rows)
    # What was written by hand below the marker (history, where the model fails) stays.
    kept = ""
    if Path(args.card).exists() and HAND_WRITTEN in Path(args.card).read_text():
        kept = Path(args.card).read_text().split(HAND_WRITTEN, 1)[1]
    Path(args.card).write_text(f"""# vinept-yolov8n-seg

vinept's default detector: YOLOv8n-seg (ultralytics `yolov8n-seg.yaml`, trained from scratch: no
pretrained weights{", then fine-tuned as below" if args.init else ""}) segmenting vine trunks (class 0) and support poles (class 1).

{data}
- Training: {stage}, at imgsz {args.imgsz}, batch {args.batch}, CPU, ultralytics defaults otherwise
  (mosaic, HSV and flip augmentation), seed 0; `{args.command}` reproduces it.
- Export: ONNX opset 17, input {h} × {args.imgsz} (the camera image letterboxed), outputs
  `output0` [1, 38, N] (box, 2 class scores, 32 mask coefficients) and `output1` [1, 32, {h // 4}, {args.imgsz // 4}] protos.
- Measured ({datetime.date.today()}), mAP50 on each test set, twice: by ultralytics'
  val (its masks compared at a quarter of the input's resolution) and by COCO's rules at image
  resolution (`vinept eval coco`, which agrees with pycocotools), on ultralytics' predictions with
  val's settings (conf 0.001, IoU 0.7, 300 detections):

| test set | images | class | box mAP50 (val) | mask mAP50 (val) | box mAP50 (COCO) | mask mAP50 (COCO) |
|---|---|---|---|---|---|---|
{table}

Synthetic images only: fine-tune on your own vineyard before trusting it in the field, and pass
your model with `--model`.

{HAND_WRITTEN}{kept}""")
    print(Path(args.card).read_text())


if __name__ == "__main__":
    main()
