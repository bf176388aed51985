"""Where a figure's axes end up, without drawing the figure: what the report's pictures need before they place
the symptoms' numbers in pixels (pipeline/report/labels.py).

matplotlib settles an axes' view limits (autoscaling) and its box (the data aspect, e.g. "equal") only when it
draws; a full draw renders every artist and lays out every tick label, which costs as much again as the final
savefig. `fix_axes_box` does just the two steps the data -> pixel transform depends on, the way Axes.draw does
them (matplotlib's documented use of Axes.apply_aspect), so the saved picture is the same, byte for byte."""
from __future__ import annotations

from typing import Any


def fix_axes_box(*axes: Any) -> None:
    """Make each axes' data -> display transform (ax.transData, ax.bbox, display pixels, y up) final: the
    autoscaled view limits settled, the aspect applied to its box. Call after the layout (tight_layout) and
    the last change of limits or aspect."""
    for ax in axes:
        ax.get_xlim()              # settles a pending autoscale of the view limits (Axes.viewLim)
        ax.get_ylim()
        ax.apply_aspect()          # the box (position) the data aspect gives, as Axes.draw does first


def tight_layout(fig: Any, rect: tuple[float, float, float, float] | None = None) -> None:
    """fig.tight_layout(rect=rect) with each axes' extent (ticks, tick labels, axis labels, title; display
    pixels) measured once. With a `rect`, matplotlib computes the layout twice, the second time inside the
    rect given by the first, and measures every axes both times, on a figure nothing has changed in between;
    here the second measurement is the first one's result, so the layout is the same and costs half."""
    memos: list[Any] = []
    for ax in fig.axes:
        memo: dict[tuple, Any] = {}
        ax.get_tightbbox = _measured_once(ax.get_tightbbox, memo)   # an instance attribute shadows the method
        memos.append(ax)
    try:
        fig.tight_layout(rect=rect)
    finally:
        for ax in memos:
            del ax.get_tightbbox            # the method again


def _measured_once(measure: Any, memo: dict[tuple, Any]) -> Any:
    def once(renderer: Any = None, *args: Any, **kwargs: Any) -> Any:
        key = (id(renderer), args, tuple(sorted(kwargs.items())))
        if key not in memo:
            memo[key] = measure(renderer, *args, **kwargs)
        return memo[key]
    return once
