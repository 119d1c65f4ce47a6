"""Videos cut and put together: a grid of runs, GIFs and stills.

:func:`tile_videos` puts several videos side by side (one seed, several methods; ``auv-safe
paper --video`` and ``compare --video`` make their grids with it). :class:`Footage` is
videos of one length shown one above the other; :func:`make_gif` and :func:`make_stills`
cut a GIF and PNGs out of it at simulated times. From the command line::

    python -m agents.video.montage gif A.mp4 B.mp4 --out ab.gif --start 46 --stop 102
    python -m agents.video.montage stills A.mp4 B.mp4 --out stills --at 55,94
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.arguments import positive_int
from agents.video.recorder import DEFAULT_FRAME_SKIP, open_mp4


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
    writer = open_mp4(partial, fps)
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


def _crop(text: str) -> tuple[int, int, int, int]:
    parts = [int(v) for v in text.split(",")]
    if len(parts) != 4:
        raise argparse.ArgumentTypeError(f"crop is left,top,right,bottom pixels, got {text!r}")
    return tuple(parts)  # type: ignore[return-value]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m agents.video.montage", description="GIFs and stills from episode videos"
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
        p.add_argument("--frame-skip", type=positive_int, default=DEFAULT_FRAME_SKIP,
                       help="the videos' frame skip (default %(default)s)")  # fmt: skip
    args = parser.parse_args(argv)
    footage = Footage(tuple(args.videos), crop=args.crop, frame_skip=args.frame_skip)
    if args.command == "gif":
        times = gif_times(args.start, args.stop, args.step)
        paths = [make_gif(footage, args.out, times, scale=args.scale, fps=args.fps)]
    else:
        paths = make_stills(footage, args.out, args.at)
    for p in paths:
        print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
