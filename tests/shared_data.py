"""Where the shared reference data is, relative to the checkout: ``<repo>/../shared`` (never an absolute path).

A git worktree (``.git`` is a file naming the main repository's ``.git/worktrees/<name>``) looks beside the
main checkout as well, so a worktree next to other worktrees finds the same folder.
"""
from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]


def _candidates() -> list[Path]:
    out = [REPO_ROOT.parent / "shared"]
    git = REPO_ROOT / ".git"
    if git.is_file():
        text = git.read_text(encoding="utf-8").strip()
        if text.startswith("gitdir:"):
            main_git = Path(text.split(":", 1)[1].strip()).resolve().parents[1]  # <main>/.git
            out.append(main_git.parent.parent / "shared")
    return out


def shared_dir() -> Path | None:
    """The shared folder (DESIGN.md, reference/), or None where this checkout has none beside it."""
    return next((p for p in _candidates() if (p / "reference").is_dir()), None)


def reference_data_dir() -> Path | None:
    """``shared/reference/data`` (the paper's calibration, GT and camera files), or None."""
    s = shared_dir()
    return s / "reference" / "data" if s is not None else None
