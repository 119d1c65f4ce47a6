"""Frames per second of ``render_mode="rgb_array"``: the old renderer against the new ones.

Replays one recorded episode of the default scenario (the go-to-goal policy, seed 0) and
times only the drawing of each frame, for:

* ``before``: the renderer as it was before the fast one (3-D + top view, full redraw
  each frame), loaded from git history (commit ``--before``);
* ``3-D view``: :class:`auv_gym.render.Renderer3D`, the full 3-D view kept as an option;
* ``default``: :class:`auv_gym.render.Renderer` (top, side, close-up; blitting);
* ``default + filter overlay``: the frame :meth:`safety.SafetyFilter.render` returns,
  the overlay of :mod:`safety.overlay` composited on the default frame;

then films a whole 120 s episode (2400 steps) of the filter with the video recorder's
default frame skip, and reports its wall time against the same episode without a video,
and ``render_mode="human"``'s achieved frame rate against the env's ``render_fps`` (in a
real window when there is a display, e.g. under ``xvfb-run``). Medians of ``--repeats``
runs, all in one process.

    python benchmarks/bench_render.py [--frames 200] [--repeats 5] [--skip-episode]
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym

import auv_gym  # noqa: F401  (registers AUVObstacle-v0)
from agents.scripted import GoToGoalPolicy

ROOT = Path(__file__).resolve().parents[1]
BEFORE = "3d3f4f6"
"""The last commit with the old renderer."""


def _old_renderer(commit: str):
    """The module auv_gym/render.py at ``commit`` (None when git or the commit is missing)."""
    try:
        source = subprocess.run(
            ["git", "-C", str(ROOT), "show", f"{commit}:auv_gym/render.py"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    path = Path(tempfile.mkdtemp()) / "render_before.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("render_before", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _episode(n: int):
    """(scenario, snapshots) of ``n`` steps: what each frame is drawn from."""
    env = gym.make("AUVObstacle-v0")
    obs, info = env.reset(seed=0)
    policy = GoToGoalPolicy(env)
    base = env.unwrapped
    snaps = []
    for _ in range(n):
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        snaps.append(
            dict(
                path=base.path,
                state=base.state,
                t=base.t,
                disturbance=info["disturbance"],
                collisions=list(info["collisions"]),
            )
        )
        if terminated or truncated:
            break
    return base.scenario, snaps


def frames_per_second(renderer, scenario, snaps, repeats: int) -> float:
    """Median over ``repeats`` of frames / second drawing every snapshot once."""
    renderer.draw(scenario=scenario, **snaps[0])  # the figure is built outside the timing
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for s in snaps:
            renderer.draw(scenario=scenario, **s)
        rates.append(len(snaps) / (time.perf_counter() - start))
    return statistics.median(rates)


def overlay_fps(n: int, repeats: int) -> float:
    """Frames / second of SafetyFilter.render() (env frame + overlay), stepping excluded."""
    from safety.filter import SafetyFilter

    env = SafetyFilter(gym.make("AUVObstacle-v0", render_mode="rgb_array"), method="rcbf")
    obs, _ = env.reset(seed=0)
    policy = GoToGoalPolicy(env)
    for _ in range(60):  # into the approach of O2, where the filter acts
        obs, *_ = env.step(policy.predict(obs)[0])
    env.render()
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(n):
            env.render()
        rates.append(n / (time.perf_counter() - start))
    env.close()
    return statistics.median(rates)


def film_episode(frame_skip: int | None) -> tuple[float, int]:
    """Wall seconds of a 120 s filtered go-to-goal episode, filmed or not; frames written."""
    from agents.video import DEFAULT_FRAME_SKIP, VideoRecorder
    from safety.filter import SafetyFilter

    mode = "rgb_array" if frame_skip is not None else None
    env = gym.make(
        "AUVObstacle-v0", render_mode=mode, terminate_on_goal=False, max_episode_steps=2400
    )
    env = SafetyFilter(env, method="rcbf")
    recorder = None
    with tempfile.TemporaryDirectory() as tmp:
        if frame_skip is not None:
            env = recorder = VideoRecorder(
                env, Path(tmp) / "episode.mp4", frame_skip=frame_skip or DEFAULT_FRAME_SKIP
            )
        policy = GoToGoalPolicy(env)
        start = time.perf_counter()
        obs, _ = env.reset(seed=0)
        steps = 0
        while True:
            obs, _, terminated, truncated, _ = env.step(policy.predict(obs)[0])
            steps += 1
            if terminated or truncated:
                break
        env.close()
        wall = time.perf_counter() - start
    assert steps == 2400, steps
    return wall, (recorder.frames_written if recorder else 0)


def human_fps(n: int) -> tuple[float, bool]:
    """Achieved frames / second of render_mode="human" stepping a scripted policy."""
    env = gym.make("AUVObstacle-v0", render_mode="human")
    obs, _ = env.reset(seed=0)
    policy = GoToGoalPolicy(env)
    for _ in range(5):
        obs, *_ = env.step(policy.predict(obs)[0])
    start = time.perf_counter()
    for _ in range(n):
        obs, *_ = env.step(policy.predict(obs)[0])
    rate = n / (time.perf_counter() - start)
    window = env.unwrapped._renderer.window_open
    env.close()
    return rate, window


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200, help="frames per timed run")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--before", default=BEFORE, help="commit of the old renderer")
    parser.add_argument("--skip-episode", action="store_true", help="skip the 120 s filming")
    parser.add_argument("--skip-human", action="store_true")
    args = parser.parse_args()

    from auv_gym.render import Renderer, Renderer3D

    scenario, snaps = _episode(args.frames)
    print(f"default scenario, {len(snaps)} frames per run, median of {args.repeats} runs")
    print(f"{'renderer':<28} {'frames/s':>9} {'ms/frame':>9}")
    rows = {}
    old = _old_renderer(args.before)
    if old is not None:
        rows["before (3-D + top)"] = frames_per_second(
            old.Renderer(), scenario, snaps, args.repeats
        )
    else:
        print(f"(no git history: commit {args.before} not found, 'before' left out)")
    rows["3-D view (Renderer3D)"] = frames_per_second(Renderer3D(), scenario, snaps, args.repeats)
    rows["default (Renderer)"] = frames_per_second(Renderer(), scenario, snaps, args.repeats)
    rows["default + filter overlay"] = overlay_fps(args.frames, args.repeats)
    for name, fps in rows.items():
        print(f"{name:<28} {fps:9.1f} {1e3 / fps:9.2f}")
    if "before (3-D + top)" in rows:
        ratio = rows["default (Renderer)"] / rows["before (3-D + top)"]
        print(f"default / before: {ratio:.1f}x")

    if not args.skip_episode:
        from agents.video import DEFAULT_FRAME_SKIP

        plain, _ = film_episode(None)
        filmed, frames = film_episode(DEFAULT_FRAME_SKIP)
        print(
            f"120 s filtered episode (2400 steps, rcbf, go-to-goal): {plain:.1f} s without video, "
            f"{filmed:.1f} s filmed with frame skip {DEFAULT_FRAME_SKIP} ({frames} frames, "
            f"{filmed - plain:+.1f} s for the video)"
        )

    if not args.skip_human:
        rate, window = human_fps(60)
        fps = gym.make("AUVObstacle-v0").metadata["render_fps"]
        where = "in a window" if window else "no display: drawn, not shown, not paced"
        display = os.environ.get("DISPLAY", "none")
        print(
            f'render_mode="human": {rate:.1f} frames/s ({where}, DISPLAY={display}), '
            f"render_fps = {fps}"
        )


if __name__ == "__main__":
    sys.exit(main())
