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


@pytest.mark.parametrize("mismatch", [(), (("damping", 0.8), ("inertia", 1.2))])
def test_the_lookahead_filter_keeps_clear_where_rcbf_is_driven_in(mismatch):
    """vrcbf on the case above: the same robust rows over a 4 s look-ahead see the drift
    coming and steer across the current while the thrust still can (rcbf enters by about
    3 cm there without the mismatch)."""
    conditions = dataclasses.replace(CASE, mismatch=mismatch)
    episode = Episode("mpc", "vrcbf", seed=7, conditions=conditions, hold_at_goal=True)
    record = run_episode(episode, SafetyCache())
    assert record.steps == 2400
    assert not record.collided
    assert record.min_clearance > 0.0


def test_rcbf_warns_before_its_rows_fail():
    """The early warning: on the case above the plan foresees failing rows (a later state's)
    before the next state's fail, and the record says how long before."""
    episode = Episode("mpc", "rcbf", seed=7, conditions=CASE, hold_at_goal=True)
    record = run_episode(episode, SafetyCache())
    summary = record.summary()
    assert summary["warning_steps"] == int(record.warning.sum()) > 0
    failing_now = np.isfinite(record.foresight) & ~record.warning
    first = int(np.argmax(failing_now))
    assert failing_now.any() and record.warning[:first].any()
    assert summary["warning_lead"] is not None and summary["warning_lead"] >= 0.0
    # a warning always names a horizon: how far ahead the failing state lies
    assert np.all(record.foresight[record.warning] > 0.05 - 1e-12)
    assert np.all(record.foresight[record.warning] <= 0.4 + 1e-9)
