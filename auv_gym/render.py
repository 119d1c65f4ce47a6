"""Pictures of a scenario: the env's frames, a transparent layer for overlays, and figures.

* :class:`Renderer`, the default for ``render_mode="rgb_array"`` and ``"human"``: a top view
  (x-y) and a side view (x-z) of the whole scene, a close-up that follows the vehicle and
  cuts the spheres at its depth (so "inside the circle" means "inside the sphere"), and a
  panel with the time, the current and the clearance. The figure and its static artists are
  drawn once per scenario; each frame restores that background and draws only the moving
  artists (Agg blitting), a few milliseconds instead of a full redraw.
* :class:`OverlayLayer`: a transparent figure with the :class:`Renderer`'s axes and limits,
  for a wrapper to draw on the env's frames without the env knowing (the safety filter's
  overlay, :mod:`safety.overlay`). :func:`frame_geometry` is the one place the limits come
  from, so the layer lines up with the frame pixel for pixel.
* :func:`plot_scene`: several labelled paths in a 3-D and a top view, for figures like the
  paper's Fig. 1.

Coordinates are NED (z down): the side view's and the 3-D view's z axes point down. Frames
use private :class:`matplotlib.figure.Figure` objects on Agg canvases and never touch
pyplot's global state; ``human`` mode opens a pyplot window when a display is available
(drawn at the env's ``render_fps``) and otherwise draws silently.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LightSource, to_rgb
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon
from matplotlib.text import Text

from auv_gym.scenario import Scenario

OBSTACLE_COLOR = "tab:blue"
HIT_COLOR = "tab:red"
PATH_COLOR = "tab:orange"
START_COLOR = "tab:green"
GOAL_COLOR = "tab:purple"
VEHICLE_COLOR = "black"
DISTURBANCE_COLOR = "tab:cyan"

FRAME_DPI = 80
FRAME_INCHES = (14.0, 5.6)
"""Frames are 1120 x 448 pixels at 80 dpi (multiples of 16, as video encoders want)."""

_W, _H = FRAME_INCHES[0] * FRAME_DPI, FRAME_INCHES[1] * FRAME_DPI


@dataclass(frozen=True)
class Snapshot:
    """What one frame shows: the scene and the vehicle at one moment of an episode."""

    scenario: Scenario
    path: np.ndarray
    """(N, 3) positions so far, the present one last (m, earth frame)."""
    state: np.ndarray
    """The true state x = [eta, eta_dot] (the first four entries are drawn)."""
    t: float
    """Seconds since reset."""
    disturbance: np.ndarray
    """The earth-frame force p of eq. (31) acting now (N)."""
    collisions: Sequence[int] = ()
    """Indices of the obstacles entered so far (drawn red)."""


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

TITLE_OVERLAY_X = (420 - 40) / 1068
"""Where an overlay's title starts in the title band (over the close-up; the env writes the
scenario's name over the top view)."""
"""Axes of a :class:`Renderer` frame, in figure fractions (left, bottom, width, height)."""

CLOSE_UP_HALF_WIDTH = 0.6
"""Half the width (m) of the close-up around the vehicle."""

COMPASS_RANGE = 32.0
"""The current's compass spans +-32 N (the paper's horizontal force peaks at 28.3 N)."""

VIEW_MARGIN = 0.6
"""Metres of room around the scene in the top and side views."""

GROWTH_STEP = 1.0
"""The views grow in steps of this many metres when the path leaves them (rarely redrawn)."""

_SPHERE_U, _SPHERE_V = np.meshgrid(np.linspace(0.0, 2.0 * np.pi, 49), np.linspace(0, np.pi, 25))


def _sphere_mesh(center: Sequence[float], radius: float) -> tuple[np.ndarray, ...]:
    cx, cy, cz = center
    x = cx + radius * np.cos(_SPHERE_U) * np.sin(_SPHERE_V)
    y = cy + radius * np.sin(_SPHERE_U) * np.sin(_SPHERE_V)
    z = cz + radius * np.cos(_SPHERE_V)
    return x, y, z


def _scene_bounds(scenario: Scenario, paths: Sequence[np.ndarray] = ()) -> np.ndarray:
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


# ---------------------------------------------------------------------------------------------
# Geometry of a frame: one function, shared by the renderer and any overlay
# ---------------------------------------------------------------------------------------------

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
    """Data limits of a :class:`Renderer` frame's views (the side view's z runs downwards)."""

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
    b = _scene_bounds(scenario)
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


def rotate_to_earth(tau: Sequence[float], psi: float) -> np.ndarray:
    """The force part of a body-frame tau in earth axes (x, y, z), J(psi) of eq. (2)."""
    c, s = math.cos(psi), math.sin(psi)
    return np.array([c * tau[0] - s * tau[1], s * tau[0] + c * tau[1], tau[2]], dtype=float)


def set_limits(ax: Axes, lim: Limits) -> None:
    """Set an axes' limits, skipping the (costly) call when they are already so."""
    if (ax.get_xlim(), ax.get_ylim()) != (tuple(lim[0]), tuple(lim[1])):
        ax.set_xlim(*lim[0])
        ax.set_ylim(*lim[1])


def _frame_axes(fig: Figure, transparent: bool = False) -> dict[str, Axes]:
    axes = {name: fig.add_axes(rect) for name, rect in VIEW_RECTS.items()}
    for name, ax in axes.items():
        if transparent:
            ax.set_axis_off()
            ax.patch.set_visible(False)
        if name in ("top", "side", "close", "compass"):
            ax.set_aspect("auto")  # the limits are fitted to the box by frame_geometry
    return axes


# ---------------------------------------------------------------------------------------------
# Labels that do not overlap
# ---------------------------------------------------------------------------------------------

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


def _labels_2d(ax: Axes, scenario: Scenario, hit: frozenset[int], dims: tuple[int, int]):
    i, j = dims
    a, b = scenario.start[:3], scenario.goal
    bold = {"fontsize": 11, "fontweight": "bold"}
    points = [
        ("A", (a[i], a[j]), {"color": START_COLOR, **bold}),
        ("B", (b[i], b[j]), {"color": GOAL_COLOR, **bold}),
    ]
    discs = [
        (
            f"O{n + 1}",
            (c[i], c[j]),
            float(r),
            {"color": HIT_COLOR if n in hit else OBSTACLE_COLOR, "fontsize": 8},
        )
        for n, (c, r) in enumerate(zip(scenario.centers, scenario.radii, strict=True))
    ]
    return place_labels(ax, points, discs)


def _draw_scene_2d(
    ax: Axes, scenario: Scenario, hit: frozenset[int], dims: tuple[int, int]
) -> list[Artist]:
    """Obstacle silhouettes, A, B and the goal tolerance in a 2-D view of axes ``dims``."""
    i, j = dims
    artists: list[Artist] = []
    for n, (c, r) in enumerate(zip(scenario.centers, scenario.radii, strict=True)):
        color = HIT_COLOR if n in hit else OBSTACLE_COLOR
        artists.append(
            ax.add_patch(Circle((c[i], c[j]), r, facecolor=color, alpha=0.25, edgecolor=color))
        )
    a, b = scenario.start[:3], scenario.goal
    (pa,) = ax.plot([a[i]], [a[j]], "o", color=START_COLOR, markersize=8)
    (pb,) = ax.plot([b[i]], [b[j]], "*", color=GOAL_COLOR, markersize=12)
    tol = Circle((b[i], b[j]), scenario.goal_tolerance, fill=False, edgecolor=GOAL_COLOR, ls=":")
    artists += [pa, pb, ax.add_patch(tol)]
    return artists


# ---------------------------------------------------------------------------------------------
# Moving text and arrows, drawn cheaply
# ---------------------------------------------------------------------------------------------


@dataclass
class FastText:
    """A line of text put on finished frames (see :class:`TextLayer`)."""

    text: str
    xy: tuple[float, float]
    color: str | tuple = "black"
    size: int = 10
    """Pixels (the em size; 10 px is 7.5 pt at 80 dpi)."""
    bold: bool = False
    anchor: str = "la"
    """Where ``xy`` is on the text: ``l``/``m``/``r`` then ``a`` (top) or ``m`` (middle)."""
    visible: bool = True


class _Glyphs:
    """Bitmaps of DejaVu Sans Mono's characters at one size, rendered once by Pillow.

    A monospaced line is its characters' bitmaps side by side, so a frame's changing text
    costs a few array copies, where Pillow or matplotlib lay out and rasterise each string
    anew (a few tenths of a millisecond to milliseconds per line). At 10 px the font's
    advance is 6.02 px, drawn as 6.
    """

    def __init__(self, size: int, bold: bool) -> None:
        from matplotlib import font_manager
        from PIL import ImageFont

        prop = font_manager.FontProperties(
            family="DejaVu Sans Mono", weight="bold" if bold else "normal"
        )
        self.font = ImageFont.truetype(font_manager.findfont(prop), size)
        self.advance = max(1, round(self.font.getlength("M")))
        ascent, descent = self.font.getmetrics()
        self.height = ascent + descent
        self._cache: dict[str, np.ndarray] = {}

    def _glyph(self, char: str) -> np.ndarray:
        if char not in self._cache:
            from PIL import Image, ImageDraw

            img = Image.new("L", (self.advance, self.height), 0)
            ImageDraw.Draw(img).text((0, 0), char, fill=255, font=self.font, anchor="la")
            self._cache[char] = np.asarray(img, dtype=np.uint16)
        return self._cache[char]

    def mask(self, text: str) -> np.ndarray:
        """(height, advance * len(text)) coverage, 0-255."""
        return np.concatenate([self._glyph(c) for c in text], axis=1)


class TextLayer:
    """Text that changes every frame, written straight into the frame's pixels.

    Items are placed in an axes' fractions (``coords="axes"``) or data (``"data"``) and
    clipped to that axes' box; see :class:`_Glyphs` for why not matplotlib's text.
    """

    def __init__(self, fig: Figure, axes: Mapping[str, Axes]) -> None:
        self.fig = fig
        self.axes = axes
        self.items: list[tuple[str, str, FastText]] = []
        self._glyphs: dict[tuple[int, bool], _Glyphs] = {}

    def add(self, axes: str, coords: str = "axes", **kwargs) -> FastText:
        item = FastText(**{"text": "", "xy": (0.0, 0.0), **kwargs})
        self.items.append((axes, coords, item))
        return item

    def remove(self, item: FastText) -> None:
        self.items = [entry for entry in self.items if entry[2] is not item]

    def paint(self, frame: np.ndarray) -> np.ndarray:
        """Write the visible items into ``frame`` (an (H, W, 3) uint8 array), in place."""
        from matplotlib.colors import to_rgb

        height = frame.shape[0]
        for name, coords, it in self.items:
            if not (it.visible and it.text):
                continue
            key = (it.size, it.bold)
            if key not in self._glyphs:
                self._glyphs[key] = _Glyphs(*key)
            glyphs = self._glyphs[key]
            ax = self.axes[name]
            transform = ax.transAxes if coords == "axes" else ax.transData
            x, y = transform.transform(it.xy)
            box = ax.bbox
            if not (box.x0 <= x <= box.x1 and box.y0 <= y <= box.y1):
                continue
            mask = glyphs.mask(it.text)
            h, w = mask.shape
            col = int(round(x - {"l": 0.0, "m": 0.5, "r": 1.0}[it.anchor[0]] * w))
            row = int(round(height - y - {"a": 0.0, "m": 0.5}[it.anchor[1]] * h))
            # clip to the axes' pixels
            c0, c1 = max(col, int(box.x0)), min(col + w, int(box.x1))
            r0, r1 = max(row, height - int(box.y1)), min(row + h, height - int(box.y0))
            if c0 >= c1 or r0 >= r1:
                continue
            a = mask[r0 - row : r1 - row, c0 - col : c1 - col, None]
            region = frame[r0:r1, c0:c1]
            rgb = np.array([round(255 * v) for v in to_rgb(it.color)], dtype=np.uint16)
            region[...] = (rgb * a + region * (255 - a) + 127) // 255
        return frame


class Arrow:
    """An arrow, one filled polygon in an axes' data units; cheap to move.

    ``set(x0, y0, x1, y1)``: from (x0, y0) to (x1, y1), with a head ``head`` units long
    and a shaft ``width`` units wide (the views have equal scales on both axes, so it
    looks the same in any direction).
    """

    def __init__(self, ax: Axes, color: str, head: float, width: float | None = None, **kw) -> None:
        self.patch = ax.add_patch(
            Polygon(np.zeros((7, 2)), closed=True, facecolor=color, edgecolor="none", **kw)
        )
        self.head = head
        self.width = 0.3 * head if width is None else width

    @property
    def artists(self) -> list[Artist]:
        return [self.patch]

    def set(self, x0: float, y0: float, x1: float, y1: float) -> None:
        dx, dy = x1 - x0, y1 - y0
        length = math.hypot(dx, dy)
        self.patch.set_visible(length > 1e-9)
        if length <= 1e-9:
            return
        ux, uy = dx / length, dy / length  # along
        nx, ny = -uy, ux  # across
        h = min(self.head, length)
        hw, sw = 0.42 * self.head, 0.5 * self.width
        bx, by = x1 - h * ux, y1 - h * uy
        self.patch.set_xy(
            [
                (x0 + sw * nx, y0 + sw * ny),
                (bx + sw * nx, by + sw * ny),
                (bx + hw * nx, by + hw * ny),
                (x1, y1),
                (bx - hw * nx, by - hw * ny),
                (bx - sw * nx, by - sw * ny),
                (x0 - sw * nx, y0 - sw * ny),
            ]
        )

    def set_visible(self, visible: bool) -> None:
        self.patch.set_visible(visible)


def circles_path(
    centers: np.ndarray, radii: np.ndarray, dims: tuple[int, int] = (0, 1), points: int = 90
) -> tuple[np.ndarray, np.ndarray]:
    """x and y of several circles as one polyline, NaN between them (one Line2D draws all;
    a radius <= 0 is left out)."""
    angles = np.linspace(0.0, 2.0 * np.pi, points)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    parts = []
    for c, r in zip(np.asarray(centers).reshape(-1, 3), np.asarray(radii).reshape(-1), strict=True):
        if r > 0:
            parts += [np.array([c[dims[0]], c[dims[1]]]) + r * ring, np.full((1, 2), np.nan)]
    if not parts:
        return np.empty(0), np.empty(0)
    xy = np.concatenate(parts)
    return xy[:, 0], xy[:, 1]


def _rgb_of(buffer: np.ndarray) -> np.ndarray:
    """The RGB part of an RGBA buffer as a new contiguous array (twice as fast as slicing)."""
    h, w = buffer.shape[:2]
    rgb = np.dtype({"names": ["rgb"], "formats": ["V3"], "offsets": [0], "itemsize": 4})
    packed = np.ascontiguousarray(np.ascontiguousarray(buffer).view(rgb).reshape(h, w)["rgb"])
    return packed.view(np.uint8).reshape(h, w, 3)


# ---------------------------------------------------------------------------------------------
# The default renderer: 2-D views with blitting
# ---------------------------------------------------------------------------------------------


def _has_display() -> bool:
    if os.name == "nt" or os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return True
    return sys.platform == "darwin"


def _default_fps() -> float:
    from auv_gym.env import AUVObstacleEnv

    return float(AUVObstacleEnv.metadata["render_fps"])


class _Window:
    """A pyplot window for ``human`` mode, or a bare Agg figure when there is no display."""

    def __init__(self, human: bool, dpi: int, size: tuple[float, float], fps: float | None):
        self.open = False
        self.fps = fps
        self._next_time: float | None = None
        self._image = None
        if human and _has_display():
            try:
                import matplotlib.pyplot as plt

                plt.ion()
                self.screen = plt.figure(figsize=size, dpi=dpi)
                self.open = True
            except Exception:  # no usable interactive backend: draw only
                self.open = False
        if self.open and self.fps is None:
            self.fps = _default_fps()

    def show(self, frame: np.ndarray) -> None:
        """Put a finished frame on screen, then wait for its slot (``fps`` frames a second).

        The frame is copied into the window canvas's pixel buffer and blitted (a copy and
        the toolkit's image update, ~10 ms); a resized window, or a backend without Agg
        buffers, gets a full redraw of the image instead."""
        if not self.open:
            return
        canvas = self.screen.canvas
        if self._image is None:
            ax = self.screen.add_axes((0, 0, 1, 1))
            ax.set_axis_off()
            self._image = ax.imshow(frame, interpolation="nearest")
            if canvas.manager is not None:
                canvas.manager.set_window_title("AUVObstacle-v0")
            canvas.draw()
        # (the image artist keeps the first frame: updating it would mark the figure stale
        # and make pyplot redraw all of it, ~90 ms; a resize redraws it, and the next frame
        # is blitted over it)
        buffer = np.asarray(canvas.buffer_rgba()) if hasattr(canvas, "buffer_rgba") else None
        if canvas.supports_blit and buffer is not None and buffer.flags.writeable:
            if buffer.shape[:2] == frame.shape[:2]:
                buffer[..., :3] = frame
            else:  # a resized window, or a screen scaling: nearest pixels, letterboxed
                r0, c0, rows, cols = self._fit(buffer.shape[:2], frame.shape[:2])
                buffer[..., :3] = 255
                buffer[r0 : r0 + len(rows), c0 : c0 + len(cols), :3] = frame[rows][:, cols]
            canvas.blit()
        else:
            self._image.set_data(frame)
            canvas.draw_idle()
        canvas.flush_events()
        now = time.perf_counter()
        if self._next_time is not None and now < self._next_time:
            time.sleep(self._next_time - now)
        self._next_time = max(now, self._next_time or now) + 1.0 / float(self.fps or 20.0)

    def _fit(self, buffer: tuple[int, int], frame: tuple[int, int]):
        key = (buffer, frame)
        if getattr(self, "_fit_key", None) != key:
            (bh, bw), (fh, fw) = buffer, frame
            scale = min(bh / fh, bw / fw)
            th, tw = max(1, int(fh * scale)), max(1, int(fw * scale))
            rows = np.minimum((np.arange(th) / scale).astype(int), fh - 1)
            cols = np.minimum((np.arange(tw) / scale).astype(int), fw - 1)
            self._fit_key, self._fit_value = key, ((bh - th) // 2, (bw - tw) // 2, rows, cols)
        return self._fit_value

    def close(self) -> None:
        if self.open:
            import matplotlib.pyplot as plt

            plt.close(self.screen)
        self.open = False
        self._image = None


class Renderer:
    """Frames of one env: top and side views, a close-up at the vehicle's depth, a panel.

    The static background (axes, obstacles, labels, A, B) is drawn once per scenario, set
    of entered obstacles and view size and kept as a pixel buffer; a frame restores it and
    draws the path, the vehicle, its heading, the close-up's sphere cuts, the true
    clearance and the current's arrow on top (Agg blitting), then the changing text with
    Pillow (:class:`TextLayer`).

    Args:
        human: show each frame in a window (when a display is available) at ``fps``
            frames per second, the env's ``render_fps`` by default.
        fps: frame rate of the window; ``rgb_array`` frames are never paced.
        dpi: pixels per inch (80 gives 1120 x 448 frames).
    """

    def __init__(self, human: bool = False, fps: float | None = None, dpi: int = FRAME_DPI):
        self.human, self._args = human, (human, fps, dpi)
        self._window = _Window(human, dpi, FRAME_INCHES, fps)
        self.fig = Figure(figsize=FRAME_INCHES, dpi=dpi)
        FigureCanvasAgg(self.fig)
        self.axes = _frame_axes(self.fig)
        self.text = TextLayer(self.fig, self.axes)
        self._key: tuple | None = None
        self._static: list[Artist] = []
        self._slices: list[tuple[Circle, FastText]] = []
        self._background = None
        self._build_fixed()
        self._build_dynamic()

    def __reduce__(self):
        # a copy (pickle, deepcopy: a filtered env sent to a worker) starts with a fresh
        # figure; pixel buffers and windows do not travel
        return (type(self), self._args)

    @property
    def window_open(self) -> bool:
        """Whether ``human`` mode found a display and shows the frames."""
        return self._window.open

    def _build_fixed(self) -> None:
        """What no scenario changes: the close-up's scale bar, the panel and the compass."""
        close = self.axes["close"]
        close.set_xticks([])
        close.set_yticks([])
        close.set_title("close-up: spheres cut at the vehicle's depth", fontsize=9, pad=3)
        bar = 0.2 / (2 * CLOSE_UP_HALF_WIDTH)  # 20 cm in axes fractions
        close.plot([0.04, 0.04 + bar], [0.04, 0.04], color="0.2", lw=2, transform=close.transAxes)
        close.text(0.04 + bar / 2, 0.055, "20 cm", transform=close.transAxes, fontsize=7,
                   ha="center", va="bottom", color="0.2")  # fmt: skip
        panel = self.axes["panel"]
        panel.set_xticks([])
        panel.set_yticks([])
        comp = self.axes["compass"]
        comp.set_xlim(-COMPASS_RANGE, COMPASS_RANGE)
        comp.set_ylim(-COMPASS_RANGE, COMPASS_RANGE)
        comp.set_axis_off()
        comp.add_patch(Circle((0, 0), 25.0, fill=False, edgecolor="0.7", lw=0.8))
        comp.plot([-COMPASS_RANGE, COMPASS_RANGE], [0, 0], color="0.85", lw=0.6)
        comp.plot([0, 0], [-COMPASS_RANGE, COMPASS_RANGE], color="0.85", lw=0.6)
        comp.text(0, -COMPASS_RANGE, "current, 25 N ring", fontsize=6.5, ha="center",
                  va="top", color="0.4")  # fmt: skip
        self.axes["title"].set_axis_off()

    def _build_dynamic(self) -> None:
        ax = self.axes
        kw = {"animated": True}
        (self._path_top,) = ax["top"].plot([], [], color=PATH_COLOR, lw=1.8, **kw)
        (self._path_side,) = ax["side"].plot([], [], color=PATH_COLOR, lw=1.5, **kw)
        (self._path_close,) = ax["close"].plot([], [], color=PATH_COLOR, lw=1.8, **kw)
        self._vehicle = {
            name: ax[name].plot([], [], "o", color=VEHICLE_COLOR, markersize=5, **kw)[0]
            for name in ("top", "side", "close")
        }
        self._heading = {
            name: ax[name].plot([], [], "-", color=VEHICLE_COLOR, lw=2.0, **kw)[0]
            for name in ("top", "close")
        }
        (self._goal_close,) = ax["close"].plot([], [], "*", color=GOAL_COLOR, ms=12, **kw)
        self._goal_tol_close = ax["close"].add_patch(
            Circle((0, 0), 0.1, fill=False, edgecolor=GOAL_COLOR, ls=":", **kw)
        )
        (self._clear_line,) = ax["close"].plot([], [], "-", color="0.25", lw=1.0, **kw)
        self._current = Arrow(ax["compass"], DISTURBANCE_COLOR, head=9.0, width=4.0, **kw)
        self._dynamic: list[Artist] = [
            self._path_top,
            self._path_side,
            self._goal_tol_close,
            self._goal_close,
            self._path_close,
            self._clear_line,
            *self._vehicle.values(),
            *self._heading.values(),
            *self._current.artists,
        ]
        self._lines = [
            self.text.add("panel", xy=(0.03, panel_line(k))) for k in range(ENV_PANEL_LINES)
        ]
        self._lines[3].color = DISTURBANCE_COLOR
        self._scenario_name = self.text.add("title", xy=(0.0, 0.5), color="0.35", anchor="lm")

    def _setup(self, scenario: Scenario, hit: frozenset[int], g: FrameGeometry) -> None:
        for artist in self._static:
            artist.remove()
        for circle, label in self._slices:
            circle.remove()
            self.text.remove(label)
        self._static, self._slices = [], []
        ax = self.axes
        for name, dims, lim, title in (
            ("top", (0, 1), g.top, "top view (x-y)"),
            ("side", (0, 2), g.side, "side view (x-z, z down)"),
        ):
            a = ax[name]
            a.set_xlim(*lim[0])
            a.set_ylim(*lim[1])
            self._static += _draw_scene_2d(a, scenario, hit, dims)
            self._static += _labels_2d(a, scenario, hit, dims)
            a.set_title(title, fontsize=9, pad=3)
            a.tick_params(labelsize=7, pad=1)
            a.grid(True, alpha=0.3)
        ax["top"].set_xlabel("x (m)", fontsize=8, labelpad=1)
        ax["top"].set_ylabel("y (m)", fontsize=8, labelpad=1)
        close = ax["close"]
        for n in range(len(scenario.radii)):
            color = HIT_COLOR if n in hit else OBSTACLE_COLOR
            circle = close.add_patch(
                Circle((0, 0), 0.0, facecolor=color, alpha=0.25, edgecolor=color, animated=True)
            )
            label = self.text.add(
                "close", coords="data", text=f"O{n + 1}", color=color, anchor="mm"
            )
            self._slices.append((circle, label))
        self.fig.canvas.draw()
        self._background = self.fig.canvas.copy_from_bbox(self.fig.bbox)
        self._key = (scenario, hit, g.scene_key)
        self._scenario_name.text = f"AUVObstacle-v0, scenario {scenario.name!r}"

    def draw(self, snap: Snapshot) -> np.ndarray:
        """One frame of ``snap`` as an (H, W, 3) uint8 array."""
        scenario, t, disturbance = snap.scenario, snap.t, snap.disturbance
        path, state = snap.path, snap.state
        hit = frozenset(int(i) for i in snap.collisions)
        path = np.asarray(path, dtype=float).reshape(-1, 3)
        x, y, z, psi = (float(v) for v in state[:4])
        g = frame_geometry(scenario, path, (x, y, z))
        if self._key != (scenario, hit, g.scene_key):
            self._setup(scenario, hit, g)
        self._draw_vehicle(path, (x, y, z, psi), g)
        set_limits(self.axes["close"], g.close)
        self._draw_slices(scenario, (x, y, z))
        b = scenario.goal
        self._goal_close.set_data([b[0]], [b[1]])
        self._goal_tol_close.set_center((b[0], b[1]))
        self._goal_tol_close.set_radius(scenario.goal_tolerance)
        lines = [f"t = {t:7.2f} s", self._draw_clearance(scenario, np.array([x, y, z]))]
        lines.append("entered: " + (", ".join(f"O{i + 1}" for i in sorted(hit)) or "none"))
        p = np.asarray(disturbance, dtype=float)
        lines.append(f"current {math.hypot(p[0], p[1]):4.1f} N (x-y)")
        lines.append(f"p = [{p[0]:+.1f}, {p[1]:+.1f}, {p[2]:+.1f}] N")
        for item, line in zip(self._lines, lines, strict=True):
            item.text = line
        self._current.set(0.0, 0.0, float(p[0]), float(p[1]))
        frame = self.text.paint(_rgb_of(self._blit()))
        self._window.show(frame)
        return frame

    def _draw_vehicle(self, path: np.ndarray, pose: tuple, g: FrameGeometry) -> None:
        """The path so far, the vehicle and its heading in every view."""
        x, y, z, psi = pose
        self._path_top.set_data(path[:, 0], path[:, 1])
        self._path_side.set_data(path[:, 0], path[:, 2])
        self._path_close.set_data(path[:, 0], path[:, 1])
        for name, (i, j) in (("top", (x, y)), ("side", (x, z)), ("close", (x, y))):
            self._vehicle[name].set_data([i], [j])
        for name, lim in (("top", g.top), ("close", g.close)):
            length = 0.06 * (lim[0][1] - lim[0][0])
            self._heading[name].set_data(
                [x, x + length * math.cos(psi)], [y, y + length * math.sin(psi)]
            )

    def _draw_slices(self, scenario: Scenario, position: tuple[float, float, float]) -> None:
        """The close-up's cuts of the spheres at the vehicle's depth, each with its name."""
        x, y, z = position
        half = CLOSE_UP_HALF_WIDTH
        cuts = zip(self._slices, scenario.centers, scenario.radii, strict=True)
        for (circle, label), c, r in cuts:
            rs = sphere_slice(c, float(r), z)
            circle.set_center((c[0], c[1]))
            circle.set_radius(rs)
            circle.set_visible(rs > 0)
            # the name inside the cut, near its edge, a little along it from the vehicle's
            # nearest point (so that it stays in the window but off the vehicle)
            angle = math.atan2(y - c[1], x - c[0]) + (0.3 * half / rs if rs > 0 else 0.0)
            inset = min(0.15 * half, 0.5 * rs)
            label.xy = (
                c[0] + (rs - inset) * math.cos(angle),
                c[1] + (rs - inset) * math.sin(angle),
            )
            label.visible = rs > 0

    def _draw_clearance(self, scenario: Scenario, pos: np.ndarray) -> str:
        """The true clearance: a line to the nearest surface point; its panel line."""
        if not len(scenario.radii):
            self._clear_line.set_data([], [])
            return "clearance: no obstacles"
        centers, radii = scenario.centers, scenario.radii
        dist = np.linalg.norm(centers - pos, axis=1)
        clearance = dist - radii
        k = int(np.argmin(clearance))
        surf = centers[k] + radii[k] * (pos - centers[k]) / max(dist[k], 1e-9)
        self._clear_line.set_data([pos[0], surf[0]], [pos[1], surf[1]])
        return f"clearance {clearance[k]:+.3f} m (O{k + 1})"

    def _blit(self) -> np.ndarray:
        """The static background with the moving artists drawn over it (RGBA)."""
        canvas = self.fig.canvas
        canvas.restore_region(self._background)
        for artist in self._dynamic:
            if artist.get_visible():
                self.fig.draw_artist(artist)
        for circle, _ in self._slices:
            if circle.get_visible():
                self.fig.draw_artist(circle)
        return np.asarray(canvas.buffer_rgba())

    def close(self) -> None:
        self._window.close()
        self._key = None
        self._background = None


ENV_PANEL_LINES = 5
"""Lines of the panel the env's frame uses; an overlay writes below them."""

PANEL_LINE_PX = 13.0


def panel_line(k: int) -> float:
    """The height (axes fraction) of the top of the panel's k-th line of text."""
    height = VIEW_RECTS["panel"][3] * FRAME_INCHES[1] * FRAME_DPI
    return 1.0 - (5.0 + PANEL_LINE_PX * k) / height


# ---------------------------------------------------------------------------------------------
# A transparent layer over a Renderer frame
# ---------------------------------------------------------------------------------------------


class OverlayLayer:
    """A transparent copy of the :class:`Renderer`'s axes, to draw on its frames.

    Artists added to :attr:`axes` (``"top"``, ``"side"``, ``"close"``, ``"panel"``,
    ``"compass"``) in the views' data coordinates and registered with :meth:`add` land on
    the same pixels as the env's frame: :meth:`compose` sets the limits from
    :func:`frame_geometry`, draws the registered artists on a transparent background,
    blends them onto the frame and writes :attr:`text`'s items on top. The env needs to
    know nothing about it.
    """

    def __init__(self, dpi: int = FRAME_DPI) -> None:
        self._dpi = dpi
        self.fig = Figure(figsize=FRAME_INCHES, dpi=dpi, facecolor="none")
        FigureCanvasAgg(self.fig)
        self.fig.patch.set_alpha(0.0)
        self.axes = _frame_axes(self.fig, transparent=True)
        self.axes["compass"].set_xlim(-COMPASS_RANGE, COMPASS_RANGE)
        self.axes["compass"].set_ylim(-COMPASS_RANGE, COMPASS_RANGE)
        self.text = TextLayer(self.fig, self.axes)
        self.artists: list[Artist] = []
        self.fig.canvas.draw()
        self._blank = self.fig.canvas.copy_from_bbox(self.fig.bbox)
        w, h = self.fig.canvas.get_width_height()
        self.shape = (h, w)

    def __reduce__(self):
        return (type(self), (self._dpi,))  # a copy starts blank

    def add(self, *artists: Artist) -> None:
        """Register artists (already added to one of :attr:`axes`) to be drawn."""
        for artist in artists:
            artist.set_animated(True)
            self.artists.append(artist)

    def compose(
        self, frame: np.ndarray, scenario: Scenario, path: np.ndarray, position: Sequence[float]
    ) -> np.ndarray:
        """``frame`` with the layer drawn over it, as a new (H, W, 3) uint8 array.

        ``scenario``, ``path`` and ``position`` must be what the frame was drawn from (the
        env's), so that the views' limits are the frame's.
        """
        frame = np.asarray(frame)
        if frame.shape != (*self.shape, 3) or frame.dtype != np.uint8:
            raise ValueError(
                f"the overlay is laid out for the {self.shape[1]} x {self.shape[0]} uint8 "
                f"frames of auv_gym.render.Renderer, got {frame.dtype} {frame.shape}"
            )
        g = frame_geometry(scenario, path, position)
        for name in ("top", "side", "close"):
            set_limits(self.axes[name], getattr(g, name))
        canvas = self.fig.canvas
        canvas.restore_region(self._blank)
        for artist in self.artists:
            if artist.get_visible():
                self.fig.draw_artist(artist)
        out = blend(frame, np.asarray(canvas.buffer_rgba()))
        return self.text.paint(out)


def blend(frame: np.ndarray, rgba: np.ndarray) -> np.ndarray:
    """Alpha-composite a straight-alpha RGBA layer over an RGB frame (only where it shows)."""
    out = frame.copy()
    pixels = np.ascontiguousarray(rgba).reshape(-1, 4)
    # alpha is the high byte of each little-endian RGBA word: a contiguous scan of words is
    # 3x faster than one of the strided alpha bytes
    words = pixels.view(np.uint32).reshape(-1)
    idx = np.flatnonzero(words > 0x00FFFFFF if sys.byteorder == "little" else words & 0xFF)
    if idx.size:
        flat = out.reshape(-1, 3)
        src = pixels[idx].astype(np.uint16)
        a = src[:, 3:]
        flat[idx] = ((src[:, :3] * a + flat[idx] * (255 - a) + 127) // 255).astype(np.uint8)
    return out


# ---------------------------------------------------------------------------------------------
# Comparison figures: a 3-D and a top view of several paths
# ---------------------------------------------------------------------------------------------


def _set_limits(ax3d: Axes, ax_top: Axes, bounds: np.ndarray, margin: float = 0.5) -> None:
    """Equal aspect in both views; the 3-D z axis inverted (NED: z down)."""
    mid = bounds.mean(axis=1)
    span = float(np.max(bounds[:, 1] - bounds[:, 0]))
    half = 0.5 * span + margin + 0.08 * span  # room for the heading arrow
    ax3d.set_xlim(mid[0] - half, mid[0] + half)
    ax3d.set_ylim(mid[1] - half, mid[1] + half)
    ax3d.set_zlim(mid[2] + half, mid[2] - half)  # inverted: z down
    ax3d.set_box_aspect((1.0, 1.0, 1.0))
    ax3d.set_xlabel("x (m)")
    ax3d.set_ylabel("y (m)")
    ax3d.set_zlabel("z (m, down)")
    ax_top.set_xlim(mid[0] - half, mid[0] + half)
    ax_top.set_ylim(mid[1] - half, mid[1] + half)
    ax_top.set_aspect("equal", adjustable="box")
    ax_top.set_xlabel("x (m)")
    ax_top.set_ylabel("y (m)")
    ax_top.grid(True, alpha=0.3)


_LIGHT = LightSource(azdeg=315, altdeg=45)


def _draw_static(
    ax3d: Axes, ax_top: Axes, scenario: Scenario, hit: set[int] | frozenset[int] = frozenset()
) -> None:
    """Obstacles (entered ones in red), start A and goal B, on both axes."""
    hit = frozenset(hit)
    for i, (c, r) in enumerate(zip(scenario.centers, scenario.radii, strict=True)):
        color = HIT_COLOR if i in hit else OBSTACLE_COLOR
        # opaque and lit: a translucent mesh shows its facets where front and back overlap
        tint = 0.45 + 0.55 * np.asarray(to_rgb(color))
        ax3d.plot_surface(
            *_sphere_mesh(c, r),
            color=tint,
            shade=True,
            lightsource=_LIGHT,
            linewidth=0,
            edgecolor="none",
            antialiased=False,
            rstride=1,
            cstride=1,
        )
    a, b = scenario.start[:3], scenario.goal
    for point, name, color, marker in ((a, "A", START_COLOR, "o"), (b, "B", GOAL_COLOR, "*")):
        size = 14 if marker == "*" else 9
        ax3d.plot(
            [point[0]],
            [point[1]],
            [point[2]],
            marker=marker,
            color=color,
            markersize=size,
            linestyle="none",
        )
        ax3d.text(
            point[0], point[1], point[2] - 0.4, name, color=color, fontsize=11, fontweight="bold"
        )
    _draw_scene_2d(ax_top, scenario, hit, (0, 1))


def plot_scene(
    ax3d: Axes,
    ax_top: Axes,
    scenario: Scenario,
    paths: Mapping[str, np.ndarray],
    colors: Mapping[str, str] | Sequence[str] | None = None,
    collisions: Mapping[str, np.ndarray] | None = None,
) -> None:
    """Draw the scenario and several labelled paths on a 3-D axis and a top-view axis.

    ``paths`` maps a label (a controller's name) to an (N, 3) array of positions;
    ``collisions`` maps the same labels to (M, 3) arrays of points inside an obstacle, drawn
    as red crosses. ``colors`` maps labels to colours (or lists them in order); by default
    matplotlib's colour cycle. A legend is added to the top view.
    """
    labels = list(paths)
    if colors is None:
        cycle = [f"C{i}" for i in range(10)]
        color_of = {k: cycle[i % 10] for i, k in enumerate(labels)}
    elif isinstance(colors, Mapping):
        color_of = dict(colors)
    else:
        color_of = {k: colors[i % len(colors)] for i, k in enumerate(labels)}
    hit: set[int] = set()
    collisions = collisions or {}
    for pts in collisions.values():
        pts = np.asarray(pts, dtype=float).reshape(-1, 3)
        if len(pts) and len(scenario.radii):
            d = np.linalg.norm(pts[:, None, :] - scenario.centers[None], axis=-1)
            hit.update(np.flatnonzero((d < scenario.radii[None]).any(axis=0)).tolist())
    _draw_static(ax3d, ax_top, scenario, hit)
    for label in labels:
        p = np.asarray(paths[label], dtype=float).reshape(-1, 3)
        color = color_of.get(label)
        ax3d.plot(p[:, 0], p[:, 1], p[:, 2], color=color, linewidth=1.5, label=label)
        ax_top.plot(p[:, 0], p[:, 1], color=color, linewidth=1.5, label=label)
    first = True
    for pts in collisions.values():
        pts = np.asarray(pts, dtype=float).reshape(-1, 3)
        if not len(pts):
            continue
        kw = {"label": "collision"} if first else {}
        first = False
        ax3d.plot(pts[:, 0], pts[:, 1], pts[:, 2], "x", color=HIT_COLOR, markersize=6)
        ax_top.plot(pts[:, 0], pts[:, 1], "x", color=HIT_COLOR, markersize=6, **kw)
    _set_limits(ax3d, ax_top, _scene_bounds(scenario, list(paths.values())))
    _labels_2d(ax_top, scenario, frozenset(hit), (0, 1))
    ax_top.legend(loc="best", fontsize=8)


__all__ = [
    "Arrow",
    "FastText",
    "FrameGeometry",
    "OverlayLayer",
    "Renderer",
    "Snapshot",
    "blend",
    "circles_path",
    "frame_geometry",
    "place_labels",
    "plot_scene",
    "rotate_to_earth",
    "set_limits",
    "panel_line",
    "sphere_slice",
    "TextLayer",
    "TITLE_OVERLAY_X",
]
