"""The label placer (auv_gym.render.labels) on the frame's top and side views: every name
drawn, none overlapping, none over the markers of A and B."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from auv_gym.render import Renderer, Snapshot
from auv_gym.scenario import make_scenario


def _label_boxes(renderer: Renderer, view: str):
    ax = renderer.axes[view]
    r = renderer.fig.canvas.get_renderer()
    return [(t.get_text(), t.get_window_extent(r)) for t in ax.texts if t.get_text()]


@pytest.mark.parametrize("spec", ["paper", "diagonal", *(f"random:{k}" for k in range(6))])
def test_labels_do_not_overlap(spec: str) -> None:
    if spec.startswith("random:"):
        scenario = make_scenario("random", np.random.default_rng(int(spec.split(":")[1])))
    else:
        scenario = make_scenario(spec)
    renderer = Renderer()
    start = np.array([*scenario.start, 0, 0, 0, 0])
    renderer.draw(Snapshot(scenario, start[None, :3], start, 0.0, np.zeros(4)))
    for view in ("top", "side"):
        boxes = _label_boxes(renderer, view)
        names = sorted(name for name, _ in boxes)
        assert names == sorted(["A", "B", *(f"O{i + 1}" for i in range(len(scenario.radii)))])
        for (a, box_a), (b, box_b) in itertools.combinations(boxes, 2):
            assert not box_a.overlaps(box_b), f"{view} view of {spec}: {a} overlaps {b}"
        # nor does any label cover the markers of A and B
        i, j = (0, 1) if view == "top" else (0, 2)
        to_px = renderer.axes[view].transData.transform
        for name, point in (("A", scenario.start), ("B", scenario.goal)):
            px, py = to_px((point[i], point[j]))
            for label, box in boxes:
                assert not (box.x0 < px < box.x1 and box.y0 < py < box.y1), (
                    f"{view} view of {spec}: {label} covers {name}"
                )
