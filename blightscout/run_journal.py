"""The run directory as a journal: every finished viewpoint is committed, so `--resume` after any stop —
Ctrl-C, a fault, a failure, or kill -9 at any moment — continues from the last complete viewpoint.

Per viewpoint k, in this order:
  1. the loop appends k's rows to metrics.csv and timing.csv and flushes them (pipeline/inspection.py);
  2. `commit` writes k's symptom crops to view_crops/, appends k's line to views.jsonl (capture id, joints,
     camera pose, detections, symptom observations, coverage, F1, phase timings, planner reason, elapsed
     time), and saves the map to checkpoint/map-<k>.npz (temporary name, then rename);
  3. the commit point: checkpoint/state.json is replaced atomically; it names viewpoint k, its map file and
     the byte length of metrics.csv, timing.csv and views.jsonl at that moment.
A process killed anywhere leaves either the old or the new state.json, and everything it names complete.
`rollback()` truncates the appended files back to the lengths it records and removes crops and maps of
viewpoints after it, so the files hold each committed viewpoint exactly once, in order. Without state.json
(killed before the first commit) the journal is empty and the run starts again at viewpoint 0.

Resuming restores the map, the views (plots and report cover the whole run) and the symptom observations
with their crops (every symptom keeps the views that saw it in earlier segments). Kill -9 is covered
(flushed data is in the kernel); files are not fsynced, so a power cut may lose the last viewpoints.
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from blightscout.rundir import RunDirError

APPENDED_FILES = ("metrics.csv", "timing.csv", "views.jsonl")
CHECKPOINT_DIR = "checkpoint"
CROPS_DIR = "view_crops"


@dataclass
class Restored:
    """What a resumed run takes over from the journal."""
    viewpoint: int                 # the last committed viewpoint (-1: nothing committed)
    grid: Any | None               # the map after it (None: nothing committed)
    views: list[Any]               # pipeline.inspection.ViewRecord, one per committed viewpoint
    observations: list[Any]        # pipeline.report.symptom_views.SymptomObservation, crops included
    elapsed_s: float               # the loop's clock (metrics.csv Time) at the last commit
    view_images: list[Any] = dataclasses.field(default_factory=list)   # SymptomViews.views (report overview)
    instances: dict | None = None  # the map's instance layer after it (InstanceMap.to_dict; None: none kept)


class RunJournal:
    """Commits and restores the viewpoints of one run directory (see the module docstring)."""

    def __init__(self, run_dir: str | Path):
        self.run_dir = Path(run_dir)
        self.ckpt = self.run_dir / CHECKPOINT_DIR
        self.crops = self.run_dir / CROPS_DIR
        self._committed_obs = 0
        self._committed_images = 0
        self.committed_viewpoint = -1
        self.committed_frames = 0

    # ---- a fresh run ------------------------------------------------------------------------------
    def reset(self) -> None:
        """Start empty (a new run in this directory): remove any earlier journal and appended files."""
        for name in APPENDED_FILES:
            (self.run_dir / name).unlink(missing_ok=True)
        for d in (self.ckpt, self.crops):
            if d.is_dir():
                for f in d.iterdir():
                    f.unlink()
        self.committed_viewpoint, self.committed_frames, self._committed_obs, self._committed_images = -1, 0, 0, 0

    # ---- per viewpoint ----------------------------------------------------------------------------
    def commit(self, rec: Any, observations: list[Any], grid: Any, elapsed_s: float,
               view_images: list[Any] = (), instances: Any | None = None) -> None:
        """Commit viewpoint `rec.viewpoint` (a ViewRecord): its new symptom observations and view images
        (those of `observations` / `view_images` added since the last commit: SymptomViews.observations and
        .views), the map after it (and its instance layer, a pipeline.mapping.instances.InstanceMap, when
        given), and where the appended files end."""
        k = int(rec.viewpoint)
        self.ckpt.mkdir(exist_ok=True)
        self.crops.mkdir(exist_ok=True)
        new = observations[self._committed_obs:]
        obs_rows = []
        for i, o in enumerate(new):
            crop = ""
            if o.crop_png:
                crop = f"{CROPS_DIR}/v{k:04d}-{i:02d}.png"
                (self.run_dir / crop).write_bytes(o.crop_png)
            obs_rows.append(_observation_row(o, crop))
        image_rows = []
        for i, v in enumerate(view_images[self._committed_images:]):
            name = f"{CROPS_DIR}/v{k:04d}-view{i:02d}.png"
            ok, png = cv2.imencode(".png", cv2.cvtColor(v.image_rgb, cv2.COLOR_RGB2BGR))
            if ok:
                (self.run_dir / name).write_bytes(png.tobytes())
                image_rows.append(_observation_row(v, name, skip="image_rgb"))
        line = {"viewpoint": k, "capture_id": rec.capture_id, "elapsed_s": float(elapsed_s),
                "q_rad": _list(rec.q), "T_map_cam": _list(rec.T_map_cam),
                "n_detections": int(rec.n_detections), "detections": list(getattr(rec, "detections", [])),
                "coverage": float(rec.coverage), "mean_f1": rec.mean_f1, "mean_f1_strict": rec.mean_f1_strict,
                "timings_s": {p: float(v) for p, v in rec.timings_s.items()}, "planner_reason": rec.planner_reason,
                "best_gain": getattr(rec, "best_gain", None), "observations": obs_rows, "view_images": image_rows}
        with open(self.run_dir / "views.jsonl", "a", encoding="utf-8") as f:
            f.write(json.dumps(line) + "\n")
        map_name = f"map-{k:04d}.npz"
        tmp = self.ckpt / f".{map_name}.tmp"
        grid.save_npz(tmp)
        tmp.replace(self.ckpt / map_name)
        state = {"viewpoint": k, "map": map_name, "frames_integrated": int(grid.frames_integrated),
                 "elapsed_s": float(elapsed_s), "observations": len(observations), "view_images": len(view_images),
                 "lengths": {n: _size(self.run_dir / n) for n in APPENDED_FILES}}
        if instances is not None:
            state["instances"] = f"instances-{k:04d}.json"
            tmp = self.ckpt / f".{state['instances']}.tmp"
            tmp.write_text(json.dumps(instances.to_dict()))
            tmp.replace(self.ckpt / state["instances"])
        tmp = self.ckpt / ".state.json.tmp"
        tmp.write_text(json.dumps(state, indent=1))
        tmp.replace(self.ckpt / "state.json")        # <- the commit point
        for old in [*self.ckpt.glob("map-*.npz"), *self.ckpt.glob("instances-*.json")]:
            if old.name not in (map_name, state.get("instances")):
                old.unlink(missing_ok=True)
        self.committed_viewpoint, self.committed_frames = k, int(grid.frames_integrated)
        self._committed_obs, self._committed_images = len(observations), len(view_images)

    # ---- after any stop ---------------------------------------------------------------------------
    def state(self) -> dict | None:
        f = self.ckpt / "state.json"
        if not f.exists():
            return None
        try:
            return json.loads(f.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise RunDirError(f"{f}: the run's checkpoint is unreadable ({e})") from None

    def rollback(self) -> int:
        """Cut every appended file back to the last commit; returns its viewpoint (-1: none)."""
        st = self.state()
        if st is None:
            self.reset()
            return -1
        for name, length in st["lengths"].items():
            f = self.run_dir / name
            if f.exists() and f.stat().st_size > length:
                with open(f, "r+b") as fh:
                    fh.truncate(length)
            elif _size(f) < length:
                raise RunDirError(f"{f}: shorter ({_size(f)} bytes) than at the last checkpoint ({length} "
                                  "bytes); the run directory was changed by hand, cannot resume")
        k = int(st["viewpoint"])
        if self.crops.is_dir():
            for c in self.crops.glob("v*.png"):
                if _viewpoint_of(c) > k:
                    c.unlink()
        for f in self.ckpt.iterdir():
            if f.name not in ("state.json", st["map"], st.get("instances")):
                f.unlink(missing_ok=True)
        self.committed_viewpoint, self.committed_frames = k, int(st.get("frames_integrated", 0))
        self._committed_obs = int(st.get("observations", 0))
        self._committed_images = int(st.get("view_images", 0))
        return k

    def restore(self) -> Restored:
        """Roll back, then load the committed map, views and symptom observations."""
        from pipeline.inspection import ViewRecord
        from pipeline.mapping.grid import SemanticOccupancyGrid
        from pipeline.report.symptom_views import SymptomObservation, ViewImage

        k = self.rollback()
        if k < 0:
            return Restored(-1, None, [], [], 0.0)
        st = self.state()
        grid = SemanticOccupancyGrid.load_npz(self.ckpt / st["map"])
        views, obs, images = [], [], []
        for n, text in enumerate((self.run_dir / "views.jsonl").read_text(encoding="utf-8").splitlines()):
            try:
                d = json.loads(text)
            except json.JSONDecodeError as e:
                raise RunDirError(f"{self.run_dir / 'views.jsonl'}: line {n + 1} is not JSON ({e})") from None
            views.append(ViewRecord(
                viewpoint=int(d["viewpoint"]), capture_id=d["capture_id"], T_map_cam=_array(d["T_map_cam"]),
                q=_array(d["q_rad"]), n_detections=int(d["n_detections"]), coverage=float(d["coverage"]),
                mean_f1=d["mean_f1"], mean_f1_strict=d["mean_f1_strict"], timings_s=dict(d["timings_s"]),
                planner_reason=d["planner_reason"], detections=list(d.get("detections", [])),
                best_gain=d.get("best_gain")))
            for o in d["observations"]:
                obs.append(_observation(SymptomObservation, o, self.run_dir))
            for v in d.get("view_images", []):
                png = np.frombuffer((self.run_dir / v["crop"]).read_bytes(), dtype=np.uint8)
                rgb = cv2.cvtColor(cv2.imdecode(png, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
                images.append(_observation(ViewImage, {**v, "image_rgb": rgb}, self.run_dir))
        if [v.viewpoint for v in views] != list(range(k + 1)):
            raise RunDirError(f"{self.run_dir / 'views.jsonl'}: viewpoints {[v.viewpoint for v in views]} are not "
                              f"contiguous up to the checkpoint's {k}")
        return Restored(k, grid, views, obs, float(st.get("elapsed_s", 0.0)), images, self.committed_instances())

    def committed_instances(self) -> dict | None:
        """The instance layer as of the last commit (InstanceMap.to_dict), None when none was kept."""
        st = self.state()
        if st is None or not st.get("instances"):
            return None
        f = self.ckpt / st["instances"]
        try:
            return json.loads(f.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise RunDirError(f"{f}: the run's instance checkpoint is unreadable ({e})") from None

    def committed_grid(self) -> Any | None:
        """The map as of the last commit (None: nothing committed)."""
        from pipeline.mapping.grid import SemanticOccupancyGrid

        st = self.state()
        return None if st is None else SemanticOccupancyGrid.load_npz(self.ckpt / st["map"])


def _observation_row(o: Any, crop: str, skip: str = "crop_png") -> dict:
    """A SymptomObservation (or ViewImage) as JSON: every field (arrays as lists) but `skip`, the image,
    which is the PNG file `crop`."""
    row: dict = {"crop": crop}
    for f in dataclasses.fields(o):
        if f.name == skip:
            continue
        v = getattr(o, f.name)
        row[f.name] = np.asarray(v).tolist() if isinstance(v, (np.ndarray, tuple)) else _scalar(v)
    return row


def _observation(cls: Any, row: dict, run_dir: Path) -> Any:
    """The SymptomObservation of a journal row (fields the class no longer has are ignored; new ones default)."""
    kw = {}
    for f in dataclasses.fields(cls):
        if f.name == "crop_png":
            kw[f.name] = (run_dir / row["crop"]).read_bytes() if row.get("crop") else b""
        elif f.name == "image_rgb":
            kw[f.name] = row[f.name]
        elif f.name in row:
            v = row[f.name]
            if isinstance(v, list):      # arrays were written as lists; tuples (a box) stay tuples
                v = np.asarray(v, dtype=float) if "ndarray" in str(f.type) else tuple(v)
            kw[f.name] = v
    return cls(**kw)


def _scalar(v: Any) -> Any:
    return v.item() if isinstance(v, np.generic) else v


def _size(f: Path) -> int:
    try:
        return f.stat().st_size
    except FileNotFoundError:
        return 0


def _viewpoint_of(crop: Path) -> int:
    try:
        return int(crop.stem[1:].split("-")[0])
    except ValueError:
        return 1 << 30       # not ours: removed with the uncommitted ones


def _list(a: Any) -> list | None:
    return None if a is None else np.asarray(a, dtype=float).tolist()


def _array(v: Any) -> np.ndarray | None:
    return None if v is None else np.asarray(v, dtype=float)
