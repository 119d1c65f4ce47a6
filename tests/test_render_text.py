"""The frames' changing text (auv_gym.render.text): written into the pixels, clipped to its
axes."""

from __future__ import annotations

import numpy as np

from auv_gym.render import FRAME_DPI, FRAME_INCHES, Renderer, TextLayer

H, W = round(FRAME_INCHES[1] * FRAME_DPI), round(FRAME_INCHES[0] * FRAME_DPI)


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
