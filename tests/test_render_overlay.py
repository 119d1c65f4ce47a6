"""The overlay primitives (auv_gym.render.overlay): alpha compositing, a layer that lands on
the frame's pixels, a body-frame force turned into the views' earth axes."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from frames import FULL_AHEAD, H, W

import auv_gym  # noqa: F401  (registers AUVObstacle-v0)
from auv_gym.dynamics import rotation_J
from auv_gym.render import OverlayLayer, blend, rotate_to_earth

ENV_ID = "AUVObstacle-v0"


def _red_mask(frame: np.ndarray) -> np.ndarray:
    r, g, b = (frame[..., i].astype(int) for i in range(3))
    return (r > 220) & (g < 50) & (b < 50)


def test_blend_is_alpha_compositing() -> None:
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    layer = rng.integers(0, 256, (H, W, 4), dtype=np.uint8)
    layer[rng.random((H, W)) < 0.7, 3] = 0
    a = layer[..., 3:].astype(float) / 255
    expected = np.round(layer[..., :3] * a + frame * (1 - a))
    assert np.abs(blend(frame, layer).astype(int) - expected).max() == 0
    assert np.array_equal(blend(frame, np.zeros((H, W, 4), np.uint8)), frame)


def test_overlay_lands_on_the_frames_pixels() -> None:
    """A marker the overlay puts at the vehicle's position lands where the frame drew it."""
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(30):
        env.step(FULL_AHEAD)
    base = env.unwrapped
    frame = env.render()
    layer = OverlayLayer()
    x, y, z = base.state[:3]
    for view, (i, j) in (("top", (x, y)), ("side", (x, z)), ("close", (x, y))):
        (marker,) = layer.axes[view].plot([i], [j], "s", color="red", ms=4)
        layer.add(marker)
    out = layer.compose(frame, base.scenario, base.path, (x, y, z))
    changed = np.argwhere(_red_mask(out) & ~_red_mask(frame))
    renderer = base._renderer
    for view, (i, j) in (("top", (x, y)), ("side", (x, z)), ("close", (x, y))):
        px, py = renderer.axes[view].transData.transform((i, j))
        near = changed[(np.abs(changed[:, 1] - px) < 10) & (np.abs(changed[:, 0] - (H - py)) < 10)]
        assert len(near) > 5, view
        assert np.abs(near[:, 1].mean() - px) < 1.0 and np.abs(near[:, 0].mean() - (H - py)) < 1.0
    with pytest.raises(ValueError, match="1120 x 448"):
        layer.compose(frame[:100], base.scenario, base.path, (x, y, z))


def test_rotate_to_earth_is_the_force_part_of_j_psi() -> None:
    """J(psi) of eq. (2) on tau's forces: surge points along the heading, heave stays z."""
    assert rotate_to_earth((10.0, 0.0, 3.0, 1.0), math.pi / 2) == pytest.approx([0, 10, 3])
    assert rotate_to_earth((0.0, 10.0, 0.0, 0.0), math.pi / 2) == pytest.approx([-10, 0, 0])
    rng = np.random.default_rng(0)
    for _ in range(20):
        tau, psi = rng.normal(size=4) * 30, float(rng.uniform(-4, 4))
        want = (rotation_J(psi) @ tau)[:3]
        np.testing.assert_allclose(rotate_to_earth(tau, psi), want, rtol=0, atol=1e-12)
