"""What the result figures share: a colour-blind-safe palette and sparse collision marks.

The palette is Okabe and Ito's (*Color Universal Design*, 2008), eight colours that stay
distinct under the common colour-vision deficiencies. Its vermillion is left out of the paths:
red belongs to collisions (:data:`~auv_gym.render.style.HIT_COLOR`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

OKABE_ITO = {
    "orange": "#E69F00",
    "sky blue": "#56B4E9",
    "bluish green": "#009E73",
    "yellow": "#F0E442",
    "blue": "#0072B2",
    "vermillion": "#D55E00",
    "reddish purple": "#CC79A7",
    "black": "#000000",
}
"""Okabe and Ito's eight colours by name."""

TOL_MUTED = {"wine": "#882255", "olive": "#999933", "indigo": "#332288"}
"""Three more colour-blind-safe colours, from Paul Tol's muted scheme, for figures that need
more lines than Okabe and Ito's give on white."""

LINE_COLORS = tuple(
    OKABE_ITO[name]
    for name in ("blue", "orange", "bluish green", "reddish purple", "sky blue", "black")
)
"""Colours of lines on white, in the order to hand them out (no yellow: too pale on white;
no vermillion: collisions are red)."""


def collision_marks(
    centers: np.ndarray, radii: np.ndarray, points: np.ndarray | Sequence[Sequence[float]]
) -> np.ndarray:
    """Of a path's points inside obstacles (in time order), the few worth a mark: per
    obstacle entered, the first point inside it and the deepest one. An (M, 3) array.

    A vehicle that holds station against a sphere sits inside it for hundreds of steps;
    a cross at each of them draws a band that hides the scene's labels.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    centers = np.asarray(centers, dtype=float).reshape(-1, 3)
    radii = np.asarray(radii, dtype=float).reshape(-1)
    if not len(pts) or not len(radii):
        return np.empty((0, 3))
    depth = np.linalg.norm(pts[:, None, :] - centers[None], axis=-1) - radii[None]  # < 0 inside
    keep: list[int] = []
    for n in range(len(radii)):
        inside = np.flatnonzero(depth[:, n] < 0)
        if inside.size:
            keep += [int(inside[0]), int(inside[np.argmin(depth[inside, n])])]
    return pts[sorted(set(keep))]


def marks_of(scenario, collisions: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """:func:`collision_marks` of each label's points inside the ``scenario``'s spheres."""
    return {k: collision_marks(scenario.centers, scenario.radii, v) for k, v in collisions.items()}


def finish_scene_figure(fig, ax3d, ax_top, marks: Mapping[str, np.ndarray]) -> None:
    """After :func:`~auv_gym.render.plot_scene` and the title: the paths from wide to narrow
    in the order drawn (where paths coincide, the earlier ones show as a coloured rim), the
    scene's names above the paths, marks and spheres (a white halo keeps them readable), one
    legend under both views, naming what the collision marks are, and the layout."""
    from matplotlib import patheffects

    handles, labels = ax_top.get_legend_handles_labels()
    paths = [lab for h, lab in zip(handles, labels, strict=True) if h.get_linestyle() != "None"]
    widths = dict(zip(paths, np.linspace(3.2, 1.3, len(paths)), strict=True))
    if len(paths) == 1:
        widths = {paths[0]: 1.5}
    for ax in (ax3d, ax_top):
        for line in ax.get_lines():
            if line.get_label() in widths:
                line.set_linewidth(widths[line.get_label()])
    halo = [patheffects.withStroke(linewidth=2.5, foreground="white")]
    for text in [*ax_top.texts, *ax3d.texts]:
        text.set_zorder(100)  # in 3-D: above the spheres, whose depth sort starts at ~3
        text.set_path_effects(halo)
    if any(len(m) for m in marks.values()):
        labels = [
            "inside an obstacle: first and deepest point" if lab == "collision" else lab
            for lab in labels
        ]
    if ax_top.get_legend() is not None:
        ax_top.get_legend().remove()
    ncol = min(len(labels), 4)
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=9, frameon=False)
    rows = -(-len(labels) // ncol) if labels else 0
    fig.tight_layout(rect=(0, 0.035 * rows + 0.01, 1, 1))


__all__ = ["LINE_COLORS", "OKABE_ITO", "collision_marks", "finish_scene_figure", "marks_of"]
