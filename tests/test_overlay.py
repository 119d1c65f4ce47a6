"""The safety layer's overlay: FilterOverlay over a SafetyFilter, what it draws, where it lives."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import imageio.v2 as imageio
import numpy as np
import pytest
from frames import FULL_AHEAD, WALL, H, W, assert_picture, red_pixels

import auv_gym  # noqa: F401  (registers AUVObstacle-v0)
from agents.overlay import FilterOverlay, SafetyOverlay, filter_view, find_safety_filter
from safety.filter import SafetyFilter
from safety.slots import robust_radius

ROOT = Path(__file__).resolve().parents[1]
ENV_ID = "AUVObstacle-v0"


def _wall_filter(method: str = "rcbf", render_mode: str | None = "rgb_array") -> SafetyFilter:
    env = gym.make(ENV_ID, scenario=WALL, render_mode=render_mode, max_episode_steps=100)
    return SafetyFilter(env, method=method)


def test_filter_overlay_shows_an_intervention() -> None:
    env = FilterOverlay(_wall_filter())
    env.reset(seed=0)
    calm = env.render()  # before any step: the filter's map over the env's frame
    assert_picture(calm)
    assert np.array_equal(env.env.render(), env.env.env.render())  # the filter draws nothing
    assert not np.array_equal(calm, env.env.render())  # the map and shell are drawn
    assert red_pixels(calm) == 0
    intervened = None
    for _ in range(60):
        _, _, _, _, info = env.step(FULL_AHEAD)
        if info["filter"]["intervened"]:
            intervened = env.render()
            break
    assert intervened is not None, "the filter never stepped in"
    assert_picture(intervened)
    plain = env.env.render()  # the same state without the overlay
    assert (intervened != plain).any(axis=2).sum() > 500
    assert (
        red_pixels(intervened) > 100 and red_pixels(plain) == 0
    )  # the marker and the "INTERVENED" line
    env.close()


def test_filter_overlay_keeps_the_latest_report_and_is_remade_from_its_spec() -> None:
    env = FilterOverlay(_wall_filter())
    env.reset(seed=0)
    assert env.report is None and env.safety_filter is env.env
    _, _, _, _, info = env.step(FULL_AHEAD)
    assert env.report is info["filter"]
    env.reset(seed=1)
    assert env.report is None  # a new episode: the map only until its first step
    assert env.spec.additional_wrappers[-1].name == "FilterOverlay"
    remade = gym.make(env.spec)
    assert isinstance(remade, FilterOverlay) and isinstance(remade.env, SafetyFilter)
    remade.close()
    env.close()


def test_filter_overlay_needs_a_filter_and_passes_other_modes_through() -> None:
    for env in (gym.make(ENV_ID), gym.make("CartPole-v1")):
        with pytest.raises(TypeError, match="no SafetyFilter"):
            FilterOverlay(env)
    # with wrappers between: the filter below is found
    filtered = _wall_filter()
    assert find_safety_filter(gym.wrappers.ClipAction(filtered)) is filtered
    assert find_safety_filter(gym.make(ENV_ID)) is None
    env = FilterOverlay(_wall_filter(render_mode=None))
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None  # what the env gives, untouched


def test_overlay_draws_the_filters_map_not_the_truth() -> None:
    from auv_gym.env import MapError

    frames = {}
    for name, error in (("exact", None), ("shifted", MapError(0.0, 0.3))):
        env = FilterOverlay(
            SafetyFilter(gym.make(ENV_ID, render_mode="rgb_array", map_error=error))
        )
        env.reset(seed=0)
        frames[name] = (env.env.render(), env.render())
    (plain_a, over_a), (plain_b, over_b) = frames["exact"], frames["shifted"]
    assert np.array_equal(plain_a, plain_b)  # the env draws the true spheres either way
    assert (over_a != over_b).any(axis=2).sum() > 500  # the filter's map moved


def test_the_overlay_draws_the_robust_shell_of_the_slots() -> None:
    """The dotted shell is safety.slots.robust_radius of the filter's e_h: the surface the
    slot selection measures clearance to."""
    np.testing.assert_allclose(robust_radius(np.array([1.0, 0.5]), np.array([0.21, 0.0])),
                               [1.1, 0.5])  # fmt: skip
    assert robust_radius(np.array([0.5]), np.array([-0.1]))[0] == 0.5  # no shell inside
    env = FilterOverlay(_wall_filter())
    env.reset(seed=0)
    _, _, _, _, info = env.step(FULL_AHEAD)
    view = filter_view(env.safety_filter, info["filter"])
    assert view.robust and view.e_h is not None
    overlay = SafetyOverlay()
    overlay.draw(env.env.render(), env.unwrapped, view)
    x, y = overlay._outlines[("top", "shell")].get_data()
    center = np.asarray(WALL["obstacles"][0]["center"])
    drawn = np.hypot(np.asarray(x) - center[0], np.asarray(y) - center[1])
    want = robust_radius(view.map_radii, view.e_h)[0]
    assert want > view.map_radii[0]
    np.testing.assert_allclose(drawn[np.isfinite(drawn)], want, rtol=1e-9)


def test_a_rendered_filtered_env_pickles_and_copies() -> None:
    """Workers get envs by pickling; a rendered env's figures and buffers do not travel."""
    import copy
    import pickle

    env = FilterOverlay(_wall_filter())
    env.reset(seed=0)
    env.step(FULL_AHEAD)
    frame = env.render()
    assert np.array_equal(pickle.loads(pickle.dumps(env)).render(), frame)
    assert np.array_equal(copy.deepcopy(env).render(), frame)


def test_record_video_wraps_the_filter_and_writes_a_playable_file(tmp_path: Path) -> None:
    pytest.importorskip("moviepy")
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(
        FilterOverlay(_wall_filter()),
        str(tmp_path / "videos"),
        episode_trigger=lambda _: True,
        disable_logger=True,
    )
    env.reset(seed=0)
    for _ in range(12):
        _, _, _, _, info = env.step(FULL_AHEAD)
    assert info["filter"]["intervened"]  # from step 5 on, pressing ahead into the sphere
    with_overlay, plain = env.env.render(), env.env.env.render()  # what step 12 recorded
    env.close()
    (video,) = (tmp_path / "videos").glob("*.mp4")
    frames = list(imageio.get_reader(video).iter_data())  # (its len() is inf)
    assert len(frames) == 13  # the reset and 12 steps
    last = frames[-1].astype(int)
    assert last.shape == (H, W, 3) and last.std() > 20  # a picture, not a flat colour
    # the file holds the filter's frames (lossy: compared where the overlay drew)
    drawn = (with_overlay != plain).any(axis=2)
    assert drawn.sum() > 500
    err_overlay = np.abs(last - with_overlay)[drawn].mean()
    err_plain = np.abs(last - plain)[drawn].mean()
    assert err_overlay < 0.5 * err_plain, (err_overlay, err_plain)


def test_the_video_recorder_draws_what_filter_overlay_draws(tmp_path: Path) -> None:
    from agents.video.recorder import VideoRecorder, VideoSpec

    env = FilterOverlay(_wall_filter())
    rec = VideoRecorder(env, VideoSpec(str(tmp_path / "v.mp4"), frame_skip=1))
    _, info = rec.reset(seed=0)
    assert np.array_equal(rec.frame(info), env.render())
    for _ in range(6):
        _, _, _, _, info = rec.step(FULL_AHEAD)
    assert info["filter"]["intervened"]
    assert np.array_equal(rec.frame(info), env.render())
    rec.close()
