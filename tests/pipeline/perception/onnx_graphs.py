"""Small ONNX graphs with known outputs, built with onnx.helper, for the perception tests and benchmark.

Each YOLO-shaped graph takes `images` [1, 3, H, W] and returns constant `output0` / `output1` tensors
(plus 0 * mean(images), so the outputs depend on the input and ONNX Runtime really runs the graph).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OPSET = 17


def _save(graph: onnx.GraphProto, path: Path, metadata: dict[str, str] | None = None) -> Path:
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)])
    model.ir_version = 8
    if metadata:
        helper.set_model_props(model, metadata)
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def constant_yolo_graph(path: Path, output0: np.ndarray, output1: np.ndarray, input_hw: tuple,
                        metadata: dict[str, str] | None = None,
                        output_names: tuple[str, str] = ("output0", "output1")) -> Path:
    """A YOLO-seg-shaped model: input `images` float32 [1, 3, H, W] (H, W may be symbolic names, i.e. a
    dynamic export); outputs = the given arrays."""
    h, w = input_hw
    inp = helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, h, w])
    outs = [helper.make_tensor_value_info(n, TensorProto.FLOAT, list(a.shape))
            for n, a in zip(output_names, (output0, output1))]
    inits = [numpy_helper.from_array(output0.astype(np.float32), "c0"),
             numpy_helper.from_array(output1.astype(np.float32), "c1"),
             numpy_helper.from_array(np.array(0.0, np.float32), "zero")]
    nodes = [helper.make_node("ReduceMean", ["images"], ["m"], keepdims=0),
             helper.make_node("Mul", ["m", "zero"], ["z"]),
             helper.make_node("Add", ["c0", "z"], [output_names[0]]),
             helper.make_node("Add", ["c1", "z"], [output_names[1]])]
    return _save(helper.make_graph(nodes, "yolo_seg_constant", [inp], outs, inits), path, metadata)


def yolo_graph_failing_on_real_images(path: Path, output0: np.ndarray, output1: np.ndarray,
                                      input_hw: tuple[int, int], metadata: dict[str, str] | None = None,
                                      blank_mean: float = 114 / 255) -> Path:
    """A YOLO-seg-shaped model that runs on a blank letterbox (mean pixel `blank_mean`: the runner's test
    inference at load) but fails inside ONNX Runtime on any other image: output0 is Reshape(c0) to a shape
    one row larger when |mean(images) - blank_mean| > 0.01, which ORT refuses at run time. output0's shape
    is data-dependent, so ONNX Runtime declares it [1, ?, ?]: only an inference shows it."""
    h, w = input_hw
    n, cols = output0.shape[1], output0.shape[2]
    inp = helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, h, w])
    outs = [helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, "n", "c"]),
            helper.make_tensor_value_info("output1", TensorProto.FLOAT, list(output1.shape))]
    inits = [numpy_helper.from_array(output0.astype(np.float32), "c0"),
             numpy_helper.from_array(output1.astype(np.float32), "c1"),
             numpy_helper.from_array(np.array(blank_mean, np.float32), "blank"),
             numpy_helper.from_array(np.array(0.01, np.float32), "tol"),
             numpy_helper.from_array(np.array([1, n, cols], np.int64), "shape"),
             numpy_helper.from_array(np.array([0, 1, 0], np.int64), "one_row")]
    nodes = [helper.make_node("ReduceMean", ["images"], ["m"], keepdims=0),
             helper.make_node("Sub", ["m", "blank"], ["d"]),
             helper.make_node("Abs", ["d"], ["ad"]),
             helper.make_node("Greater", ["ad", "tol"], ["differs"]),
             helper.make_node("Cast", ["differs"], ["flag"], to=TensorProto.INT64),
             helper.make_node("Mul", ["one_row", "flag"], ["extra"]),
             helper.make_node("Add", ["shape", "extra"], ["target"]),
             helper.make_node("Reshape", ["c0", "target"], ["output0"]),
             helper.make_node("Identity", ["c1"], ["output1"])]
    return _save(helper.make_graph(nodes, "yolo_seg_failing", [inp], outs, inits), path, metadata)


def random_yolo26_graph(path: Path, input_hw: tuple[int, int] = (640, 640), width: int = 16, seed: int = 0,
                        nc: int = 2, nm: int = 32, max_det: int = 300) -> tuple[Path, float]:
    """A RANDOM-WEIGHT network with YOLO26-seg's I/O (for timing only, outputs are meaningless):
    a stride-2 conv stem down to stride 32 (channels `width`..8*width), a stride-4 prototype head
    [1, nm, H/4, W/4] and an end-to-end head [1, max_det, 6 + nm] from the stride-32 features.
    Returns (path, multiply-accumulates per inference); width 32 at 640 x 640 gives ~4.1 GMAC (YOLO26n-seg: ~4.55)."""
    rng = np.random.default_rng(seed)
    h, w = input_hw
    inits, nodes = [], []
    macs = [0.0]
    strides = {"images": 1}

    def conv(x: str, cin: int, cout: int, stride: int, name: str, act: bool = True) -> str:
        s_out = strides[x] * stride
        macs[0] += (h / s_out) * (w / s_out) * cout * cin * 9
        wgt = (rng.standard_normal((cout, cin, 3, 3)) * (1.0 / np.sqrt(9 * cin))).astype(np.float32)
        inits.append(numpy_helper.from_array(wgt, f"{name}_w"))
        inits.append(numpy_helper.from_array(np.zeros(cout, np.float32), f"{name}_b"))
        nodes.append(helper.make_node("Conv", [x, f"{name}_w", f"{name}_b"], [f"{name}_y"], pads=[1, 1, 1, 1],
                                      strides=[stride, stride]))
        strides[f"{name}_y"] = strides[f"{name}_a"] = s_out
        if not act:
            return f"{name}_y"
        nodes.append(helper.make_node("Relu", [f"{name}_y"], [f"{name}_a"]))
        return f"{name}_a"

    x = conv("images", 3, width, 2, "s1")            # /2
    x = conv(x, width, width * 2, 2, "s2")            # /4
    p4 = conv(x, width * 2, width * 2, 1, "s2b")
    x = conv(p4, width * 2, width * 4, 2, "s3")       # /8
    x = conv(x, width * 4, width * 4, 1, "s3b")
    x = conv(x, width * 4, width * 8, 2, "s4")        # /16
    x = conv(x, width * 8, width * 8, 2, "s5")        # /32
    protos = conv(p4, width * 2, nm, 1, "proto", act=False)
    head = conv(x, width * 8, 6 + nm, 1, "head", act=False)  # [1, 6+nm, h/32, w/32]
    cells = (h // 32) * (w // 32)
    inits.append(numpy_helper.from_array(np.array([1, 6 + nm, cells], np.int64), "shape3"))
    nodes.append(helper.make_node("Reshape", [head, "shape3"], ["flat"]))
    nodes.append(helper.make_node("Transpose", ["flat"], ["rows"], perm=[0, 2, 1]))  # [1, cells, 6+nm]
    reps = int(np.ceil(max_det / cells))
    inits.append(numpy_helper.from_array(np.array([1, reps, 1], np.int64), "reps"))
    nodes.append(helper.make_node("Tile", ["rows", "reps"], ["tiled"]))
    for n, v in (("st", [0, 0, 0]), ("en", [1, max_det, 6 + nm]), ("ax", [0, 1, 2])):
        inits.append(numpy_helper.from_array(np.array(v, np.int64), n))
    nodes.append(helper.make_node("Slice", ["tiled", "st", "en", "ax"], ["output0"]))
    nodes.append(helper.make_node("Identity", [protos], ["output1"]))
    inp = helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, h, w])
    outs = [helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, max_det, 6 + nm]),
            helper.make_tensor_value_info("output1", TensorProto.FLOAT, [1, nm, h // 4, w // 4])]
    names = {0: "shepherds_crook", 1: "canker"} if nc == 2 else {i: f"class_{i}" for i in range(nc)}
    meta = {"task": "segment", "names": str(names), "end2end": "True",
            "stride": "32", "imgsz": str([h, w])}
    return _save(helper.make_graph(nodes, "yolo26_seg_random", [inp], outs, inits), path, meta), macs[0]


def channel0_difference_stereo_graph(path: Path, hw: tuple[int, int], input_names=("left", "right"),
                                     output_name: str = "disp") -> Path:
    """A FoundationStereo-shaped model whose disparity is left[:, 0] - right[:, 0] (first input channel)."""
    h, w = hw
    ins = [helper.make_tensor_value_info(n, TensorProto.FLOAT, [1, 3, h, w]) for n in input_names]
    out = helper.make_tensor_value_info(output_name, TensorProto.FLOAT, [1, 1, h, w])
    inits = [numpy_helper.from_array(np.array([0], np.int64), "idx")]
    nodes = [helper.make_node("Gather", [input_names[0], "idx"], ["l0"], axis=1),
             helper.make_node("Gather", [input_names[1], "idx"], ["r0"], axis=1),
             helper.make_node("Sub", ["l0", "r0"], [output_name])]
    return _save(helper.make_graph(nodes, "stereo_channel0_diff", ins, [out], inits), path)
