"""The grower's overview pictures: the tree as seen from the row, and the best wide photo, both with the
symptoms' numbers on them (the same numbers as the report's table).

`plot_tree_from_row`: the map's occupied voxels projected onto the plane the person faces (across the row:
their left to right; up: height above the ground), the trunk's axis and each symptom's number;
`plot_tree_from_above`: the view from above with the clock face around the trunk (12 o'clock straight ahead,
6 o'clock facing the row) and distance rings. `photo_overview`: the kept camera view showing the most symptoms,
exposure normalised, with a numbered ring where each symptom projects (drawn even where a branch hides it).

Numbers never overlap: where symptoms cluster, their labels move apart and a leader line joins each to its
symptom's point (pipeline/report/labels.py). Each picture function returns the labels' placements in the
saved image's pixels (x right, y down), so tests can check them.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pipeline.mapping.config import CLASS_CANKER, CLASS_SHEPHERDS_CROOK
from pipeline.report.facts import CLASS_NAMES
from pipeline.report.labels import Placement, place_labels
from pipeline.report.layout import fix_axes_box, tight_layout
from pipeline.report.symptoms import CLASS_COLORS, _mpl
from pipeline.report.symptom_views import ViewImage, normalise_exposure
from pipeline.report.tree_location import TreeFrame

SYMPTOM_CLASSES = (CLASS_SHEPHERDS_CROOK, CLASS_CANKER)
DPI = 100
LABEL_AREA_PT2 = 300.0          # matplotlib marker area of a number's disc (points^2)
LABEL_RADIUS_PX = math.sqrt(LABEL_AREA_PT2) / 2 * DPI / 72 + 1.0   # its radius in saved pixels, edge included


def _hex_to_bgr(h: str) -> tuple[int, int, int]:
    return int(h[5:7], 16), int(h[3:5], 16), int(h[1:3], 16)


def _projected(grid: Any, frame: TreeFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Occupied voxels as (across, ahead, height, class id): metres to the person's right of the trunk, metres
    beyond it (away from the row), metres above the ground."""
    centers = grid.occupied_voxel_centers()
    idx = np.argwhere(grid.occupied_mask())
    classes = grid.class_ids[tuple(idx.T)] if len(idx) else np.zeros(0, int)
    if len(centers) == 0:
        z = np.zeros(0)
        return z, z, z, classes
    rel = centers[:, :2] - np.asarray(frame.trunk_xy, float)
    return rel @ frame.right, rel @ frame.forward, centers[:, 2] - frame.ground_z, classes


def _symptom_xy(s: Any, frame: TreeFrame) -> tuple[float, float, float]:
    r = np.asarray(s.position_m[:2], float) - np.asarray(frame.trunk_xy, float)
    return float(r @ frame.right), float(r @ frame.forward), float(s.position_m[2] - frame.ground_z)


def _scatter_map(ax: Any, u: np.ndarray, v: np.ndarray, classes: np.ndarray) -> None:
    wood = ~np.isin(classes, SYMPTOM_CLASSES)
    ax.scatter(u[wood], v[wood], s=6, c="#9a8f80", alpha=0.45, linewidths=0)
    for cid in SYMPTOM_CLASSES:
        sel = classes == cid
        if sel.any():
            ax.scatter(u[sel], v[sel], s=10, c=CLASS_COLORS[cid], alpha=0.7, linewidths=0)


def _numbers(fig: Any, ax: Any, points: list[tuple[float, float, Any]]) -> list[tuple[int, Placement]]:
    """Draw each symptom's numbered disc at (u, v) (data units), moved apart with a leader line where they would
    overlap; call after the layout is final. Returns (number, placement) in saved-image pixels (y down)."""
    if not points:
        return []
    fix_axes_box(ax)                        # the axes' box and aspect: data -> pixels is final now
    to_px = ax.transData
    height = fig.bbox.height
    anchors = to_px.transform(np.array([(u, v) for u, v, _ in points], float))
    x0, y0, x1, y1 = ax.bbox.extents
    placed = place_labels(anchors, LABEL_RADIUS_PX, (x0, y0, x1, y1))
    back = to_px.inverted()
    out = []
    for (u, v, s), p in zip(points, placed):
        color = CLASS_COLORS.get(s.class_id, "k")
        cu, cv = back.transform(p.center)
        if p.moved:
            ax.plot([u, cu], [v, cv], color=color, lw=1.2, zorder=5, clip_on=False)
            ax.scatter([u], [v], s=14, c=color, edgecolors="k", linewidths=0.5, zorder=5, clip_on=False)
        ax.scatter([cu], [cv], s=LABEL_AREA_PT2, facecolors="white", edgecolors=color, linewidths=2, zorder=6,
                   clip_on=False)
        ax.annotate(str(s.number), (cu, cv), ha="center", va="center", fontsize=9, fontweight="bold", zorder=7,
                    annotation_clip=False)
        # display pixels have y up from the bottom; the saved image's rows go down
        out.append((s.number, Placement((p.anchor[0], height - p.anchor[1]), (p.center[0], height - p.center[1]),
                                        p.radius)))
    return out


def _legend(fig: Any, plt: Any, simulated: bool) -> None:
    handles = [plt.Line2D([], [], marker="o", ls="", mfc="white", mec=CLASS_COLORS[k], mew=2, label=CLASS_NAMES[k])
               for k in SYMPTOM_CLASSES]
    fig.legend(handles=handles, loc="lower center", ncol=2)
    if simulated:
        fig.suptitle("SIMULATED tree", color="#8a6d00")


def plot_tree_from_row(grid: Any, frame: TreeFrame, symptoms: list[Any], path: Path,
                       simulated: bool = False) -> list[tuple[int, Placement]]:
    """The map as the person in the row sees the tree (module docstring); `symptoms` need .number,
    .class_id, .position_m. Returns the labels' placements (saved-image pixels)."""
    plt = _mpl()
    across, _, height, classes = _projected(grid, frame)
    fig, ax = plt.subplots(figsize=(6.4, 7.6), dpi=DPI)
    _scatter_map(ax, across, height, classes)
    z_top = float(max(height.max() if len(height) else 1.0, 1.0)) + 0.1
    ax.plot([0, 0], [0, z_top], color="#5b4636", lw=2.5, alpha=0.8)
    ax.axhline(0, color="#6b8e23", lw=2)
    ax.set_xlim(-0.7, 0.7)
    ax.set_ylim(-0.05, z_top)
    ax.set_xlabel("your left  <-  trunk  ->  your right [m]")
    ax.set_ylabel("height above the ground [m]")
    ax.set_title("the tree as you see it from the row")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    _legend(fig, plt, simulated)
    tight_layout(fig, rect=(0, 0.05, 1, 0.96))
    labels = _numbers(fig, ax, [(x, h, s) for s in symptoms for x, _, h in [_symptom_xy(s, frame)]])
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return labels


def plot_tree_from_above(grid: Any, frame: TreeFrame, symptoms: list[Any], path: Path,
                         simulated: bool = False) -> list[tuple[int, Placement]]:
    """The map from above with the clock face around the trunk, the row at the bottom (6 o'clock). Returns
    the labels' placements (saved-image pixels)."""
    plt = _mpl()
    across, ahead, _, classes = _projected(grid, frame)
    fig, top = plt.subplots(figsize=(6.4, 7.0), dpi=DPI)
    _scatter_map(top, across, ahead, classes)
    lim = 0.7
    for r in (0.25, 0.5):
        top.add_patch(plt.Circle((0, 0), r, fill=False, ls=":", ec="#888"))
        top.annotate(f"{r:.2f} m", (0.01, -r), fontsize=8, color="#666", ha="left", va="top")
    for hour in range(1, 13):
        a = np.radians(hour * 30.0)
        top.annotate(str(hour), (0.62 * np.sin(a), 0.62 * np.cos(a)), ha="center", va="center", fontsize=11,
                     color="#333")
    top.scatter([0], [0], s=120, c="#5b4636", zorder=4)
    top.annotate("the row: you stand here", (0, -lim + 0.02), ha="center", va="bottom", fontsize=10)
    top.set_xlim(-lim, lim)
    top.set_ylim(-lim, lim)
    top.set_aspect("equal")
    top.set_title("from above: the clock face around the trunk")
    top.set_xticks([])
    top.set_yticks([])
    _legend(fig, plt, simulated)
    tight_layout(fig, rect=(0, 0.05, 1, 0.96))
    labels = _numbers(fig, top, [(x, y, s) for s in symptoms for x, y, _ in [_symptom_xy(s, frame)]])
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return labels


def photo_overview(view: ViewImage, symptoms: list[Any], path: Path, simulated: bool = False
                   ) -> list[tuple[int, Placement]]:
    """Write the numbered photo; returns the placements (image pixels) of the symptoms marked on it (those
    that project into the image), so len() is how many it shows."""
    img = np.ascontiguousarray(normalise_exposure(view.image_rgb)[:, :, ::-1])  # BGR for OpenCV drawing
    pts = np.array([s.position_m for s in symptoms], float).reshape(-1, 3)
    uv, inside = view.project(pts) if len(pts) else (np.zeros((0, 2)), np.zeros(0, bool))
    r = max(11, img.shape[1] // 45)
    shown = [(s, p) for s, p, ok in zip(symptoms, uv, inside) if ok]
    h, w = img.shape[:2]
    placed = place_labels(np.array([p for _, p in shown], float).reshape(-1, 2), r + 1, (0, 26, w, h))
    for (s, _), p in zip(shown, placed):          # leader lines and anchor dots first, discs over them
        if p.moved:
            color = _hex_to_bgr(CLASS_COLORS.get(s.class_id, "#000000"))
            a, c = tuple(int(round(v)) for v in p.anchor), tuple(int(round(v)) for v in p.center)
            cv2.line(img, a, c, (255, 255, 255), 3, cv2.LINE_AA)
            cv2.line(img, a, c, color, 1, cv2.LINE_AA)
            cv2.circle(img, a, 3, color, -1, cv2.LINE_AA)
    for (s, _), p in zip(shown, placed):
        c = tuple(int(round(v)) for v in p.center)
        cv2.circle(img, c, r, (255, 255, 255), -1, cv2.LINE_AA)
        cv2.circle(img, c, r, _hex_to_bgr(CLASS_COLORS.get(s.class_id, "#000000")), 2, cv2.LINE_AA)
        text = str(s.number)
        (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.55, 2)
        cv2.putText(img, text, (c[0] - tw // 2, c[1] + th // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 2,
                    cv2.LINE_AA)
    label = f"view {view.viewpoint + 1}" + (" - SIMULATED image" if simulated else "")
    cv2.putText(img, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
    cv2.imwrite(str(path), img)
    return [(s.number, p) for (s, _), p in zip(shown, placed)]
