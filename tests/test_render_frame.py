"""The env's frames (auv_gym.render.frame, .window): pictures that follow the vehicle, paced
at the frame rate the env passes, drawn by a package that imports nothing of the env."""

from __future__ import annotations

import copy
import pickle
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from frames import FULL_AHEAD, H, W, assert_picture

import auv_gym  # noqa: F401  (registers AUVObstacle-v0)
from auv_gym.render import FRAME_DPI, FRAME_INCHES, Renderer

ENV_ID = "AUVObstacle-v0"
RENDER_PACKAGE = Path(__file__).resolve().parents[1] / "auv_gym" / "render"


def test_rgb_array_frames_are_pictures_and_follow_the_vehicle() -> None:
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    assert_picture(first)
    for _ in range(40):
        env.step(FULL_AHEAD)
    later = env.render()
    assert_picture(later)
    assert (first != later).any(axis=2).mean() > 0.01  # the path, the close-up, the time
    assert np.array_equal(later, env.render())  # same state, same frame
    env.close()


def test_a_rendered_env_pickles_and_copies_with_a_fresh_figure() -> None:
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(FULL_AHEAD)
    frame = env.render()
    assert np.array_equal(pickle.loads(pickle.dumps(env)).render(), frame)
    assert np.array_equal(copy.deepcopy(env).render(), frame)


def test_the_env_passes_its_frame_rate_to_the_renderer(monkeypatch: pytest.MonkeyPatch) -> None:
    from auv_gym.render import window

    monkeypatch.setattr(window, "_has_display", lambda: False)  # no window opens
    for mode in ("rgb_array", "human"):
        env = gym.make(ENV_ID, render_mode=mode)
        env.reset(seed=0)
        env.render()
        renderer = env.unwrapped._renderer
        assert renderer.fps == env.unwrapped.metadata["render_fps"] == 20
        env.close()
    assert Renderer().fps is None  # by itself: not paced


def test_the_window_paces_only_at_a_given_frame_rate(monkeypatch: pytest.MonkeyPatch) -> None:
    """A window (here on Agg, as if there were a display) waits 1 / fps between frames,
    and does not wait without an fps."""
    import matplotlib
    import matplotlib.pyplot as plt

    from auv_gym.render import window

    if matplotlib.get_backend().lower() != "agg":
        pytest.skip("would open a real window")
    monkeypatch.setattr(window, "_has_display", lambda: True)
    interactive = plt.isinteractive()
    frame = np.full((H, W, 3), 255, np.uint8)
    try:
        for fps, least in ((None, 0.0), (20.0, 0.1)):
            win = window.Window(True, FRAME_DPI, FRAME_INCHES, fps)
            assert win.open
            start = time.perf_counter()
            for _ in range(3):
                win.show(frame)
            assert time.perf_counter() - start >= least  # two waits of 1/20 s
            assert (win._next_time is None) == (fps is None)
            win.close()
            assert not win.open
    finally:
        plt.interactive(interactive)
