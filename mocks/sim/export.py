"""Export a SIMULATED tree (mesh, ground truth, ROI, preview) and render stereo pairs from joint angles.

These are the functions behind ``blightscout sim tree --seed S --out DIR`` and ``blightscout sim render``.
"""
from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from calib.ground_truth import save_ground_truth
from calib.stereo_model import StereoModel, load_rig_stereo_model
from mocks.sim.renderer import RenderOptions, SimStereoFrame, StereoRenderer, look_at
from mocks.sim.tree import MATERIAL_NAMES, SimTree

# Face colours (RGBA) per material in the exported mesh.
_EXPORT_COLORS = {0: (120, 104, 88, 255), 1: (140, 84, 56, 255), 2: (30, 20, 15, 255), 3: (90, 20, 20, 255),
                  4: (80, 80, 55, 255)}
# Instance overlay colours: crooks yellow, cankers magenta.
_OVERLAY = {0: np.array([255, 220, 0]), 1: np.array([255, 0, 200])}


def preview_pose(tree: SimTree, distance_m: float | None = None) -> np.ndarray:
    """A left-optical pose on the robot's side (+y) of the tree, ``distance_m`` from the trunk (default: the
    ROI's height fits the rig's 34 deg vertical field of view with 15 % margin), looking at the ROI's middle."""
    tx, ty = tree.trunk_xy
    zc = 0.5 * (tree.roi_min[2] + tree.roi_max[2])
    if distance_m is None:
        half_h = 0.5 * float(tree.roi_max[2] - tree.roi_min[2])
        distance_m = max(1.5, 1.15 * half_h / np.tan(np.radians(17.0)) + 0.3)
    return look_at([tx, ty + distance_m, zc], [tx, ty, zc])


def overlay_instances(rgb: np.ndarray, instance_ids: np.ndarray, instances: dict[int, int]) -> np.ndarray:
    """``rgb`` with symptom pixels tinted by class (crook yellow, canker magenta)."""
    out = rgb.astype(np.float32)
    for iid, cid in instances.items():
        m = instance_ids == iid
        if m.any():
            out[m] = 0.35 * out[m] + 0.65 * _OVERLAY.get(cid, np.array([0, 255, 0]))
    return out.clip(0, 255).astype(np.uint8)


def export_tree(tree: SimTree, out_dir: str | Path, stereo_model: StereoModel | None = None,
                preview_size: tuple[int, int] = (720, 540)) -> dict[str, Path]:
    """Write the SIMULATED tree to ``out_dir``: ``<name>.ply`` and ``<name>.obj`` (face colours by
    material), ``<name>_labels.npz`` (face_material, face_instance), ``<name>_gt.yaml`` (paper's GT format),
    ``<name>_roi.json`` (ROI box, trunk, symptom table), and ``<name>_preview.png`` (left raw render from
    :func:`preview_pose`, evenly lit, with a class overlay beside it). Returns the paths by kind."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = tree.name
    paths: dict[str, Path] = {}
    mesh = tree.mesh.copy()
    colors = np.array([_EXPORT_COLORS.get(int(m), (255, 0, 255, 255)) for m in range(max(_EXPORT_COLORS) + 1)],
                      dtype=np.uint8)
    mesh.visual.face_colors = colors[tree.face_material]
    for ext in ("ply", "obj"):
        paths[ext] = out / f"{name}.{ext}"
        mesh.export(paths[ext])
    paths["labels"] = out / f"{name}_labels.npz"
    np.savez_compressed(paths["labels"], face_material=tree.face_material, face_instance=tree.face_instance)
    paths["gt"] = save_ground_truth(tree.ground_truth, out / f"{name}_gt.yaml",
                                    comment=f"SIMULATED tree {name} (seed {tree.seed}): symptom positions")
    roi = {
        "simulated": True,
        "name": name,
        "seed": tree.seed,
        "frame_id": tree.frame_id,
        "roi_min": tree.roi_min.tolist(),
        "roi_max": tree.roi_max.tolist(),
        "trunk_xy": tree.trunk_xy.tolist(),
        "triangles": int(len(tree.mesh.faces)),
        "materials": {str(k): v for k, v in MATERIAL_NAMES.items()},
        "symptoms": [{"id": s.id, "class_id": s.class_id, "position": s.position.tolist(),
                      "facing": s.facing.tolist(), "size_m": s.size_m} for s in tree.instances],
    }
    paths["roi"] = out / f"{name}_roi.json"
    paths["roi"].write_text(json.dumps(roi, indent=2) + "\n")
    sm = stereo_model or load_rig_stereo_model()
    lit = RenderOptions(flash_floor=1.0, flash_peak=0.0, noise_std_dn=0.0, threads=1)
    with StereoRenderer(tree, sm, preview_size[0], preview_size[1], lit) as r:
        cam = r.render_camera("left", preview_pose(tree))
    img = np.hstack([cam.rgb, overlay_instances(cam.rgb, cam.instance_ids, tree.instance_classes)])
    cv2.putText(img, f"SIMULATED {name}", (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 2)
    paths["preview"] = out / f"{name}_preview.png"
    cv2.imwrite(str(paths["preview"]), img[:, :, ::-1])
    return paths


def render_stereo_from_joints(tree: SimTree, q, stereo_model: StereoModel | None = None,
                              fk_camera: Callable[[np.ndarray], np.ndarray] | None = None,
                              width: int | None = None, height: int | None = None,
                              out_dir: str | Path | None = None, options: RenderOptions | None = None,
                              noise_seed: int = 0) -> tuple[SimStereoFrame, dict[str, Path]]:
    """Render the SIMULATED stereo pair seen at joint positions ``q`` (6,) rad.

    ``fk_camera``: q -> T_map_leftoptical (default: ``robot_model.kinematics.RobotModel().fk_camera``);
    ``stereo_model``: default the rig's. With ``out_dir``, writes ``left.png``, ``right.png`` (RAW), ``depth.npy``
    (float32 m), ``instance_ids.npy`` (int32), ``overlay.png`` and ``frame.json`` (pose, q, instance table,
    the calibration scaled to the rendered size)."""
    from mocks.sim.camera_source import joint_positions

    q = joint_positions(q)
    if fk_camera is None:
        from robot_model.kinematics import RobotModel

        fk_camera = RobotModel().fk_camera
    sm = stereo_model or load_rig_stereo_model()
    with StereoRenderer(tree, sm, width, height, options) as r:
        frame = r.render(np.asarray(fk_camera(q), dtype=np.float64), noise_seed=noise_seed)
        infos = (r.left_info, r.right_info)
    paths: dict[str, Path] = {}
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        for key, img in (("left", frame.left), ("right", frame.right),
                         ("overlay", overlay_instances(frame.left, frame.instance_ids_left, frame.instances))):
            paths[key] = out / f"{key}.png"
            cv2.imwrite(str(paths[key]), img[:, :, ::-1])
        paths["depth"] = out / "depth.npy"
        np.save(paths["depth"], frame.depth_left)
        paths["instance_ids"] = out / "instance_ids.npy"
        np.save(paths["instance_ids"], frame.instance_ids_left)
        meta = {
            "simulated": True, "tree": tree.name, "q_rad": q.tolist(),
            "T_map_leftoptical": frame.T_map_leftoptical.tolist(),
            "T_map_rightoptical": frame.T_map_rightoptical.tolist(),
            "instances": {str(k): v for k, v in frame.instances.items()},
            "visible_instances": sorted(int(i) for i in np.unique(frame.instance_ids_left) if i >= 0),
            "camera_info": {side: {"width": ci.width, "height": ci.height, "K": ci.K.tolist(), "D": ci.D.tolist(),
                                   "R": ci.R.tolist(), "P": ci.P.tolist(),
                                   "distortion_model": ci.distortion_model}
                            for side, ci in zip(("left", "right"), infos)},
        }
        paths["frame"] = out / "frame.json"
        paths["frame"].write_text(json.dumps(meta, indent=2) + "\n")
    return frame, paths
