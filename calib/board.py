"""Calibration targets: the ChArUco board and the ArUco marker sheet, as OpenCV objects and printable files.

Board frame (OpenCV >= 4.6 ChArUco convention): origin at the board's outer top-left corner, x along the
``squares_x`` columns, y along the ``squares_y`` rows, z into the board; inner chessboard corner k sits at
``((k % (squares_x-1)) + 1, (k // (squares_x-1)) + 1) * square_m``.

Printing (:func:`write_board_files`): the board is drawn as vector geometry (calib.printable) on a named
paper size (A4, Letter, A3; checked to fit inside the printer's margins) or on a page of its own size, with
a scale bar; the PDF is exact at any printer resolution, the PNG is rendered at ``dpi`` and says so in its
header. Check the scale bar and a square with a ruler and pass the measured square to ``--square-mm``.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from calib.printable import (MIN_PRINT_MARGIN_MM, PAGE_SIZES_MM, Page, page_size_mm, rasterize, scale_bar,
                             write_pdf, write_png)

#: Every predefined ArUco dictionary of OpenCV by name (the paper's markers are DICT_4X4_50, UPSTREAM.md §10).
#: OpenCV spells some AprilTag names twice (DICT_APRILTAG_36h11 / DICT_APRILTAG_36H11): both are accepted.
DICTIONARIES = {name: getattr(cv2.aruco, name) for name in sorted(
    (n for n in dir(cv2.aruco) if n.startswith("DICT_") and isinstance(getattr(cv2.aruco, n), int)),
    key=lambda n: (getattr(cv2.aruco, n), n))}



def dictionary_name(text: str) -> str:
    """The OpenCV name of a predefined dictionary given in any case, with or without ``DICT_``
    (``5x5_100`` -> ``DICT_5X5_100``, ``dict_apriltag_36h11`` -> ``DICT_APRILTAG_36h11``); ValueError listing
    the names otherwise."""
    key = str(text).strip().upper()
    key = key if key.startswith("DICT_") else "DICT_" + key
    matches = [n for n in DICTIONARIES if n.upper() == key]
    if not matches:
        names = dict.fromkeys(_canonical(n) for n in DICTIONARIES)
        raise ValueError(f"dictionary: must be an OpenCV predefined dictionary ({', '.join(names)}), got {text!r}")
    return _canonical(matches[0])


def _canonical(name: str) -> str:
    """OpenCV's documented spelling of a dictionary with aliases (DICT_APRILTAG_36H11 -> DICT_APRILTAG_36h11)."""
    same = [n for n in DICTIONARIES if n.upper() == name.upper()]
    return next((n for n in same if n != n.upper()), same[0])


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
        object.__setattr__(self, "dictionary", dictionary_name(self.dictionary))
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
    """OpenCV's predefined dictionary ``name`` (any spelling :func:`dictionary_name` accepts)."""
    return cv2.aruco.getPredefinedDictionary(DICTIONARIES[dictionary_name(name)])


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


def board_page_geometry(spec: BoardSpec, page: Page, x0_mm: float, y0_mm: float) -> None:
    """Draw the board of ``spec`` on ``page`` with its top-left corner at (x0, y0) mm, following OpenCV's
    ChArUco layout exactly (``make_charuco_board``: the same board object the detector uses): markers from
    ``getObjPoints()`` (corner 0 = the code's top-left) with the dictionary's bits, white squares are those
    holding a marker, the others black."""
    board = make_charuco_board(spec)
    dictionary = aruco_dictionary(spec.dictionary)
    n_bits = dictionary.markerSize + 2  # the code plus its one-bit black border
    sq = spec.square_m * 1e3
    white = set()
    for mid, corners in zip(np.asarray(board.getIds()).ravel(), board.getObjPoints()):
        c = np.asarray(corners, np.float64).reshape(4, 3)[:, :2] * 1e3
        white.add((int(c[:, 0].mean() // sq), int(c[:, 1].mean() // sq)))
    for r in range(spec.squares_y):
        for col in range(spec.squares_x):
            if (col, r) not in white:
                page.rect(x0_mm + col * sq, y0_mm + r * sq, sq, sq, 0.0)
    for mid, corners in zip(np.asarray(board.getIds()).ravel(), board.getObjPoints()):
        c = np.asarray(corners, np.float64).reshape(4, 3)[:, :2] * 1e3
        bits = cv2.aruco.generateImageMarker(dictionary, int(mid), n_bits, borderBits=1)
        page.bits(bits, x0_mm + c[0, 0], y0_mm + c[0, 1], spec.marker_m * 1e3)


#: Height of the scale bar and its note under a board (mm), and the gap above it.
SCALE_STRIP_MM, SCALE_GAP_MM = 8.0, 4.0


def board_page(spec: BoardSpec, page: str = "A4", margin_mm: float = 10.0) -> tuple[Page, tuple[float, float]]:
    """The printable page of ``spec``: the board centred on the named paper (A4, Letter, A3) or, with
    ``page="fit"``, on a page of the board plus ``margin_mm`` on each side; a scale bar under it. Returns
    the page and the board's top-left corner (x, y) on it (mm). ValueError when the board and the scale bar
    do not fit inside the printable area (MIN_PRINT_MARGIN_MM from each edge)."""
    bw, bh = (v * 1e3 for v in spec.size_m)
    content_h = bh + SCALE_GAP_MM + SCALE_STRIP_MM
    if str(page).lower() == "fit":
        if margin_mm < MIN_PRINT_MARGIN_MM:
            raise ValueError(f"margin_mm: must be >= {MIN_PRINT_MARGIN_MM:g} (printers leave the edge blank), "
                             f"got {margin_mm}")
        pw, ph = bw + 2 * margin_mm, content_h + 2 * margin_mm
    else:
        pw, ph = page_size_mm(page)
        need_w, need_h = bw + 2 * MIN_PRINT_MARGIN_MM, content_h + 2 * MIN_PRINT_MARGIN_MM
        if need_w > pw or need_h > ph:
            bigger = [k for k, (w, h) in PAGE_SIZES_MM.items() if w >= need_w and h >= need_h]
            raise ValueError(f"page: a {bw:g} x {bh:g} mm board ({spec.describe()}) with its scale bar does not fit "
                             f"{page} ({pw:g} x {ph:g} mm) inside {MIN_PRINT_MARGIN_MM:g} mm margins: use "
                             + (f"--page {bigger[0]}, " if bigger else "")
                             + "smaller --square-mm / --marker-mm, fewer --squares, or --page fit")
    x0, y0 = (pw - bw) / 2, (ph - content_h) / 2
    out = Page(pw, ph)
    board_page_geometry(spec, out, x0, y0)
    bar = next(v for v in (100.0, 50.0, 20.0, 10.0) if v <= bw)
    scale_bar(out, x0, y0 + bh + SCALE_GAP_MM, bar,
              f"print at 100 % (no fit to page); {spec.describe()}")
    return out, (x0, y0)


def write_board_files(spec: BoardSpec, out_dir: str | Path, dpi: int = 300, margin_mm: float = 10.0,
                      pdf: bool = True, page: str = "A4") -> dict[str, Path]:
    """Write ``charuco_board.pdf`` (vector) and ``charuco_board.png`` (``dpi``, stored in the file) of
    ``spec`` on ``page`` (:func:`board_page`), and ``charuco_board.json`` with the parameters a later
    ``calib stereo`` needs and where the board lies on the page."""
    if dpi < 72:
        raise ValueError(f"dpi: must be >= 72, got {dpi}")
    pg, (x0, y0) = board_page(spec, page, margin_mm)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"board_png": write_png(rasterize(pg, dpi), out / "charuco_board.png", dpi)}
    if pdf:
        paths["board_pdf"] = write_pdf(pg, out / "charuco_board.pdf", title=spec.describe())
    params = {**asdict(spec), "square_mm": spec.square_m * 1e3, "marker_mm": spec.marker_m * 1e3,
              "dpi": dpi, "page": page, "page_mm": [round(pg.width_mm, 3), round(pg.height_mm, 3)],
              "board_origin_mm": [round(x0, 4), round(y0, 4)],
              "board_size_mm": [round(v * 1e3, 4) for v in spec.size_m],
              "n_corners": spec.n_corners, "n_markers": spec.n_markers,
              "note": "board_origin_mm: the board's top-left corner from the page's top-left; print at 100 % "
                      "(no fit-to-page), check the scale bar, measure a square, pass it as --square-mm"}
    paths["board_json"] = out / "charuco_board.json"
    paths["board_json"].write_text(json.dumps(params, indent=2) + "\n")
    return paths


def write_marker_sheet(out_dir: str | Path, ids: list[int] | range = range(12), marker_mm: float = 50.0,
                       dictionary: str = "DICT_4X4_50", dpi: int = 300, page: str = "A4",
                       pdf: bool = True) -> dict[str, Path]:
    """Write ArUco marker sheets (``aruco_sheet_N.pdf`` vector / ``.png`` at ``dpi``, A4 by default) with
    ``marker_mm`` codes on plates with a 10 % white border (a light grey cut line around each) and the id
    printed under each, plus ``aruco_sheet.json``."""
    ids = [int(i) for i in ids]
    d = aruco_dictionary(dictionary)
    n_dict = d.bytesList.shape[0]
    bad = [i for i in ids if not 0 <= i < n_dict]
    if bad:
        raise ValueError(f"ids: {dictionary} has ids 0..{n_dict - 1}, got {bad}")
    pw, ph = page_size_mm(page)
    plate = marker_mm * 1.2
    cell = plate + 15.0  # plate + gap + label
    margin = 10.0
    cols = int((pw - 2 * margin + 15.0) // cell)
    rows = int((ph - 2 * margin - SCALE_STRIP_MM - SCALE_GAP_MM + 15.0) // cell)  # the scale bar below
    if cols * rows == 0:
        raise ValueError(f"marker_mm: {marker_mm} mm markers ({plate:g} mm plates) do not fit a {page} page "
                         f"({pw:g} x {ph:g} mm) inside {margin:g} mm margins")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n_bits = d.markerSize + 2
    paths: dict[str, Path] = {}
    per_page = cols * rows
    for k_page in range((len(ids) + per_page - 1) // per_page):
        pg = Page(pw, ph)
        for k, mid in enumerate(ids[k_page * per_page:(k_page + 1) * per_page]):
            r, c = divmod(k, cols)
            x0, y0 = margin + c * cell, margin + r * cell
            for x, y, w, h in ((x0, y0, plate, 0.2), (x0, y0 + plate - 0.2, plate, 0.2), (x0, y0, 0.2, plate),
                               (x0 + plate - 0.2, y0, 0.2, plate)):
                pg.rect(x, y, w, h, 0.78)  # cut line
            bits = cv2.aruco.generateImageMarker(d, mid, n_bits, borderBits=1)
            pg.bits(bits, x0 + 0.1 * marker_mm, y0 + 0.1 * marker_mm, marker_mm)
            pg.text(x0, y0 + plate + 6.0, 3.5, f"id {mid}")
        scale_bar(pg, margin, ph - margin - SCALE_STRIP_MM, 100.0 if pw - 2 * margin >= 100 else 50.0,
                  f"print at 100 %; {dictionary}, {marker_mm:g} mm codes")
        p = out / f"aruco_sheet_{k_page}.png"
        paths[f"sheet_{k_page}_png"] = write_png(rasterize(pg, dpi), p, dpi)
        if pdf:
            paths[f"sheet_{k_page}_pdf"] = write_pdf(pg, p.with_suffix(".pdf"), title=f"{dictionary} markers")
    paths["sheet_json"] = out / "aruco_sheet.json"
    paths["sheet_json"].write_text(json.dumps({
        "dictionary": dictionary, "marker_mm": marker_mm, "plate_mm": plate, "ids": ids, "dpi": dpi,
        "page": page, "page_mm": [pw, ph],
        "note": "marker_mm is the black code's side; print at 100 %, glue each plate flat at a symptom"},
        indent=2) + "\n")
    return paths
