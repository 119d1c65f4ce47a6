"""One MP4 per episode: :class:`VideoRecorder`, the :class:`VideoSpec` that configures it, and
the glue of ``auv-safe paper --video`` / ``compare --video`` (:func:`add_video_arguments`,
:func:`run_name`).

:class:`VideoRecorder` wraps an ``AUVObstacle-v0`` env (filtered or not) and films its
episodes with :class:`auv_gym.render.Renderer`, drawing the safety layer's overlay
(:mod:`agents.overlay`) from a :class:`~safety.filter.SafetyFilter`'s ``info["filter"]``
or from the MPC planner's latest step. Unlike Gymnasium's ``RecordVideo``, which keeps
every frame in memory and encodes at the end, it draws only every ``frame_skip``-th step
and streams the frames to ffmpeg (imageio-ffmpeg) as it goes, so a 120 s episode
(2,400 steps) is 601 frames and no more than one of them is held at a time. It needs no
``render_mode``: the frames are drawn from the env's public state and ``info``, as
``env.render()`` draws them. The file is written as ``NAME.partial.mp4`` and renamed when
the episode ends, so a killed run never leaves a truncated file under the final name.
"""

from __future__ import annotations

import argparse
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.arguments import positive_int
from agents.episode import BatchOptions

DEFAULT_FRAME_SKIP = 4
"""Film every 4th step: 5 frames per simulated second, a 120 s episode in 601 frames."""


_X264_SPEED = ("-preset", "veryfast")
"""x264's encoding speed: flat drawings compress well even at a fast preset, and the
encoder shares the CPU with the simulation."""


def open_mp4(path: str | os.PathLike, fps: float):
    """An imageio writer of H.264 frames to ``path`` (the settings every video here shares)."""
    import imageio.v2 as imageio

    return imageio.get_writer(
        path,
        fps=fps,
        codec="libx264",
        quality=7,
        pixelformat="yuv420p",
        macro_block_size=16,
        ffmpeg_log_level="error",
        output_params=list(_X264_SPEED),
    )


def frame_count(steps: int, frame_skip: int) -> int:
    """Frames a :class:`VideoRecorder` writes for an episode of ``steps`` steps: the reset,
    every ``frame_skip``-th step, and the last step when it falls between."""
    return 1 + steps // frame_skip + (1 if steps % frame_skip else 0)


@dataclass(frozen=True)
class VideoSpec:
    """Where a run's video goes and how it is filmed (picklable, for worker processes)."""

    path: str | os.PathLike
    """The first episode's file (``.mp4``, or anything ffmpeg writes); later episodes go to
    ``NAME-1.mp4``, ``NAME-2.mp4``, ..."""
    frame_skip: int = DEFAULT_FRAME_SKIP
    """Film every ``frame_skip``-th step (and the reset and the last step)."""
    fps: float | None = None
    """Frames per second of the video; None: the env's ``render_fps`` (20), so that the video
    plays ``frame_skip`` times faster than real time."""
    overlay: bool = True
    """Draw the safety layer's overlay."""

    def __post_init__(self) -> None:
        if not (isinstance(self.frame_skip, int) and self.frame_skip >= 1):
            raise ValueError(f"frame_skip must be a positive integer, got {self.frame_skip!r}")
        if self.fps is not None and not (math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps must be positive, got {self.fps!r}")

    def wrap(self, env: gym.Env, policy: Any = None) -> VideoRecorder:
        return VideoRecorder(env, self, policy=policy)

    @classmethod
    def of_batch(cls, batch: BatchOptions, name: str) -> VideoSpec | None:
        """The video of the run filmed as ``name`` in ``batch.video`` (None: no videos)."""
        if not batch.video:
            return None
        return cls(str(Path(batch.video) / name), batch.video_frame_skip)


class VideoRecorder(gym.Wrapper):
    """Film every episode of an ``AUVObstacle-v0`` env to a video file.

    Args:
        env: the env (any wrappers, any ``render_mode``).
        video: a :class:`VideoSpec`, or just the file (every other setting its default).
        policy: the agent stepping the env, when it is the MPC planner
            (:class:`~agents.mpc_policy.MPCPolicy`): its estimates and plan are drawn like
            the filter's. A filter in the wrapper stack is found by itself.

    Example::

        env = VideoRecorder(SafetyFilter(gym.make("AUVObstacle-v0")), VideoSpec("run.mp4"))

    ``frames_written`` counts the frames of the current (or last) file, ``files`` lists
    the files finished.
    """

    def __init__(
        self, env: gym.Env, video: VideoSpec | str | os.PathLike, policy: Any = None
    ) -> None:
        super().__init__(env)
        from auv_gym.env import unwrap_auv

        unwrap_auv(env, "VideoRecorder")
        self.video = video if isinstance(video, VideoSpec) else VideoSpec(video)
        """Where the episodes go and how they are filmed."""
        self.fps = float(self.video.fps or env.metadata.get("render_fps", 20))
        """The videos' frames per second."""
        self.policy = policy
        self.frames_written = 0
        self.files: list[Path] = []
        self._episode = 0
        self._steps = 0
        self._writer = None
        self._partial: Path | None = None
        self._final: Path | None = None
        self._renderer = None
        self._overlay = None
        from agents.overlay import find_safety_filter

        self._filter = find_safety_filter(env)

    # -- frames ---------------------------------------------------------------------------
    def _view(self, info: dict[str, Any]):
        from agents.overlay import filter_view, planner_view

        if self._filter is not None:
            return filter_view(self._filter, info.get("filter"))
        return planner_view(self.env.unwrapped, self.policy)

    def frame(self, info: dict[str, Any]) -> np.ndarray:
        """The frame of the env's present state (``info``: the latest reset's or step's)."""
        from auv_gym.render import Renderer

        base = self.env.unwrapped
        if self._renderer is None:
            self._renderer = Renderer()
        frame = self._renderer.draw(base.snapshot())
        view = self._view(info) if self.video.overlay else None
        if view is None:
            return frame
        if self._overlay is None:
            from agents.overlay import SafetyOverlay

            self._overlay = SafetyOverlay()
        return self._overlay.draw(frame, base, view)

    # -- files ----------------------------------------------------------------------------
    def _open(self) -> None:
        self._finish()
        path = Path(self.video.path)
        stem = path.stem if self._episode == 0 else f"{path.stem}-{self._episode}"
        self._final = path.with_name(stem + path.suffix)
        self._partial = path.with_name(stem + ".partial" + path.suffix)
        self._final.parent.mkdir(parents=True, exist_ok=True)
        self._writer = open_mp4(self._partial, self.fps)
        self.frames_written = 0
        self._episode += 1

    def _write(self, info: dict[str, Any]) -> None:
        self._writer.append_data(self.frame(info))
        self.frames_written += 1

    def _finish(self) -> None:
        if self._writer is None:
            return
        self._writer.close()
        self._writer = None
        os.replace(self._partial, self._final)
        self.files.append(self._final)

    # -- the wrapper ----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._open()
        self._steps = 0
        self._write(info)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self._writer is not None:
            self._steps += 1
            done = terminated or truncated
            if self._steps % self.video.frame_skip == 0 or done:
                self._write(info)
            if done:
                self._finish()
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        self._finish()
        if self._renderer is not None:
            self._renderer.close()
        super().close()


def add_video_arguments(parser: argparse.ArgumentParser) -> None:
    """``--video`` and ``--video-frame-skip``, for ``auv-safe paper`` and ``compare``."""
    parser.add_argument(
        "--video",
        action="store_true",
        help="film every run to OUT/videos/NAME_seedS.mp4 (and a grid per seed)",
    )
    parser.add_argument(
        "--video-frame-skip",
        type=positive_int,
        default=DEFAULT_FRAME_SKIP,
        metavar="K",
        help="film every K-th step; the video plays K times faster than real time "
        "(default %(default)s: a 120 s run is 601 frames, 30 s of video)",
    )


def run_name(*parts: Any) -> str:
    """A file name from a run's agent/method and seed, e.g. ``dcbf-0.05_seed0``."""
    text = "_".join(str(p) for p in parts)
    return "".join(c if c.isalnum() or c in "-_." else "-" for c in text)
