#!/usr/bin/env python3
"""ONNX Runtime's options for the segmentation model, measured (issue 22): inference time per
frame at each graph optimisation level and intra-op thread count, and INT8 exports made with
onnxruntime's own quantisation tools, each timed the same way: static QDQ with per-channel
weights calibrated on training frames, of every operator or of the convolutions only, and
dynamic (weights only). Quantising every operator also quantises the output that concatenates
box coordinates (hundreds of pixels) with class scores (0 to 1) under one scale, which rounds
the scores away; the convolutions alone hold nearly all the arithmetic. Accuracy is not judged here:
score each exported model with `vinept eval perception --model MODEL.onnx` on a held-out
campaign, beside the FP32 model.

    python3 -m venv ~/.cache/vinept/onnx-venv
    ~/.cache/vinept/onnx-venv/bin/pip install --require-hashes -r scripts/onnx-requirements.txt
    vinept simulate TRAINING.toml --export-yolo CALIB --every 15 --no-recording
    ~/.cache/vinept/onnx-venv/bin/python scripts/onnx_runtime_options.py \\
        --model models/vinept-yolov8n-seg.onnx --calibration CALIB/images --out OUT

The calibration images come from a training campaign (never from a scored one). The same
frames, letterboxed (PIL's bilinear resize, close to vinept's; grey 114 padding), are the
timing input. Writes
OUT/model_int8_static.onnx, OUT/model_int8_conv.onnx, OUT/model_int8_dynamic.onnx and
OUT/timings.md. The wheel's
onnxruntime is the build whose libonnxruntime.so scripts/setup installs, so its timings are
vinept's. Run it on an otherwise idle machine.
"""

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_dynamic, quantize_static
from onnxruntime.quantization.shape_inference import quant_pre_process
from PIL import Image


def letterbox(path, height, width):
    """The model input of one image: resized into (height, width) keeping its aspect, centred on grey 114."""
    image = Image.open(path).convert("RGB")
    gain = min(height / image.height, width / image.width)
    size = (max(1, round(image.width * gain)), max(1, round(image.height * gain)))
    canvas = Image.new("RGB", (width, height), (114, 114, 114))
    canvas.paste(image.resize(size, Image.BILINEAR), ((width - size[0]) // 2, (height - size[1]) // 2))
    return (np.asarray(canvas, dtype=np.float32) / 255.0).transpose(2, 0, 1)[None]


class Frames(CalibrationDataReader):
    """The calibration frames, one at a time, as quantize_static reads them."""

    def __init__(self, name, inputs):
        self.items = iter([{name: x} for x in inputs])

    def get_next(self):
        return next(self.items, None)


def session(model, level, threads):
    options = ort.SessionOptions()
    options.graph_optimization_level = level
    options.intra_op_num_threads = threads
    return ort.InferenceSession(str(model), options, providers=["CPUExecutionProvider"])


def time_per_frame(model, inputs, level, threads, repeats):
    """Median and p90 wall time (ms) of one inference over `inputs`, after two warm-up runs."""
    s = session(model, level, threads)
    name = s.get_inputs()[0].name
    for x in inputs[:2]:
        s.run(None, {name: x})
    times = []
    for k in range(repeats):
        x = inputs[k % len(inputs)]
        t = time.perf_counter()
        s.run(None, {name: x})
        times.append((time.perf_counter() - t) * 1e3)
    times.sort()
    return statistics.median(times), times[int(0.9 * (len(times) - 1))]


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", type=Path, required=True)
    parser.add_argument("--calibration", type=Path, required=True, help="a folder of training images (PNG or JPEG)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--repeats", type=int, default=40, help="timed inferences per setting")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    probe = ort.InferenceSession(str(args.model), providers=["CPUExecutionProvider"])
    name, shape = probe.get_inputs()[0].name, probe.get_inputs()[0].shape
    height, width = shape[2], shape[3]
    images = sorted(p for p in args.calibration.rglob("*") if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
    if not images:
        raise SystemExit(f"no images under {args.calibration}")
    inputs = [letterbox(p, height, width) for p in images]
    print(f"{len(inputs)} frames from {args.calibration}, input {height} × {width}")

    prepared = args.out / "model_prepared.onnx"
    quant_pre_process(str(args.model), str(prepared), skip_symbolic_shape=True)
    static = args.out / "model_int8_static.onnx"
    quantize_static(str(prepared), str(static), Frames(name, inputs), quant_format=QuantFormat.QDQ, per_channel=True,
                    activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8)
    conv = args.out / "model_int8_conv.onnx"
    quantize_static(str(prepared), str(conv), Frames(name, inputs), quant_format=QuantFormat.QDQ, per_channel=True,
                    activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8, op_types_to_quantize=["Conv"])
    dynamic = args.out / "model_int8_dynamic.onnx"
    quantize_dynamic(str(prepared), str(dynamic), weight_type=QuantType.QUInt8)

    levels = [("disabled", ort.GraphOptimizationLevel.ORT_DISABLE_ALL), ("basic", ort.GraphOptimizationLevel.ORT_ENABLE_BASIC),
              ("extended", ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED), ("all", ort.GraphOptimizationLevel.ORT_ENABLE_ALL)]
    rows = ["| model | graph optimisation | intra-op threads | median ms / frame | p90 ms |", "|---|---|---:|---:|---:|"]
    runs = [(args.model, "FP32", label, level, threads) for label, level in levels for threads in (1, 2)]
    runs += [(m, tag, "all", ort.GraphOptimizationLevel.ORT_ENABLE_ALL, threads) for m, tag in ((static, "INT8 static QDQ, every operator"), (conv, "INT8 static QDQ, convolutions"), (dynamic, "INT8 dynamic")) for threads in (1, 2)]
    for model, tag, label, level, threads in runs:
        median, p90 = time_per_frame(model, inputs, level, threads, args.repeats)
        rows.append(f"| {tag} | {label} | {threads} | {median:.1f} | {p90:.1f} |")
        print(rows[-1], flush=True)
    (args.out / "timings.md").write_text("\n".join(rows) + "\n")


if __name__ == "__main__":
    main()
