"""A scenario's static drawing, and figures of several paths in a 3-D and a top view.

:func:`draw_scene_2d` and :func:`label_scene_2d` draw the obstacles, A, B and their names
in a 2-D view (the :class:`~auv_gym.render.Renderer`'s background uses them);
:func:`plot_scene` draws labelled paths among the spheres, for figures like the paper's
Fig. 1.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.colors import LightSource, to_rgb
from matplotlib.patches import Circle
from matplotlib.text import Text

from auv_gym.render.labels import place_labels
from auv_gym.render.layout import scene_bounds
from auv_gym.render.style import GOAL_COLOR, HIT_COLOR, OBSTACLE_COLOR, START_COLOR
from auv_gym.scenario import Scenario


def label_scene_2d(
    ax: Axes, scenario: Scenario, hit: frozenset[int], dims: tuple[int, int]
) -> list[Text]:
    """The names A, B and O1, O2, ... in a 2-D view of axes ``dims``, none overlapping
    (:func:`~auv_gym.render.labels.place_labels`; the axes' limits must be set)."""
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


def draw_scene_2d(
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


_SPHERE_U, _SPHERE_V = np.meshgrid(np.linspace(0.0, 2.0 * np.pi, 49), np.linspace(0, np.pi, 25))


def _sphere_mesh(center: Sequence[float], radius: float) -> tuple[np.ndarray, ...]:
    cx, cy, cz = center
    x = cx + radius * np.cos(_SPHERE_U) * np.sin(_SPHERE_V)
    y = cy + radius * np.sin(_SPHERE_U) * np.sin(_SPHERE_V)
    z = cz + radius * np.cos(_SPHERE_V)
    return x, y, z


def _set_scene_limits(ax3d: Axes, ax_top: Axes, bounds: np.ndarray, margin: float = 0.5) -> None:
    """Equal aspect in both views; the 3-D z axis inverted (NED: z down)."""
    mid = bounds.mean(axis=1)
    span = float(np.max(bounds[:, 1] - bounds[:, 0]))
    half = 0.5 * span + margin + 0.08 * span  # and 8 % of the span of room around the paths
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
    draw_scene_2d(ax_top, scenario, hit, (0, 1))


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
    color_of = _colors_of(labels, colors)
    collisions = collisions or {}
    hit = _entered(scenario, collisions.values())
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
    _set_scene_limits(ax3d, ax_top, scene_bounds(scenario, list(paths.values())))
    label_scene_2d(ax_top, scenario, frozenset(hit), (0, 1))
    ax_top.legend(loc="best", fontsize=8)


def _colors_of(
    labels: Sequence[str], colors: Mapping[str, str] | Sequence[str] | None
) -> dict[str, str]:
    """Each label's colour: as mapped, as listed in order (cycling), or matplotlib's cycle."""
    if colors is None:
        cycle = [f"C{i}" for i in range(10)]
        return {k: cycle[i % 10] for i, k in enumerate(labels)}
    if isinstance(colors, Mapping):
        return dict(colors)
    return {k: colors[i % len(colors)] for i, k in enumerate(labels)}


def _entered(scenario: Scenario, collisions: Iterable[np.ndarray]) -> set[int]:
    """Indices of the obstacles that contain any of the collision points."""
    hit: set[int] = set()
    for pts in collisions:
        pts = np.asarray(pts, dtype=float).reshape(-1, 3)
        if len(pts) and len(scenario.radii):
            d = np.linalg.norm(pts[:, None, :] - scenario.centers[None], axis=-1)
            hit.update(np.flatnonzero((d < scenario.radii[None]).any(axis=0)).tolist())
    return hit


__all__ = ["draw_scene_2d", "label_scene_2d", "plot_scene"]
