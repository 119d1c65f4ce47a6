"""Videos: the recorder's files and frames, the CLI's videos, grids, GIFs and stills."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import imageio.v2 as imageio
import numpy as np
import pytest
from frames import FULL_AHEAD, WALL, H, W, red_pixels

import auv_gym  # noqa: F401  (registers AUVObstacle-v0)
from agents.video.recorder import VideoRecorder, VideoSpec, frame_count, run_name
from safety.filter import SafetyFilter

ROOT = Path(__file__).resolve().parents[1]
ENV_ID = "AUVObstacle-v0"


@pytest.mark.parametrize("frame_skip", [1, 4, 7])
def test_video_recorder_frame_count_and_files(tmp_path: Path, frame_skip: int) -> None:
    env = gym.make(ENV_ID, max_episode_steps=30)  # no render_mode needed
    env = VideoRecorder(env, VideoSpec(tmp_path / "run.mp4", frame_skip=frame_skip))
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

    filtered = SafetyFilter(gym.make(ENV_ID, scenario=WALL, max_episode_steps=100))
    env = VideoRecorder(filtered, VideoSpec(tmp_path / "f.mp4", frame_skip=1))
    obs, info = env.reset(seed=0)
    for _ in range(60):
        obs, _, _, _, info = env.step(FULL_AHEAD)
        if info["filter"]["intervened"]:
            break
    assert info["filter"]["intervened"]
    assert red_pixels(env.frame(info)) > 100

    planner_env = gym.make(ENV_ID, max_episode_steps=100)
    policy = MPCPolicy(planner_env, "rcbf")
    rec = VideoSpec(tmp_path / "m.mp4", frame_skip=1).wrap(planner_env, policy)
    plain = VideoRecorder(planner_env, VideoSpec(tmp_path / "n.mp4", frame_skip=1, overlay=False))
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
        VideoSpec(tmp_path / "x.mp4", frame_skip=0)
    with pytest.raises(ValueError, match="fps"):
        VideoSpec(tmp_path / "x.mp4", fps=0.0)
    with pytest.raises(TypeError, match="VideoRecorder needs an AUVObstacle-v0 env"):
        VideoRecorder(gym.make("CartPole-v1"), tmp_path / "x.mp4")
    rec = VideoRecorder(gym.make(ENV_ID), tmp_path / "x.mp4")  # a path: the defaults
    assert rec.video == VideoSpec(tmp_path / "x.mp4") and rec.fps == 20.0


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
    """python -m agents.video.montage gif / stills: the videos one above the other, cropped,
    the frame of each simulated time (frame k filmed at k * frame_skip * 0.05 s)."""
    from PIL import Image

    top = _numbered_video(tmp_path / "a.mp4", 12, shade=40)
    bottom = _numbered_video(tmp_path / "b.mp4", 12, shade=200)
    run = [sys.executable, "-m", "agents.video.montage"]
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


def test_tile_videos_puts_runs_side_by_side(tmp_path: Path) -> None:
    from agents.video.montage import tile_videos

    a = _numbered_video(tmp_path / "a.mp4", 4, shade=40)
    b = _numbered_video(tmp_path / "b.mp4", 6, shade=200)  # longer: a holds its last frame
    grid = tile_videos([a, b, a], tmp_path / "grid.mp4", columns=2)
    frames = list(imageio.get_reader(grid).iter_data())
    assert len(frames) == 6 and frames[0].shape == (64, 96, 3)
    assert abs(float(frames[5][20, 5].mean()) - 40) < 8  # a's last frame, held
    assert abs(float(frames[5][20, 53].mean()) - 200) < 8
    assert frames[5][40:, 48:].min() > 240  # the empty cell stays white
    assert not list(tmp_path.glob("*.partial*"))


def test_the_readme_gif_goes_under_results_unless_asked(monkeypatch, tmp_path: Path) -> None:
    from agents.video import readme_gif

    calls = []
    monkeypatch.setattr(readme_gif, "sandwich", lambda *a, **k: calls.append((a, k)) or [])
    readme_gif.main([])
    readme_gif.main(["--out", str(tmp_path / "docs")])
    (default, _), (asked, _) = calls
    assert Path(default[0]).parts[0] == "results"
    assert asked[0] == str(tmp_path / "docs")
