"""Running a sweep: each cell an episode on a backend, each finished cell a row of the store.

Each cell is one episode (:class:`agents.episode.Episode`), run on the backend of
:mod:`agents.backend` (Ray when installed, else a process pool). The driver alone writes
the store: workers return rows, and :func:`run_sweep` appends each as it comes in, with the
cell's full configuration, the package version and the records of ``paper`` / ``compare``.
``--resume`` skips the cells already there.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.backend import BackendSpec
from agents.sweep.grid import Cell, Grid
from agents.sweep.store import ROW_FORMAT, STORE_NAME, ResultStore, flatten

TIMING_KEYS = ("solve_ms_median", "solve_ms_p95", "wall_s", "cpu_s")
"""Measured times: they vary from run to run, unlike everything else in a row."""


def run_cell(cell: Cell) -> dict[str, Any]:
    """Run one cell where the backend put it; the row to store."""
    from agents.episode import run_episode

    t0, cpu0 = time.perf_counter(), time.process_time()
    summary = run_episode(cell.episode).summary()
    timing = {k: summary.pop(k) for k in TIMING_KEYS if k in summary}
    timing["wall_s"] = time.perf_counter() - t0
    timing["cpu_s"] = time.process_time() - cpu0  # what the cell costs on an idle core
    return {
        "key": cell.key,
        "row_format": ROW_FORMAT,
        "package_version": package_version(),
        "config": cell.config(),
        "episode": cell.episode.flat(),
        "result": summary,
        "timing": timing,
    }


def package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("auv-safe-gym")
    except PackageNotFoundError:
        from auv_gym import __version__

        return __version__


@dataclass
class SweepReport:
    """What a sweep run did."""

    total: int
    skipped: int
    """Cells already in the store (``--resume``)."""
    finished: int
    failed: dict[str, str]
    """Cell key -> error, for cells that raised or whose worker died."""
    wall_s: float
    backend: str
    workers: int
    repaired_bytes: int = 0


def run_sweep(
    grid: Grid,
    out: str | Path,
    *,
    resume: bool = False,
    engine: BackendSpec = BackendSpec(),
    progress: bool = True,
) -> SweepReport:
    """Run the cells of ``grid`` not yet in ``out/results.jsonl``, appending a row per cell
    as it finishes. A cell that fails is reported and left out (``--resume`` runs it again).
    """
    from tqdm import tqdm

    from agents.backend import make_backend

    out = Path(out)
    store = ResultStore(out / STORE_NAME)
    done = {r["key"] for r in store.open(resume)}
    try:
        _write_spec(out / "sweep.yaml", grid)
        todo = [c for c in grid.cells if c.key not in done]
        failed: dict[str, str] = {}
        t0 = time.perf_counter()
        # on a cluster (address) Ray counts its CPUs; here, one worker per core at most
        n = engine.workers or (None if engine.address else min(len(todo), os.cpu_count() or 1))
        backend = make_backend(engine.kind, n, engine.address) if todo else None
        name, n_workers = (backend.name, backend.workers) if backend else ("none", 0)
        try:
            with tqdm(total=len(todo), desc="cells", unit="cell", disable=not progress) as bar:
                for outcome in backend.imap(run_cell, todo) if backend else ():
                    cell = todo[outcome.index]
                    if outcome.error is not None:
                        failed[cell.key] = outcome.error
                        print(
                            f"cell {cell.key} {cell.factors} failed:\n{outcome.error}",
                            file=sys.stderr,
                        )
                    else:
                        row = outcome.result
                        row["worker"] = outcome.worker
                        row["finished_at"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
                        store.append(row)
                    bar.update(1)
        finally:
            if backend is not None:
                backend.close()
        return SweepReport(
            total=len(grid.cells),
            skipped=len(grid.cells) - len(todo),
            finished=len(todo) - len(failed),
            failed=failed,
            wall_s=time.perf_counter() - t0,
            backend=name,
            workers=n_workers,
            repaired_bytes=store.repaired_bytes,
        )
    finally:
        store.close()


def _write_spec(path: Path, grid: Grid) -> None:
    import yaml

    tmp = path.with_suffix(".tmp")
    tmp.write_text(yaml.safe_dump(grid.spec, sort_keys=False))
    os.replace(tmp, path)


def grid_results(grid: Grid, out: str | Path):
    """The stored rows of this grid's cells (a DataFrame in grid order), and how many rows of
    the store belong to other grids."""
    import pandas as pd

    rows = {r["key"]: r for r in ResultStore(Path(out) / STORE_NAME).rows()}
    keys = [c.key for c in grid.cells if c.key in rows]
    frame = pd.DataFrame([flatten(rows[k]) for k in keys])
    return frame, len(set(rows) - {c.key for c in grid.cells})
