"""Printable pages (calibration boards, marker sheets) as exact geometry: a vector PDF and a PNG at a DPI.

A :class:`Page` holds filled axis-aligned rectangles and text lines in millimetres (origin at the page's
top-left corner, x right, y down). :func:`write_pdf` writes it as a one-page PDF whose rectangles are PDF
path operators (``re f``): no raster, so a print at 100 % puts every edge where the geometry says, at any
printer resolution. :func:`rasterize` renders it at a DPI with exact area coverage (each pixel's value is the
fraction of its area a rectangle covers, composited in drawing order, as a PDF renderer anti-aliases), and
:func:`write_png` stores the DPI in the PNG (``pHYs``) so viewers and printers know the physical size.
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

MM_PER_INCH = 25.4
PT_PER_MM = 72.0 / MM_PER_INCH

#: Paper sizes by name (width, height) in mm: ISO 216 A4/A3, US Letter.
PAGE_SIZES_MM = {"A4": (210.0, 297.0), "Letter": (215.9, 279.4), "A3": (297.0, 420.0)}

#: Most printers cannot print within about 4-5 mm of the paper's edge: content must keep this margin.
MIN_PRINT_MARGIN_MM = 5.0


def page_size_mm(name: str) -> tuple[float, float]:
    """(width, height) mm of a paper size by name (case-insensitive); ValueError naming the known ones."""
    for k, v in PAGE_SIZES_MM.items():
        if k.lower() == str(name).lower():
            return v
    raise ValueError(f"page: must be one of {', '.join(PAGE_SIZES_MM)} or fit, got {name!r}")


@dataclass
class Page:
    """A page of ``width_mm`` x ``height_mm``: ``rects`` (x, y, w, h, grey) filled in order (grey 0 = black,
    1 = white) and ``texts`` (x, y_baseline, height, text) in black Helvetica, all in mm (origin top-left,
    y down); the background is white."""

    width_mm: float
    height_mm: float
    rects: list[tuple[float, float, float, float, float]] = field(default_factory=list)
    texts: list[tuple[float, float, float, str]] = field(default_factory=list)

    def rect(self, x: float, y: float, w: float, h: float, grey: float = 0.0) -> None:
        self.rects.append((float(x), float(y), float(w), float(h), float(grey)))

    def text(self, x: float, y: float, height: float, text: str) -> None:
        self.texts.append((float(x), float(y), float(height), str(text)))

    def bits(self, bits: np.ndarray, x: float, y: float, side_mm: float) -> None:
        """A square bit pattern (``bits`` (n, n), 0 black / nonzero white) of ``side_mm`` with its top-left
        corner at (x, y): a black square, then the white runs of each row (no seams between black cells)."""
        n = bits.shape[0]
        cell = side_mm / n
        self.rect(x, y, side_mm, side_mm, 0.0)
        for r in range(n):
            c = 0
            while c < n:
                if bits[r, c]:
                    c0 = c
                    while c < n and bits[r, c]:
                        c += 1
                    self.rect(x + c0 * cell, y + r * cell, (c - c0) * cell, cell, 1.0)
                else:
                    c += 1


def scale_bar(page: Page, x: float, y: float, length_mm: float, note: str) -> None:
    """A ``length_mm`` black bar 2 mm high at (x, y) (top-left) with 1 mm ticks every 10 mm below it, and
    ``note`` (with the bar's length) under it: a ruler check that the print is at 100 %."""
    page.rect(x, y, length_mm, 2.0)
    for k in range(int(round(length_mm / 10.0)) + 1):
        tx = min(x + 10.0 * k, x + length_mm - 0.3) if k else x
        page.rect(tx, y + 2.0, 0.3, 1.0)
    page.text(x, y + 6.5, 2.5, f"{length_mm:g} mm: {note}")


def _pdf_text(s: str) -> str:
    """A PDF literal string's content: Latin-1, with backslashes and parentheses escaped."""
    s = s.encode("latin-1", "replace").decode("latin-1")
    return s.replace("\\", "\\\\").replace("(", "\\(").replace(")", "\\)")


def write_pdf(page: Page, path: str | Path, title: str = "") -> Path:
    """``page`` as a one-page vector PDF (MediaBox = the page size in points; rectangles as ``re f``)."""
    H = page.height_mm * PT_PER_MM
    ops = []
    grey = None
    for x, y, w, h, g in page.rects:
        if g != grey:
            ops.append(f"{g:.4g} g")
            grey = g
        ops.append(f"{x * PT_PER_MM:.4f} {H - (y + h) * PT_PER_MM:.4f} {w * PT_PER_MM:.4f} {h * PT_PER_MM:.4f} re f")
    if page.texts:
        ops.append("0 g")
    for x, y, h, t in page.texts:
        # Helvetica's cap height is 0.718 em: the em size that makes capitals ``h`` mm high
        ops.append(f"BT /F1 {h / 0.718 * PT_PER_MM:.3f} Tf {x * PT_PER_MM:.4f} {H - y * PT_PER_MM:.4f} Td "
                   f"({_pdf_text(t)}) Tj ET")
    content = zlib.compress(("\n".join(ops) + "\n").encode("latin-1"))
    W = page.width_mm * PT_PER_MM
    objects = [
        b"<< /Type /Catalog /Pages 2 0 R >>",
        b"<< /Type /Pages /Kids [3 0 R] /Count 1 >>",
        (f"<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {W:.4f} {H:.4f}] /Contents 4 0 R "
         f"/Resources << /Font << /F1 5 0 R >> >> >>").encode(),
        f"<< /Length {len(content)} /Filter /FlateDecode >>\nstream\n".encode() + content + b"\nendstream",
        b"<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica /Encoding /WinAnsiEncoding >>",
        f"<< /Title ({_pdf_text(title)}) /Producer (blightscout calib board) >>".encode(),
    ]
    out = bytearray(b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n")
    offsets = []
    for i, body in enumerate(objects, start=1):
        offsets.append(len(out))
        out += f"{i} 0 obj\n".encode() + body + b"\nendobj\n"
    xref = len(out)
    out += f"xref\n0 {len(objects) + 1}\n0000000000 65535 f \n".encode()
    out += b"".join(f"{o:010d} 00000 n \n".encode() for o in offsets)
    out += (f"trailer\n<< /Size {len(objects) + 1} /Root 1 0 R /Info {len(objects)} 0 R >>\n"
            f"startxref\n{xref}\n%%EOF\n").encode()
    path = Path(path)
    path.write_bytes(bytes(out))
    return path


def _coverage(a: float, b: float, n: int) -> tuple[int, np.ndarray]:
    """First index and the fraction of each pixel [i, i+1) covered by the interval [a, b) (px), clipped to
    [0, n)."""
    a, b = max(a, 0.0), min(b, float(n))
    if b <= a:
        return 0, np.zeros(0)
    i0, i1 = int(np.floor(a)), int(np.ceil(b))
    idx = np.arange(i0, i1, dtype=np.float64)
    return i0, np.clip(np.minimum(idx + 1, b) - np.maximum(idx, a), 0.0, 1.0)


def rasterize(page: Page, dpi: float) -> np.ndarray:
    """``page`` as a grey uint8 image at ``dpi`` (size round(page mm / 25.4 * dpi)); rectangles by exact
    area coverage composited in order, text with OpenCV's Hershey font (for reading, not measuring)."""
    s = dpi / MM_PER_INCH
    w, h = int(round(page.width_mm * s)), int(round(page.height_mm * s))
    img = np.ones((h, w), np.float32)
    for x, y, rw, rh, g in page.rects:
        c0, cx = _coverage(x * s, (x + rw) * s, w)
        r0, cy = _coverage(y * s, (y + rh) * s, h)
        if not len(cx) or not len(cy):
            continue
        alpha = np.outer(cy, cx).astype(np.float32)
        patch = img[r0:r0 + len(cy), c0:c0 + len(cx)]
        patch *= 1.0 - alpha
        patch += g * alpha
    out = np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)
    for x, y, th, t in page.texts:
        scale = th * s / 22.0  # FONT_HERSHEY_SIMPLEX capitals are ~22 px high at scale 1
        cv2.putText(out, t, (int(round(x * s)), int(round(y * s))), cv2.FONT_HERSHEY_SIMPLEX, scale, 0,
                    max(1, int(round(th * s / 10))), cv2.LINE_AA)
    return out


def write_png(img: np.ndarray, path: str | Path, dpi: float) -> Path:
    """Write a grey image as PNG with its resolution (``pHYs``, pixels per metre) so its printed size is
    known."""
    from PIL import Image

    path = Path(path)
    Image.fromarray(img).save(path, format="PNG", dpi=(dpi, dpi))
    return path
