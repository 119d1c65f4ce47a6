"""Frames, the filter's overlay and videos: pictures, alignment, labels, files read back."""

from __future__ import annotations

import itertools
import os
import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import imageio.v2 as imageio
import numpy as np
import pytest

import auv_gym  # noqa: F401  (registers AUVObstacle-v0)
from agents.video import VideoRecorder, frame_count
from auv_gym.render import (
    FRAME_DPI,
    FRAME_INCHES,
    VIEW_RECTS,
    OverlayLayer,
    Renderer,
    Snapshot,
    TextLayer,
    blend,
    frame_geometry,
    sphere_slice,
)
from auv_gym.scenario import make_scenario
from safety.filter import SafetyFilter

ENV_ID = "AUVObstacle-v0"
H, W = round(FRAME_INCHES[1] * FRAME_DPI), round(FRAME_INCHES[0] * FRAME_DPI)
FULL_AHEAD = np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32)

# a sphere 1 m ahead of the start: full thrust ahead makes the filter step in within a second
WALL = {
    "name": "wall",
    "start": (0.0, 0.0, 0.0, 0.0),
    "goal": (4.0, 0.0, 0.0),
    "obstacles": [{"center": (1.5, 0.0, 0.0), "radius": 0.5}],
    "duration": 5.0,
}


def _is_picture(frame: np.ndarray) -> None:
    assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8
    assert frame.shape == (H, W, 3)
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 50
    assert (frame < 200).any(axis=2).mean() > 0.02  # ink, not a blank page
    assert (frame > 250).all(axis=2).mean() > 0.2  # and not a black one


def _red(frame: np.ndarray) -> int:
    """Pixels of the overlay's pure red (the intervention marker and text)."""
    r, g, b = (frame[..., i].astype(int) for i in range(3))
    return int(((r > 220) & (g < 50) & (b < 50)).sum())


def test_rgb_array_frames_are_pictures_and_follow_the_vehicle() -> None:
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    _is_picture(first)
    for _ in range(40):
        env.step(FULL_AHEAD)
    later = env.render()
    _is_picture(later)
    assert (first != later).any(axis=2).mean() > 0.01  # the path, the close-up, the time
    assert np.array_equal(later, env.render())  # same state, same frame
    env.close()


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


def _red_mask(frame: np.ndarray) -> np.ndarray:
    r, g, b = (frame[..., i].astype(int) for i in range(3))
    return (r > 220) & (g < 50) & (b < 50)


def test_text_stays_inside_its_axes() -> None:
    renderer = Renderer()
    layer = TextLayer(renderer.fig, renderer.axes)
    layer.add("panel", xy=(0.9, 0.5), text="a long line that runs off the panel", color="red")
    frame = np.full((H, W, 3), 255, np.uint8)
    layer.paint(frame)
    rows, cols = np.nonzero(_red_mask(frame) | (frame < 250).any(axis=2))
    box = renderer.axes["panel"].bbox
    assert len(cols) > 20
    assert cols.max() <= box.x1 and cols.min() >= box.x0
    assert (H - rows).max() <= box.y1 + 1 and (H - rows).min() >= box.y0 - 1


def _wall_filter(method: str = "rcbf") -> SafetyFilter:
    env = gym.make(ENV_ID, scenario=WALL, render_mode="rgb_array", max_episode_steps=100)
    return SafetyFilter(env, method=method)


def test_filter_overlay_shows_an_intervention() -> None:
    env = _wall_filter()
    env.reset(seed=0)
    calm = env.render()  # before any step: the filter's map over the env's frame
    _is_picture(calm)
    assert not np.array_equal(calm, env.env.render())  # the map and shell are drawn
    assert _red(calm) == 0
    intervened = None
    for _ in range(60):
        _, _, _, _, info = env.step(FULL_AHEAD)
        if info["filter"]["intervened"]:
            intervened = env.render()
            break
    assert intervened is not None, "the filter never stepped in"
    _is_picture(intervened)
    plain = env.env.render()  # the same state without the overlay
    assert (intervened != plain).any(axis=2).sum() > 500
    assert _red(intervened) > 100 and _red(plain) == 0  # the marker and the "INTERVENED" line
    env.close()


def test_overlay_draws_the_filters_map_not_the_truth() -> None:
    from auv_gym.env import MapError

    frames = {}
    for name, error in (("exact", None), ("shifted", MapError(0.0, 0.3))):
        env = SafetyFilter(gym.make(ENV_ID, render_mode="rgb_array", map_error=error))
        env.reset(seed=0)
        frames[name] = (env.env.render(), env.render())
    (plain_a, over_a), (plain_b, over_b) = frames["exact"], frames["shifted"]
    assert np.array_equal(plain_a, plain_b)  # the env draws the true spheres either way
    assert (over_a != over_b).any(axis=2).sum() > 500  # the filter's map moved


def test_a_rendered_filtered_env_pickles_and_copies() -> None:
    """Workers get envs by pickling; a rendered env's figures and buffers do not travel."""
    import copy
    import pickle

    env = _wall_filter()
    env.reset(seed=0)
    env.step(FULL_AHEAD)
    frame = env.render()
    assert np.array_equal(pickle.loads(pickle.dumps(env)).render(), frame)
    assert np.array_equal(copy.deepcopy(env).render(), frame)


def test_record_video_wraps_the_filter_and_writes_a_playable_file(tmp_path: Path) -> None:
    pytest.importorskip("moviepy")
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(
        _wall_filter(),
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


@pytest.mark.parametrize("frame_skip", [1, 4, 7])
def test_video_recorder_frame_count_and_files(tmp_path: Path, frame_skip: int) -> None:
    env = gym.make(ENV_ID, max_episode_steps=30)  # no render_mode needed
    env = VideoRecorder(env, tmp_path / "run.mp4", frame_skip=frame_skip)
    for _ in range(2):
        env.reset(seed=0)
        done = False
        while not done:
            _, _, terminated, truncated, _ = env.step(FULL_AHEAD)
            done = terminated or truncated
        assert env.frames_written == frame_count(30, frame_skip)
    env.close()
    assert [p.name for p in env.files] == ["run.mp4", "run-1.mp4"]
    assert not list(tmp_path.glob("*.partial*"))
    reader = imageio.get_reader(tmp_path / "run.mp4")
    assert reader.count_frames() == frame_count(30, frame_skip)
    assert reader.get_meta_data()["fps"] == 20.0


def test_frame_count_of_a_120_s_episode() -> None:
    assert frame_count(2400, 4) == 601  # 30 s of video at 20 frames/s
    assert frame_count(2400, 1) == 2401
    assert frame_count(10, 4) == 4  # reset, steps 4 and 8, and the last


def test_video_recorder_draws_the_filter_and_the_planner(tmp_path: Path) -> None:
    from agents.mpc_policy import MPCPolicy

    env = VideoRecorder(_wall_filter(), tmp_path / "f.mp4", frame_skip=1)
    obs, info = env.reset(seed=0)
    for _ in range(60):
        obs, _, _, _, info = env.step(FULL_AHEAD)
        if info["filter"]["intervened"]:
            break
    assert info["filter"]["intervened"]
    assert _red(env.frame(info)) > 100

    planner_env = gym.make(ENV_ID, max_episode_steps=100)
    policy = MPCPolicy(planner_env, "rcbf")
    rec = VideoRecorder(planner_env, tmp_path / "m.mp4", frame_skip=1, policy=policy)
    plain = VideoRecorder(planner_env, tmp_path / "n.mp4", frame_skip=1, overlay=False)
    obs, info = rec.reset(seed=0)
    policy.reset(info)
    for _ in range(5):
        action, _ = policy.predict(obs, info=info)
        obs, _, _, _, info = rec.step(action)
    with_plan, without = rec.frame(info), plain.frame(info)
    assert (with_plan != without).any(axis=2).sum() > 300  # estimates, plan, forces drawn
    rec.close()


def test_video_recorder_refuses_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="frame_skip"):
        VideoRecorder(gym.make(ENV_ID), tmp_path / "x.mp4", frame_skip=0)
    with pytest.raises(TypeError, match="AUVObstacle-v0"):
        VideoRecorder(gym.make("CartPole-v1"), tmp_path / "x.mp4")


def test_auv_safe_paper_video_writes_playable_files(tmp_path: Path) -> None:
    """The installed console script, default flags but a short run and --video."""
    exe = shutil.which("auv-safe")
    if exe is None:
        pytest.skip("the auv-safe console script is not installed")
    out = tmp_path / "paper"
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run(
        [exe, "paper", "--duration", "0.5", "--video", "--out", str(out), "--no-progress"],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    from agents.paper import DEFAULT_METHODS
    from agents.video import run_name

    for method in DEFAULT_METHODS:
        reader = imageio.get_reader(out / "videos" / (run_name(method, "seed0") + ".mp4"))
        assert reader.count_frames() == frame_count(10, 4)
    grid = imageio.get_reader(out / "videos" / "seed0_grid.mp4")
    assert grid.get_meta_data()["size"] == (2 * W, 3 * H)  # five runs, two columns
    assert not list((out / "videos").glob("*.partial*"))


def _numbered_video(path: Path, n: int, shade: int) -> Path:
    """``n`` frames of 32 x 48 px whose first pixel row carries the frame number."""
    with imageio.get_writer(path, fps=20, macro_block_size=1) as writer:
        for k in range(n):
            frame = np.full((32, 48, 3), shade, dtype=np.uint8)
            frame[:8] = 10 * k
            writer.append_data(frame)
    return path


def test_gif_and_stills_stack_the_videos_at_the_asked_simulated_times(tmp_path: Path) -> None:
    """python -m agents.video gif / stills: the videos one above the other, cropped, the frame
    of each simulated time (frame k filmed at k * frame_skip * 0.05 s)."""
    from PIL import Image

    top = _numbered_video(tmp_path / "a.mp4", 12, shade=40)
    bottom = _numbered_video(tmp_path / "b.mp4", 12, shade=200)
    run = [sys.executable, "-m", "agents.video"]
    common = ["--crop", "0,0,40,30", "--frame-skip", "2"]  # a frame every 0.1 s
    gif = tmp_path / "out.gif"
    subprocess.run(
        [*run, "gif", str(top), str(bottom), "--out", str(gif), "--start", "0.2",
         "--stop", "0.8", "--step", "0.3", *common],
        check=True, capture_output=True, timeout=120,
    )  # fmt: skip
    with Image.open(gif) as image:
        assert image.n_frames == 3 and image.size == (40, 60)  # 0.2, 0.5, 0.8 s
        image.seek(1)
        rgb = np.asarray(image.convert("RGB"), dtype=float)
    assert abs(rgb[2, 5].mean() - 50) < 8  # frame 5 (0.5 s): row 0-7 reads 10 * 5
    assert abs(rgb[20, 5].mean() - 40) < 8 and abs(rgb[50, 5].mean() - 200) < 8
    subprocess.run(
        [*run, "stills", str(top), str(bottom), "--out", str(tmp_path / "st"), "--at", "0.3,1.0",
         *common],
        check=True, capture_output=True, timeout=120,
    )  # fmt: skip
    stills = sorted((tmp_path / "st").glob("*.png"))
    assert [p.name for p in stills] == ["still_t000.3s.png", "still_t001.0s.png"]
    last = imageio.imread(stills[1])
    assert last.shape == (60, 40, 3) and abs(float(last[2, 5].mean()) - 100) < 8
    past = subprocess.run(  # frame 20 (2.0 s) is past the end
        [*run, "stills", str(top), "--out", str(tmp_path / "x"), "--at", "2.0", *common],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert past.returncode != 0 and "has no frame 20" in past.stderr


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))
