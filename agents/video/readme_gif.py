"""The README's GIF and stills: the nominal CBF above the robust one at B (the *sandwich*).

Runs the paper's planner with ``cbf`` and ``rcbf`` on the default scenario, filmed
(:func:`agents.paper.run_paper` with videos), then cuts the GIF and the stills out of the two
MP4s (:mod:`agents.video.montage`)::

    python -m agents.video.readme_gif                    # into results/readme_gif
    python -m agents.video.readme_gif --out docs/video   # the README's files (~3 min)

It writes into ``docs/`` only when asked to. Nothing imports this module: it is the one
part of :mod:`agents.video` that imports :mod:`agents.paper`.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Sequence
from pathlib import Path

from agents.episode import BatchOptions
from agents.paper import run_paper
from agents.video.montage import Footage, gif_times, make_gif, make_stills

SANDWICH_CROP = (410, 0, 1112, 448)
"""The close-up, the side view and the panel of a frame (pixels: left, top, right, bottom)."""

SANDWICH_SCALE = 1.25
"""The crop enlarged to 878 px, about the width of a README column on a code host, so that
the panel's 10 px text shows at 12 px and the axes' at about 9 px."""

SANDWICH_STILLS = (55.0, 94.0)
"""Seconds: the nominal CBF deepest in O1 (about 55 s) and in O4 (about 94 s), seed 0."""

DEFAULT_OUT = "results/readme_gif"
"""Where the GIF, the stills and the table go unless ``--out`` says otherwise."""


def sandwich(
    out: str | os.PathLike = DEFAULT_OUT,
    runs: str | os.PathLike = "results/sandwich",
    seed: int = 0,
    rerun: bool = True,
) -> list[Path]:
    """The MPC planner with the nominal CBF above the one with the robust CBF on the default
    scenario, while the current presses both onto O1 and O4 at B: a GIF of 46-102 s and
    stills of the deepest moments. Runs ``auv-safe paper --methods cbf,rcbf --video`` into
    ``runs`` first (unless ``rerun`` is False and the videos are there)."""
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
        scale=SANDWICH_SCALE,
    )
    stills = make_stills(Footage(tuple(videos)), out, SANDWICH_STILLS, prefix="sandwich")
    table = out / "table.md"  # what the two filmed runs gave
    table.write_text((runs / "table.md").read_text())
    return [gif, *stills, table]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m agents.video.readme_gif",
        description="the README's GIF and stills (runs the paper's cbf and rcbf first)",
    )
    parser.add_argument(
        "--out", default=DEFAULT_OUT, help="folder (default %(default)s; docs/video: the README's)"
    )
    parser.add_argument("--runs", default="results/sandwich", help="where the runs' videos go")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-rerun", action="store_true", help="reuse the runs' videos")
    args = parser.parse_args(argv)
    for p in sandwich(args.out, args.runs, args.seed, rerun=not args.no_rerun):
        print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
