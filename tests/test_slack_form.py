"""The soft form of the safe MPC (eq. 30e-g): where some CBF rows cannot hold, each row has its
own slack, so a row that cannot hold relaxes no other row.

The case: the vehicle runs at 1 m/s towards sphere A, 5 cm from its surface, too close to
brake in time, so A's rows need slack at every stage. Sphere B lies 3 cm to its side and the
goal lies beyond B, so the cost pulls the plan towards B. B's rows can hold, and with a slack
per row they do, exactly, on both solvers. With one slack per stage shared by all its CBF
rows (the real-time solver's form before), the slack that A needs relaxed B's rows for free
and the plan came to 5 mm of B instead of 18 mm.
"""

from __future__ import annotations

import numpy as np
import pytest

from auv_gym.params import InputBounds, get_vehicle
from safety.mpc import MPCConfig, MPCProblem, ProblemSpec, SafeMPC
from safety.ocp import CBF_SLACK_TOL, N_SPEED_ROWS
from safety.rti import soft_slack_map

K = MPCConfig().obstacle_slots
GAP_A, GAP_B, RADIUS_B = 0.05, 0.03, 0.5
CENTER_B = np.array([0.0, GAP_B + RADIUS_B, 0.0])


def the_problem() -> MPCProblem:
    centers, radii, active = np.tile([50.0, 50.0, 50.0], (K, 1)), np.full(K, 0.3), np.zeros(K)
    centers[0], active[0] = [GAP_A + 0.3, 0.0, 0.0], 1.0
    centers[1], radii[1], active[1] = CENTER_B, RADIUS_B, 1.0
    x0 = np.zeros(8)
    x0[4] = 1.0  # surge, straight at A
    return MPCProblem(
        x0=x0,
        goal=np.array([0.0, 5.0, 0.0]),
        goal_heading=0.0,
        centers=centers,
        radii=radii,
        active=active,
        w_f=np.zeros(8),
        e_h=np.zeros(K),
        e_grad=np.zeros(K),
        u_prop=np.zeros(4),
    )


@pytest.mark.parametrize("solver", ["rti", "ipopt"])
def test_a_row_that_cannot_hold_relaxes_no_other(solver):
    spec = ProblemSpec(
        get_vehicle("bluerov2_heavy"), 0.05, "dcbf:0.1", "track", InputBounds(),
        MPCConfig(solver=solver),
    )  # fmt: skip
    solution = SafeMPC(spec).solve(the_problem())
    assert solution.success
    slack = np.asarray(solution.cbf_slack).reshape(-1, K)
    assert np.all(slack[:, 0] > 1e-3), "A's rows cannot hold at any stage"
    assert np.all(slack[:, 1] <= CBF_SLACK_TOL), "B's rows hold, whatever A's need"
    X = solution.X if solution.X.shape[0] == 8 else solution.X.T
    clearance_b = np.linalg.norm(X[:3] - CENTER_B[:, None], axis=0) - RADIUS_B
    # the plan keeps B's DCBF decay from 3 cm (ipopt and the real-time solver: 18 mm)
    assert clearance_b.min() > 0.015


def test_each_row_has_its_own_slack():
    """The real-time solver's slack map: every CBF row its own slack, every speed row that of
    its axis (one slack serves both signs of an axis's bound, as in the ipopt form)."""
    N = 3
    E = soft_slack_map(N, K)
    rows_per_stage = N_SPEED_ROWS + K
    assert E.shape == (rows_per_stage * N, (K + 3) * N)
    assert np.all(E.sum(axis=1) == 1.0), "every row has exactly one slack"
    cbf = np.concatenate([np.arange(k * rows_per_stage + N_SPEED_ROWS, (k + 1) * rows_per_stage)
                          for k in range(N)])  # fmt: skip
    assert np.all(E[cbf].sum(axis=0)[: N * K] == 1.0), "no two CBF rows share a slack"
    speed_columns = E[np.setdiff1d(np.arange(E.shape[0]), cbf)][:, N * K :]
    assert np.all(speed_columns.sum(axis=0) == 2.0), "each speed slack serves +/- of one axis"
