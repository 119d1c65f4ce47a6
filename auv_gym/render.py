"""Pictures of a scenario: a 3-D view and a top view (x-y) side by side.

:class:`Renderer` draws the env's frames (``render_mode="rgb_array"`` or ``"human"``);
:func:`plot_scene` draws several labelled paths on given axes, for comparison figures like
the paper's Fig. 1. Coordinates are NED (z down), so the 3-D view's z axis points down.

``rgb_array`` frames use a private :class:`matplotlib.figure.Figure` on an Agg canvas and
never touch pyplot's global state; ``human`` mode opens a pyplot window when a display is
available and otherwise draws silently.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from auv_gym.scenario import Scenario

OBSTACLE_COLOR = "tab:blue"
HIT_COLOR = "tab:red"
PATH_COLOR = "tab:orange"
START_COLOR = "tab:green"
GOAL_COLOR = "tab:purple"
VEHICLE_COLOR = "black"
DISTURBANCE_COLOR = "tab:cyan"

_SPHERE_U, _SPHERE_V = np.meshgrid(np.linspace(0.0, 2.0 * np.pi, 25), np.linspace(0, np.pi, 13))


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


def _draw_static(
    ax3d: Axes, ax_top: Axes, scenario: Scenario, hit: set[int] | frozenset[int] = frozenset()
) -> None:
    """Obstacles (entered ones in red), start A and goal B, on both axes."""
    for i, (c, r) in enumerate(zip(scenario.centers, scenario.radii, strict=True)):
        color = HIT_COLOR if i in hit else OBSTACLE_COLOR
        ax3d.plot_surface(
            *_sphere_mesh(c, r),
            color=color,
            alpha=0.3,
            shade=True,
            linewidth=0,
            edgecolor="none",
            antialiased=False,
        )
        ax_top.add_patch(Circle((c[0], c[1]), r, facecolor=color, alpha=0.25, edgecolor=color))
        label = f"O{i + 1}"
        ax_top.annotate(label, (c[0], c[1]), ha="center", va="center", fontsize=8, color=color)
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
        ax_top.plot(
            [point[0]], [point[1]], marker=marker, color=color, markersize=size, linestyle="none"
        )
        ax_top.annotate(
            name,
            (point[0], point[1]),
            xytext=(6, 6),
            textcoords="offset points",
            color=color,
            fontsize=11,
            fontweight="bold",
        )
    # the goal tolerance, seen from above
    ax_top.add_patch(
        Circle(
            (b[0], b[1]),
            scenario.goal_tolerance,
            fill=False,
            edgecolor=GOAL_COLOR,
            linestyle=":",
            linewidth=1,
        )
    )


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
    ax_top.legend(loc="best", fontsize=8)


def _has_display() -> bool:
    if os.name == "nt" or os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return True
    import sys

    return sys.platform == "darwin"


class Renderer:
    """Frames of one env: 3-D view and top view, the path so far, the vehicle and the force.

    The figure and its static artists (obstacles, A, B) are built once per scenario and
    redrawn only when the scenario or the set of entered obstacles changes; each frame
    updates the path, the vehicle, its heading arrow, the disturbance arrow and the title.
    """

    def __init__(
        self, human: bool = False, size: tuple[float, float] = (11.0, 5.2), dpi: int = 80
    ) -> None:
        self.human = human
        self._window = False
        if human and _has_display():
            try:
                import matplotlib.pyplot as plt

                plt.ion()
                self.fig = plt.figure(figsize=size, dpi=dpi)
                self._window = True
            except Exception:  # no usable interactive backend: draw only
                self._window = False
        if not self._window:
            self.fig = Figure(figsize=size, dpi=dpi)
            FigureCanvasAgg(self.fig)
        self.ax3d = self.fig.add_subplot(1, 2, 1, projection="3d")
        self.ax_top = self.fig.add_subplot(1, 2, 2)
        self.fig.subplots_adjust(left=0.02, right=0.97, bottom=0.1, top=0.86, wspace=0.15)
        self._key: tuple | None = None
        self._dynamic: list = []

    def _setup(self, scenario: Scenario, hit: frozenset[int]) -> None:
        self.ax3d.cla()
        self.ax_top.cla()
        self._dynamic = []  # cla() removed them already
        _draw_static(self.ax3d, self.ax_top, scenario, hit)
        _set_limits(self.ax3d, self.ax_top, _scene_bounds(scenario))
        self.ax3d.view_init(elev=25, azim=-60)
        self.ax3d.set_title("3-D view (NED)", fontsize=10)
        self.ax_top.set_title("top view (x-y)", fontsize=10)
        (self._path3d,) = self.ax3d.plot([], [], [], color=PATH_COLOR, linewidth=1.8)
        (self._path_top,) = self.ax_top.plot([], [], color=PATH_COLOR, linewidth=1.8, label="path")
        (self._veh3d,) = self.ax3d.plot([], [], [], "o", color=VEHICLE_COLOR, markersize=6)
        (self._veh_top,) = self.ax_top.plot(
            [], [], "o", color=VEHICLE_COLOR, markersize=6, label="vehicle"
        )
        self._bounds = _scene_bounds(scenario)
        self._span = float(np.max(np.ptp(self._bounds, axis=1)))
        self.ax_top.legend(loc="lower left", fontsize=8)
        self._key = (scenario, hit)

    def draw(
        self,
        scenario: Scenario,
        path: np.ndarray,
        state: np.ndarray,
        t: float,
        disturbance: np.ndarray,
        collisions: Sequence[int],
    ) -> np.ndarray:
        """One frame as an (H, W, 3) uint8 array."""
        hit = frozenset(int(i) for i in collisions)
        if self._key != (scenario, hit):
            self._setup(scenario, hit)
        for artist in self._dynamic:
            artist.remove()
        self._dynamic = []
        path = np.asarray(path, dtype=float).reshape(-1, 3)
        x, y, z, psi = (float(v) for v in state[:4])
        self._path3d.set_data_3d(path[:, 0], path[:, 1], path[:, 2])
        self._path_top.set_data(path[:, 0], path[:, 1])
        self._veh3d.set_data_3d([x], [y], [z])
        self._veh_top.set_data([x], [y])
        # the view grows to keep the path in sight
        bounds = _scene_bounds(scenario, [path])
        if not np.array_equal(bounds, self._bounds):
            self._bounds = bounds
            _set_limits(self.ax3d, self.ax_top, bounds)
            self._span = float(np.max(np.ptp(bounds, axis=1)))

        arrow = 0.08 * self._span
        hx, hy = arrow * math.cos(psi), arrow * math.sin(psi)
        self._dynamic.append(
            self.ax3d.quiver(
                x, y, z, hx, hy, 0.0, color=VEHICLE_COLOR, linewidth=1.5, arrow_length_ratio=0.35
            )
        )
        self._dynamic.append(
            self.ax_top.arrow(
                x,
                y,
                hx,
                hy,
                width=0.012 * self._span,
                color=VEHICLE_COLOR,
                length_includes_head=True,
            )
        )
        p = np.asarray(disturbance, dtype=float)
        p_h = math.hypot(p[0], p[1])
        # the horizontal force as an arrow in the top view's upper right corner (axes
        # coordinates, so it stays put while the view grows); 20 N spans 0.12 of the axes
        ox, oy = 0.86, 0.86
        scale = 0.12 / 20.0
        self._dynamic.append(
            self.ax_top.annotate(
                "",
                xy=(ox + scale * p[0], oy + scale * p[1]),
                xytext=(ox, oy),
                xycoords="axes fraction",
                arrowprops={
                    "arrowstyle": "-|>",
                    "color": DISTURBANCE_COLOR,
                    "lw": 2.5,
                    "mutation_scale": 15,
                },
            )
        )
        self._dynamic.append(
            self.ax_top.annotate(
                f"current\n{p_h:.1f} N",
                (ox, oy - 0.04),
                xycoords="axes fraction",
                ha="center",
                va="top",
                fontsize=8,
                color=DISTURBANCE_COLOR,
            )
        )
        entered = ", ".join(f"O{i + 1}" for i in sorted(hit)) or "none"
        self._dynamic.append(
            self.fig.suptitle(
                f"t = {t:6.2f} s    p = [{p[0]:+6.2f}, {p[1]:+6.2f}, {p[2]:+6.2f}] N, "
                f"{p[3]:+5.2f} N m    entered: {entered}",
                fontsize=11,
            )
        )
        self._dynamic.pop()  # the suptitle is replaced, not removed, on the next frame

        self.fig.canvas.draw()
        frame = np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()
        if self._window:
            import matplotlib.pyplot as plt

            self.fig.canvas.flush_events()
            plt.pause(0.001)
        return frame

    def close(self) -> None:
        if self._window:
            import matplotlib.pyplot as plt

            plt.close(self.fig)
        self._window = False
        self._dynamic = []
        self._key = None


__all__ = ["Renderer", "plot_scene"]
