"""What the tests of frames share (tests/test_render_*.py, test_overlay.py, test_video.py):
the frame's size, a full-ahead action, a scenario where the filter must step in, and what
makes an array a drawn frame."""

from __future__ import annotations

import numpy as np

from auv_gym.render import FRAME_DPI, FRAME_INCHES

H, W = round(FRAME_INCHES[1] * FRAME_DPI), round(FRAME_INCHES[0] * FRAME_DPI)
"""A frame's height and width in pixels."""
FULL_AHEAD = np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32)
WALL = {  # a sphere 1 m ahead of the start: full thrust ahead makes the filter step in
    "name": "wall",
    "start": (0.0, 0.0, 0.0, 0.0),
    "goal": (4.0, 0.0, 0.0),
    "obstacles": [{"center": (1.5, 0.0, 0.0), "radius": 0.5}],
    "duration": 5.0,
}


def red_pixels(frame: np.ndarray) -> int:
    """Pixels of the overlay's pure red (the intervention marker and text)."""
    r, g, b = (frame[..., i].astype(int) for i in range(3))
    return int(((r > 220) & (g < 50) & (b < 50)).sum())


def assert_picture(frame: np.ndarray) -> None:
    """``frame`` is a drawn RGB frame of the renderer's size: many colours, some ink, mostly
    a white page."""
    assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8
    assert frame.shape == (H, W, 3)
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 50
    assert (frame < 200).any(axis=2).mean() > 0.02  # ink, not a blank page
    assert (frame > 250).all(axis=2).mean() > 0.2  # and not a black one
