"""Frames per second of ``render_mode="rgb_array"``: the old renderer against the new ones.

Replays one recorded episode of the default scenario (the go-to-goal policy, seed 0) and
times only the drawing of each frame, for:

* ``before``: the renderer as it was before the fast one (3-D + top view, full redraw
  each frame), loaded from git history (commit ``--before``; left out without the history);
* ``default``: :class:`auv_gym.render.Renderer` (top, side, close-up; blitting);
* ``default + filter overlay``: the frame :class:`agents.overlay.FilterOverlay` renders
  over a filtered env, its overlay composited on the default frame;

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
import resource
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
    """The module auv_gym/render.py at ``commit``, a single file then (None when git or the
    commit is missing)."""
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


def _rates(draw, n: int, repeats: int) -> tuple[float, float]:
    """Median over ``repeats`` of frames / second of ``n`` calls to ``draw``: by the wall
    clock and by this process's CPU time (what a busy shared machine does not distort)."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        draw()
        wall.append(n / (time.perf_counter() - t0))
        cpu.append(n / max(time.process_time() - c0, 1e-9))
    return statistics.median(wall), statistics.median(cpu)


def frames_per_second(draw_one, snaps, repeats: int) -> tuple[float, float]:
    """Frames / second (wall, CPU) of ``draw_one(snapshot)`` over every snapshot once."""
    draw_one(snaps[0])  # the figure is built outside the timing

    def draw() -> None:
        for s in snaps:
            draw_one(s)

    return _rates(draw, len(snaps), repeats)


def _drawer(renderer, scenario, keywords: bool = False):
    """``renderer.draw`` of one snapshot: a :class:`Snapshot`, or the old renderer's keyword
    arguments (``keywords``)."""
    from auv_gym.render import Snapshot

    if keywords:
        return lambda s: renderer.draw(scenario=scenario, **s)
    return lambda s: renderer.draw(Snapshot(scenario=scenario, **s))


def overlay_fps(n: int, repeats: int) -> tuple[float, float]:
    """Frames / second of FilterOverlay(SafetyFilter(env)).render() (env frame + overlay),
    stepping excluded."""
    from agents.overlay import FilterOverlay
    from safety.filter import SafetyFilter

    env = SafetyFilter(gym.make("AUVObstacle-v0", render_mode="rgb_array"), method="rcbf")
    env = FilterOverlay(env)
    obs, _ = env.reset(seed=0)
    policy = GoToGoalPolicy(env)
    for _ in range(60):  # into the approach of O2, where the filter acts
        obs, *_ = env.step(policy.predict(obs)[0])
    env.render()

    def draw() -> None:
        for _ in range(n):
            env.render()

    rates = _rates(draw, n, repeats)
    env.close()
    return rates


def film_episode(frame_skip: int | None) -> tuple[float, float, int]:
    """Wall and CPU seconds (this process and its ffmpeg) of a 120 s filtered go-to-goal
    episode, filmed or not; frames written."""
    from agents.video.recorder import DEFAULT_FRAME_SKIP, VideoRecorder, VideoSpec
    from safety.filter import SafetyFilter

    mode = "rgb_array" if frame_skip is not None else None
    env = gym.make(
        "AUVObstacle-v0", render_mode=mode, terminate_on_goal=False, max_episode_steps=2400
    )
    env = SafetyFilter(env, method="rcbf")
    recorder = None
    with tempfile.TemporaryDirectory() as tmp:
        if frame_skip is not None:
            video = VideoSpec(Path(tmp) / "episode.mp4", frame_skip or DEFAULT_FRAME_SKIP)
            env = recorder = VideoRecorder(env, video)
        policy = GoToGoalPolicy(env)
        start, cpu = time.perf_counter(), _cpu()
        obs, _ = env.reset(seed=0)
        steps = 0
        while True:
            obs, _, terminated, truncated, _ = env.step(policy.predict(obs)[0])
            steps += 1
            if terminated or truncated:
                break
        env.close()  # waits for ffmpeg to finish the file
        wall, cpu = time.perf_counter() - start, _cpu() - cpu
    assert steps == 2400, steps
    return wall, cpu, (recorder.frames_written if recorder else 0)


def _cpu() -> float:
    """CPU seconds of this process and of its finished children (the ffmpeg encoders)."""
    me, kids = (
        resource.getrusage(resource.RUSAGE_SELF),
        resource.getrusage(resource.RUSAGE_CHILDREN),
    )
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def human_fps(n: int) -> tuple[float, bool]:
    """Achieved frames / second of render_mode="human" stepping a scripted policy, and
    the CPU time per frame of this process (the X server's is not counted)."""
    env = gym.make("AUVObstacle-v0", render_mode="human")
    obs, _ = env.reset(seed=0)
    policy = GoToGoalPolicy(env)
    for _ in range(5):
        obs, *_ = env.step(policy.predict(obs)[0])
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(n):
        obs, *_ = env.step(policy.predict(obs)[0])
    rate = n / (time.perf_counter() - start)
    cpu_ms = 1e3 * (time.process_time() - cpu) / n
    window = env.unwrapped._renderer.window_open
    env.close()
    return rate, cpu_ms, window


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200, help="frames per timed run")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--before", default=BEFORE, help="commit of the old renderer")
    parser.add_argument("--skip-episode", action="store_true", help="skip the 120 s filming")
    parser.add_argument("--skip-human", action="store_true")
    args = parser.parse_args()

    from auv_gym.render import Renderer

    scenario, snaps = _episode(args.frames)
    print(f"default scenario, {len(snaps)} frames per run, median of {args.repeats} runs")
    print(f"load average at the start: {os.getloadavg()[0]:.1f} ({os.cpu_count()} CPUs)")
    print(f"{'renderer':<28} {'frames/s':>9} {'ms/frame':>9} {'CPU frames/s':>13}")
    rows = {}
    old = _old_renderer(args.before)
    if old is not None:
        rows["before (3-D + top)"] = frames_per_second(
            _drawer(old.Renderer(), scenario, keywords=True), snaps, args.repeats
        )
    else:
        print(f"(no git history: commit {args.before} not found, 'before' left out)")
    rows["default (Renderer)"] = frames_per_second(
        _drawer(Renderer(), scenario), snaps, args.repeats
    )
    rows["default + filter overlay"] = overlay_fps(args.frames, args.repeats)
    for name, (fps, cpu) in rows.items():
        print(f"{name:<28} {fps:9.1f} {1e3 / fps:9.2f} {cpu:13.1f}")
    if "before (3-D + top)" in rows:
        wall = rows["default (Renderer)"][0] / rows["before (3-D + top)"][0]
        cpu = rows["default (Renderer)"][1] / rows["before (3-D + top)"][1]
        print(f"default / before: {wall:.1f}x (wall clock), {cpu:.1f}x (CPU time)")

    if not args.skip_episode:
        from agents.video.recorder import DEFAULT_FRAME_SKIP

        plain, plain_cpu, _ = film_episode(None)
        filmed, filmed_cpu, frames = film_episode(DEFAULT_FRAME_SKIP)
        print(
            f"120 s filtered episode (2400 steps, rcbf, go-to-goal), frame skip "
            f"{DEFAULT_FRAME_SKIP} ({frames} frames):\n"
            f"  without video {plain:5.1f} s wall, {plain_cpu:5.1f} s CPU\n"
            f"  filmed        {filmed:5.1f} s wall, {filmed_cpu:5.1f} s CPU (ffmpeg included)"
        )

    if not args.skip_human:
        rate, cpu_ms, window = human_fps(60)
        fps = gym.make("AUVObstacle-v0").metadata["render_fps"]
        where = "in a window" if window else "no display: drawn, not shown, not paced"
        display = os.environ.get("DISPLAY", "none")
        print(
            f'render_mode="human": {rate:.1f} frames/s ({where}, DISPLAY={display}), '
            f"{cpu_ms:.1f} ms CPU per frame; render_fps = {fps}"
        )
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    sys.exit(main())
