"""The env's frames: what one shows (:class:`Snapshot`) and what draws it (:class:`Renderer`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.artist import Artist
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle

import auv_gym.render.style as style
from auv_gym.render.layout import (
    CLOSE_UP_HALF_WIDTH,
    COMPASS_RANGE,
    ENV_PANEL_LINES,
    FRAME_DPI,
    FRAME_INCHES,
    FrameGeometry,
    frame_axes,
    frame_geometry,
    panel_line,
    set_limits,
    sphere_slice,
)
from auv_gym.render.overlay import Arrow
from auv_gym.render.scene import draw_scene_2d, label_scene_2d
from auv_gym.render.text import FastText, TextLayer
from auv_gym.render.window import Window
from auv_gym.scenario import Scenario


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


def _rgb_of(buffer: np.ndarray) -> np.ndarray:
    """The RGB part of an RGBA buffer as a new contiguous array (twice as fast as slicing)."""
    h, w = buffer.shape[:2]
    rgb = np.dtype({"names": ["rgb"], "formats": ["V3"], "offsets": [0], "itemsize": 4})
    packed = np.ascontiguousarray(np.ascontiguousarray(buffer).view(rgb).reshape(h, w)["rgb"])
    return packed.view(np.uint8).reshape(h, w, 3)


class Renderer:
    """Frames of one env: top and side views, a close-up at the vehicle's depth, a panel.

    The static background (axes, obstacles, labels, A, B) is drawn once per scenario, set
    of entered obstacles and view size and kept as a pixel buffer; a frame restores it and
    draws the path, the vehicle, its heading, the close-up's sphere cuts, the true
    clearance and the current's arrow on top (Agg blitting), then the changing text with
    Pillow (:class:`TextLayer`).

    Args:
        human: show each frame in a window (when a display is available).
        fps: frames per second the window is paced to; the env passes its ``render_fps``.
            None shows each frame as soon as it is drawn; ``rgb_array`` frames are never
            paced.
        dpi: pixels per inch (80 gives 1120 x 448 frames).
    """

    def __init__(self, human: bool = False, fps: float | None = None, dpi: int = FRAME_DPI):
        self.human, self._args = human, (human, fps, dpi)
        self._window = Window(human, dpi, FRAME_INCHES, fps)
        self.fig = Figure(figsize=FRAME_INCHES, dpi=dpi)
        FigureCanvasAgg(self.fig)
        self.axes = frame_axes(self.fig)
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
    def fps(self) -> float | None:
        """Frames per second the ``human`` window is paced to (None: not paced)."""
        return self._window.fps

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
        (self._path_top,) = ax["top"].plot([], [], color=style.PATH_COLOR, lw=1.8, **kw)
        (self._path_side,) = ax["side"].plot([], [], color=style.PATH_COLOR, lw=1.5, **kw)
        (self._path_close,) = ax["close"].plot([], [], color=style.PATH_COLOR, lw=1.8, **kw)
        self._vehicle = {
            name: ax[name].plot([], [], "o", color=style.VEHICLE_COLOR, markersize=5, **kw)[0]
            for name in ("top", "side", "close")
        }
        self._heading = {
            name: ax[name].plot([], [], "-", color=style.VEHICLE_COLOR, lw=2.0, **kw)[0]
            for name in ("top", "close")
        }
        (self._goal_close,) = ax["close"].plot([], [], "*", color=style.GOAL_COLOR, ms=12, **kw)
        self._goal_tol_close = ax["close"].add_patch(
            Circle((0, 0), 0.1, fill=False, edgecolor=style.GOAL_COLOR, ls=":", **kw)
        )
        (self._clear_line,) = ax["close"].plot([], [], "-", color="0.25", lw=1.0, **kw)
        self._current = Arrow(ax["compass"], style.DISTURBANCE_COLOR, head=9.0, width=4.0, **kw)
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
        self._lines[3].color = style.DISTURBANCE_COLOR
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
            self._static += draw_scene_2d(a, scenario, hit, dims)
            self._static += label_scene_2d(a, scenario, hit, dims)
            a.set_title(title, fontsize=9, pad=3)
            a.tick_params(labelsize=7, pad=1)
            a.grid(True, alpha=0.3)
        ax["top"].set_xlabel("x (m)", fontsize=8, labelpad=1)
        ax["top"].set_ylabel("y (m)", fontsize=8, labelpad=1)
        close = ax["close"]
        for n in range(len(scenario.radii)):
            color = style.HIT_COLOR if n in hit else style.OBSTACLE_COLOR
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


__all__ = ["Renderer", "Snapshot"]
