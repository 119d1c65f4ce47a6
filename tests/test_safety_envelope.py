"""The robust CBF off the tuned layout: a random layout at 1.5x the paper's current.

At 1.5x the current pushes with 42 N horizontally against about 25 N of thrust, so near its
peak no input within the bounds can meet the robust rows (eqs. 25-28) and the guarantee of
Theorem 1 lapses: the planner may then enter a sphere. What must hold wherever it does is
that the rows had already failed: the safety layer never enters an obstacle while its rows
were satisfiable, and it reports the steps where they were not (``cbf_slack_steps``). The
paper's default scenario at its design amplitude cannot show this; layout ``random:93`` at
1.5x, seed 7, is a case where the planner is driven in (min clearance about -3 cm on the
real-time solver), with and without model mismatch.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from agents.episode import Conditions, Episode, SafetyCache, run_episode
from safety.report import CBF_SLACK_TOL

CASE = Conditions(scenario="random:93", disturbance_scale=1.5)


@pytest.mark.parametrize("mismatch", [(), (("damping", 0.8), ("inertia", 1.2))])
def test_beyond_the_thrust_envelope_rcbf_enters_only_after_its_rows_failed(mismatch):
    conditions = dataclasses.replace(CASE, mismatch=mismatch)
    episode = Episode("mpc", "rcbf", seed=7, conditions=conditions, hold_at_goal=True)
    record = run_episode(episode, SafetyCache())
    infeasible = record.cbf_slack > CBF_SLACK_TOL
    assert infeasible.any()  # the current outran the thrust: the rows could not hold
    inside = np.flatnonzero((record.clearance[1:] < 0).any(axis=1))
    if inside.size:  # the first step that ends inside an obstacle follows a failed row
        assert infeasible[: inside[0] + 1].any()
        assert record.summary()["cbf_slack_steps"] == int(infeasible.sum()) > 0
    assert record.steps == 2400
    # how deep it may go: a regression guard (measured: -0.029 m, and +0.034 m with the
    # mismatch, on the real-time solver)
    assert record.min_clearance > -0.06
