"""Videos of episodes: one MP4 per run, a grid of runs, a short GIF.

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

:func:`tile_videos` puts several videos side by side (one seed, several methods);
:func:`make_gif` cuts a short GIF out of a video. ``auv-safe paper --video`` and
``auv-safe compare --video`` use them (:class:`VideoSpec`); ``python -m agents.video``
makes the README's GIF and stills.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.episode import BatchOptions

DEFAULT_FRAME_SKIP = 4
"""Film every 4th step: 5 frames per simulated second, a 120 s episode in 601 frames."""


_X264_SPEED = ("-preset", "veryfast")
"""x264's encoding speed: flat drawings compress well even at a fast preset, and the
encoder shares the CPU with the simulation."""


def frame_count(steps: int, frame_skip: int) -> int:
    """Frames a :class:`VideoRecorder` writes for an episode of ``steps`` steps: the reset,
    every ``frame_skip``-th step, and the last step when it falls between."""
    return 1 + steps // frame_skip + (1 if steps % frame_skip else 0)


def _find_filter(env: gym.Env):
    """The :class:`~safety.filter.SafetyFilter` in a wrapper stack, or None."""
    from safety.filter import SafetyFilter

    while isinstance(env, gym.Wrapper):
        if isinstance(env, SafetyFilter):
            return env
        env = env.env
    return None


class VideoRecorder(gym.Wrapper):
    """Film every episode of an ``AUVObstacle-v0`` env to a video file.

    Args:
        env: the env (any wrappers, any ``render_mode``).
        path: the first episode's file (``.mp4``, or anything ffmpeg writes); later
            episodes go to ``NAME-1.mp4``, ``NAME-2.mp4``, ...
        frame_skip: film every ``frame_skip``-th step (and the reset and the last step).
        fps: frames per second of the video; by default the env's ``render_fps`` (20), so
            the video plays ``frame_skip`` times faster than real time.
        policy: the agent stepping the env, when it is the MPC planner
            (:class:`~agents.mpc_policy.MPCPolicy`): its estimates and plan are drawn like
            the filter's. A filter in the wrapper stack is found by itself.
        overlay: draw the safety layer's overlay (default True).

    ``frames_written`` counts the frames of the current (or last) file, ``files`` lists
    the files finished.
    """

    def __init__(
        self,
        env: gym.Env,
        path: str | os.PathLike,
        frame_skip: int = DEFAULT_FRAME_SKIP,
        fps: float | None = None,
        policy: Any = None,
        overlay: bool = True,
    ) -> None:
        super().__init__(env)
        if not (isinstance(frame_skip, int) and frame_skip >= 1):
            raise ValueError(f"frame_skip must be a positive integer, got {frame_skip!r}")
        from auv_gym.env import AUVObstacleEnv

        if not isinstance(env.unwrapped, AUVObstacleEnv):
            raise TypeError(
                f"VideoRecorder films AUVObstacle-v0 envs, got {type(env.unwrapped).__name__}"
            )
        self.path = Path(path)
        self.frame_skip = frame_skip
        self.fps = float(fps or env.metadata.get("render_fps", 20))
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps must be positive, got {fps!r}")
        self.policy = policy
        self.draw_overlay = overlay
        self.frames_written = 0
        self.files: list[Path] = []
        self._episode = 0
        self._steps = 0
        self._writer = None
        self._partial: Path | None = None
        self._final: Path | None = None
        self._renderer = None
        self._overlay = None
        self._filter = _find_filter(env)

    # -- frames ---------------------------------------------------------------------------
    def _view(self, info: dict[str, Any]):
        from agents.overlay import SafetyView

        base = self.env.unwrapped
        centers, radii = base.safety_map()
        if self._filter is not None:
            return SafetyView.from_filter(
                info.get("filter"),
                base.bounds.tau_max_array,
                centers,
                radii,
                method=self._filter.method.label,
            )
        method = getattr(self.policy, "method", None)
        if method is None:
            return None
        step = getattr(self.policy, "last_step", None)
        if step is None:
            from safety.cbf import CBFSpec

            spec = CBFSpec.parse(method)
            return SafetyView(f"{spec.label} MPC", spec.robust, centers, radii)
        return SafetyView.from_step(step, method, centers, radii)

    def frame(self, info: dict[str, Any]) -> np.ndarray:
        """The frame of the env's present state (``info``: the latest reset's or step's)."""
        from auv_gym.render import Renderer

        base = self.env.unwrapped
        if self._renderer is None:
            self._renderer = Renderer()
        frame = self._renderer.draw(base.snapshot())
        view = self._view(info) if self.draw_overlay else None
        if view is None:
            return frame
        if self._overlay is None:
            from agents.overlay import SafetyOverlay

            self._overlay = SafetyOverlay()
        return self._overlay.draw(frame, base, view)

    # -- files ----------------------------------------------------------------------------
    def _open(self) -> None:
        import imageio.v2 as imageio

        self._finish()
        stem = self.path.stem if self._episode == 0 else f"{self.path.stem}-{self._episode}"
        self._final = self.path.with_name(stem + self.path.suffix)
        self._partial = self.path.with_name(stem + ".partial" + self.path.suffix)
        self._final.parent.mkdir(parents=True, exist_ok=True)
        self._writer = imageio.get_writer(
            self._partial,
            fps=self.fps,
            codec="libx264",
            quality=7,
            pixelformat="yuv420p",
            macro_block_size=16,
            ffmpeg_log_level="error",
            output_params=list(_X264_SPEED),
        )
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
            if self._steps % self.frame_skip == 0 or done:
                self._write(info)
            if done:
                self._finish()
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        self._finish()
        if self._renderer is not None:
            self._renderer.close()
        super().close()


@dataclass(frozen=True)
class VideoSpec:
    """Where a run's video goes and how it is filmed (picklable, for worker processes)."""

    path: str
    frame_skip: int = DEFAULT_FRAME_SKIP

    def wrap(self, env: gym.Env, policy: Any) -> VideoRecorder:
        return VideoRecorder(env, self.path, frame_skip=self.frame_skip, policy=policy)

    @classmethod
    def of_batch(cls, batch: BatchOptions, name: str) -> VideoSpec | None:
        """The video of the run filmed as ``name`` in ``batch.video`` (None: no videos)."""
        if not batch.video:
            return None
        return cls(str(Path(batch.video) / name), batch.video_frame_skip)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def add_video_arguments(parser: argparse.ArgumentParser) -> None:
    """``--video`` and ``--video-frame-skip``, for ``auv-safe paper`` and ``compare``."""
    parser.add_argument(
        "--video",
        action="store_true",
        help="film every run to OUT/videos/NAME_seedS.mp4 (and a grid per seed)",
    )
    parser.add_argument(
        "--video-frame-skip",
        type=_positive_int,
        default=DEFAULT_FRAME_SKIP,
        metavar="K",
        help="film every K-th step; the video plays K times faster than real time "
        "(default %(default)s: a 120 s run is 601 frames, 30 s of video)",
    )


def run_name(*parts: Any) -> str:
    """A file name from a run's agent/method and seed, e.g. ``dcbf-0.05_seed0``."""
    text = "_".join(str(p) for p in parts)
    return "".join(c if c.isalnum() or c in "-_." else "-" for c in text)


# -------------------------------------------------------------------------------------------
# Several videos in one, and GIFs
# -------------------------------------------------------------------------------------------


def tile_videos(
    paths: Sequence[str | os.PathLike], out: str | os.PathLike, columns: int | None = None
) -> Path:
    """Put videos side by side, frame by frame (``columns`` per row; all of them by
    default), into ``out``. A shorter video holds its last frame; frames must share a size."""
    import imageio.v2 as imageio

    if not paths:
        raise ValueError("tile_videos needs at least one video")
    readers = [imageio.get_reader(p) for p in paths]
    fps = readers[0].get_meta_data()["fps"]
    columns = columns or len(readers)
    rows = math.ceil(len(readers) / columns)
    out = Path(out)
    partial = out.with_name(out.stem + ".partial" + out.suffix)
    writer = imageio.get_writer(
        partial, fps=fps, codec="libx264", quality=7, pixelformat="yuv420p",
        macro_block_size=16, ffmpeg_log_level="error", output_params=list(_X264_SPEED),
    )  # fmt: skip
    iters = [iter(r) for r in readers]
    last: list[np.ndarray | None] = [None] * len(readers)
    try:
        while True:
            alive = False
            for i, it in enumerate(iters):
                frame = next(it, None)
                if frame is not None:
                    last[i], alive = frame, True
            if not alive:
                break
            h, w = last[0].shape[:2]
            grid = np.full((rows * h, columns * w, 3), 255, dtype=np.uint8)
            for i, frame in enumerate(last):
                if frame is None:
                    continue
                if frame.shape[:2] != (h, w):
                    raise ValueError(f"{paths[i]}: frames of {frame.shape[:2]}, not {(h, w)}")
                r, c = divmod(i, columns)
                grid[r * h : (r + 1) * h, c * w : (c + 1) * w] = frame[..., :3]
            writer.append_data(grid)
    finally:
        writer.close()
        for r in readers:
            r.close()
    os.replace(partial, out)
    return out


GIF_COLORS = 192
"""Colours of a GIF's one palette (of 256 at most): enough for the scene's flat shading."""


@dataclass(frozen=True)
class Footage:
    """Videos of one length to show one above the other, and how a simulated time maps to a
    frame of them (they were filmed every ``frame_skip`` steps of ``dt`` seconds)."""

    videos: tuple[str | os.PathLike, ...]
    crop: tuple[int, int, int, int] | None = None
    """Pixels (left, top, right, bottom) kept of every frame; None: the whole frame."""
    frame_skip: int = DEFAULT_FRAME_SKIP
    dt: float = 0.05

    def index(self, t: float) -> int:
        """The frame filmed at simulated time ``t`` (s)."""
        return int(round(t / (self.frame_skip * self.dt)))

    def frames(self, indices: Sequence[int]) -> Iterator[tuple[int, np.ndarray]]:
        """(index, image) for each wanted frame index, in increasing order: the videos'
        frames, cropped, one above the other."""
        import imageio.v2 as imageio

        wanted = sorted(set(indices))
        readers = [imageio.get_reader(v) for v in self.videos]
        try:
            iters = [enumerate(r) for r in readers]
            current = [None] * len(readers)
            for k in wanted:
                for i, it in enumerate(iters):
                    while current[i] is None or current[i][0] < k:
                        nxt = next(it, None)
                        if nxt is None:
                            raise ValueError(f"{self.videos[i]} has no frame {k}")
                        current[i] = nxt
                parts = [c[1][..., :3] for c in current]
                if self.crop is not None:
                    x0, y0, x1, y1 = self.crop
                    parts = [p[y0:y1, x0:x1] for p in parts]
                yield k, np.concatenate(parts, axis=0)
        finally:
            for r in readers:
                r.close()


def make_gif(
    footage: Footage,
    out: str | os.PathLike,
    times: Sequence[float],
    *,
    scale: float = 1.0,
    fps: float = 8.0,
) -> Path:
    """A looping GIF of ``footage`` at the simulated ``times`` (s), one GIF frame each, shown
    at ``fps`` frames a second, resized by ``scale``."""
    from PIL import Image

    frames = []
    for _, image in footage.frames([footage.index(t) for t in times]):
        img = Image.fromarray(image)
        if scale != 1.0:
            img = img.resize((round(img.width * scale), round(img.height * scale)), Image.LANCZOS)
        frames.append(img)
    # one palette for every frame (from the first, middle and last side by side): no
    # flicker, and unchanged pixels compress away
    sample = Image.new("RGB", (3 * frames[0].width, frames[0].height))
    for i, f in enumerate((frames[0], frames[len(frames) // 2], frames[-1])):
        sample.paste(f, (i * f.width, 0))
    palette = sample.quantize(colors=GIF_COLORS, method=Image.Quantize.MEDIANCUT)
    frames = [f.quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(
        out, save_all=True, append_images=frames[1:], duration=round(1000 / fps), loop=0,
        optimize=True,
    )  # fmt: skip
    return out


def make_stills(
    footage: Footage, out: str | os.PathLike, times: Sequence[float], *, prefix: str = "still"
) -> list[Path]:
    """PNGs ``<out>/<prefix>_t<time>s.png`` of ``footage`` at the simulated ``times`` (s)."""
    import imageio.v2 as imageio

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    by_index = {footage.index(t): t for t in times}
    paths = []
    for k, image in footage.frames(list(by_index)):
        path = out / f"{prefix}_t{by_index[k]:05.1f}s.png"
        imageio.imwrite(path, image)
        paths.append(path)
    return paths


def gif_times(start: float, stop: float, step: float) -> np.ndarray:
    """Simulated times from ``start`` to ``stop`` (both included) every ``step`` seconds."""
    return np.arange(start, stop + 1e-9, step)


# -------------------------------------------------------------------------------------------
# The README's sandwich: python -m agents.video sandwich
# -------------------------------------------------------------------------------------------

SANDWICH_CROP = (410, 0, 1112, 448)
"""The close-up, the side view and the panel of a frame (pixels: left, top, right, bottom)."""

SANDWICH_STILLS = (55.0, 94.0)
"""Seconds: the nominal CBF deepest in O1 (about 55 s) and in O4 (about 94 s), seed 0."""


def sandwich(
    out: str | os.PathLike = "docs/video",
    runs: str | os.PathLike = "results/sandwich",
    seed: int = 0,
    rerun: bool = True,
) -> list[Path]:
    """The MPC planner with the nominal CBF above the one with the robust CBF on the default
    scenario, while the current presses both onto O1 and O4 at B: a GIF of 46-102 s and
    stills of the deepest moments. Runs ``auv-safe paper --methods cbf,rcbf --video`` into
    ``runs`` first (unless ``rerun`` is False and the videos are there)."""
    from agents.paper import run_paper

    runs = Path(runs)
    videos = [runs / "videos" / f"{m}_seed{seed}.mp4" for m in ("cbf", "rcbf")]
    if rerun or not all(v.exists() for v in videos):
        batch = BatchOptions(progress=False, video=str(runs / "videos"))
        run_paper(["cbf", "rcbf"], [seed], batch=batch, out=runs)
    out = Path(out)
    gif = make_gif(
        Footage(tuple(videos), crop=SANDWICH_CROP),
        out / "sandwich.gif",
        gif_times(46.0, 102.0, 0.8),
        scale=0.8,
    )
    stills = make_stills(Footage(tuple(videos)), out, SANDWICH_STILLS, prefix="sandwich")
    table = out / "table.md"  # what the two filmed runs gave
    table.write_text((runs / "table.md").read_text())
    return [gif, *stills, table]


def _crop(text: str) -> tuple[int, int, int, int]:
    parts = [int(v) for v in text.split(",")]
    if len(parts) != 4:
        raise argparse.ArgumentTypeError(f"crop is left,top,right,bottom pixels, got {text!r}")
    return tuple(parts)  # type: ignore[return-value]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m agents.video", description="GIFs and stills from episode videos"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    g = sub.add_parser("gif", help="videos one above the other, as a GIF")
    g.add_argument("videos", nargs="+")
    g.add_argument("--out", required=True)
    g.add_argument("--start", type=float, default=0.0, help="simulated seconds")
    g.add_argument("--stop", type=float, required=True, help="simulated seconds")
    g.add_argument("--step", type=float, default=0.8, help="simulated seconds per GIF frame")
    g.add_argument("--crop", type=_crop, default=None, help="left,top,right,bottom (pixels)")
    g.add_argument("--scale", type=float, default=1.0)
    g.add_argument("--fps", type=float, default=8.0, help="GIF frames per second")
    st = sub.add_parser("stills", help="videos one above the other, as PNGs")
    st.add_argument("videos", nargs="+")
    st.add_argument("--out", required=True, help="folder")
    st.add_argument("--at", type=lambda t: [float(v) for v in t.split(",")], required=True,
                    help="simulated seconds, e.g. 55,94")  # fmt: skip
    st.add_argument("--crop", type=_crop, default=None)
    for p in (g, st):
        p.add_argument("--frame-skip", type=_positive_int, default=DEFAULT_FRAME_SKIP,
                       help="the videos' frame skip (default %(default)s)")  # fmt: skip
    sw = sub.add_parser("sandwich", help="the README's GIF and stills (runs the paper first)")
    sw.add_argument("--out", default="docs/video")
    sw.add_argument("--runs", default="results/sandwich", help="where the runs' videos go")
    sw.add_argument("--seed", type=int, default=0)
    sw.add_argument("--no-rerun", action="store_true", help="reuse the runs' videos")
    args = parser.parse_args(argv)
    if args.command == "gif":
        footage = Footage(tuple(args.videos), crop=args.crop, frame_skip=args.frame_skip)
        times = gif_times(args.start, args.stop, args.step)
        paths = [make_gif(footage, args.out, times, scale=args.scale, fps=args.fps)]
    elif args.command == "stills":
        footage = Footage(tuple(args.videos), crop=args.crop, frame_skip=args.frame_skip)
        paths = make_stills(footage, args.out, args.at)
    else:
        paths = sandwich(args.out, args.runs, args.seed, rerun=not args.no_rerun)
    for p in paths:
        print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
