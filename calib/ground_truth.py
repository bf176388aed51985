"""Ground-truth symptom positions in the paper's GT YAML format (UPSTREAM.md §4.7).

The format (``metrics/gt_points/*.yaml`` of the paper's code)::

    # ArUco Marker Positions          <- comment lines are informational
    frame_id: husky/a200_base_footprint
    markers:
      - id: 0                         # marker / symptom id (int, unique in the file)
        class_id: 0                   # 0 = shepherd's crook, 1 = canker
        position: {x: 0.34, y: -0.64, z: 1.03}   # metres, in frame_id
        last_seen: 0.0                # seconds, optional, informational only

Only ``id``, ``class_id`` and ``position`` carry meaning; ``last_seen`` is kept when present so a file
round-trips. The paper's five simulated trees and the lab tree are bundled as package data
(``calib/data/gt/``); :func:`bundled_ground_truth_path` names them.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

#: Class ids of the paper (UPSTREAM.md §1.6).
CLASS_SHEPHERDS_CROOK = 0
CLASS_CANKER = 1
CLASS_NAMES = {CLASS_SHEPHERDS_CROOK: "shepherds_crook", CLASS_CANKER: "canker"}

#: Directory of the bundled GT files (package data).
GT_DATA_DIR = Path(__file__).resolve().parent / "data" / "gt"

#: Names of the bundled GT files (without ``.yaml``).
BUNDLED_GT_NAMES = ("sim_tree_1_gt", "sim_tree_2_gt", "sim_tree_3_gt", "sim_tree_4_gt", "sim_tree_5_gt",
                    "aruco_gt_points_lab")

DEFAULT_FRAME_ID = "husky/a200_base_footprint"


class GroundTruthFormatError(ValueError):
    """A GT YAML file (or GT object) is malformed; the message names the file and the key."""


@dataclass(frozen=True)
class GTMarker:
    """One ground-truth symptom: its id, class (0 crook / 1 canker) and position (3,) in metres."""

    id: int
    class_id: int
    position: np.ndarray
    last_seen: float | None = None

    def __post_init__(self) -> None:
        pos = np.asarray(self.position, dtype=np.float64).reshape(-1)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise GroundTruthFormatError(f"GTMarker {self.id}: position must be 3 finite numbers, got {self.position!r}")
        if self.class_id not in CLASS_NAMES:
            raise GroundTruthFormatError(
                f"GTMarker {self.id}: class_id must be one of {sorted(CLASS_NAMES)}, got {self.class_id!r}")
        object.__setattr__(self, "position", pos)

    @property
    def class_name(self) -> str:
        return CLASS_NAMES[self.class_id]


@dataclass(frozen=True)
class GroundTruth:
    """All ground-truth symptoms of one tree, positions in frame ``frame_id``."""

    frame_id: str
    markers: tuple[GTMarker, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        object.__setattr__(self, "markers", tuple(self.markers))
        ids = [m.id for m in self.markers]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise GroundTruthFormatError(f"GroundTruth: duplicate marker ids {dup}")

    def __len__(self) -> int:
        return len(self.markers)

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) float64 positions in metres."""
        return np.array([m.position for m in self.markers], dtype=np.float64).reshape(-1, 3)

    @property
    def class_ids(self) -> np.ndarray:
        """(N,) int class ids."""
        return np.array([m.class_id for m in self.markers], dtype=np.int64)

    @property
    def ids(self) -> np.ndarray:
        return np.array([m.id for m in self.markers], dtype=np.int64)

    def of_class(self, class_id: int) -> list[GTMarker]:
        return [m for m in self.markers if m.class_id == class_id]

    def count(self, class_id: int) -> int:
        return len(self.of_class(class_id))


def _require(mapping: object, key: str, where: str) -> object:
    if not isinstance(mapping, dict):
        raise GroundTruthFormatError(f"{where}: expected a mapping, got {type(mapping).__name__}")
    if key not in mapping:
        raise GroundTruthFormatError(f"{where}: missing key '{key}'")
    return mapping[key]


def _as_int(value: object, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise GroundTruthFormatError(f"{where}: expected an integer, got {value!r}")
    return int(value)


def _as_float(value: object, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise GroundTruthFormatError(f"{where}: expected a number, got {value!r}")
    return float(value)


def parse_ground_truth(data: object, source: str = "<data>") -> GroundTruth:
    """Build a :class:`GroundTruth` from the parsed YAML document ``data``; errors name ``source`` and the key."""
    frame_id = _require(data, "frame_id", source)
    if not isinstance(frame_id, str) or not frame_id:
        raise GroundTruthFormatError(f"{source}: key 'frame_id' must be a non-empty string, got {frame_id!r}")
    markers_raw = _require(data, "markers", source)
    if markers_raw is None:
        markers_raw = []
    if not isinstance(markers_raw, list):
        raise GroundTruthFormatError(f"{source}: key 'markers' must be a list, got {type(markers_raw).__name__}")
    markers = []
    for i, item in enumerate(markers_raw):
        where = f"{source}: markers[{i}]"
        mid = _as_int(_require(item, "id", where), f"{where}.id")
        cid = _as_int(_require(item, "class_id", where), f"{where}.class_id")
        if cid not in CLASS_NAMES:
            raise GroundTruthFormatError(f"{where}.class_id: must be 0 (shepherd's crook) or 1 (canker), got {cid}")
        pos_raw = _require(item, "position", where)
        pos = [_as_float(_require(pos_raw, k, f"{where}.position"), f"{where}.position.{k}") for k in ("x", "y", "z")]
        if not all(np.isfinite(pos)):
            raise GroundTruthFormatError(f"{where}.position: must be finite, got {pos}")
        last_seen = item.get("last_seen")
        if last_seen is not None:
            last_seen = _as_float(last_seen, f"{where}.last_seen")
        markers.append(GTMarker(mid, cid, np.array(pos), last_seen))
    try:
        return GroundTruth(frame_id, tuple(markers))
    except GroundTruthFormatError as e:
        raise GroundTruthFormatError(f"{source}: {e}") from None


def load_ground_truth(path: str | Path) -> GroundTruth:
    """Read a GT YAML file in the paper's format; raises GroundTruthFormatError naming the file and key."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise GroundTruthFormatError(f"{path}: cannot read ground-truth file ({e.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise GroundTruthFormatError(f"{path}: not valid YAML ({e})") from None
    return parse_ground_truth(data, str(path))


def ground_truth_to_yaml(gt: GroundTruth, comment: str | None = "Ground truth symptom positions") -> str:
    """The paper's GT YAML text for ``gt`` (comment header, frame_id, markers with x/y/z)."""
    lines = []
    if comment:
        lines += [f"# {c}" for c in comment.splitlines()]
    lines.append(f"# Reference frame: {gt.frame_id}")
    lines.append(f"frame_id: {gt.frame_id}")
    if not gt.markers:
        lines.append("markers: []")
    else:
        lines.append("markers:")
    for m in gt.markers:
        x, y, z = (repr(float(v)) for v in m.position)
        lines += [f"  - id: {m.id}", f"    class_id: {m.class_id}", "    position:",
                  f"      x: {x}", f"      y: {y}", f"      z: {z}"]
        if m.last_seen is not None:
            lines.append(f"    last_seen: {float(m.last_seen)!r}")
    return "\n".join(lines) + "\n"


def save_ground_truth(gt: GroundTruth, path: str | Path, comment: str | None = "Ground truth symptom positions") -> Path:
    """Write ``gt`` to ``path`` in the paper's GT YAML format (positions at full float precision)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(ground_truth_to_yaml(gt, comment))
    return path


def bundled_ground_truth_path(name: str | int) -> Path:
    """Path of a bundled GT file: an int N -> ``sim_tree_N_gt.yaml``; or a name from BUNDLED_GT_NAMES."""
    if isinstance(name, int):
        name = f"sim_tree_{name}_gt"
    name = name.removesuffix(".yaml")
    if name not in BUNDLED_GT_NAMES:
        raise ValueError(f"bundled ground truth: unknown name {name!r}; expected one of {BUNDLED_GT_NAMES}")
    return GT_DATA_DIR / f"{name}.yaml"


def load_bundled_ground_truth(name: str | int) -> GroundTruth:
    """Load a bundled GT file (see :func:`bundled_ground_truth_path`)."""
    return load_ground_truth(bundled_ground_truth_path(name))
