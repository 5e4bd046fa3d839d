#!/usr/bin/env python3
"""Writes tests/fixtures/tiny_seg.onnx with the `onnx` package: a stand-in for an ultralytics
YOLOv8-seg export, small enough to commit, whose outputs are constants worked out by hand, so the
Rust tests can check vinept's decoding against them.

The model takes images [1, 3, 64, 64] and returns
  output0 [1, 4 + 2 + 1, 4]: four anchors (cx, cy, w, h, trunk score, pole score, 1 coefficient);
  output1 [1, 1, 16, 16]: one prototype, +1 in its left half and −1 in its right half;
with ultralytics' metadata (task, names, imgsz, stride). The anchors:
  0. trunk 0.90, box x 16–24, y 24–40 (input pixels): inside the prototype's left half, kept;
  1. trunk 0.85, the same box moved 1 px right: IoU 0.78 with anchor 0, suppressed at θ_IoU 0.7;
  2. pole 0.95 over the same box as anchor 0: another class, kept;
  3. pole 0.88, box x 40–56, y 8–56: in the right half, where the prototype is negative:
     an empty mask, dropped.
Run with the fixtures venv (scripts/fixtures-requirements.txt).
"""
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OUT = Path(__file__).resolve().parent.parent / "tests" / "fixtures" / "tiny_seg.onnx"

anchors = [
    # cx, cy, w, h, trunk, pole, coefficient
    (20.0, 32.0, 8.0, 16.0, 0.90, 0.01, 1.0),
    (21.0, 32.0, 8.0, 16.0, 0.85, 0.02, 1.0),
    (20.0, 32.0, 8.0, 16.0, 0.03, 0.95, 1.0),
    (48.0, 32.0, 16.0, 48.0, 0.01, 0.88, 1.0),
]
boxes = np.array(anchors, dtype=np.float32).T[None]  # [1, 7, 4], channel-major like ultralytics
protos = np.ones((1, 1, 16, 16), dtype=np.float32)
protos[..., 8:] = -1.0

images = helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 64, 64])
out0 = helper.make_tensor_value_info("output0", TensorProto.FLOAT, list(boxes.shape))
out1 = helper.make_tensor_value_info("output1", TensorProto.FLOAT, list(protos.shape))
# Outputs = constants + 0 × mean(image), so that the graph really consumes its input.
nodes = [
    helper.make_node("ReduceMean", ["images"], ["mean"], keepdims=1),
    helper.make_node("Mul", ["mean", "zero"], ["nothing"]),
    helper.make_node("Reshape", ["nothing", "scalar_shape"], ["nothing_scalar"]),
    helper.make_node("Add", ["boxes", "nothing_scalar"], ["output0"]),
    helper.make_node("Add", ["protos", "nothing_scalar"], ["output1"]),
]
initializers = [
    numpy_helper.from_array(np.zeros((1,), np.float32), "zero"),
    numpy_helper.from_array(np.array([1], np.int64), "scalar_shape"),
    numpy_helper.from_array(boxes, "boxes"),
    numpy_helper.from_array(protos, "protos"),
]
graph = helper.make_graph(nodes, "tiny_seg", [images], [out0, out1], initializers)
model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="vinept make_model_fixture")
model.ir_version = 8
for key, value in {"task": "segment", "names": "{0: 'trunk', 1: 'pole'}", "imgsz": "[64, 64]", "stride": "32", "description": "vinept test fixture"}.items():
    entry = model.metadata_props.add()
    entry.key, entry.value = key, value
onnx.checker.check_model(model)
OUT.write_bytes(model.SerializeToString())
print(f"wrote {OUT} ({OUT.stat().st_size} bytes)")
