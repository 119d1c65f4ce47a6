"""Videos of episodes: one MP4 per run, a grid of runs, a short GIF.

* :mod:`agents.video.recorder`: :class:`VideoRecorder` films an env's episodes as it steps,
  with the safety layer's overlay (:mod:`agents.overlay`); :class:`VideoSpec` says where
  and how, :func:`run_name` names a run's file; ``auv-safe paper --video`` and
  ``compare --video`` use them (:func:`add_video_arguments`).
* :mod:`agents.video.montage`: :func:`tile_videos` (a grid of runs), :class:`Footage`,
  :func:`make_gif`, :func:`make_stills` (``python -m agents.video.montage gif|stills``).
* :mod:`agents.video.readme_gif`: the README's GIF and stills
  (``python -m agents.video.readme_gif --out docs/video``); not imported here, since it
  runs :mod:`agents.paper`, which imports this package.
"""

from agents.video.montage import Footage, gif_times, make_gif, make_stills, tile_videos
from agents.video.recorder import (
    DEFAULT_FRAME_SKIP,
    VideoRecorder,
    VideoSpec,
    add_video_arguments,
    frame_count,
    run_name,
)

__all__ = [
    "DEFAULT_FRAME_SKIP",
    "Footage",
    "VideoRecorder",
    "VideoSpec",
    "add_video_arguments",
    "frame_count",
    "gif_times",
    "make_gif",
    "make_stills",
    "run_name",
    "tile_videos",
]
