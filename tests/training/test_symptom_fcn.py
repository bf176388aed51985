"""The trainer's whole path on a tiny dataset: train (time-boxed, checkpointed), resume, export with the
train-split calibration, and the exported file passes the runner's load-time contract and runs (torch: the
optional [train] extra; skipped without it)."""
from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from mocks.sim.dataset import DatasetOptions, write_dataset  # noqa: E402
from pipeline.perception.yolo_seg import YoloSegDetector, YoloSegOptions  # noqa: E402
from training.symptom_fcn import export, train  # noqa: E402


@pytest.mark.slow
def test_train_resume_export_and_run(tmp_path):
    data = tmp_path / "ds"
    write_dataset(DatasetOptions(train_trees=1, val_trees=0, views_per_tree=2, seed=4242), data)
    ckpt = tmp_path / "m.pt"
    args = argparse.Namespace(dataset=str(data), out=str(ckpt), minutes=0.02, batch=2, lr=3e-3, width=4,
                              resume=False)
    train(args)
    first = torch.load(ckpt, weights_only=False)["state"]
    assert first["epoch"] >= 1 and first["log"]
    args.resume, args.minutes = True, first["seconds"] / 60 + 0.02
    train(args)
    assert torch.load(ckpt, weights_only=False)["state"]["epoch"] > first["epoch"]
    onnx_path = tmp_path / "m.onnx"
    export(argparse.Namespace(checkpoint=str(ckpt), out=str(onnx_path), calibrate=str(data)))
    det = YoloSegDetector(YoloSegOptions(model_path=str(onnx_path)))
    assert det.layout == "v8" and det.class_map == {0: 0, 1: 1} and det.metadata["logit_offset"]
    img = np.full((336, 448, 3), 90, np.uint8)
    assert isinstance(det.detect(img), list)


def _args(data, out, **kw):
    base = dict(dataset=[str(data)], out=str(out), minutes=5.0, batch=2, lr=3e-3, width=4, resume=False,
                epochs=2, seed=0, crop="64x48", crop_crook=0.5, crop_canker=0.2, crook_pos_weight=30.0, dice=0.5,
                init=None)
    base.update(kw)
    return argparse.Namespace(**base)


@pytest.mark.slow
def test_fixed_epochs_resumed_equal_uninterrupted_and_init_from_export(tmp_path):
    """A fixed-epoch run (crops, crook weight, Dice) stopped after epoch 1 and resumed ends with the same weights
    as one uninterrupted run; an exported model (per-class offsets) loaded back with init_from_onnx computes
    the exported class maps."""
    from training.symptom_fcn import SymptomFCN, init_from_onnx, load_split

    torch.set_num_threads(1)
    data = tmp_path / "ds"
    write_dataset(DatasetOptions(train_trees=1, val_trees=0, views_per_tree=2, seed=4243), data)
    train(_args(data, tmp_path / "a.pt"))
    train(_args(data, tmp_path / "b.pt", epochs=1))
    train(_args(data, tmp_path / "b.pt", epochs=2, resume=True))
    a, b = (torch.load(tmp_path / f"{n}.pt", weights_only=False) for n in "ab")
    assert a["state"]["epoch"] == b["state"]["epoch"] == 2
    for k, v in a["model"].items():
        assert torch.equal(v, b["model"][k]), k
    onnx_path = tmp_path / "a.onnx"
    export(argparse.Namespace(checkpoint=str(tmp_path / "a.pt"), out=str(onnx_path), calibrate=str(data),
                              per_class_offset=True))
    det = YoloSegDetector(YoloSegOptions(model_path=str(onnx_path)))
    offsets = json.loads(det.metadata["logit_offset"])
    assert len(offsets) == 2
    x, _ = load_split(data, "train")
    fcn = SymptomFCN(4)
    init_from_onnx(fcn, str(onnx_path), x)
    fcn.eval()
    import onnxruntime as ort

    img = x[:1].astype(np.float32) / 255.0
    want = ort.InferenceSession(str(onnx_path)).run(None, {"images": img})[1]
    with torch.no_grad():
        got = fcn(torch.from_numpy(img)).numpy() - np.array(offsets, np.float32).reshape(1, 2, 1, 1)
    assert np.abs(got - want).max() < 1e-3
