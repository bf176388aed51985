"""`blightscout sim dataset` on a tiny set: the YOLO-seg layout any trainer reads, labels that are the renderer's
instance masks, held-out trees, reserved seeds refused, the same files for the same options."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from blightscout.cli import main
from mocks.sim.dataset import DatasetOptions, instance_polygons, label_lines, view_pose, view_rng

ARGS = ["--train-trees", "1", "--val-trees", "1", "--views", "3", "--seed", "4242", "--size", "224x168"]


def _digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "tiny"
    assert main(["sim", "dataset", "--out", str(out), *ARGS]) == 0
    return out


def test_layout_is_yolo_seg_with_a_held_out_split(tiny, capsys):
    data = yaml.safe_load((tiny / "data.yaml").read_text())
    assert data["train"] == "images/train" and data["val"] == "images/val" and "path" not in data
    assert data["names"] == {0: "shepherds_crook", 1: "canker"} and data["nc"] == 2
    summary = json.loads((tiny / "dataset.json").read_text())
    assert summary["splits"]["train"]["tree_seeds"] == [4242] and summary["splits"]["val"]["tree_seeds"] == [4243]
    for split in ("train", "val"):
        images = sorted((tiny / "images" / split).glob("*.png"))
        labels = sorted((tiny / "labels" / split).glob("*.txt"))
        assert len(images) == len(labels) == 3 == summary["splits"][split]["images"]
        assert [p.stem for p in images] == [p.stem for p in labels]
        img = cv2.imread(str(images[0]))
        assert img.shape == (168, 224, 3)
        meta = [json.loads(line) for line in (tiny / "meta" / f"{split}.jsonl").read_text().splitlines()]
        assert [m["image"] for m in meta] == [f"images/{split}/{p.name}" for p in images]
    n_lines = sum(summary["splits"][s]["label_lines"][c] for s in ("train", "val") for c in ("shepherds_crook", "canker"))
    assert n_lines > 0, "symptom-aimed views should show symptoms"


def test_label_polygons_are_the_renderer_instance_masks(tiny):
    checked = 0
    for mask_path in sorted((tiny / "masks" / "train").glob("*.png")):
        ids = cv2.imread(str(mask_path), cv2.IMREAD_UNCHANGED).astype(np.int64) - 1
        h, w = ids.shape
        meta = {m["image"]: m for m in map(json.loads, (tiny / "meta" / "train.jsonl").read_text().splitlines())}
        classes = {i["id"]: i["class_id"] for i in meta[f"images/train/{mask_path.name}"]["instances"]}
        lines = (tiny / "labels" / "train" / f"{mask_path.stem}.txt").read_text().splitlines()
        assert lines == label_lines(ids, classes, DatasetOptions().min_part_px)
        drawn = np.zeros((h, w), np.uint8)
        for line in lines:
            parts = line.split()
            assert parts[0] in ("0", "1") and len(parts) % 2 == 1 and len(parts) >= 7
            xy = np.array(parts[1:], float).reshape(-1, 2)
            assert (xy >= 0).all() and (xy <= 1).all()
            cv2.fillPoly(drawn, [np.rint(xy * [w, h] - 0.5).astype(np.int32)], 1)
        truth = ids >= 0
        if truth.sum() >= 200:
            iou = (truth & (drawn > 0)).sum() / (truth | (drawn > 0)).sum()
            assert iou > 0.75, (mask_path.name, iou)
            checked += 1
    assert checked >= 1


def test_same_options_same_files_and_progress_is_shown(tiny, tmp_path, capsys):
    again = tmp_path / "again"
    assert main(["sim", "dataset", "--out", str(again), *ARGS]) == 0
    err = capsys.readouterr().err
    assert "train: tree 4242 done (1/2 trees" in err and "val: tree 4243 done (2/2 trees" in err
    assert _digest(again) == _digest(tiny)


@pytest.mark.parametrize("args, needle", [(["--seed", "3"], "seed: must be >= 100"),
                                          (["--size", "16x16"], "at least 32 x 32"),
                                          (["--size", "448"], "--size is WxH"),
                                          (["--crook-fraction", "1.5"], "crook_view_fraction: must be in [0, 1]"),
                                          (["--min-distance", "1.2"], "min_distance_m < max_distance_m")])
def test_bad_options_are_refused_in_one_line(tmp_path, capsys, args, needle):
    assert main(["sim", "dataset", "--out", str(tmp_path / "x"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]
    assert not (tmp_path / "x").exists()


def test_a_non_empty_output_directory_is_refused(tiny, capsys):
    before = _digest(tiny)
    assert main(["sim", "dataset", "--out", str(tiny), *ARGS]) == 2
    assert "is not an empty directory" in capsys.readouterr().err
    assert _digest(tiny) == before


def test_polygon_of_a_thin_part_is_its_box():
    m = np.zeros((10, 10), bool)
    m[2, 1:8] = True                                     # a one-pixel-high line: a 2-vertex contour
    (poly,) = instance_polygons(m, 4)
    assert len(poly) >= 3 and poly[:, 0].min() == 1 and poly[:, 0].max() == 7


def test_crook_views_look_at_crooks():
    """crook_view_fraction = 1: every symptom view aims (within the 2 cm target jitter) at a crook."""
    from mocks.sim.benchmark_trees import random_tree

    tree = random_tree(4242)
    crooks = np.array([s.position for s in tree.instances if s.class_id == 0])
    assert len(crooks) and any(s.class_id == 1 for s in tree.instances)
    o = DatasetOptions(seed=4242, symptom_view_fraction=1.0, crook_view_fraction=1.0, min_distance_m=0.6,
                       max_distance_m=1.1)
    for view in range(8):
        T = view_pose(tree, view_rng(4242, view), o)
        eye, axis = T[:3, 3], T[:3, 2]
        rel = crooks - eye
        miss = np.linalg.norm(rel - (rel @ axis)[:, None] * axis, axis=1)   # distance of each crook off the axis
        assert miss.min() < 0.1, (view, miss.min())
