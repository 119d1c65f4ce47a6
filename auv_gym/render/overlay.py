"""Drawing over a :class:`~auv_gym.render.Renderer` frame without the env knowing.

:class:`OverlayLayer` is a transparent copy of the frame's axes; :func:`blend` composites it
onto the frame. :class:`Arrow` and :func:`circles_path` are cheap-to-move shapes (the frame's
current arrow is an :class:`Arrow` too), and :func:`rotate_to_earth` puts a body-frame force
in the views' earth axes.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence

import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from auv_gym.dynamics import body_to_earth
from auv_gym.render.layout import (
    COMPASS_RANGE,
    FRAME_DPI,
    FRAME_INCHES,
    frame_axes,
    frame_geometry,
    set_limits,
)
from auv_gym.render.text import TextLayer
from auv_gym.scenario import Scenario


class OverlayLayer:
    """A transparent copy of the :class:`~auv_gym.render.Renderer`'s axes, to draw on its
    frames.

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
        self.axes = frame_axes(self.fig, transparent=True)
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


def rotate_to_earth(tau: Sequence[float], psi: float) -> np.ndarray:
    """The force part (x, y, z) of a body-frame tau in earth axes, to draw it in the views:
    J(psi) of eq. (2) (:func:`auv_gym.dynamics.body_to_earth`) turns the horizontal part, z
    is the same in both frames."""
    x, y = body_to_earth(psi, tau[0], tau[1])
    return np.array([x, y, tau[2]], dtype=float)


__all__ = ["Arrow", "OverlayLayer", "blend", "circles_path", "rotate_to_earth"]
