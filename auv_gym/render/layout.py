"""Where things are on a frame: its size, the views' rectangles and the limits they show.

:func:`frame_geometry` is the one place the views' data limits come from, shared by the
:class:`~auv_gym.render.Renderer` and the :class:`~auv_gym.render.OverlayLayer`, so that an
overlay lands on the frame's pixels.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from auv_gym.scenario import Scenario

FRAME_DPI = 80
FRAME_INCHES = (14.0, 5.6)
"""Frames are 1120 x 448 pixels at 80 dpi (multiples of 16, as video encoders want)."""

_W, _H = FRAME_INCHES[0] * FRAME_DPI, FRAME_INCHES[1] * FRAME_DPI


def _px_rect(left: float, bottom: float, width: float, height: float) -> tuple[float, ...]:
    return (left / _W, bottom / _H, width / _W, height / _H)


VIEW_RECTS: dict[str, tuple[float, ...]] = {
    "top": _px_rect(40, 36, 352, 352),
    "close": _px_rect(420, 36, 352, 352),
    "side": _px_rect(812, 250, 296, 138),
    "panel": _px_rect(812, 36, 296, 178),
    "compass": _px_rect(1018, 120, 84, 84),  # inside the panel, top right
    "title": _px_rect(40, 414, 1068, 30),  # a band for text over the views
}
"""Axes of a :class:`~auv_gym.render.Renderer` frame, in figure fractions (left, bottom,
width, height)."""

TITLE_OVERLAY_X = (420 - 40) / 1068
"""Where an overlay's title starts in the title band (over the close-up; the env writes the
scenario's name over the top view)."""

CLOSE_UP_HALF_WIDTH = 0.6
"""Half the width (m) of the close-up around the vehicle."""

COMPASS_RANGE = 32.0
"""The current's compass spans +-32 N (the paper's horizontal force peaks at 28.3 N)."""

VIEW_MARGIN = 0.6
"""Metres of room around the scene in the top and side views."""

GROWTH_STEP = 1.0
"""The views grow in steps of this many metres when the path leaves them (rarely redrawn)."""


def scene_bounds(scenario: Scenario, paths: Sequence[np.ndarray] = ()) -> np.ndarray:
    """(3, 2) array of [min, max] per axis covering start, goal, obstacles and paths."""
    pts = [np.asarray(scenario.start[:3]), np.asarray(scenario.goal)]
    for c, r in zip(scenario.centers, scenario.radii, strict=True):
        pts += [c - r, c + r]
    for p in paths:
        p = np.asarray(p, dtype=float).reshape(-1, 3)
        if len(p):
            pts += [np.nanmin(p, axis=0), np.nanmax(p, axis=0)]
    pts = np.array(pts)
    return np.stack([pts.min(axis=0), pts.max(axis=0)], axis=1)


Limits = tuple[tuple[float, float], tuple[float, float]]


def _fit_box(xlim: tuple[float, float], ylim: tuple[float, float], rect: str) -> Limits:
    """Widen one of the ranges so that a metre is as long on both axes of the view."""
    w_px, h_px = VIEW_RECTS[rect][2] * _W, VIEW_RECTS[rect][3] * _H
    (x0, x1), (y0, y1) = xlim, ylim
    need_x = (y1 - y0) * w_px / h_px
    if need_x > x1 - x0:
        mid = 0.5 * (x0 + x1)
        x0, x1 = mid - 0.5 * need_x, mid + 0.5 * need_x
    else:
        need_y = (x1 - x0) * h_px / w_px
        mid = 0.5 * (y0 + y1)
        y0, y1 = mid - 0.5 * need_y, mid + 0.5 * need_y
    return (x0, x1), (y0, y1)


@dataclass(frozen=True)
class FrameGeometry:
    """Data limits of the views of a :class:`~auv_gym.render.Renderer` frame (the side view's
    z runs downwards)."""

    top: Limits
    side: Limits
    close: Limits
    depth: float
    """The depth z (m) at which the close-up cuts the spheres: the vehicle's."""

    @property
    def scene_key(self) -> tuple[Limits, Limits]:
        """What the static background depends on (the close-up moves every frame)."""
        return self.top, self.side


def frame_geometry(
    scenario: Scenario, path: np.ndarray, position: Sequence[float]
) -> FrameGeometry:
    """The views' limits for a scenario, the path so far and the vehicle's position.

    The top and side views cover the scene and the path, grown in steps of
    :data:`GROWTH_STEP` so that a wandering path redraws the background only now and then;
    the close-up is centred on the vehicle.
    """
    b = scene_bounds(scenario)
    path = np.asarray(path, dtype=float).reshape(-1, 3)
    if len(path):
        lo, hi = np.nanmin(path, axis=0), np.nanmax(path, axis=0)
        s = GROWTH_STEP
        grow_lo = lo < b[:, 0]
        grow_hi = hi > b[:, 1]
        b[grow_lo, 0] = np.floor(lo[grow_lo] / s) * s
        b[grow_hi, 1] = np.ceil(hi[grow_hi] / s) * s
    mid = b.mean(axis=1)
    half = 0.5 * float(max(b[0, 1] - b[0, 0], b[1, 1] - b[1, 0])) + VIEW_MARGIN
    top = _fit_box((mid[0] - half, mid[0] + half), (mid[1] - half, mid[1] + half), "top")
    zlim = (b[2, 0] - VIEW_MARGIN, b[2, 1] + VIEW_MARGIN)
    side = _fit_box(top[0], zlim, "side")
    side = (side[0], (side[1][1], side[1][0]))  # inverted: z down
    x, y, z = (float(v) for v in position[:3])
    h = CLOSE_UP_HALF_WIDTH
    close = _fit_box((x - h, x + h), (y - h, y + h), "close")
    return FrameGeometry(top=_rounded(top), side=_rounded(side), close=close, depth=z)


def _rounded(lim: Limits) -> Limits:
    # exact floats would make two equal views compare unequal after arithmetic noise
    return tuple((round(a, 9), round(b, 9)) for a, b in lim)  # type: ignore[return-value]


def sphere_slice(center: Sequence[float], radius: float, depth: float) -> float:
    """Radius of the circle where the plane z = depth cuts a sphere (0 when it misses)."""
    dz = depth - float(center[2])
    return math.sqrt(radius * radius - dz * dz) if abs(dz) < radius else 0.0


def set_limits(ax: Axes, lim: Limits) -> None:
    """Set an axes' limits, skipping the (costly) call when they are already so."""
    if (ax.get_xlim(), ax.get_ylim()) != (tuple(lim[0]), tuple(lim[1])):
        ax.set_xlim(*lim[0])
        ax.set_ylim(*lim[1])


def frame_axes(fig: Figure, transparent: bool = False) -> dict[str, Axes]:
    """The axes of :data:`VIEW_RECTS` on ``fig`` by name; ``transparent``: without frame,
    ticks or background (an overlay's)."""
    axes = {name: fig.add_axes(rect) for name, rect in VIEW_RECTS.items()}
    for name, ax in axes.items():
        if transparent:
            ax.set_axis_off()
            ax.patch.set_visible(False)
        if name in ("top", "side", "close", "compass"):
            ax.set_aspect("auto")  # the limits are fitted to the box by frame_geometry
    return axes


ENV_PANEL_LINES = 5
"""Lines of the panel the env's frame uses; an overlay writes below them."""

PANEL_LINE_PX = 13.0
"""Pixels from the top of one panel line to the next's."""


def panel_line(k: int) -> float:
    """The height (axes fraction) of the top of the panel's k-th line of text."""
    height = VIEW_RECTS["panel"][3] * FRAME_INCHES[1] * FRAME_DPI
    return 1.0 - (5.0 + PANEL_LINE_PX * k) / height


__all__ = [
    "CLOSE_UP_HALF_WIDTH",
    "COMPASS_RANGE",
    "ENV_PANEL_LINES",
    "FRAME_DPI",
    "FRAME_INCHES",
    "GROWTH_STEP",
    "PANEL_LINE_PX",
    "TITLE_OVERLAY_X",
    "VIEW_MARGIN",
    "VIEW_RECTS",
    "FrameGeometry",
    "Limits",
    "frame_axes",
    "frame_geometry",
    "panel_line",
    "scene_bounds",
    "set_limits",
    "sphere_slice",
]
