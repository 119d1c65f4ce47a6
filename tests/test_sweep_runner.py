"""Running a sweep: solver reuse, the backends, faults, kills and resumes
(agents/sweep/runner.py, agents/backend.py)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from sweep_support import needs_ray, records

from agents.backend import BackendSpec, ProcessBackend, SerialBackend, make_backend
from agents.cli import main
from agents.episode import Conditions, Episode, SafetyCache, run_episode
from agents.sweep import STORE_NAME, ResultStore, build_grid, run_sweep

TINY = {
    "method": ["cbf", "rcbf"],
    "amplitude_scale": [0.5, 2.0],
    "seed": [0],
    "duration": 3.0,
}
"""Four cells of 3 s (60 steps) on the paper layout."""


def _same_episode(a, b) -> None:
    sa, sb = a.summary(), b.summary()
    for timing in ("solve_ms_median", "solve_ms_p95"):
        sa.pop(timing), sb.pop(timing)
    assert sa == sb
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.tau, b.tau)


def test_a_worker_reuses_its_solvers_without_changing_a_result():
    cache = SafetyCache()
    first = Episode(
        method="rcbf",
        conditions=Conditions(scenario="random:1", amplitude_scale=2.0, duration=3.0),
    )
    target = Episode(
        method="rcbf", seed=3, conditions=Conditions(duration=3.0, map_radius_error=0.1)
    )
    filtered = Episode(agent="scripted+filter", conditions=Conditions(duration=3.0))
    run_episode(first, cache)
    reused = run_episode(target, cache)
    run_episode(filtered, cache)
    run_episode(filtered, cache)
    assert cache.built == 2  # one planner and one filter, for four episodes
    _same_episode(reused, run_episode(target, SafetyCache()))
    _same_episode(run_episode(filtered, cache), run_episode(filtered, SafetyCache()))


def _square_or_fail(x: int) -> int:
    if x == 3:
        raise ValueError("three is not allowed")
    return x * x


def _die_on_two(x: int) -> int:
    if x == 2:
        os._exit(1)  # the worker process dies without a word
    return x


def test_backends_report_errors_per_item_and_survive_a_dying_worker():
    for backend in (SerialBackend(), ProcessBackend(2)):
        outcomes = sorted(backend.imap(_square_or_fail, range(5)), key=lambda o: o.index)
        backend.close()
        assert [o.result for o in outcomes] == [0, 1, 4, None, 16]
        assert "three is not allowed" in outcomes[3].error
        assert isinstance(outcomes[3].exception, ValueError)
    pool = ProcessBackend(2, retries=1)
    outcomes = sorted(pool.imap(_die_on_two, range(6)), key=lambda o: o.index)
    pool.close()
    assert [o.result for o in outcomes] == [0, 1, None, 3, 4, 5]
    assert outcomes[2].error == "worker process died 2 times"
    with pytest.raises(ValueError, match="unknown backend 'dask'"):
        make_backend("dask")
    with pytest.raises(ValueError, match="--address joins a Ray cluster"):
        make_backend("process", address="auto")


def _parent_of(pid: int) -> int | None:
    """The parent pid of a live process, None once it is gone or a zombie (Linux)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            state, parent = fh.read().rsplit(")", 1)[1].split()[:2]
    except OSError:
        return None
    return None if state in ("Z", "X") else int(parent)


def _children(pid: int) -> set[int]:
    """The live child processes of ``pid`` (Linux)."""
    names = (name for name in os.listdir("/proc") if name.isdigit())
    return {int(name) for name in names if _parent_of(int(name)) == pid}


def _wait_gone(pids: set[int], timeout: float) -> set[int]:
    """Wait up to ``timeout`` s for ``pids`` to end; those still running."""
    deadline = time.monotonic() + timeout
    while (left := {p for p in pids if _parent_of(p) is not None}) and time.monotonic() < deadline:
        time.sleep(0.02)
    return left


def _kill_leftovers(pids: set[int]) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


POOL_DRIVER = """
import os, sys, time
import agents.backend
if sys.argv[1] == "thread":  # as where prctl is missing: the watching thread alone
    agents.backend._kill_with_parent = lambda: False
def report_and_wait(item):
    print(os.getpid(), flush=True)
    time.sleep(60)
for _ in agents.backend.ProcessBackend(1).imap(report_and_wait, [0]):
    pass
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("watch", ["prctl", "thread"])
def test_pool_workers_end_with_their_driver(watch):
    driver = subprocess.Popen([sys.executable, "-c", POOL_DRIVER, watch], stdout=subprocess.PIPE,
                              text=True)  # fmt: skip
    worker = set()
    try:
        worker.add(int(driver.stdout.readline()))  # busy with its item
        assert _parent_of(next(iter(worker))) == driver.pid
        os.kill(driver.pid, signal.SIGKILL)  # the driver alone
        driver.wait()
        assert _wait_gone(worker, timeout=5.0) == set(), "the worker outlived its driver"
    finally:
        _kill_leftovers(worker)
        driver.stdout.close()


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray with 2 CPUs for this module's Ray tests (the backend joins it)."""
    ray = pytest.importorskip("ray")
    from ray.job_config import JobConfig

    paths = [p for p in sys.path if p and os.path.isdir(p)]
    ray.init(num_cpus=2, include_dashboard=False, job_config=JobConfig(code_search_path=paths))
    yield ray
    ray.shutdown()


@needs_ray
def test_ray_backend_survives_a_dying_worker(local_ray):
    from agents.backend import RayBackend

    backend = RayBackend(2, retries=1)
    outcomes = sorted(backend.imap(_die_on_two, range(6)), key=lambda o: o.index)
    backend.close()
    assert [o.result for o in outcomes] == [0, 1, None, 3, 4, 5]
    assert outcomes[2].error.startswith("Ray worker lost")
    assert local_ray.is_initialized()  # a Ray the backend joined is left running


@needs_ray
@pytest.mark.slow
def test_ray_and_the_process_pool_give_identical_records(tmp_path, local_ray):
    grid = build_grid(TINY)
    run_sweep(grid, tmp_path / "pool", engine=BackendSpec("process", 2), progress=False)
    report = run_sweep(grid, tmp_path / "ray", engine=BackendSpec("ray", 2), progress=False)
    assert report.backend == "ray" and report.workers == 2 and not report.failed
    pool, ray = records(tmp_path / "pool"), records(tmp_path / "ray")
    assert len(pool) == 4 and pool == ray
    workers = {r["worker"] for r in ResultStore(tmp_path / "ray" / STORE_NAME).rows()}
    assert len(workers) == 2 and str(os.getpid()) not in {w.split(":")[-1] for w in workers}


FAULT_CELLS = {
    "method": ["cbf", "rcbf"],
    "amplitude_scale": [0.5, 1.0, 1.5, 2.0],
    "seed": [0],
    "duration": 10.0,
}


def test_a_sweep_killed_part_way_and_resumed_equals_an_uninterrupted_one(tmp_path):
    import yaml

    spec = tmp_path / "sweep.yaml"
    spec.write_text(yaml.safe_dump(FAULT_CELLS))
    killed = tmp_path / "killed"
    command = [sys.executable, "-m", "agents.cli", "sweep", "--file", str(spec), "--out",
               str(killed), "--backend", "serial", "--no-progress"]  # fmt: skip
    proc = subprocess.Popen(command, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # fmt: skip
    store = killed / STORE_NAME
    deadline = time.monotonic() + 240
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if store.is_file() and store.read_bytes().count(b"\n") >= 2:
                break
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    rows_at_kill = store.read_bytes().count(b"\n")
    assert proc.returncode == -signal.SIGKILL
    assert 2 <= rows_at_kill < 8, "the sweep was not killed part-way"
    for line in store.read_text().splitlines():
        json.loads(line)  # no partial row

    rc = main(["sweep", "--file", str(spec), "--out", str(killed), "--resume", "--backend",
               "serial", "--no-progress"])  # fmt: skip
    assert rc == 0
    whole = tmp_path / "whole"
    assert main(["sweep", "--file", str(spec), "--out", str(whole), "--backend", "serial",
                 "--no-progress"]) == 0  # fmt: skip
    assert len(records(killed)) == 8 and records(killed) == records(whole)
    # the resumed run skipped what the killed one had finished
    keys = [r["key"] for r in ResultStore(store).rows()]
    assert len(keys) == len(set(keys)) == 8


KILL_CELLS = ["--method", "cbf,rcbf", "--amplitude-scale", "0.5,1.5", "--seeds", "0",
              "--duration", "3"]  # fmt: skip
"""Four cells of 3 s, on the paper layout."""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_kill_9_of_the_driver_alone_lets_resume_run_at_once(tmp_path):
    """``kill -9`` of a sweep's driver (a user's kill, the OOM killer), not of its process
    group: its pool worker must neither hold the store's lock nor live on, so that
    ``--resume`` right after runs the rest, and the rows equal an uninterrupted run's."""
    exe = shutil.which("auv-safe")
    assert exe is not None, "auv-safe is not installed (pip install -e .)"
    killed = tmp_path / "killed"
    command = [exe, "sweep", *KILL_CELLS, "--backend", "process", "--workers", "1", "--out",
               str(killed), "--no-progress"]  # fmt: skip
    env = {**os.environ, "MPLBACKEND": "Agg"}
    driver = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)  # fmt: skip
    store = killed / STORE_NAME
    workers: set[int] = set()
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and driver.poll() is None:
            workers |= _children(driver.pid)
            if store.is_file() and store.read_bytes().count(b"\n") >= 1:
                break
            time.sleep(0.02)
        workers |= _children(driver.pid)
        os.kill(driver.pid, signal.SIGKILL)
        driver.wait()
        rows_at_kill = store.read_bytes().count(b"\n")
        resumed = subprocess.run([*command, "--resume"], env=env, capture_output=True,
                                 text=True, timeout=300)  # fmt: skip
        left = _wait_gone(workers, timeout=2.0)
    finally:
        _kill_leftovers(workers)
    assert driver.returncode == -signal.SIGKILL
    assert 1 <= rows_at_kill < 4, "the sweep was not killed part-way"
    assert len(workers) == 1 and left == set(), f"pool workers outlived their driver: {left}"
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert f"{4 - rows_at_kill} cells run, {rows_at_kill} already done, 0 failed" in resumed.stdout

    whole = tmp_path / "whole"
    assert main(["sweep", *KILL_CELLS, "--backend", "serial", "--out", str(whole),
                 "--no-progress"]) == 0  # fmt: skip
    assert len(records(killed)) == 4 and records(killed) == records(whole)
