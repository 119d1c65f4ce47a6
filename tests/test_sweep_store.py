"""The results store: append, refuse, repair, lock, load (agents/sweep/store.py)."""

from __future__ import annotations

import json
import os
import sys

import pytest

from agents.backend import BackendSpec
from agents.sweep import STORE_NAME, ResultStore, StoreError, build_grid, load_results, run_sweep


def test_store_appends_rows_refuses_to_overwrite_and_cuts_a_torn_tail(tmp_path):
    store = ResultStore(tmp_path / STORE_NAME)
    assert store.open(resume=False) == []
    store.append({"key": "a", "x": 1.0 / 3.0})
    store.append({"key": "b", "x": float("nan")})
    with pytest.raises(StoreError, match="another sweep is writing"):
        ResultStore(tmp_path / STORE_NAME).open(resume=True)
    store.close()
    rows = ResultStore(tmp_path / STORE_NAME).rows()
    assert [r["key"] for r in rows] == ["a", "b"] and rows[0]["x"] == 1.0 / 3.0
    with pytest.raises(StoreError, match="holds 2 finished cells: pass --resume"):
        ResultStore(tmp_path / STORE_NAME).open(resume=False)

    with (tmp_path / STORE_NAME).open("ab") as fh:  # a write cut short by a crash
        fh.write(b'{"key": "c", "x"')
    assert [r["key"] for r in ResultStore(tmp_path / STORE_NAME).rows()] == ["a", "b"]
    again = ResultStore(tmp_path / STORE_NAME)
    assert [r["key"] for r in again.open(resume=True)] == ["a", "b"]
    assert again.repaired_bytes == len(b'{"key": "c", "x"')
    again.append({"key": "c", "x": 2.0})
    again.close()
    lines = (tmp_path / STORE_NAME).read_text().splitlines()
    assert [json.loads(line)["key"] for line in lines] == ["a", "b", "c"]


def test_store_refuses_a_corrupt_row_in_the_middle(tmp_path):
    (tmp_path / STORE_NAME).write_text('{"key": "a"}\nnot json\n{"key": "b"}\n')
    with pytest.raises(ValueError, match="line 2 is not a JSON row"):
        ResultStore(tmp_path / STORE_NAME).rows()


def test_load_results_is_a_dataframe_of_configuration_record_and_timing(tmp_path):
    grid = build_grid({"method": ["cbf"], "amplitude_scale": [1.0], "duration": 1.0})
    run_sweep(grid, tmp_path, engine=BackendSpec("serial"), progress=False)
    frame = load_results(tmp_path)
    assert len(frame) == 1
    row = frame.iloc[0]
    assert row["method"] == "cbf" and row["agent"] == "mpc" and row["steps"] == 20
    assert row["package_version"] == "0.1.0" and row["solver"] == "rti" and row["compile"]
    columns = ("collided", "min_clearance", "reached_goal", "interventions", "wall_s",
               "solve_ms_median", "key", "worker", "finished_at", "amplitude_scale")  # fmt: skip
    for column in columns:
        assert column in frame.columns, column


def _open_files(pid: int) -> set[str]:
    """The files a process holds open (Linux)."""
    folder = f"/proc/{pid}/fd"
    paths = set()
    for fd in os.listdir(folder):
        try:
            paths.add(os.readlink(f"{folder}/{fd}"))
        except OSError:  # closed meanwhile
            pass
    return paths


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_a_forked_child_of_the_stores_owner_does_not_hold_its_lock(tmp_path):
    """What a pool worker forked by the driver has: neither the store's descriptor nor its
    lock, so that when the driver dies (kill -9) the store is free at once."""
    path = tmp_path / STORE_NAME
    store = ResultStore(path)
    store.open(resume=False)
    store.append({"key": "a"})
    ready_r, ready_w = os.pipe()
    hold_r, hold_w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child reports what it holds, then waits as an idle worker does
        try:
            os.close(ready_r)
            os.close(hold_w)
            linux = sys.platform.startswith("linux")
            held = linux and str(path.resolve()) in _open_files(os.getpid())
            os.write(ready_w, b"closed" if store._fd is None and not held else b"held")
            os.read(hold_r, 1)  # until the parent closes its end
        finally:
            os._exit(0)
    os.close(ready_w)
    os.close(hold_r)
    try:
        assert os.read(ready_r, 16) == b"closed"
        with pytest.raises(StoreError, match="another sweep is writing"):
            ResultStore(path).open(resume=True)  # the owner still holds it
        store.close()  # the owner ends, as at a kill -9; the child lives on
        again = ResultStore(path)
        assert [r["key"] for r in again.open(resume=True)] == ["a"]
        again.append({"key": "b"})
        again.close()
        assert [r["key"] for r in ResultStore(path).rows()] == ["a", "b"]
    finally:
        os.close(hold_w)  # ends the child
        os.close(ready_r)
        os.waitpid(pid, 0)
