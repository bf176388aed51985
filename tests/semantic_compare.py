"""Semantic comparison of generated text files: the same structure, numbers equal within a tolerance.

A committed generated file (the URDF) is current when it *means* what a fresh generation means: the same
elements in the same order, the same attributes, equal text, and numbers equal within ``rel``/``abs``. Its
exact digits are not the point (they are fixed by the writer's precision, and a CPU's last-bit differences
must not make a test fail).
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET


def _numbers(text: str) -> list[float] | None:
    """The whitespace-separated floats of an attribute value, or None when it is not all numbers."""
    parts = text.split()
    try:
        return [float(p) for p in parts] if parts else None
    except ValueError:
        return None


def _same_value(a: str, b: str, rel: float, abs_: float) -> bool:
    na, nb = _numbers(a), _numbers(b)
    if na is None or nb is None:
        return a.strip() == b.strip()
    return len(na) == len(nb) and all(math.isclose(x, y, rel_tol=rel, abs_tol=abs_) for x, y in zip(na, nb))


def xml_differences(committed: str, fresh: str, rel: float = 1e-8, abs_: float = 1e-9) -> list[str]:
    """Where two XML documents differ in meaning, one line each (empty when equal): element tags and order,
    attribute names, attribute values and text (numbers compared within rel/abs, the rest exactly)."""
    out: list[str] = []

    def walk(a: ET.Element, b: ET.Element, where: str) -> None:
        here = f"{where}/{a.tag}" + (f"[@name={a.get('name')}]" if a.get("name") else "")
        if a.tag != b.tag:
            out.append(f"{where}: element <{a.tag}> vs <{b.tag}>")
            return
        if set(a.attrib) != set(b.attrib):
            out.append(f"{here}: attributes {sorted(a.attrib)} vs {sorted(b.attrib)}")
        for k in sorted(set(a.attrib) & set(b.attrib)):
            if not _same_value(a.attrib[k], b.attrib[k], rel, abs_):
                out.append(f"{here}@{k}: {a.attrib[k]!r} vs {b.attrib[k]!r}")
        if not _same_value(a.text or "", b.text or "", rel, abs_):
            out.append(f"{here}: text {a.text!r} vs {b.text!r}")
        ca, cb = list(a), list(b)
        if len(ca) != len(cb):
            out.append(f"{here}: {len(ca)} children vs {len(cb)}")
        for x, y in zip(ca, cb):
            walk(x, y, here)

    walk(ET.fromstring(committed), ET.fromstring(fresh), "")
    return out
