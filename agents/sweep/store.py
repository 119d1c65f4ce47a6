"""The results store of a sweep: ``results.jsonl``, one JSON row per finished cell.

Why JSON lines and not SQLite: a row is written by one process (the driver; workers return
results), once, never updated, so the store needs append and fsync, not transactions; a
line is one ``write`` of a complete row, a killed run can at worst leave one torn last
line, which :class:`ResultStore` detects and cuts on resume (its cell runs again); the file
is readable with ``head``, ``grep`` and ``pandas.read_json(lines=True)``, diffs and merges
as text, and a sweep's folder can be copied off a cluster node as it is.

The store's lock is the driver's alone. It is an ``flock``, held by the open file
description: unlike a POSIX record lock (``fcntl.lockf``) it is not dropped when the process
closes some other descriptor of the file (a reader's :meth:`ResultStore.rows`), and a second
store in the same process is refused. But a ``fork`` copies the descriptor and with it the
lock, so a process-pool worker forked while the store is open would keep the store locked
after a ``kill -9`` of its driver, and ``--resume`` would be refused for as long as the
orphan lived. So a forked child closes every open store's descriptor at once
(:func:`os.register_at_fork`), and an ``exec``'d one never gets it (the descriptor is not
inheritable); :mod:`agents.backend` makes the workers end with their driver as well.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import weakref
from collections.abc import Mapping
from pathlib import Path
from typing import Any

STORE_NAME = "results.jsonl"
ROW_FORMAT = 1
"""Version of the row layout (``row_format`` in every row)."""


class StoreError(ValueError):
    """A results store that cannot be written now: it holds rows (and no ``--resume``), or
    another sweep is writing it."""


class ResultStore:
    """An append-only JSON lines file: one complete row per finished cell.

    Each row is written with a single ``write`` on a file opened with ``O_APPEND`` and
    fsync'ed before the next, so a killed run keeps every row it reported. A torn last line
    (a write cut short by a crash of the machine) is cut off on :meth:`open` and its cell
    runs again; a malformed line anywhere else is an error, never skipped. One sweep at a
    time writes a store (an exclusive ``flock``, held by this process only: see the module
    docstring).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._fd: int | None = None
        self.repaired_bytes = 0

    def rows(self) -> list[dict[str, Any]]:
        """The complete rows on disk (a torn last line left out)."""
        return _read_rows(self.path)[0]

    def open(self, resume: bool) -> list[dict[str, Any]]:
        """Open for appending; the rows already there (``resume``), else refuse a non-empty
        store."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise StoreError(f"another sweep is writing to {self.path}") from None
        rows, good = _read_rows(self.path)
        size = os.fstat(fd).st_size
        if size and not resume:
            os.close(fd)
            raise StoreError(
                f"{self.path} holds {len(rows)} finished cells: pass --resume to run the rest, "
                "or choose another --out"
            )
        if good < size:
            os.ftruncate(fd, good)
            os.fsync(fd)
            self.repaired_bytes = size - good
        self._fd = fd
        _OPEN_STORES.add(self)
        _fsync_dir(self.path.parent)
        return rows

    def append(self, row: Mapping[str, Any]) -> None:
        if self._fd is None:
            raise RuntimeError("ResultStore.append() before open()")
        data = (json.dumps(row, sort_keys=True, allow_nan=True) + "\n").encode()
        view = memoryview(data)
        while view:
            view = view[os.write(self._fd, view) :]
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # releases the lock
            self._fd = None
        _OPEN_STORES.discard(self)


_OPEN_STORES: weakref.WeakSet[ResultStore] = weakref.WeakSet()
"""The stores this process holds open (and locked)."""


def _drop_stores_in_child() -> None:
    """In a forked child: close the inherited descriptors of the open stores, which leaves
    their locks with the parent alone."""
    for store in list(_OPEN_STORES):
        if store._fd is not None:
            with contextlib.suppress(OSError):
                os.close(store._fd)
            store._fd = None
    _OPEN_STORES.clear()


os.register_at_fork(after_in_child=_drop_stores_in_child)


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _read_rows(path: Path) -> tuple[list[dict[str, Any]], int]:
    """The rows of a store and the byte length of its complete lines."""
    if not path.is_file():
        return [], 0
    data = path.read_bytes()
    good = data.rfind(b"\n") + 1  # a last line without its newline is torn
    rows = []
    for number, line in enumerate(data[:good].splitlines(), start=1):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: line {number} is not a JSON row ({exc})") from None
    return rows, good


def load_results(path: str | Path):
    """A sweep's rows as a pandas DataFrame: one row per finished cell, with the columns of
    its configuration (the factors, the settings, ``agent`` and ``cbf``), its record
    (``collided``, ``min_clearance``, ...) and its timings, plus ``key``,
    ``package_version``, ``worker`` and ``finished_at``. ``path``: the store or its folder."""
    import pandas as pd

    path = Path(path)
    if path.is_dir():
        path = path / STORE_NAME
    if not path.is_file():
        raise FileNotFoundError(f"no sweep results at {str(path)!r}")
    return pd.DataFrame([flatten(r) for r in _read_rows(path)[0]])


def flatten(row: Mapping[str, Any]) -> dict[str, Any]:
    meta = {k: row[k] for k in ("key", "package_version", "worker", "finished_at") if k in row}
    return {**meta, **row["config"], **row["result"], **row["timing"]}
