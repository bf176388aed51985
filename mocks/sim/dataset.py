"""A SIMULATED instance-segmentation dataset for training a symptom detector, in the standard YOLO-seg layout.

`write_dataset(options, out)` renders `views_per_tree` left-camera views of each of `train_trees` random trees
(split "train") and of `val_trees` other random trees (split "val", held out: no tree is in both), rectified
to the processing resolution exactly as the inspection loop's perception sees them (pipeline.perception's
Rectifier for the image, StereoModel.rectify_labels for the renderer's instance ids), and writes:

    data.yaml                      train/val image folders and the class names (no `path`: trainers resolve
                                   the folders against the YAML's own directory)
    images/{train,val}/<name>.png  rectified left RGB, processing resolution
    labels/{train,val}/<name>.txt  one line per visible connected part of a symptom instance:
                                   "<class> x1 y1 x2 y2 ..." polygon vertices normalised to [0, 1] by the image
                                   width/height (Ultralytics' segment format; class 0 shepherds_crook, 1 canker)
    masks/{train,val}/<name>.png   uint16 instance masks: 0 = none, k + 1 = symptom instance k of the tree
    meta/{train,val}.jsonl         per image: tree seed, view, camera pose T_map_cam, and per instance its class,
                                   visible pixels, median depth (m) and viewing angle (deg): for metrics per
                                   distance band and for calibrating the oracle against a network
    dataset.json                   the options, seeds and counts

Tree seeds: train trees use seeds `seed .. seed + train_trees - 1`, val trees the next `val_trees` seeds.
Seeds below RESERVED_SEEDS are refused: the simulated experiments report random trees and run seeds from 0
upwards (blightscout/experiment.py, docs/results), and the benchmark trees 1-5 are never drawn here.
Views: with probability `symptom_view_fraction` the camera looks at a random symptom of the tree from the side
it faces (within `max_view_angle_deg` of its outward direction; with `crook_view_fraction` set, that symptom is a
shepherd's crook with that probability, else a canker, when the tree has both), else at a random point of the tree's ROI from
the robot's side; the distance is uniform in [min_distance_m, max_distance_m] (the paper's training renders:
0.1-0.5 m from the symptoms; the loop observes from 0.3-0.9 m); the camera is rolled uniformly within
+-max_roll_deg. Everything is drawn from numpy generators seeded by (tree seed, view), so the same options
give the same files.
"""
from __future__ import annotations

import json
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

RESERVED_SEEDS = 100
CLASS_NAMES = {0: "shepherds_crook", 1: "canker"}


@dataclass
class DatasetOptions:
    """What `write_dataset` renders (CLI: blightscout sim dataset).

    train_trees, val_trees: random trees per split (val trees are held out: other seeds).
    views_per_tree: rendered views per tree.
    seed: the first tree seed (>= RESERVED_SEEDS); see the module docstring.
    raw_width, raw_height: rendered raw image size (the simulated cameras'; the rig's calibration is scaled).
    width, height: processing resolution the images and labels are written at (the loop's perception size).
    rectify_method: "pyramid" or "full" (pipeline.perception.rectify), as the loop's perception.
    min_distance_m, max_distance_m: camera distance from the target point.
    symptom_view_fraction: share of views aimed at a symptom.
    max_view_angle_deg: a symptom view's direction is within this of the symptom's outward direction.
    max_roll_deg: camera roll about its optical axis, uniform within +-this.
    min_part_px: connected parts of an instance smaller than this (processing pixels) get no label line.
    crook_view_fraction: share of the symptom views aimed at a shepherd's crook (the rest at a canker); None =
        a symptom drawn uniformly over the tree's instances (the original sets; the generator draws then
        stay exactly as before, so their files do not change).
    """

    train_trees: int = 40
    val_trees: int = 8
    views_per_tree: int = 30
    seed: int = 1000
    raw_width: int = 720
    raw_height: int = 540
    width: int = 448
    height: int = 336
    rectify_method: str = "pyramid"
    min_distance_m: float = 0.15
    max_distance_m: float = 0.9
    symptom_view_fraction: float = 0.7
    max_view_angle_deg: float = 60.0
    max_roll_deg: float = 30.0
    min_part_px: int = 4
    crook_view_fraction: float | None = None

    def __post_init__(self) -> None:
        if self.seed < RESERVED_SEEDS:
            raise ValueError(f"seed: must be >= {RESERVED_SEEDS} (seeds below are the simulated experiments' "
                             f"random trees and runs), got {self.seed}")
        for name in ("train_trees", "val_trees", "views_per_tree"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)}")
        if self.train_trees + self.val_trees < 1 or self.views_per_tree < 1:
            raise ValueError("the dataset needs at least one tree and one view per tree")
        if not 0 < self.min_distance_m < self.max_distance_m:
            raise ValueError(f"distances: need 0 < min_distance_m < max_distance_m, got "
                             f"{self.min_distance_m}, {self.max_distance_m}")
        if not 0.0 <= self.symptom_view_fraction <= 1.0:
            raise ValueError(f"symptom_view_fraction: must be in [0, 1], got {self.symptom_view_fraction}")
        if self.crook_view_fraction is not None and not 0.0 <= self.crook_view_fraction <= 1.0:
            raise ValueError(f"crook_view_fraction: must be in [0, 1], got {self.crook_view_fraction}")
        if min(self.width, self.height) < 32:
            raise ValueError(f"processing size: must be at least 32 x 32, got {self.width}x{self.height}")
        if self.width > self.raw_width or self.height > self.raw_height:
            raise ValueError(f"processing size {self.width}x{self.height} exceeds the rendered "
                             f"{self.raw_width}x{self.raw_height}")

    def split_seeds(self) -> dict[str, list[int]]:
        """Tree seeds per split: train first, then val (disjoint)."""
        return {"train": list(range(self.seed, self.seed + self.train_trees)),
                "val": list(range(self.seed + self.train_trees, self.seed + self.train_trees + self.val_trees))}


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _rotz(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def view_rng(tree_seed: int, view: int) -> np.random.Generator:
    """The generator of view `view` of tree `tree_seed` (its pose); also training/calibrate_oracle.py's views."""
    return np.random.default_rng([tree_seed, view, 0xDA7A])


def view_pose(tree, rng: np.random.Generator, o: DatasetOptions) -> np.ndarray:
    """T_map_cam (left optical) of one random view of `tree` (module docstring)."""
    from mocks.sim.renderer import look_at

    d = rng.uniform(o.min_distance_m, o.max_distance_m)
    if tree.instances and rng.uniform() < o.symptom_view_fraction:
        pool = tree.instances
        if o.crook_view_fraction is not None:
            by_class = {c: [i for i in tree.instances if i.class_id == c] for c in (0, 1)}
            want = 0 if rng.uniform() < o.crook_view_fraction else 1
            pool = by_class[want] or by_class[1 - want] or tree.instances
        s = pool[int(rng.integers(len(pool)))]
        target = s.position + rng.normal(0.0, 0.02, 3)
        facing = _unit(np.asarray(s.facing, dtype=np.float64))
        # a direction within max_view_angle_deg of the outward normal, uniform over the cap's solid angle
        cos_max = math.cos(math.radians(o.max_view_angle_deg))
        cos_t = rng.uniform(cos_max, 1.0)
        phi = rng.uniform(0.0, 2 * math.pi)
        a = _unit(np.cross(facing, [0.0, 0.0, 1.0] if abs(facing[2]) < 0.9 else [1.0, 0.0, 0.0]))
        b = np.cross(facing, a)
        sin_t = math.sqrt(max(0.0, 1.0 - cos_t ** 2))
        direction = cos_t * facing + sin_t * (math.cos(phi) * a + math.sin(phi) * b)
    else:
        target = rng.uniform(tree.roi_min, tree.roi_max)
        az = math.radians(rng.uniform(-75.0, 75.0))          # around +y, the robot's side of the row
        el = math.radians(rng.uniform(-30.0, 45.0))
        direction = np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el)])
    eye = target + d * direction
    eye[2] = max(eye[2], 0.05)
    if abs(_unit(target - eye)[2]) > 0.98:                   # look_at needs a direction not parallel to up
        eye[:2] += 0.05
    T = look_at(eye, target)
    T[:3, :3] = T[:3, :3] @ _rotz(math.radians(rng.uniform(-o.max_roll_deg, o.max_roll_deg)))
    return T


def instance_polygons(mask: np.ndarray, min_part_px: int) -> list[np.ndarray]:
    """Polygons (k, 2) float, in pixel coordinates (x right, y down, pixel centres at integers), of the
    connected parts of a boolean mask with at least `min_part_px` pixels: the outer contour of each part
    (OpenCV's border following); a part whose contour has fewer than 3 vertices (a line) becomes its box."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    out = []
    for k in range(1, n):
        if stats[k, cv2.CC_STAT_AREA] < min_part_px:
            continue
        part = (labels == k).astype(np.uint8)
        contours, _ = cv2.findContours(part, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        c = max(contours, key=len).reshape(-1, 2).astype(np.float64)
        if len(c) < 3:
            x, y, w, h = (int(stats[k, i]) for i in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH,
                                                     cv2.CC_STAT_HEIGHT))
            c = np.array([[x, y], [x + w - 1, y], [x + w - 1, y + h - 1], [x, y + h - 1]], np.float64)
        out.append(c)
    return out


def label_lines(ids_rect: np.ndarray, classes: dict[int, int], min_part_px: int) -> list[str]:
    """YOLO-seg label lines of the instance-id image `ids_rect` (-1 = none): per instance (ascending id), per
    connected part, "<class> x y x y ..." normalised by the width/height, 6 decimals."""
    h, w = ids_rect.shape
    lines = []
    for iid in sorted(int(i) for i in np.unique(ids_rect) if i >= 0):
        cid = classes.get(iid)
        if cid not in CLASS_NAMES:
            continue
        for poly in instance_polygons(ids_rect == iid, min_part_px):
            xy = np.clip((poly + 0.5) / np.array([w, h]), 0.0, 1.0)
            lines.append(f"{cid} " + " ".join(f"{v:.6f}" for v in xy.ravel()))
    return lines


def _instances_meta(ids_rect: np.ndarray, ids_raw: np.ndarray, depth_raw: np.ndarray, classes: dict[int, int],
                    T_map_cam: np.ndarray, tree) -> list[dict]:
    """Per visible instance: class, visible processing pixels, median depth over its raw pixels (m), the
    angle (deg) between the optical axis and the line of sight to its ground-truth position."""
    out = []
    z_axis, eye = T_map_cam[:3, 2], T_map_cam[:3, 3]
    for iid in sorted(int(i) for i in np.unique(ids_rect) if i >= 0):
        raw = depth_raw[ids_raw == iid]
        raw = raw[np.isfinite(raw)]
        los = _unit(tree.instance(iid).position - eye)
        out.append({"id": iid, "class_id": int(classes.get(iid, -1)), "visible_px": int((ids_rect == iid).sum()),
                    "median_depth_m": round(float(np.median(raw)), 4) if raw.size else None,
                    "angle_deg": round(math.degrees(math.acos(float(np.clip(los @ z_axis, -1.0, 1.0)))), 2)})
    return out


def _data_yaml() -> str:
    names = "\n".join(f"  {k}: {v}" for k, v in CLASS_NAMES.items())
    return ("# SIMULATED blightscout symptom dataset (blightscout sim dataset); folders are relative to this file\n"
            f"train: images/train\nval: images/val\nnc: {len(CLASS_NAMES)}\nnames:\n{names}\n")


def write_dataset(options: DatasetOptions, out: str | Path,
                  progress: Callable[[str], None] | None = None) -> dict:
    """Render and write the dataset of `options` into `out` (module docstring); returns the summary written
    to dataset.json (seeds, image and label counts per split). `progress(line)` gets one line per tree."""
    from calib.camera_info import RIG_LEFT, RIG_RIGHT, load_camera_info
    from calib.stereo_model import StereoModel
    from mocks.sim.benchmark_trees import random_tree
    from mocks.sim.renderer import StereoRenderer, scaled_camera_info
    from pipeline.perception.rectify import Rectifier

    o = options
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        # files of an earlier, larger set would stay beside the new ones and mix into training
        raise FileExistsError(f"{out}: exists and is not an empty directory; write the dataset to a new one")
    sm = StereoModel(scaled_camera_info(load_camera_info(RIG_LEFT), o.raw_width, o.raw_height),
                     scaled_camera_info(load_camera_info(RIG_RIGHT), o.raw_width, o.raw_height))
    rectifier = Rectifier(sm, o.width, o.height, o.rectify_method)
    size = (o.width, o.height)
    seeds = o.split_seeds()
    summary: dict = {"simulated": True, "options": asdict(o), "classes": CLASS_NAMES, "splits": {}}
    (out / "meta").mkdir(parents=True, exist_ok=True)
    total = sum(len(s) for s in seeds.values())
    done = 0
    for split, tree_seeds in seeds.items():
        for sub in ("images", "labels", "masks"):
            (out / sub / split).mkdir(parents=True, exist_ok=True)
        counts = {"trees": len(tree_seeds), "tree_seeds": tree_seeds, "images": 0, "images_with_symptoms": 0,
                  "label_lines": {name: 0 for name in CLASS_NAMES.values()}}
        with open(out / "meta" / f"{split}.jsonl", "w") as meta_f:
            for tree_seed in tree_seeds:
                tree = random_tree(tree_seed)
                classes = tree.instance_classes
                with StereoRenderer(tree, sm, o.raw_width, o.raw_height) as renderer:
                    for view in range(o.views_per_tree):
                        T = view_pose(tree, view_rng(tree_seed, view), o)
                        cam = renderer.render_camera("left", T, noise_seed=tree_seed * 1000 + view)
                        left = rectifier.rectify_left(cam.rgb)
                        ids_rect = sm.rectify_labels(cam.instance_ids, size)
                        name = f"tree{tree_seed}_view{view:03d}"
                        cv2.imwrite(str(out / "images" / split / f"{name}.png"), left[:, :, ::-1])
                        lines = label_lines(ids_rect, classes, o.min_part_px)
                        (out / "labels" / split / f"{name}.txt").write_text("".join(f"{ln}\n" for ln in lines))
                        cv2.imwrite(str(out / "masks" / split / f"{name}.png"),
                                    (ids_rect.astype(np.int64) + 1).clip(0, 65535).astype(np.uint16))
                        inst = _instances_meta(ids_rect, cam.instance_ids, cam.depth, classes, T, tree)
                        meta_f.write(json.dumps({"image": f"images/{split}/{name}.png", "tree_seed": tree_seed,
                                                 "view": view, "T_map_cam": np.round(T, 6).tolist(),
                                                 "instances": inst}) + "\n")
                        counts["images"] += 1
                        counts["images_with_symptoms"] += bool(lines)
                        for ln in lines:
                            counts["label_lines"][CLASS_NAMES[int(ln.split(" ", 1)[0])]] += 1
                done += 1
                if progress is not None:
                    progress(f"{split}: tree {tree_seed} done ({done}/{total} trees, {o.views_per_tree} views "
                             "each)")
        summary["splits"][split] = counts
    (out / "data.yaml").write_text(_data_yaml())
    (out / "dataset.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def print_progress(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


__all__ = ["DatasetOptions", "RESERVED_SEEDS", "instance_polygons", "label_lines", "view_pose", "view_rng",
           "write_dataset"]
