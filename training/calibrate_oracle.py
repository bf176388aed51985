"""Calibrate the SIMULATED oracle detector against the detector network on held-out random trees.

    python -m training.calibrate_oracle --out oraclecal/                      # held-out trees 1016-1019, 40 views
    python -m training.calibrate_oracle --out oraclecal/ --fit                # also refit the oracle's parameters
    python -m training.calibrate_oracle --trees 1016 --views 2 --out /tmp/c   # a tiny sample (seconds)

What it does, per view: renders the SIMULATED stereo pair of a random held-out tree (the views of
`blightscout sim dataset`: same poses and noise seeds, so views 0-19 are the model card's val images),
runs the loop's own perception chain (pipeline.perception.Perception: rectification, SGBM, the network through
ONNX Runtime with [perception.yolo] at the paper's 0.3 score threshold, exactly as `--detector model` runs it),
then the oracle of every requested profile on the same rectified image, stereo depth and instance ids
(`--oracle-draws` independent noise draws each, so the oracle's rates are not one draw's luck).

Matching (the model card's criterion): an instance with at least `--min-px` visible pixels (processing
resolution) counts as detected when detections OF ITS CLASS cover at least `--min-coverage` of its visible
pixels; a detection whose mask touches no instance of its class is a false positive. Per instance it records
the renderer's truth: median depth over its raw pixels (m), off-axis angle (optical axis to the line of sight
to the instance, the angle the oracle's noise model uses, deg), incidence angle (line of sight to the
instance's outward normal, deg) and visible pixels.

Writes into --out: oracle_calibration.md (tables: P(detect) per distance / off-axis / incidence / pixel band,
per class and together, false positives per image, each model side by side, and the within-0.1 check per
distance band), oracle_calibration.json (the same numbers, the options, the fitted parameters) and
oracle_calibration.png (the curves). Everything is SIMULATED and says so.

--fit: least-squares fit of the oracle's noise-model parameters (p_detect_max_by_class, pixels_half,
distance_half_m, distance_width_m, detect_quality_exponent, angle_exponent) to the network's per-band P(detect)
(distance bands, overall and per class, plus the pixel and off-axis bands at half weight), using the oracle's
analytic P(detect) on the same instances (its observations: stereo depth, full-resolution pixels, off-axis
angle); the false-positive rate is set from the network's false positives per image less the oracle's expected
wrong-class detections (`fit_oracle`). The fit is deterministic (bounded Nelder-Mead from the default
profile); the fitted oracle is evaluated beside the others as
"fitted". Paste the printed values into pipeline/perception/oracle_profiles.py to make them a profile.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from models import SIM_SYMPTOM_DETECTOR
from pipeline.perception.detection import integer_box
from pipeline.perception.oracle import OracleDetector, OracleOptions
from pipeline.perception.oracle_profiles import ORACLE_PROFILES, apply_oracle_profile

#: trees the shipped network trained on (models/MODEL_CARD.md): never calibrated on
TRAINING_TREE_SEEDS = range(1000, 1016)
HELD_OUT_TREE_SEEDS = (1016, 1017, 1018, 1019)
CLOSE_DISTANCE_M = (0.1, 0.35)
CLOSE_VIEW_OFFSET = 10000
DISTANCE_BANDS_M = ((0.1, 0.2), (0.2, 0.3), (0.3, 0.5), (0.5, 0.8), (0.8, math.inf))
ANGLE_BANDS_DEG = ((0.0, 10.0), (10.0, 20.0), (20.0, 30.0), (30.0, 90.0))
INCIDENCE_BANDS_DEG = ((0.0, 30.0), (30.0, 50.0), (50.0, 70.0), (70.0, 180.0))
PIXEL_BANDS = ((20, 100), (100, 300), (300, 1000), (1000, 3000), (3000, 10 ** 9))
CLASS_NAMES = {0: "shepherds_crook", 1: "canker"}


@dataclass
class CalibrationOptions:
    """What `run_calibration` measures.

    model: the detector network (.onnx, YOLO-seg contract).
    trees: random tree seeds (held out: refused when in TRAINING_TREE_SEEDS or below 100).
    views, first_view: views first_view .. first_view + views - 1 of each tree (dataset view poses:
        0.15-0.9 m from a symptom or the ROI).
    close_views: further views per tree drawn the same way but CLOSE_DISTANCE_M from the target (view indices
        from CLOSE_VIEW_OFFSET): the dataset's distances leave the 0.1-0.3 m bands almost empty.
    profiles: oracle profiles evaluated (oracle_profiles.py).
    oracle_draws: independent oracle noise draws per view and profile (seeds oracle_seed + k).
    oracle_seed: first oracle seed.
    score_threshold: the network's score threshold (the paper: 0.3).
    min_px, min_coverage: the matching criterion (module docstring).
    raw_width, raw_height: rendered raw size (the loop's [sim] default 720 x 540).
    fit: refit the oracle's parameters (module docstring).
    """

    model: str = str(SIM_SYMPTOM_DETECTOR)
    trees: tuple[int, ...] = HELD_OUT_TREE_SEEDS
    views: int = 40
    first_view: int = 0
    close_views: int = 15
    profiles: tuple[str, ...] = tuple(ORACLE_PROFILES)
    oracle_draws: int = 5
    oracle_seed: int = 7
    score_threshold: float = 0.3
    min_px: int = 20
    min_coverage: float = 0.5
    raw_width: int = 720
    raw_height: int = 540
    fit: bool = False

    def __post_init__(self) -> None:
        self.trees = tuple(int(t) for t in self.trees)
        bad = [t for t in self.trees if t in TRAINING_TREE_SEEDS or t < 100]
        if bad:
            raise ValueError(f"trees: {bad} are training trees of the network (1000-1015) or experiment seeds "
                             "(< 100); calibrate on held-out trees (the model card's 1016-1019, or >= 1020)")
        if not self.trees or self.views < 1 or self.first_view < 0 or self.oracle_draws < 1 or self.close_views < 0:
            raise ValueError("trees, views, oracle_draws: need at least one tree, one view and one draw")
        for p in self.profiles:
            apply_oracle_profile(OracleOptions(), p)  # unknown names fail here, before any rendering
        if not 0.0 < self.min_coverage <= 1.0:
            raise ValueError(f"min_coverage: must be in (0, 1], got {self.min_coverage}")


@dataclass
class InstanceRecord:
    """One visible instance in one view: the renderer's truth, the oracle's observation of it, and whether each
    model detected it (per oracle profile: the share of its draws)."""

    tree: int
    view: int
    instance: int
    class_id: int
    visible_px: int
    depth_m: float
    off_axis_deg: float
    incidence_deg: float
    obs_px_full: float
    obs_depth_m: float
    obs_angle_rad: float
    network: bool
    oracle: dict[str, float] = field(default_factory=dict)


def match(detections, ids: np.ndarray, classes: dict[int, int], min_px: int,
          min_coverage: float) -> tuple[dict[int, bool], int]:
    """({instance id: detected} for instances with >= min_px visible pixels, false-positive count) of
    `detections` in the processing-resolution instance-id image `ids` (-1 none); module docstring."""
    h, w = ids.shape
    pred = {c: np.zeros((h, w), bool) for c in CLASS_NAMES}
    truth = {c: np.isin(ids, [i for i, k in classes.items() if k == c]) for c in CLASS_NAMES}
    fp = 0
    for d in detections:
        x1, y1, x2, y2 = integer_box(d.box_xyxy, w, h)
        full = np.zeros((h, w), bool)
        full[y1:y2, x1:x2] = True if d.mask is None else d.mask[:y2 - y1, :x2 - x1]
        if d.class_id in pred:
            pred[d.class_id] |= full
            fp += not (full & truth[d.class_id]).any()
        else:
            fp += 1
    found = {}
    for iid in np.unique(ids[ids >= 0]):
        c = classes.get(int(iid))
        if c not in pred:
            continue
        mask = ids == iid
        n = int(mask.sum())
        if n >= min_px:
            found[int(iid)] = bool((pred[c] & mask).sum() >= min_coverage * n)
    return found, fp


def _angles(tree, iid: int, T_map_cam: np.ndarray) -> tuple[float, float]:
    """(off-axis, incidence) angles in degrees of instance iid seen from the left optical pose T_map_cam."""
    s = tree.instance(iid)
    eye = T_map_cam[:3, 3]
    los = np.asarray(s.position, float) - eye
    los /= np.linalg.norm(los)
    off = math.degrees(math.acos(float(np.clip(los @ T_map_cam[:3, 2], -1, 1))))
    facing = np.asarray(s.facing, float)
    facing /= np.linalg.norm(facing)
    inc = math.degrees(math.acos(float(np.clip(-los @ facing, -1, 1))))
    return off, inc


def run_calibration(o: CalibrationOptions, progress=None) -> dict:
    """Render, detect, match (module docstring); returns the result dict (also what the JSON holds)."""
    from calib.camera_info import RIG_LEFT, RIG_RIGHT, load_camera_info
    from calib.stereo_model import StereoModel
    from mocks.sim.benchmark_trees import random_tree
    from mocks.sim.dataset import DatasetOptions, view_pose, view_rng
    from mocks.sim.renderer import StereoRenderer, scaled_camera_info
    from pipeline.perception import Perception, PerceptionConfig, StereoFrame
    from pipeline.perception.detection import DetectionContext
    from pipeline.perception.yolo_seg import YoloSegOptions

    if not Path(o.model).is_file():
        raise FileNotFoundError(f"{o.model}: no such detector model (the shipped one is {SIM_SYMPTOM_DETECTOR})")
    sm = StereoModel(scaled_camera_info(load_camera_info(RIG_LEFT), o.raw_width, o.raw_height),
                     scaled_camera_info(load_camera_info(RIG_RIGHT), o.raw_width, o.raw_height))
    cfg = PerceptionConfig(detector="model", yolo=YoloSegOptions(model_path=o.model,
                                                                 score_threshold=o.score_threshold))
    perception = Perception(cfg, sm)
    size = cfg.size
    view_opts = DatasetOptions(raw_width=o.raw_width, raw_height=o.raw_height)
    close_opts = replace(view_opts, min_distance_m=CLOSE_DISTANCE_M[0], max_distance_m=CLOSE_DISTANCE_M[1])
    views = [(v, view_opts) for v in range(o.first_view, o.first_view + o.views)] + \
            [(CLOSE_VIEW_OFFSET + v, close_opts) for v in range(o.close_views)]
    profiles = {p: apply_oracle_profile(OracleOptions(), p) for p in o.profiles}
    records: list[InstanceRecord] = []
    contexts = []   # (tree, view, ids, classes, context, left) kept for the fitted oracle's evaluation
    fp = {"network": [], **{p: [] for p in profiles}}
    images_with_bark = 0  # images where the oracle can place a false-positive blob (stereo depth off symptoms)
    for tree_seed in o.trees:
        tree = random_tree(tree_seed)
        classes = {int(k): int(v) for k, v in tree.instance_classes.items()}
        with StereoRenderer(tree, sm, o.raw_width, o.raw_height) as renderer:
            for view, vo in views:
                T = view_pose(tree, view_rng(tree_seed, view), vo)
                f = renderer.render(T, noise_seed=tree_seed * 1000 + view)
                frame = StereoFrame(view, 0, f.left, f.right, T, f.instance_ids_left, f.instances, True)
                result = perception.process(frame)
                ids = sm.rectify_labels(f.instance_ids_left, size).astype(np.int64)
                net_found, net_fp = match(result.detections, ids, classes, o.min_px, o.min_coverage)
                fp["network"].append(net_fp)
                images_with_bark += bool((np.isfinite(result.depth_m) & (ids < 0)).any())
                k = result.intrinsics
                ctx = DetectionContext(depth_m=result.depth_m, instance_ids=ids, instance_classes=classes,
                                       fx=k.fx, fy=k.fy, cx=k.cx, cy=k.cy, full_width=perception.full_width)
                # the oracle's observation of each instance (inputs of its noise model, profile-independent)
                probe = OracleDetector(OracleOptions(fp_rate_per_image=0.0))
                probe.detect(result.left_rect, ctx)
                obs = {ob.instance_id: ob for ob in probe.last_observations}
                view_recs = {}
                for iid, hit in net_found.items():
                    raw = f.depth_left[f.instance_ids_left == iid]
                    raw = raw[np.isfinite(raw)]
                    off, inc = _angles(tree, iid, T)
                    ob = obs[iid]
                    view_recs[iid] = InstanceRecord(tree_seed, view, iid, classes[iid], int((ids == iid).sum()),
                                                    float(np.median(raw)) if raw.size else math.nan, off, inc,
                                                    ob.visible_px_full, ob.distance_m, ob.angle_rad, hit)
                for name, opts in profiles.items():
                    _oracle_draws(name, opts, o, tree_seed, view, result.left_rect, ctx, ids, classes,
                                  view_recs, fp)
                records.extend(view_recs.values())
                contexts.append((tree_seed, view, result.left_rect, ctx, ids, classes, view_recs))
        if progress is not None:
            progress(f"tree {tree_seed}: {len(views)} views done")
    fitted = None
    if o.fit:
        fitted = fit_oracle(records, float(np.mean(fp["network"])), len(fp["network"]), images_with_bark)
        opts = replace(OracleOptions(), **fitted)
        fp["fitted"] = []
        for tree_seed, view, left, ctx, ids, classes, view_recs in contexts:
            _oracle_draws("fitted", opts, o, tree_seed, view, left, ctx, ids, classes, view_recs, fp)
    models = ["network", *profiles, *(["fitted"] if fitted else [])]
    return summarize(records, fp, models, o, fitted)


def _oracle_draws(name, opts, o, tree_seed, view, left, ctx, ids, classes, view_recs, fp) -> None:
    """Run the oracle `o.oracle_draws` times on one view; store each instance's hit share and the FPs/draw."""
    hits = {iid: 0 for iid in view_recs}
    fps = 0
    for k in range(o.oracle_draws):
        seed = [o.oracle_seed + k, tree_seed, view]
        det = OracleDetector(replace(opts, seed=int(np.random.SeedSequence(seed).generate_state(1)[0])))
        found, n_fp = match(det.detect(left, ctx), ids, classes, o.min_px, o.min_coverage)
        fps += n_fp
        for iid in hits:
            hits[iid] += found.get(iid, False)
    for iid, r in view_recs.items():
        r.oracle[name] = hits[iid] / o.oracle_draws
    fp[name].append(fps / o.oracle_draws)


#: fitted parameters, their start (the default profile) and bounds (physically sensible ranges: the fit must not
#: run off along a flat ridge to a degenerate q ** 1e12 model)
FIT_START_BOUNDS = {"p_max_crook": (0.97, (0.02, 1.0)), "p_max_canker": (0.97, (0.02, 1.0)),
                    "pixels_half": (150.0, (10.0, 5000.0)), "distance_half_m": (0.8, (0.3, 1.5)),
                    "distance_width_m": (0.1, (0.02, 0.5)), "detect_quality_exponent": (0.5, (0.1, 3.0)),
                    "angle_exponent": (4.0, (0.0, 12.0))}


def _quality(x: np.ndarray, obs: np.ndarray) -> np.ndarray:
    """The oracle's observation quality q (oracle.py) of each observation row (px_full, z, angle rad, class)
    under parameter vector x (FIT_START_BOUNDS order)."""
    px_half, d_half, d_width, ang_exp = x[2], x[3], x[4], x[6]
    size = obs[:, 0] / (obs[:, 0] + px_half)
    dist = 1.0 / (1.0 + np.exp(np.minimum((obs[:, 1] - d_half) / d_width, 50.0)))
    return size * dist * np.maximum(np.cos(obs[:, 2]), 0.0) ** ang_exp


def _analytic_p(x: np.ndarray, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(P(detected with its own class), P(detected with the other class)) of each observation row under x, the
    default confusion included (oracle.py)."""
    q = _quality(x, obs)
    p_any = np.where(obs[:, 3] == 0, x[0], x[1]) * q ** x[5]
    wrong = OracleOptions().confusion_max * (1.0 - q)
    return p_any * (1.0 - wrong), p_any * wrong


def _band_index(values: np.ndarray, bands) -> np.ndarray:
    out = np.full(len(values), -1)
    for i, (lo, hi) in enumerate(bands):
        out[(values >= lo) & (values < hi)] = i
    return out


def fit_oracle(records: list[InstanceRecord], network_fp_per_image: float, n_images: int,
               n_images_with_bark: int | None = None) -> dict:
    """Fitted OracleOptions fields (module docstring), rounded to 3 significant digits (the fit is far coarser).

    Loss: per band of the distance table (weight 1), the distance tables per class, the pixel and off-axis
    tables (weight 0.5 each), instances x (mean analytic P(detect) - network's share)^2, plus a weak pull
    (0.5 x squared log ratio) towards the default profile so parameters the data cannot tell apart stay put.
    Bounded Nelder-Mead from the default profile: deterministic. The bark blobs can only appear in the
    `n_images_with_bark` images with stereo depth off the symptoms (very close views have none), so their rate
    per such image is the network's false positives less the expected wrong-class ones, over those images."""
    from scipy.optimize import minimize

    obs = np.array([[r.obs_px_full, r.obs_depth_m, r.obs_angle_rad, r.class_id] for r in records])
    hit = np.array([r.network for r in records], float)
    depth_band = _band_index(np.array([r.depth_m for r in records]), DISTANCE_BANDS_M)
    cls = obs[:, 3]
    groups = [(depth_band, 1.0), (np.where(cls == 0, depth_band, -1), 0.5),
              (np.where(cls == 1, depth_band, -1), 0.5),
              (_band_index(np.array([r.visible_px for r in records]), PIXEL_BANDS), 0.5),
              (_band_index(np.array([r.off_axis_deg for r in records]), ANGLE_BANDS_DEG), 0.5)]
    target = [(wt, idx == b, hit[idx == b].mean()) for idx, wt in groups for b in range(idx.max() + 1)
              if (idx == b).any()]
    start = np.array([v for v, _ in FIT_START_BOUNDS.values()])
    bounds = [b for _, b in FIT_START_BOUNDS.values()]
    log_start = np.log(np.maximum(start, 1e-3))

    def loss(x):
        p = _analytic_p(x, obs)[0]
        fit = sum(wt * m.sum() * (p[m].mean() - t) ** 2 for wt, m, t in target)
        return fit + 0.5 * float(np.sum((np.log(np.maximum(x, 1e-3)) - log_start) ** 2))

    res = minimize(loss, start, method="Nelder-Mead", bounds=bounds,
                   options={"maxiter": 6000, "xatol": 1e-5, "fatol": 1e-9})
    x = res.x
    r3 = lambda v: float(f"{v:.3g}")  # noqa: E731
    out: dict = {"p_detect_max_by_class": [r3(x[0]), r3(x[1])]}
    out.update({k: r3(v) for k, v in zip(list(FIT_START_BOUNDS)[2:], x[2:])})
    # every wrong-class detection is a false positive: the bark blobs make up the rest of the network's rate
    confused = float(np.sum(_analytic_p(x, obs)[1]))
    bark_images = n_images if n_images_with_bark is None else n_images_with_bark
    out["fp_rate_per_image"] = r3(max(network_fp_per_image * n_images - confused, 0.0) / max(bark_images, 1))
    return out


def _rate_table(records, models, key, bands, fmt, cls=None) -> list[dict]:
    """Per band: instance count and each model's P(detect) (oracle: mean of its draws' hit shares)."""
    rows = []
    for lo, hi in bands:
        sel = [r for r in records if lo <= getattr(r, key) < hi and (cls is None or r.class_id == cls)]
        row = {"band": fmt(lo, hi), "instances": len(sel)}
        for m in models:
            vals = [float(r.network) if m == "network" else r.oracle[m] for r in sel]
            row[m] = round(float(np.mean(vals)), 3) if vals else None
        rows.append(row)
    return rows


def _m(lo, hi):
    return f"> {lo:g} m" if hi == math.inf else f"{lo:g}-{hi:g} m"


def _deg(lo, hi):
    return f"{lo:g}-{hi:g} deg"


def _px(lo, hi):
    return f">= {lo}" if hi >= 10 ** 9 else f"{lo}-{hi}"


def summarize(records, fp, models, o: CalibrationOptions, fitted) -> dict:
    """The result dict: tables per band (all classes and per class), FPs per image, the within-0.1 check."""
    tables = {}
    for key, bands, fmt, title in (("depth_m", DISTANCE_BANDS_M, _m, "distance"),
                                   ("off_axis_deg", ANGLE_BANDS_DEG, _deg, "off_axis_angle"),
                                   ("incidence_deg", INCIDENCE_BANDS_DEG, _deg, "incidence_angle"),
                                   ("visible_px", PIXEL_BANDS, _px, "visible_pixels")):
        tables[title] = {"all": _rate_table(records, models, key, bands, fmt)}
        for c, name in CLASS_NAMES.items():
            tables[title][name] = _rate_table(records, models, key, bands, fmt, c)
    overall = {name: {m: round(float(np.mean([float(r.network) if m == "network" else r.oracle[m]
                                              for r in records if cls is None or r.class_id == cls])), 3)
                      if any(cls is None or r.class_id == cls for r in records) else None for m in models}
               for name, cls in (("all", None), *((n, c) for c, n in CLASS_NAMES.items()))}
    check = {}
    for m in models[1:]:
        diffs = [None if row[m] is None or row["network"] is None else round(row[m] - row["network"], 3)
                 for row in tables["distance"]["all"]]
        check[m] = {"differences": diffs,
                    "within_0.1": all(d is not None and abs(d) <= 0.1 for d in diffs if d is not None)}
    return {"simulated": True, "options": asdict(o), "images": len(fp["network"]), "instances": len(records),
            "fp_per_image": {m: round(float(np.mean(fp[m])), 3) for m in models},
            "p_detect": overall, "tables": tables, "distance_check": check, "fitted": fitted,
            "profiles": {p: apply_oracle_profile(OracleOptions(), p).__dict__ for p in o.profiles}}


def markdown(res: dict) -> str:
    """The report (module docstring) as markdown."""
    models = list(res["fp_per_image"])
    o = res["options"]
    out = ["# SIMULATED oracle vs detector network: P(detect) per band", "",
           f"Network `{o['model']}` (ONNX Runtime, the loop's runner, score threshold {o['score_threshold']}); "
           f"oracle profiles {', '.join(models[1:])} ({o['oracle_draws']} noise draws per view). Held-out random "
           f"trees {', '.join(map(str, o['trees']))}, views {o['first_view']}-{o['first_view'] + o['views'] - 1} "
           f"each (0.15-0.9 m, the dataset's) plus {o['close_views']} close views (0.1-0.35 m): "
           f"{res['images']} images, {res['instances']} instance sightings with >= {o['min_px']} visible px. "
           f"Detected: detections of the instance's class cover >= {o['min_coverage']:g} of its pixels.", "",
           "## Distance band (renderer's median depth of the instance), all classes: within 0.1 of the network?",
           ""]
    hdr = "| band | instances | " + " | ".join(models) + " | " + " | ".join(f"{m} - network" for m in models[1:])
    out += [hdr + " |", "|" + "---|" * (2 + len(models) + len(models) - 1)]
    for i, row in enumerate(res["tables"]["distance"]["all"]):
        cells = [_cell(row[m]) for m in models]
        diffs = []
        for m in models[1:]:
            d = res["distance_check"][m]["differences"][i]
            diffs.append("-" if d is None else f"{d:+.3f} {'ok' if abs(d) <= 0.1 else 'NO'}")
        out.append(f"| {row['band']} | {row['instances']} | " + " | ".join(cells + diffs) + " |")
    out += ["", "Every band within 0.1: " + ", ".join(
        f"{m} {'yes' if c['within_0.1'] else 'no'}" for m, c in res["distance_check"].items()), "",
            "## Overall P(detect) and false positives per image", "",
            "| | " + " | ".join(models) + " |", "|" + "---|" * (1 + len(models))]
    for name, vals in res["p_detect"].items():
        out.append(f"| P(detect), {name} | " + " | ".join(_cell(vals[m]) for m in models) + " |")
    out.append("| false positives / image | " + " | ".join(f"{res['fp_per_image'][m]:.3f}" for m in models) + " |")
    for title in ("distance", "off_axis_angle", "incidence_angle", "visible_pixels"):
        for cls, rows in res["tables"][title].items():
            if title == "distance" and cls == "all":
                continue
            out += ["", f"## {title.replace('_', ' ')}, {cls}", "",
                    "| band | instances | " + " | ".join(models) + " |", "|" + "---|" * (2 + len(models))]
            out += [f"| {r['band']} | {r['instances']} | " + " | ".join(_cell(r[m]) for m in models) + " |"
                    for r in rows]
    if res["fitted"]:
        out += ["", "## Fitted oracle parameters (--fit)", "", "| field | default | fitted |", "|---|---|---|"]
        d = OracleOptions()
        out += [f"| {k} | {getattr(d, k) or d.p_detect_max} | {v} |" for k, v in res["fitted"].items()]
    return "\n".join(out) + "\n"


def _cell(v) -> str:
    return "-" if v is None else f"{v:.2f}"


def plot(res: dict, path: Path) -> None:
    """P(detect) per band, one panel per band kind, one line per model (all classes)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    models = list(res["fp_per_image"])
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.8))
    for ax, title in zip(axes, ("distance", "off_axis_angle", "incidence_angle", "visible_pixels")):
        rows = res["tables"][title]["all"]
        x = np.arange(len(rows))
        for m in models:
            ax.plot(x, [np.nan if r[m] is None else r[m] for r in rows], marker="o", label=m)
        ax.set_xticks(x, [r["band"] for r in rows], rotation=30, fontsize=7)
        ax.set_ylim(0, 1)
        ax.set_title(f"P(detect) vs {title.replace('_', ' ')}", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("SIMULATED: oracle profiles vs the detector network, held-out trees "
                 + ", ".join(map(str, res["options"]["trees"])), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _trees(text: str) -> tuple[int, ...]:
    out = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return tuple(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m training.calibrate_oracle",
                                 description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="examples:\n" + "\n".join(__doc__.split("\n\n")[1].splitlines()))
    d = CalibrationOptions()
    ap.add_argument("--out", required=True, help="output folder (created)")
    ap.add_argument("--model", default=d.model, help=f"detector network (default {d.model})")
    ap.add_argument("--trees", default="1016-1019", help="held-out tree seeds, e.g. 1016-1019 or 1016,1020")
    ap.add_argument("--views", type=int, default=d.views, help=f"views per tree (default {d.views})")
    ap.add_argument("--first-view", type=int, default=d.first_view)
    ap.add_argument("--close-views", type=int, default=d.close_views,
                    help=f"extra views per tree 0.1-0.35 m from the target (default {d.close_views})")
    ap.add_argument("--profiles", default=",".join(d.profiles), help="oracle profiles, comma-separated")
    ap.add_argument("--oracle-draws", type=int, default=d.oracle_draws)
    ap.add_argument("--threshold", type=float, default=d.score_threshold, help="network score threshold")
    ap.add_argument("--fit", action="store_true", help="refit the oracle's parameters to the network")
    a = ap.parse_args(argv)
    try:
        o = CalibrationOptions(model=a.model, trees=_trees(a.trees), views=a.views, first_view=a.first_view,
                               close_views=a.close_views,
                               profiles=tuple(p for p in a.profiles.split(",") if p), oracle_draws=a.oracle_draws,
                               score_threshold=a.threshold, fit=a.fit)
        res = run_calibration(o, progress=lambda line: print(line, file=sys.stderr, flush=True))
    except (ValueError, FileNotFoundError) as e:
        print(f"calibrate_oracle: {e}", file=sys.stderr)
        return 2
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "oracle_calibration.json").write_text(json.dumps(res, indent=1) + "\n")
    md = markdown(res)
    (out / "oracle_calibration.md").write_text(md)
    plot(res, out / "oracle_calibration.png")
    print(md)
    if res["fitted"]:
        print("fitted OracleOptions fields (paste into pipeline/perception/oracle_profiles.py):")
        print(json.dumps(res["fitted"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
