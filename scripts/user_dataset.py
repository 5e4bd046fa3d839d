"""A user's labelled vineyard images as the YOLO-seg dataset scripts/train_detector fine-tunes on.

    python scripts/user_dataset.py SRC DST

SRC is either
- an ultralytics YOLO-seg dataset: a folder with data.yaml whose names are trunk and pole (in
  that order: vinept's classes 0 and 1) and images/ + labels/ with train and val splits; or
- COCO instance annotations: a JSON file (polygon segmentations) with its images in the same
  folder or in an images/ folder beside it; categories named trunk and pole (or post).
  Every tenth image (by file name) goes to val, the rest to train.

DST becomes a YOLO-seg dataset (links to the images, labels written) with data.yaml. Nothing
in SRC is changed. Exits with a message naming the file and what is wrong when SRC is neither.
"""
import json
import sys
from pathlib import Path

CLASSES = {"trunk": 0, "pole": 1, "post": 1}


def fail(message):
    raise SystemExit(f"user_dataset: {message}")


def from_yolo(src, dst):
    names = None
    text = (src / "data.yaml").read_text()
    # data.yaml's names as a list or a mapping; without PyYAML here, read the two simple forms.
    lines = [l.strip() for l in text.splitlines()]
    if any(l.startswith("names:") and "[" in l for l in lines):
        inside = next(l for l in lines if l.startswith("names:")).split("[", 1)[1].split("]")[0]
        names = [n.strip().strip("'\"") for n in inside.split(",")]
    else:
        start = lines.index("names:") if "names:" in lines else fail(f"{src / 'data.yaml'}: no names")
        names = []
        for l in lines[start + 1:]:
            if ":" not in l:
                break
            names.append(l.split(":", 1)[1].strip().strip("'\""))
    if [CLASSES.get(n.lower()) for n in names] != [0, 1]:
        fail(f"{src / 'data.yaml'}: names {names}; vinept's classes are trunk (0) and pole (1), in that order")
    for split in ["train", "val"]:
        if not (src / "images" / split).is_dir():
            fail(f"{src}: no images/{split}")
    dst.mkdir(parents=True, exist_ok=True)
    for kind in ["images", "labels"]:
        link = dst / kind
        if not link.exists():
            link.symlink_to((src / kind).resolve())
    return len(list((src / "images" / "train").iterdir())), len(list((src / "images" / "val").iterdir()))


def from_coco(src, dst):
    try:
        coco = json.loads(src.read_text())
    except (OSError, json.JSONDecodeError) as e:
        fail(f"{src}: not a COCO JSON file: {e}")
    categories = {}
    for c in coco.get("categories", []):
        if c["name"].lower() in CLASSES:
            categories[c["id"]] = CLASSES[c["name"].lower()]
    if set(categories.values()) != {0, 1}:
        fail(f"{src}: categories {[c['name'] for c in coco.get('categories', [])]}; need trunk and pole (or post)")
    folder = src.parent / "images" if (src.parent / "images").is_dir() else src.parent
    labels = {img["id"]: [] for img in coco["images"]}
    for a in coco.get("annotations", []):
        if a["category_id"] not in categories or a.get("iscrowd", 0):
            continue
        if not isinstance(a["segmentation"], list):
            fail(f"{src}: annotation {a['id']} is an RLE mask; give polygons")
        labels[a["image_id"]].extend((categories[a["category_id"]], poly) for poly in a["segmentation"] if len(poly) >= 6)
    counts = {"train": 0, "val": 0}
    for k, img in enumerate(sorted(coco["images"], key=lambda i: i["file_name"])):
        split = "val" if k % 10 == 9 else "train"
        image = folder / img["file_name"]
        if not image.is_file():
            fail(f"{src}: image {img['file_name']} not found in {folder}")
        w, h = img["width"], img["height"]
        for kind in ["images", "labels"]:
            (dst / kind / split).mkdir(parents=True, exist_ok=True)
        name = Path(img["file_name"]).name
        link = dst / "images" / split / name
        if not link.exists():
            link.symlink_to(image.resolve())
        rows = [f"{c} " + " ".join(f"{min(max(v / (w if i % 2 == 0 else h), 0), 1):.6f}" for i, v in enumerate(p)) for c, p in labels[img["id"]]]
        (dst / "labels" / split / (Path(name).stem + ".txt")).write_text("".join(r + "\n" for r in rows))
        counts[split] += 1
    return counts["train"], counts["val"]


def main():
    if len(sys.argv) != 3:
        fail("usage: user_dataset.py SRC DST")
    src, dst = Path(sys.argv[1]), Path(sys.argv[2])
    if src.is_dir() and (src / "data.yaml").is_file():
        train, val = from_yolo(src, dst)
    elif src.is_file() and src.suffix == ".json":
        train, val = from_coco(src, dst)
    else:
        fail(f"{src}: neither a YOLO-seg folder with data.yaml nor a COCO .json file")
    if train == 0 or val == 0:
        fail(f"{src}: {train} train and {val} val images; both splits need images")
    (dst / "data.yaml").write_text(f"path: {dst.resolve()}\ntrain: images/train\nval: images/val\nnames:\n  0: trunk\n  1: pole\n")
    print(f"{dst}: {train} train, {val} val images", flush=True)


if __name__ == "__main__":
    main()
