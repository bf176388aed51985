"""mocks.sim.export: tree export (mesh, labels, GT YAML, ROI JSON, preview) and rendering from joints."""
from __future__ import annotations

import json

import cv2
import numpy as np
import trimesh

from calib.ground_truth import load_ground_truth
from mocks.sim.benchmark_trees import random_tree
from mocks.sim.export import export_tree, render_stereo_from_joints
from mocks.sim.renderer import look_at


def test_export_tree_writes_everything(tmp_path):
    tree = random_tree(4)
    paths = export_tree(tree, tmp_path / "out", preview_size=(320, 240))
    assert set(paths) == {"ply", "obj", "labels", "gt", "roi", "preview"}
    gt = load_ground_truth(paths["gt"])
    np.testing.assert_array_equal(gt.positions, tree.ground_truth.positions)
    np.testing.assert_array_equal(gt.class_ids, tree.ground_truth.class_ids)
    assert "SIMULATED" in paths["gt"].read_text()
    mesh = trimesh.load(paths["ply"], process=False)
    assert len(mesh.faces) == len(tree.mesh.faces)
    labels = np.load(paths["labels"])
    np.testing.assert_array_equal(labels["face_instance"], tree.face_instance)
    roi = json.loads(paths["roi"].read_text())
    assert roi["simulated"] is True and roi["roi_min"] == tree.roi_min.tolist()
    assert [s["id"] for s in roi["symptoms"]] == list(tree.ground_truth.ids)
    img = cv2.imread(str(paths["preview"]))
    assert img.shape == (240, 640, 3) and img.mean() > 5


def test_render_stereo_from_joints_writes_a_pair(tmp_path):
    tree = random_tree(4)
    T = look_at([0.0, -0.45, 1.0], [0.0, -1.0, 1.0])
    frame, paths = render_stereo_from_joints(tree, np.zeros(6), fk_camera=lambda q: T, width=320, height=240,
                                             out_dir=tmp_path)
    np.testing.assert_array_equal(frame.T_map_leftoptical, T)
    assert cv2.imread(str(paths["left"])).shape == (240, 320, 3)
    np.testing.assert_array_equal(np.load(paths["depth"]), frame.depth_left)
    meta = json.loads(paths["frame"].read_text())
    assert meta["simulated"] and meta["camera_info"]["left"]["width"] == 320
    assert set(meta["visible_instances"]) <= set(tree.instance_classes)


def test_render_stereo_from_joints_default_robot_model():
    from robot_model.xarm6 import HOME_Q

    frame, paths = render_stereo_from_joints(random_tree(4), HOME_Q, width=160, height=120)
    assert paths == {} and frame.left.shape == (120, 160, 3)
    # Home pose: left optical at (0.030, -0.487, 1.421) looking along -y (UPSTREAM.md §5.4).
    np.testing.assert_allclose(frame.T_map_leftoptical[:3, 3], [0.030, -0.487, 1.421], atol=0.01)
    np.testing.assert_allclose(frame.T_map_leftoptical[:3, 2], [0, -1, 0], atol=1e-3)
