"""Text that changes every frame, written straight into the frame's pixels.

:class:`TextLayer` holds :class:`FastText` items and paints them with :class:`_Glyphs`,
bitmaps of a monospaced font's characters rendered once by Pillow.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure


@dataclass
class FastText:
    """A line of text put on finished frames (see :class:`TextLayer`)."""

    text: str
    xy: tuple[float, float]
    color: str | tuple = "black"
    size: int = 10
    """Pixels (the em size; 10 px is 7.5 pt at 80 dpi)."""
    bold: bool = False
    anchor: str = "la"
    """Where ``xy`` is on the text: ``l``/``m``/``r`` then ``a`` (top) or ``m`` (middle)."""
    visible: bool = True


class _Glyphs:
    """Bitmaps of DejaVu Sans Mono's characters at one size, rendered once by Pillow.

    A monospaced line is its characters' bitmaps side by side, so a frame's changing text
    costs a few array copies, where Pillow or matplotlib lay out and rasterise each string
    anew (a few tenths of a millisecond to milliseconds per line). At 10 px the font's
    advance is 6.02 px, drawn as 6.
    """

    def __init__(self, size: int, bold: bool) -> None:
        from matplotlib import font_manager
        from PIL import ImageFont

        prop = font_manager.FontProperties(
            family="DejaVu Sans Mono", weight="bold" if bold else "normal"
        )
        self.font = ImageFont.truetype(font_manager.findfont(prop), size)
        self.advance = max(1, round(self.font.getlength("M")))
        ascent, descent = self.font.getmetrics()
        self.height = ascent + descent
        self._cache: dict[str, np.ndarray] = {}

    def _glyph(self, char: str) -> np.ndarray:
        if char not in self._cache:
            from PIL import Image, ImageDraw

            img = Image.new("L", (self.advance, self.height), 0)
            ImageDraw.Draw(img).text((0, 0), char, fill=255, font=self.font, anchor="la")
            self._cache[char] = np.asarray(img, dtype=np.uint16)
        return self._cache[char]

    def mask(self, text: str) -> np.ndarray:
        """(height, advance * len(text)) coverage, 0-255."""
        return np.concatenate([self._glyph(c) for c in text], axis=1)


class TextLayer:
    """Text that changes every frame, written straight into the frame's pixels.

    Items are placed in an axes' fractions (``coords="axes"``) or data (``"data"``) and
    clipped to that axes' box; see :class:`_Glyphs` for why not matplotlib's text.
    """

    def __init__(self, fig: Figure, axes: Mapping[str, Axes]) -> None:
        self.fig = fig
        self.axes = axes
        self.items: list[tuple[str, str, FastText]] = []
        self._glyphs: dict[tuple[int, bool], _Glyphs] = {}

    def add(self, axes: str, coords: str = "axes", **kwargs) -> FastText:
        item = FastText(**{"text": "", "xy": (0.0, 0.0), **kwargs})
        self.items.append((axes, coords, item))
        return item

    def remove(self, item: FastText) -> None:
        self.items = [entry for entry in self.items if entry[2] is not item]

    def paint(self, frame: np.ndarray) -> np.ndarray:
        """Write the visible items into ``frame`` (an (H, W, 3) uint8 array), in place."""
        height = frame.shape[0]
        for name, coords, it in self.items:
            if not (it.visible and it.text):
                continue
            key = (it.size, it.bold)
            if key not in self._glyphs:
                self._glyphs[key] = _Glyphs(*key)
            glyphs = self._glyphs[key]
            ax = self.axes[name]
            transform = ax.transAxes if coords == "axes" else ax.transData
            x, y = transform.transform(it.xy)
            box = ax.bbox
            if not (box.x0 <= x <= box.x1 and box.y0 <= y <= box.y1):
                continue
            mask = glyphs.mask(it.text)
            h, w = mask.shape
            col = int(round(x - {"l": 0.0, "m": 0.5, "r": 1.0}[it.anchor[0]] * w))
            row = int(round(height - y - {"a": 0.0, "m": 0.5}[it.anchor[1]] * h))
            # clip to the axes' pixels
            c0, c1 = max(col, int(box.x0)), min(col + w, int(box.x1))
            r0, r1 = max(row, height - int(box.y1)), min(row + h, height - int(box.y0))
            if c0 >= c1 or r0 >= r1:
                continue
            a = mask[r0 - row : r1 - row, c0 - col : c1 - col, None]
            region = frame[r0:r1, c0:c1]
            rgb = np.array([round(255 * v) for v in to_rgb(it.color)], dtype=np.uint16)
            region[...] = (rgb * a + region * (255 - a) + 127) // 255
        return frame


__all__ = ["FastText", "TextLayer"]
