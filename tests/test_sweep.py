"""``auv-safe sweep``: the grid, the results store, the backends, the figures, RLlib."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from agents.backend import BackendSpec, ProcessBackend, SerialBackend, make_backend
from agents.cli import main
from agents.episode import Episode, SafetyCache, run_episode
from agents.sweep import (
    STORE_NAME,
    ResultStore,
    StoreError,
    SweepError,
    build_grid,
    load_results,
    plot_curves,
    plot_heatmap,
    run_sweep,
    summary_table,
)

HAS_RAY = importlib.util.find_spec("ray") is not None
needs_ray = pytest.mark.skipif(not HAS_RAY, reason="the ray extra is not installed")

TINY = {
    "method": ["cbf", "rcbf"],
    "amplitude_scale": [0.5, 2.0],
    "seed": [0],
    "duration": 3.0,
}
"""Four cells of 3 s (60 steps) on the paper layout."""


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


# ---------------------------------------------------------------------------------------------
# The grid
# ---------------------------------------------------------------------------------------------


def test_grid_is_the_product_of_the_factors_with_full_configurations(tmp_path):
    grid = build_grid(
        {
            "scenario": ["paper", "random:3-4"],
            "method": ["cbf", "dcbf:0.1", "scripted+filter"],
            "period": [40, 80],
            "seed": "0-1",
            "inertia": 1.2,
            "duration": 10,
        }
    )
    assert len(grid.cells) == 3 * 3 * 2 * 2
    assert grid.varied == ["scenario", "method", "period", "seed"]
    assert len({c.key for c in grid.cells}) == len(grid.cells)
    cell = grid.cells[-1]
    config = cell.config()
    assert config["scenario"] == "random:4" and config["seed"] == 1
    assert config["method"] == "scripted+filter" and config["cbf"] == "rcbf"
    assert config["period"] == 80 and config["omega"] == pytest.approx(2 * np.pi / 80)
    assert config["inertia"] == 1.2 and config["duration"] == 10 and config["hold_at_goal"]
    ep = cell.episode
    assert (ep.agent, ep.method, ep.seed, ep.scenario) == ("scripted+filter", "rcbf", 1, "random:4")
    assert ep.mismatch == (("inertia", 1.2),) and ep.omega == pytest.approx(2 * np.pi / 80)
    mpc = next(c for c in grid.cells if c.factors["method"] == "dcbf:0.1")
    assert (mpc.episode.agent, mpc.episode.method) == ("mpc", "dcbf:0.1")


def test_cells_cross_the_grid_and_the_default_is_the_papers_current():
    grid = build_grid({"seed": [0, 1], "cells": [{"method": "cbf"}, {"amplitude_scale": 2}]})
    assert [
        (c.factors["method"], c.factors["amplitude_scale"], c.factors["seed"]) for c in grid.cells
    ] == [("cbf", 1.0, 0), ("rcbf", 2, 0), ("cbf", 1.0, 1), ("rcbf", 2, 1)]
    first = grid.cells[0].episode
    assert (first.omega, first.yaw_noise_std, first.amplitude_scale) == (0.08, 0.1, 1.0)


def test_the_same_cell_twice_is_refused():
    with pytest.raises(SweepError, match="'rcbf' and 'mpc' make the same cell"):
        build_grid({"method": ["rcbf", "mpc"]})  # mpc runs the filter_method, rcbf


BAD_SWEEPS = [
    ("amplitud: [1, 2]\n", "unknown key 'amplitud'; did you mean 'amplitude_scale'"),
    ("method: [cbf]\nwind: 3\n", "unknown key 'wind'"),
    ("cells:\n  - {method: cbf, gust: 1}\n", "cells[0]: unknown key 'gust'"),
    ("method: []\n", "method: no values"),
    ("", "is empty: the grid is empty"),
    ("cells: []\n", "cells: a non-empty list"),
    ("scenario: random:5-2\n", "scenario: 'random:5-2' is an empty range"),
    ("amplitude_scale: [0.5, -1]\n", "amplitude_scale: -1 is out of range (must be >= 0)"),
    ("seed: [-1]\n", "seed: -1 is out of range (must be >= 0)"),
    ("map_radius_error: -1\n", "map_radius_error: -1 is out of range (must be > -1)"),
    ("period: 0\n", "period: 0 is out of range (must be > 0)"),
    ("duration: -5\n", "duration: -5 is out of range (must be > 0)"),
    ("inertia: abc\n", "inertia: 'abc' is not a number"),
    ("seed: 1.5\n", "seed: 1.5 is not an integer"),
    ("period: 40\nomega: 0.1\n", "period, omega: give the current's period or its frequency"),
    ("method: [dcbf:2]\n", "method: bad method 'dcbf:2': gamma must lie in (0, 1]"),
    ("method: [qp]\n", "method: unknown method 'qp'"),
    ("method: [ppo+filter]\n", "method: 'ppo+filter' needs a trained model"),
    ("scenario: [reef]\n", "scenario: unknown scenario 'reef'"),
    ("scenario: [missing.json]\n", "scenario: 'missing.json': scenario file"),
    ("method: [cbf, cbf]\n", "method: 'cbf' is given twice"),
    ("hold_at_goal: maybe\n", "hold_at_goal: 'maybe' is not true or false"),
    ("solver: acados\n", "solver: 'acados'; choose from ('rti', 'ipopt')"),
]


@pytest.mark.parametrize(("text", "message"), BAD_SWEEPS)
def test_bad_sweep_files_are_refused_before_anything_runs(tmp_path, capsys, text, message):
    path = tmp_path / "sweep.yaml"
    path.write_text(text)
    out = tmp_path / "out"
    rc = main(["sweep", "--file", str(path), "--out", str(out), "--no-progress"])
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith("auv-safe sweep: error:"), err
    assert message in err, err
    assert not out.exists()  # nothing ran, nothing was written


def test_bad_flags_are_refused_naming_the_key(tmp_path, capsys):
    rc = main(["sweep", "--yaw-noise-std", "0.1,-0.2", "--out", str(tmp_path / "o")])
    assert rc == 2
    assert "yaw_noise_std: '-0.2' is out of range (must be >= 0)" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# The results store
# ---------------------------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------------------------
# Running: reuse, backends, faults
# ---------------------------------------------------------------------------------------------


def _same_episode(a, b) -> None:
    sa, sb = a.summary(), b.summary()
    for timing in ("solve_ms_median", "solve_ms_p95"):
        sa.pop(timing), sb.pop(timing)
    assert sa == sb
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.tau, b.tau)


def test_a_worker_reuses_its_solvers_without_changing_a_result():
    cache = SafetyCache()
    first = Episode(method="rcbf", scenario="random:1", amplitude_scale=2.0, duration=3.0)
    target = Episode(method="rcbf", seed=3, duration=3.0, map_radius_error=0.1)
    filtered = Episode(agent="scripted+filter", duration=3.0)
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


# ---------------------------------------------------------------------------------------------
# Figures and table, from a made-up frame
# ---------------------------------------------------------------------------------------------


def _frame():
    import pandas as pd

    rows = []
    for method, margin in (("cbf", -0.05), ("rcbf", 0.03)):
        for amp in (0.5, 1.0, 2.0):
            for omega in (0.08, 0.16):
                for seed in (0, 1):
                    clearance = 0.1 + margin * amp - 0.01 * seed
                    rows.append(dict(method=method, amplitude_scale=amp, omega=omega,
                                     seed=seed, min_clearance=clearance,
                                     collided=clearance < 0, reached_goal=True,
                                     solver_failures=0, solve_ms_median=1.0))  # fmt: skip
    return pd.DataFrame(rows)


def test_summary_says_where_each_method_first_collides():
    table = summary_table(_frame(), ["method", "amplitude_scale", "omega", "seed"])
    lines = table.splitlines()
    assert lines[0].startswith("| method | cells | collision rate | worst clearance (m)")
    assert "first collides at amplitude_scale" in lines[0]
    cbf = next(line for line in lines if line.startswith("| cbf |"))
    rcbf = next(line for line in lines if line.startswith("| rcbf |"))
    # cbf: clearance 0.1 - 0.05 amp - 0.01 seed, inside only at amp 2 with seed 1
    assert "| 12 | 17% | -0.010 |" in cbf and "| 2 (50%) |" in cbf
    assert "| 0% |" in rcbf and rcbf.endswith("| none | none |")


def test_heatmap_and_curves_are_drawn(tmp_path):
    plot_heatmap(tmp_path / "h.png", _frame(), "amplitude_scale", "omega")
    plot_curves(tmp_path / "c.png", _frame(), "amplitude_scale")
    assert_png(tmp_path / "h.png")
    assert_png(tmp_path / "c.png")


# ---------------------------------------------------------------------------------------------
# The installed console script, default flags but a tiny grid
# ---------------------------------------------------------------------------------------------


def test_installed_console_script_runs_a_tiny_sweep(tmp_path):
    exe = shutil.which("auv-safe")
    assert exe is not None, "auv-safe is not installed (pip install -e .)"
    out = tmp_path / "sweep"
    tiny = ["--amplitude-scale", "0.5,1", "--omega", "0.08,0.16", "--method", "rcbf",
            "--seeds", "0", "--duration", "2", "--out", str(out)]  # fmt: skip
    env = {**os.environ, "MPLBACKEND": "Agg"}
    done = subprocess.run([exe, "sweep", *tiny], capture_output=True, text=True, env=env,
                          timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    assert "4 cells run, 0 already done, 0 failed" in done.stdout
    assert ("on ray (2 workers)" if HAS_RAY else "on process (2 workers)") in done.stdout
    assert "| rcbf | 4 |" in done.stdout
    rows = ResultStore(out / STORE_NAME).rows()
    assert len(rows) == 4 and all(r["result"]["steps"] == 40 for r in rows)
    for name in ("heatmap_amplitude_scale_omega.png", "curves_amplitude_scale.png",
                 "curves_omega.png"):  # fmt: skip
        assert_png(out / name)
    assert (out / "summary.md").read_text().startswith("| method |")


# ---------------------------------------------------------------------------------------------
# RLlib
# ---------------------------------------------------------------------------------------------


def test_filtered_env_for_rllib_is_the_filter_over_the_env():
    from agents.rllib_env import make_filtered_env
    from safety.filter import SafetyFilter

    env = make_filtered_env({"method": "cbf", "max_episode_steps": 3, "disturbance_scale": 0.5})
    assert isinstance(env, SafetyFilter)
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        obs, _, terminated, truncated, info = env.step(np.zeros(4, np.float32))
    assert truncated and info["filter"]["method"] == "cbf"
    assert env.observation_space.contains(obs)
    assert env.unwrapped.disturbance.scale == 0.5
    bare = make_filtered_env({"use_filter": False})
    assert not isinstance(bare, SafetyFilter)


@needs_ray
@pytest.mark.slow
def test_rllib_trains_one_ppo_iteration_with_the_filter_in_each_env_runner():
    import ray
    from ray.rllib.algorithms.ppo import PPOConfig

    from agents.rllib_env import register

    ray.init(num_cpus=2, include_dashboard=False)
    try:
        config = (
            PPOConfig()
            .environment(register(), env_config={"method": "rcbf", "max_episode_steps": 100})
            .env_runners(num_env_runners=1, rollout_fragment_length=200)
            .training(train_batch_size_per_learner=200, minibatch_size=100, num_epochs=1)
            .debugging(seed=0)
        )
        algo = config.build_algo()
        result = algo.train()
        assert result["num_env_steps_sampled_lifetime"] >= 200
        assert np.isfinite(result["env_runners"]["episode_return_mean"])

        def probe(runner):
            env = runner.env.unwrapped.envs[0]
            names = []
            while hasattr(env, "env"):
                names.append(type(env).__name__)
                env = env.env
            return os.getpid(), names

        ((pid, names),) = algo.env_runner_group.foreach_env_runner(probe, local_env_runner=False)
        assert pid != os.getpid() and "SafetyFilter" in names  # built inside the runner
        algo.stop()
    finally:
        ray.shutdown()


def test_episode_fields_are_what_the_rows_record():
    fields = {f.name for f in dataclasses.fields(Episode)}
    grid = build_grid({"method": ["cbf"]})
    assert set(dataclasses.asdict(grid.cells[0].episode)) == fields


def test_the_example_sweep_file_is_valid():
    from agents.sweep import load_spec

    path = Path(__file__).parents[1] / "docs" / "sweep" / "example.yaml"
    grid = build_grid(load_spec(path), path.parent)
    assert len(grid.cells) == 5 * 4 * 2 * 2 * 3
    nominal, heavy, buoyant = (c.episode for c in grid.cells[:3])
    assert nominal.mismatch == () and nominal.map_center_error == 0.05
    assert heavy.mismatch == (("damping", 0.8), ("inertia", 1.2))
    assert buoyant.mismatch == (("buoyancy", 1.05),)
