"""The window of ``render_mode="human"``: finished frames put on screen at a frame rate."""

from __future__ import annotations

import os
import sys
import time

import numpy as np


def _has_display() -> bool:
    if os.name == "nt" or os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return True
    return sys.platform == "darwin"


class Window:
    """A pyplot window for ``human`` mode, or nothing when there is no display.

    Args:
        human: open a window (when a display is available).
        dpi, size: the frames' pixels per inch and size in inches (the window's at first).
        fps: frames per second that :meth:`show` paces to, the env's ``render_fps`` (the env
            passes it); None shows each frame at once.
    """

    def __init__(self, human: bool, dpi: int, size: tuple[float, float], fps: float | None):
        self.open = False
        self.fps = fps
        self._next_time: float | None = None
        self._image = None
        if human and _has_display():
            try:
                import matplotlib.pyplot as plt

                plt.ion()
                self.screen = plt.figure(figsize=size, dpi=dpi)
                self.open = True
            except Exception:  # no usable interactive backend: draw only
                self.open = False

    def show(self, frame: np.ndarray) -> None:
        """Put a finished frame on screen, then wait for its slot (``fps`` frames a second,
        when given).

        The frame is copied into the window canvas's pixel buffer and blitted (a copy and
        the toolkit's image update, ~10 ms); a resized window, or a backend without Agg
        buffers, gets a full redraw of the image instead."""
        if not self.open:
            return
        canvas = self.screen.canvas
        if self._image is None:
            ax = self.screen.add_axes((0, 0, 1, 1))
            ax.set_axis_off()
            self._image = ax.imshow(frame, interpolation="nearest")
            if canvas.manager is not None:
                canvas.manager.set_window_title("AUVObstacle-v0")
            canvas.draw()
        # (the image artist keeps the first frame: updating it would mark the figure stale
        # and make pyplot redraw all of it, ~90 ms; a resize redraws it, and the next frame
        # is blitted over it)
        buffer = np.asarray(canvas.buffer_rgba()) if hasattr(canvas, "buffer_rgba") else None
        if canvas.supports_blit and buffer is not None and buffer.flags.writeable:
            if buffer.shape[:2] == frame.shape[:2]:
                buffer[..., :3] = frame
            else:  # a resized window, or a screen scaling: nearest pixels, letterboxed
                r0, c0, rows, cols = self._fit(buffer.shape[:2], frame.shape[:2])
                buffer[..., :3] = 255
                buffer[r0 : r0 + len(rows), c0 : c0 + len(cols), :3] = frame[rows][:, cols]
            canvas.blit()
        else:
            self._image.set_data(frame)
            canvas.draw_idle()
        canvas.flush_events()
        if self.fps:
            self._wait_for_slot()

    def _wait_for_slot(self) -> None:
        now = time.perf_counter()
        if self._next_time is not None and now < self._next_time:
            time.sleep(self._next_time - now)
        self._next_time = max(now, self._next_time or now) + 1.0 / float(self.fps)

    def _fit(self, buffer: tuple[int, int], frame: tuple[int, int]):
        key = (buffer, frame)
        if getattr(self, "_fit_key", None) != key:
            (bh, bw), (fh, fw) = buffer, frame
            scale = min(bh / fh, bw / fw)
            th, tw = max(1, int(fh * scale)), max(1, int(fw * scale))
            rows = np.minimum((np.arange(th) / scale).astype(int), fh - 1)
            cols = np.minimum((np.arange(tw) / scale).astype(int), fw - 1)
            self._fit_key, self._fit_value = key, ((bh - th) // 2, (bw - tw) // 2, rows, cols)
        return self._fit_value

    def close(self) -> None:
        if self.open:
            import matplotlib.pyplot as plt

            plt.close(self.screen)
        self.open = False
        self._image = None


__all__ = ["Window"]
