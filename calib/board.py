"""Calibration targets: the ChArUco board and the ArUco marker sheet, as OpenCV objects and printable files.

Board frame (OpenCV >= 4.6 ChArUco convention): origin at the board's outer top-left corner, x along the
``squares_x`` columns, y along the ``squares_y`` rows, z into the board; inner chessboard corner k sits at
``((k % (squares_x-1)) + 1, (k // (squares_x-1)) + 1) * square_m``.

Printing: the image is ``squares * square_m`` at ``dpi`` dots per inch (plus a white quiet zone); check the
printed square size with a ruler and pass the measured value to ``calib stereo --square-mm``.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

#: Every predefined ArUco dictionary of OpenCV by name (the paper's markers are DICT_4X4_50, UPSTREAM.md §10).
#: OpenCV spells some AprilTag names twice (DICT_APRILTAG_36h11 / DICT_APRILTAG_36H11): both are accepted.
DICTIONARIES = {name: getattr(cv2.aruco, name) for name in sorted(
    (n for n in dir(cv2.aruco) if n.startswith("DICT_") and isinstance(getattr(cv2.aruco, n), int)),
    key=lambda n: (getattr(cv2.aruco, n), n))}

MM_PER_INCH = 25.4


def parse_squares(text: str) -> tuple[int, int]:
    """``"8x11"`` -> (8, 11) = (columns, rows); ValueError naming the flag otherwise."""
    try:
        a, b = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise ValueError(f"--squares: expected COLSxROWS such as 8x11, got {text!r}") from None
    return a, b


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board: ``squares_x`` columns x ``squares_y`` rows of ``square_m`` squares, ArUco markers of
    side ``marker_m`` (in the white squares) from ``dictionary``; ``legacy_pattern`` for boards made by
    OpenCV <= 4.5 with an even row count."""

    squares_x: int = 8
    squares_y: int = 11
    square_m: float = 0.025
    marker_m: float = 0.018
    dictionary: str = "DICT_4X4_50"
    legacy_pattern: bool = False

    def __post_init__(self) -> None:
        if self.squares_x < 3 or self.squares_y < 3:
            raise ValueError(f"squares: must be at least 3x3, got {self.squares_x}x{self.squares_y}")
        if not self.square_m > 0:
            raise ValueError(f"square_m: must be > 0, got {self.square_m}")
        if not 0 < self.marker_m < self.square_m:
            raise ValueError(f"marker_m: must be in (0, square_m={self.square_m}), got {self.marker_m}")
        if self.dictionary not in DICTIONARIES:
            raise ValueError(f"dictionary: must be one of {sorted(DICTIONARIES)}, got {self.dictionary!r}")
        n_markers = self.squares_x * self.squares_y // 2
        cap = cv2.aruco.getPredefinedDictionary(DICTIONARIES[self.dictionary]).bytesList.shape[0]
        if n_markers > cap:
            raise ValueError(f"squares: a {self.squares_x}x{self.squares_y} board needs {n_markers} markers, "
                             f"{self.dictionary} has only {cap}")

    @classmethod
    def from_cli(cls, squares: str, square_mm: float, marker_mm: float, **kw) -> "BoardSpec":
        sx, sy = parse_squares(squares)
        return cls(sx, sy, square_mm / 1000.0, marker_mm / 1000.0, **kw)

    @property
    def size_m(self) -> tuple[float, float]:
        """Board (width, height) in metres."""
        return self.squares_x * self.square_m, self.squares_y * self.square_m

    @property
    def n_corners(self) -> int:
        """Number of inner chessboard (ChArUco) corners."""
        return (self.squares_x - 1) * (self.squares_y - 1)

    @property
    def n_markers(self) -> int:
        return self.squares_x * self.squares_y // 2

    def describe(self) -> str:
        return (f"{self.squares_x}x{self.squares_y} ChArUco, {self.square_m * 1e3:g} mm squares, "
                f"{self.marker_m * 1e3:g} mm {self.dictionary} markers")


def aruco_dictionary(name: str = "DICT_4X4_50") -> cv2.aruco.Dictionary:
    if name not in DICTIONARIES:
        raise ValueError(f"dictionary: must be one of {sorted(DICTIONARIES)}, got {name!r}")
    return cv2.aruco.getPredefinedDictionary(DICTIONARIES[name])


def make_charuco_board(spec: BoardSpec) -> cv2.aruco.CharucoBoard:
    """The OpenCV ChArUco board object of ``spec`` (lengths in metres)."""
    board = cv2.aruco.CharucoBoard((spec.squares_x, spec.squares_y), spec.square_m, spec.marker_m,
                                   aruco_dictionary(spec.dictionary))
    if spec.legacy_pattern:
        board.setLegacyPattern(True)
    return board


def board_corners_m(spec: BoardSpec) -> np.ndarray:
    """(n_corners, 3) inner corner positions in the board frame (m), indexed by ChArUco corner id."""
    return np.asarray(make_charuco_board(spec).getChessboardCorners(), dtype=np.float64).reshape(-1, 3)


def render_board_image(spec: BoardSpec, px_per_m: float, margin_px: int = 0) -> np.ndarray:
    """The board as a grey uint8 image at ``px_per_m`` px per metre (board extents exactly
    ``size_m * px_per_m`` px, plus ``margin_px`` of white on each side)."""
    w, h = (int(round(s * px_per_m)) for s in spec.size_m)
    img = make_charuco_board(spec).generateImage((w, h), marginSize=0, borderBits=1)
    if margin_px:
        img = cv2.copyMakeBorder(img, margin_px, margin_px, margin_px, margin_px, cv2.BORDER_CONSTANT, value=255)
    return img


def render_marker_plate(dictionary: str, marker_id: int, px_per_marker: int, border_fraction: float = 0.1
                        ) -> np.ndarray:
    """One ArUco marker (black code of ``px_per_marker`` px) on a white plate with a border of
    ``border_fraction`` of the code size on each side (the paper's plates: 5 cm code + 5 mm border)."""
    code = cv2.aruco.generateImageMarker(aruco_dictionary(dictionary), int(marker_id), int(px_per_marker))
    b = int(round(border_fraction * px_per_marker))
    return cv2.copyMakeBorder(code, b, b, b, b, cv2.BORDER_CONSTANT, value=255)


def _save_pdf(img: np.ndarray, path: Path, width_m: float, height_m: float) -> None:
    """A PDF page of exactly the image's physical size (matplotlib; a print at 100 % keeps the scale)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(width_m / MM_PER_INCH * 1000, height_m / MM_PER_INCH * 1000))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.imshow(img, cmap="gray", vmin=0, vmax=255, interpolation="nearest")
    ax.set_axis_off()
    fig.savefig(path, format="pdf")
    plt.close(fig)


def write_board_files(spec: BoardSpec, out_dir: str | Path, dpi: int = 300, margin_mm: float = 10.0,
                      pdf: bool = True) -> dict[str, Path]:
    """Write ``charuco_board.png`` (+ ``.pdf``) of ``spec`` at ``dpi`` with a white quiet zone of
    ``margin_mm``, and ``charuco_board.json`` with the parameters a later ``calib stereo`` needs."""
    if dpi < 72:
        raise ValueError(f"dpi: must be >= 72, got {dpi}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    px_per_m = dpi / MM_PER_INCH * 1000.0
    margin_px = int(round(margin_mm / 1000.0 * px_per_m))
    img = render_board_image(spec, px_per_m, margin_px)
    paths = {"board_png": out / "charuco_board.png"}
    cv2.imwrite(str(paths["board_png"]), img)
    if pdf:
        paths["board_pdf"] = out / "charuco_board.pdf"
        _save_pdf(img, paths["board_pdf"], img.shape[1] / px_per_m, img.shape[0] / px_per_m)
    params = {**asdict(spec), "square_mm": spec.square_m * 1e3, "marker_mm": spec.marker_m * 1e3,
              "dpi": dpi, "margin_mm": margin_mm, "image_px": [img.shape[1], img.shape[0]],
              "printed_size_mm": [round(img.shape[1] / px_per_m * 1e3, 2), round(img.shape[0] / px_per_m * 1e3, 2)],
              "n_corners": spec.n_corners, "n_markers": spec.n_markers,
              "note": "print at 100 % (no fit-to-page), measure a square, pass it as --square-mm"}
    paths["board_json"] = out / "charuco_board.json"
    paths["board_json"].write_text(json.dumps(params, indent=2) + "\n")
    return paths


def write_marker_sheet(out_dir: str | Path, ids: list[int] | range = range(12), marker_mm: float = 50.0,
                       dictionary: str = "DICT_4X4_50", dpi: int = 300, page_mm: tuple[float, float] = (210.0, 297.0),
                       pdf: bool = True) -> dict[str, Path]:
    """Write ArUco marker sheets (``aruco_sheet_N.png`` / ``.pdf``, A4 by default) with ``marker_mm`` codes on
    plates with a 10 % white border and the id printed under each, plus ``aruco_sheet.json``."""
    ids = [int(i) for i in ids]
    d = aruco_dictionary(dictionary)
    n_dict = d.bytesList.shape[0]
    bad = [i for i in ids if not 0 <= i < n_dict]
    if bad:
        raise ValueError(f"ids: {dictionary} has ids 0..{n_dict - 1}, got {bad}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    px_per_mm = dpi / MM_PER_INCH
    page_w, page_h = (int(round(v * px_per_mm)) for v in page_mm)
    code_px = int(round(marker_mm * px_per_mm))
    cell = int(round((marker_mm * 1.2 + 15.0) * px_per_mm))  # plate + gap + label
    cols = max(1, (page_w - int(20 * px_per_mm)) // cell)
    rows = max(1, (page_h - int(20 * px_per_mm)) // cell)
    if cols * rows == 0 or code_px * 1.2 > min(page_w, page_h):
        raise ValueError(f"marker_mm: {marker_mm} mm markers do not fit a {page_mm[0]}x{page_mm[1]} mm page")
    paths: dict[str, Path] = {}
    per_page = cols * rows
    for page in range((len(ids) + per_page - 1) // per_page):
        sheet = np.full((page_h, page_w), 255, np.uint8)
        for k, mid in enumerate(ids[page * per_page:(page + 1) * per_page]):
            plate = render_marker_plate(dictionary, mid, code_px)
            r, c = divmod(k, cols)
            x0 = int(10 * px_per_mm) + c * cell
            y0 = int(10 * px_per_mm) + r * cell
            sheet[y0:y0 + plate.shape[0], x0:x0 + plate.shape[1]] = plate
            cv2.rectangle(sheet, (x0, y0), (x0 + plate.shape[1] - 1, y0 + plate.shape[0] - 1), 200, 1)
            cv2.putText(sheet, f"id {mid}", (x0, y0 + plate.shape[0] + int(6 * px_per_mm)),
                        cv2.FONT_HERSHEY_SIMPLEX, px_per_mm * 0.15, 0, max(1, int(px_per_mm * 0.25)))
        p = out / f"aruco_sheet_{page}.png"
        cv2.imwrite(str(p), sheet)
        paths[f"sheet_{page}_png"] = p
        if pdf:
            paths[f"sheet_{page}_pdf"] = p.with_suffix(".pdf")
            _save_pdf(sheet, paths[f"sheet_{page}_pdf"], page_mm[0] / 1000, page_mm[1] / 1000)
    paths["sheet_json"] = out / "aruco_sheet.json"
    paths["sheet_json"].write_text(json.dumps({
        "dictionary": dictionary, "marker_mm": marker_mm, "plate_mm": marker_mm * 1.2, "ids": ids, "dpi": dpi,
        "page_mm": list(page_mm),
        "note": "marker_mm is the black code's side; print at 100 %, glue each plate flat at a symptom"},
        indent=2) + "\n")
    return paths
