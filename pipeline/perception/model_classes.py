"""A detector model's classes mapped onto the map's symptom classes (shepherd's crook 0, canker 1), checked
when the model is loaded.

The model's classes come from its Ultralytics metadata `names` (a Python dict literal such as
"{0: 'shepherds_crook', 1: 'canker'}", or a list literal), or from an explicit list in the configuration
(`perception.yolo.class_names`, one entry per model class index), which wins. Each name must be one of the
known spellings of a symptom class (SYMPTOM_ALIASES, compared lower-case without spaces, underscores,
hyphens or apostrophes); in an explicit list "ignore" drops that model class. Anything else is refused with
one ModelContractError naming the model, the names found and what is accepted.
"""
from __future__ import annotations

import ast
import re

from pipeline.perception.detection import CANKER, DEFAULT_CLASS_NAMES, SHEPHERDS_CROOK
from pipeline.perception.errors import ModelContractError

SYMPTOM_ALIASES: dict[str, int] = {
    "shepherdscrook": SHEPHERDS_CROOK, "shepherdcrook": SHEPHERDS_CROOK, "crook": SHEPHERDS_CROOK,
    "canker": CANKER, "cankers": CANKER,
}
IGNORE = "ignore"
ACCEPTED = "shepherds_crook (or crook, shepherd's crook), canker"


def normalize(name: str) -> str:
    """'Shepherd's crook' -> 'shepherdscrook': lower-case, without spaces, underscores, hyphens, apostrophes."""
    return re.sub(r"[\s_\-'’]", "", str(name).lower())


def parse_names(metadata: dict[str, str]) -> dict[int, str]:
    """Class names from Ultralytics metadata `names` ("{0: 'crook', 1: 'canker'}" or "['crook', 'canker']").
    {} when absent; ModelContractError when present but not such a literal."""
    text = metadata.get("names")
    if text is None or not str(text).strip():
        return {}
    try:
        names = ast.literal_eval(str(text))
    except (ValueError, SyntaxError) as exc:
        raise ModelContractError(f"metadata 'names' is not a dict or list literal: {text!r} ({exc})") from exc
    if isinstance(names, dict):
        try:
            return {int(k): str(v) for k, v in names.items()}
        except (TypeError, ValueError) as exc:
            raise ModelContractError(f"metadata 'names' keys must be class indices: {text!r}") from exc
    if isinstance(names, (list, tuple)):
        return {i: str(v) for i, v in enumerate(names)}
    raise ModelContractError(f"metadata 'names' is not a dict or list literal: {text!r}")


def resolve_class_map(metadata: dict[str, str], configured: tuple[str, ...], where: str) -> dict[int, int | None]:
    """model class index -> map class id (0 crook, 1 canker) or None (ignored), from `configured` when
    non-empty, else from the metadata `names`. `where` names the model in errors.

    From metadata, every name must be a symptom class and both symptom classes must be present (a model
    without one of them needs an explicit `class_names` saying so). From the configuration, every entry must
    be a symptom class or "ignore", and at least one must be a symptom class. Two model classes may not map
    to the same symptom class unless the list is explicit."""
    hint = ("set perception.yolo.class_names to the model's classes in index order, e.g. "
            "[\"shepherds_crook\", \"canker\"] (\"ignore\" drops a class)")
    if configured:
        out: dict[int, int | None] = {}
        for i, name in enumerate(configured):
            if normalize(name) == IGNORE:
                out[i] = None
            elif normalize(name) in SYMPTOM_ALIASES:
                out[i] = SYMPTOM_ALIASES[normalize(name)]
            else:
                raise ModelContractError(f"{where}: perception.yolo.class_names[{i}] = {name!r} is not a symptom "
                                         f"class; accepted: {ACCEPTED}, or \"ignore\"")
        if all(v is None for v in out.values()):
            raise ModelContractError(f"{where}: perception.yolo.class_names ignores every class")
        return out
    try:
        names = parse_names(metadata)
    except ModelContractError as exc:
        raise ModelContractError(f"{where}: {exc}; {hint}") from exc
    if not names:
        raise ModelContractError(f"{where}: the model has no class names (ONNX metadata 'names' is missing); "
                                 f"{hint}")
    unknown = {i: n for i, n in names.items() if normalize(n) not in SYMPTOM_ALIASES}
    if unknown:
        raise ModelContractError(f"{where}: model classes {unknown} are not symptom classes (model names "
                                 f"{names}; accepted: {ACCEPTED}); {hint}")
    out = {i: SYMPTOM_ALIASES[normalize(n)] for i, n in names.items()}
    for cid, cname in DEFAULT_CLASS_NAMES.items():
        hits = [i for i, c in out.items() if c == cid]
        if not hits:
            raise ModelContractError(f"{where}: the model has no {cname} class (model names {names}); {hint}")
        if len(hits) > 1:
            raise ModelContractError(f"{where}: model classes {hits} all name {cname} (model names {names}); "
                                     f"{hint}")
    return out


def describe_class_map(class_map: dict[int, int | None]) -> str:
    """'0->shepherds_crook, 1->canker' (model index -> map class), for reports and logs."""
    return ", ".join(f"{i}->{DEFAULT_CLASS_NAMES.get(c, 'ignored') if c is not None else 'ignored'}"
                     for i, c in sorted(class_map.items()))
