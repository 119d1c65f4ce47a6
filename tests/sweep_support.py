"""What the sweep tests share: the records a run must not change, a drawn PNG, Ray."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from agents.sweep import STORE_NAME, ResultStore

HAS_RAY = importlib.util.find_spec("ray") is not None
needs_ray = pytest.mark.skipif(not HAS_RAY, reason="the ray extra is not installed")


def records(path: Path) -> list[tuple]:
    """What must not depend on how a sweep ran: key, configuration, result (not timings,
    workers or dates), by key."""
    rows = ResultStore(path / STORE_NAME).rows()
    return sorted((r["key"], json.dumps(r["config"]), json.dumps(r["result"])) for r in rows)


def assert_png(path: Path) -> None:
    import matplotlib.image

    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", path
    pixels = matplotlib.image.imread(path)
    assert pixels.shape[0] >= 300 and pixels.shape[1] >= 400, pixels.shape
    assert float(np.std(pixels[..., :3])) > 0.01, f"{path.name} is blank"
