"""The trainer's whole path on a tiny dataset: train (time-boxed, checkpointed), resume, export with the
train-split calibration, and the exported file passes the runner's load-time contract and runs (torch: the
optional [train] extra; skipped without it)."""
from __future__ import annotations

import argparse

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
