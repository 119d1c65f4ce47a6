"""The do-mpc baseline of the safety filter (benchmarks/dompc_filter.py) solves the project's
problem: its first input agrees with the project's ipopt reference on a closed loop."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("do_mpc")

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from dompc_filter import DoMPCFilter, closed_loop_problems  # noqa: E402

from safety.mpc import MPCConfig, ProblemSpec, SafeMPC  # noqa: E402

FIRST, LAST = 124, 140
"""Steps of the default scenario's loop where the go-to-goal proposal starts heading into an
obstacle's robust margin: the filter goes from passing the proposal through to overruling it."""


@pytest.fixture(scope="module")
def loop():
    problems, env = closed_loop_problems(LAST + 1)
    return problems[FIRST:], env


def test_first_input_agrees_with_the_project_ipopt_on_a_closed_loop(loop):
    problems, env = loop
    tau_max = env.bounds.tau_max_array
    n_obstacles = len(env.map_radii)
    assert all(int(p.active.sum()) == n_obstacles for p in problems)
    dm = DoMPCFilter(env.vehicle, env.dt, env.bounds, n_obstacles, "rcbf")
    config = MPCConfig(solver="ipopt", compile=False)
    ref = SafeMPC(ProblemSpec(env.vehicle, env.dt, "rcbf", "filter", env.bounds, config))
    diffs, moved = [], []
    for problem in problems:  # in order: each solver warm-starts from its previous solve
        u0, seconds, success, iterations = dm.solve(problem)
        sol = ref.solve(problem)
        assert success and sol.success
        assert iterations > 0 and seconds > 0
        assert np.all(np.abs(u0) <= tau_max * (1 + 1e-8))
        diffs.append(np.max(np.abs(u0 - sol.u0) / tau_max))
        moved.append(np.max(np.abs(sol.u0 - problem.u_prop) / tau_max))
    assert max(diffs) <= 0.01, diffs
    # the comparison means something: most of these steps project the proposal, some hard
    assert sum(m > 0.01 for m in moved) >= len(problems) // 2, moved
    assert max(moved) > 0.5, moved


def test_spare_obstacles_are_inactive_and_too_many_are_refused(loop):
    problems, env = loop
    tau_max = env.bounds.tau_max_array
    n = len(env.map_radii)
    four = DoMPCFilter(env.vehicle, env.dt, env.bounds, n, "rcbf")
    six = DoMPCFilter(env.vehicle, env.dt, env.bounds, n + 2, "rcbf")
    for problem in problems[-2:]:
        a, b = four.solve(problem)[0], six.solve(problem)[0]
        np.testing.assert_allclose(a / tau_max, b / tau_max, atol=1e-4)
    crowded = dataclasses.replace(problems[-1], active=np.ones_like(problems[-1].active))
    with pytest.raises(
        ValueError, match=f"holds {n} obstacles, the problem has {crowded.active.size} active"
    ):
        four.solve(crowded)
