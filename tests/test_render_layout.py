"""The frame's geometry (auv_gym.render.layout): equal scales, z down, views that grow in
whole metres, sphere cuts, the panel's lines."""

from __future__ import annotations

import numpy as np
import pytest

from auv_gym.render import (
    ENV_PANEL_LINES,
    FRAME_DPI,
    FRAME_INCHES,
    PANEL_LINE_PX,
    VIEW_RECTS,
    frame_geometry,
    panel_line,
    sphere_slice,
)
from auv_gym.scenario import make_scenario

H, W = round(FRAME_INCHES[1] * FRAME_DPI), round(FRAME_INCHES[0] * FRAME_DPI)


def test_sphere_cut_and_equal_scales() -> None:
    assert sphere_slice((0, 0, 0), 1.0, 0.6) == pytest.approx(0.8)
    assert sphere_slice((0, 0, 1.0), 1.0, 1.0) == pytest.approx(1.0)
    assert sphere_slice((0, 0, 0), 1.0, 1.5) == 0.0
    scenario = make_scenario("paper")
    g = frame_geometry(scenario, np.zeros((1, 3)), (0.0, 0.0, 0.0))
    for view in ("top", "side", "close"):
        (x0, x1), (y0, y1) = getattr(g, view)
        w_px, h_px = VIEW_RECTS[view][2] * W, VIEW_RECTS[view][3] * H
        assert abs(x1 - x0) / w_px == pytest.approx(abs(y1 - y0) / h_px)  # metres per pixel
    assert g.side[1][0] > g.side[1][1]  # z down
    # a path far outside the scene widens the views, in whole metres
    far = frame_geometry(scenario, np.array([[0.0, 0.0, 0.0], [30.2, 0.0, 0.0]]), (30.2, 0, 0))
    assert far.top[0][1] >= 31.0 and far.scene_key != g.scene_key


def test_panel_lines_are_a_fixed_number_of_pixels_apart() -> None:
    panel_px = VIEW_RECTS["panel"][3] * H
    tops = [(1.0 - panel_line(k)) * panel_px for k in range(ENV_PANEL_LINES + 3)]
    assert tops[0] == pytest.approx(5.0)  # the first line 5 px below the panel's top
    assert np.diff(tops) == pytest.approx(PANEL_LINE_PX)
    assert 0.0 < panel_line(ENV_PANEL_LINES + 2) < panel_line(0) < 1.0
