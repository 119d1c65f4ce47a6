"""The paper-style figure (auv_gym.render.scene.plot_scene): each path in both views in its
colour, collisions as crosses, the entered obstacles in red, NED axes."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgb, to_rgba
from matplotlib.figure import Figure

from auv_gym.render import HIT_COLOR, OBSTACLE_COLOR, plot_scene
from auv_gym.scenario import make_scenario

PATH_A = np.linspace([0.0, 0.0, 0.0], [2.0, -3.0, 0.2], 40)
PATH_B = PATH_A + 0.3


def _axes():
    fig = Figure(figsize=(13, 5.5), dpi=60)
    FigureCanvasAgg(fig)
    return fig.add_subplot(1, 2, 1, projection="3d"), fig.add_subplot(1, 2, 2)


def _lines(ax) -> dict[str, object]:
    return {line.get_label(): line for line in ax.get_lines()}


@pytest.mark.parametrize(
    ("colors", "want"),
    [
        (None, ("C0", "C1")),  # matplotlib's cycle
        (["k"], ("k", "k")),  # a list, cycled in order
        ({"a": "tab:olive", "b": "navy"}, ("tab:olive", "navy")),  # a mapping
    ],
)
def test_plot_scene_draws_each_path_in_both_views_in_its_colour(colors, want) -> None:
    ax3d, ax_top = _axes()
    plot_scene(ax3d, ax_top, make_scenario("paper"), {"a": PATH_A, "b": PATH_B}, colors=colors)
    top, three_d = _lines(ax_top), _lines(ax3d)
    for label, path, color in (("a", PATH_A, want[0]), ("b", PATH_B, want[1])):
        np.testing.assert_array_equal(top[label].get_xydata(), path[:, :2])
        np.testing.assert_array_equal(np.array(three_d[label].get_data_3d()).T, path)
        assert to_rgba(top[label].get_color()) == to_rgba(color)
        assert to_rgba(three_d[label].get_color()) == to_rgba(color)
    assert [t.get_text() for t in ax_top.get_legend().get_texts()] == ["a", "b"]
    assert ax3d.get_zlim()[0] > ax3d.get_zlim()[1]  # NED: z down
    assert ax_top.get_aspect() == 1.0


def test_plot_scene_marks_collisions_and_the_entered_obstacle() -> None:
    scenario = make_scenario("paper")
    inside = scenario.centers[1] + [0.0, 0.2, 0.0]  # in O2
    outside = np.array([2.0, 1.0, 0.0])
    ax3d, ax_top = _axes()
    plot_scene(
        ax3d,
        ax_top,
        scenario,
        {"a": PATH_A, "b": PATH_B},
        collisions={"a": np.array([inside, outside]), "b": np.zeros((0, 3))},
    )
    crosses = [line for line in ax_top.get_lines() if line.get_marker() == "x"]
    assert len(crosses) == 1 and to_rgba(crosses[0].get_color()) == to_rgba(HIT_COLOR)
    np.testing.assert_array_equal(crosses[0].get_xydata(), [inside[:2], outside[:2]])
    assert [t.get_text() for t in ax_top.get_legend().get_texts()] == ["a", "b", "collision"]
    names = {t.get_text(): t for t in ax_top.texts}
    assert sorted(names) == ["A", "B", "O1", "O2", "O3", "O4"]
    for n in range(4):
        color = HIT_COLOR if n == 1 else OBSTACLE_COLOR
        assert to_rgba(names[f"O{n + 1}"].get_color()) == to_rgba(color), n
    silhouettes = [p for p in ax_top.patches if p.get_fill()]  # (drawn at alpha 0.25)
    assert [to_rgb(p.get_edgecolor()) for p in silhouettes] == [
        to_rgb(HIT_COLOR if n == 1 else OBSTACLE_COLOR) for n in range(4)
    ]
