"""Labels that do not overlap: a greedy placer for names beside markers and inside discs."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.text import Text

_POINT_OFFSETS = [  # (dx, dy) in points, ha, va: beside a marker
    ((8, 6), "left", "bottom"),
    ((-8, 6), "right", "bottom"),
    ((8, -6), "left", "top"),
    ((-8, -6), "right", "top"),
    ((10, 0), "left", "center"),
    ((-10, 0), "right", "center"),
    ((0, 10), "center", "bottom"),
    ((0, -10), "center", "top"),
]
_DISC_DIRECTIONS = [(0.0, 0.0)] + [
    (math.cos(a), math.sin(a)) for a in np.linspace(0, 2 * math.pi, 8, endpoint=False)
]


def _overlap(a, b) -> float:
    w = min(a.x1, b.x1) - max(a.x0, b.x0)
    h = min(a.y1, b.y1) - max(a.y0, b.y0)
    return w * h if w > 0 and h > 0 else 0.0


def place_labels(
    ax: Axes,
    points: Sequence[tuple[str, tuple[float, float], dict]],
    discs: Sequence[tuple[str, tuple[float, float], float, dict]],
    marker_px: float = 9.0,
) -> list[Text]:
    """Annotate points (beside their marker) and discs (inside, off-centre if need be) so
    that no two labels overlap and no label covers a point's marker.

    ``points`` are ``(text, (x, y), text_kwargs)``; ``discs`` are ``(text, (x, y), radius,
    text_kwargs)`` in data coordinates. Greedy: points first, then discs, each at the first
    candidate position with the least overlap (area in pixels) with what is placed already
    and with the point markers; the axes' limits must be set. Returns the annotations.
    """
    fig = ax.figure
    get_renderer = getattr(fig.canvas, "get_renderer", None)
    renderer = get_renderer() if get_renderer else FigureCanvasAgg(fig).get_renderer()
    to_px = ax.transData.transform
    pt_scale = fig.dpi / 72.0
    markers = []
    for _, xy, _ in points:
        px, py = to_px(xy)
        h = 0.5 * marker_px
        markers.append(_Box(px - h, py - h, px + h, py + h))
    placed: list = []
    out: list[Text] = []
    frame = ax.get_window_extent(renderer)

    def cost(text: Text, own_marker: int | None) -> float:
        box = text.get_window_extent(renderer)
        c = sum(_overlap(box, p) for p in placed) * 10.0
        c += sum(_overlap(box, m) for i, m in enumerate(markers) if i != own_marker) * 10.0
        outside = box.width * box.height - _overlap(box, frame)
        return c + outside * 5.0

    for i, (label, xy, kw) in enumerate(points):
        best = None
        for (dx, dy), ha, va in _POINT_OFFSETS:
            t = ax.annotate(
                label, xy, xytext=(dx, dy), textcoords="offset points", ha=ha, va=va, **kw
            )
            best = _keep_cheaper(best, t, cost(t, i))
            if best[0] == 0.0:
                break
        assert best is not None
        placed.append(best[1].get_window_extent(renderer))
        out.append(best[1])
    for label, xy, radius, kw in discs:
        r_pt = (to_px((xy[0] + radius, xy[1]))[0] - to_px(xy)[0]) / pt_scale
        best = None
        for frac in (0.0, 0.55, 0.8):
            for ux, uy in _DISC_DIRECTIONS if frac else _DISC_DIRECTIONS[:1]:
                t = ax.annotate(
                    label,
                    xy,
                    xytext=(frac * r_pt * ux, frac * r_pt * uy),
                    textcoords="offset points",
                    ha="center",
                    va="center",
                    **kw,
                )
                best = _keep_cheaper(best, t, cost(t, None) + frac)  # prefer the centre
            if best is not None and best[0] < 1.0:
                break
        assert best is not None
        placed.append(best[1].get_window_extent(renderer))
        out.append(best[1])
    return out


def _keep_cheaper(best: tuple[float, Text] | None, text: Text, c: float) -> tuple[float, Text]:
    """The cheaper of ``best`` and the candidate ``(c, text)``; the other one is removed."""
    if best is None or c < best[0] - 1e-9:
        if best is not None:
            best[1].remove()
        return (c, text)
    text.remove()
    return best


@dataclass(frozen=True)
class _Box:
    x0: float
    y0: float
    x1: float
    y1: float


__all__ = ["place_labels"]
