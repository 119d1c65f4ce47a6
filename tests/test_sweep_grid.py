"""The grid of a sweep: factors, cells, defaults, the example file (agents/sweep/grid.py)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from agents.episode import MISMATCH_KEYS, Conditions, Episode
from agents.sweep import FACTORS, SweepError, build_grid, load_spec
from auv_gym.disturbances import SinusoidalDisturbance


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
    ep, c = cell.episode, cell.episode.conditions
    assert (ep.agent, ep.method, ep.seed, c.scenario) == ("scripted+filter", "rcbf", 1, "random:4")
    assert c.mismatch == (("inertia", 1.2),) and c.omega == pytest.approx(2 * np.pi / 80)
    mpc = next(c for c in grid.cells if c.factors["method"] == "dcbf:0.1")
    assert (mpc.episode.agent, mpc.episode.method) == ("mpc", "dcbf:0.1")


def test_cells_cross_the_grid_and_the_default_is_the_papers_current():
    grid = build_grid({"seed": [0, 1], "cells": [{"method": "cbf"}, {"amplitude_scale": 2}]})
    assert [
        (c.factors["method"], c.factors["amplitude_scale"], c.factors["seed"]) for c in grid.cells
    ] == [("cbf", 1.0, 0), ("rcbf", 2, 0), ("cbf", 1.0, 1), ("rcbf", 2, 1)]
    first = grid.cells[0].episode.conditions
    assert (first.omega, first.yaw_noise_std, first.amplitude_scale) == (0.08, 0.1, 1.0)


def test_the_same_cell_twice_is_refused():
    with pytest.raises(SweepError, match="'rcbf' and 'mpc' make the same cell"):
        build_grid({"method": ["rcbf", "mpc"]})  # mpc runs the filter_method, rcbf


def test_episode_fields_are_what_the_rows_record():
    fields = {f.name for f in dataclasses.fields(Episode)} - {"conditions"}
    fields |= {f.name for f in dataclasses.fields(Conditions)}
    grid = build_grid({"method": ["cbf"]})
    assert set(grid.cells[0].episode.flat()) == fields


def test_the_example_sweep_file_is_valid():
    path = Path(__file__).parents[1] / "docs" / "sweep" / "example.yaml"
    grid = build_grid(load_spec(path), path.parent)
    assert len(grid.cells) == 5 * 4 * 2 * 2 * 3
    nominal, heavy, buoyant = (c.episode.conditions for c in grid.cells[:3])
    assert nominal.mismatch == () and nominal.map_center_error == 0.05
    assert heavy.mismatch == (("damping", 0.8), ("inertia", 1.2))
    assert buoyant.mismatch == (("buoyancy", 1.05),)


def test_the_factors_defaults_are_those_of_the_disturbance_and_the_mismatch():
    paper = SinusoidalDisturbance()
    assert FACTORS["omega"].default == paper.omega == 0.08
    assert FACTORS["yaw_noise_std"].default == paper.yaw_noise_std == 0.1
    plant = [name for name in FACTORS if name in MISMATCH_KEYS]
    assert plant == list(MISMATCH_KEYS) == ["inertia", "damping", "buoyancy"]
    assert all(FACTORS[name].default == 1.0 for name in plant)


def test_a_cells_key_is_the_hash_of_its_episode():
    """``--resume`` finds a finished cell by its key: the same cell keeps its key."""
    grid = build_grid({"method": ["rcbf"], "inertia": 1.2, "buoyancy": 1.05, "damping": 0.8})
    (cell,) = grid.cells
    mismatch = cell.episode.conditions.mismatch
    assert mismatch == (("buoyancy", 1.05), ("damping", 0.8), ("inertia", 1.2))
    assert cell.key == "0a7e407636607e63"
    assert build_grid({"method": ["cbf"]}).cells[0].key == "7907e4ad145c977e"
