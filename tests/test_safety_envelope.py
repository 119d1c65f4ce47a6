"""The robust CBF off the tuned layout: random layouts at 1.5x the paper's current.

At 1.5x the current pushes with 42 N horizontally against about 25 N of thrust, so near its
peak no input within the bounds can meet the robust rows (eqs. 25-28) and the guarantee of
Theorem 1 lapses: the planner may then enter a sphere. What must hold wherever it does is
that the rows had already failed: the safety layer never enters an obstacle while its rows
were satisfiable, and it reports the steps where they were not (``cbf_slack_steps``). The
paper's default scenario at its design amplitude cannot show this. Layout ``random:93`` at
1.5x, seed 7, is a case where the rows fail for a while (the planner keeps clear by about
6 cm); layout ``random:16`` with model mismatch, one where the planner is driven in.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.episode import Conditions, Episode, SafetyCache, run_episode
from safety.mpc import MPCConfig
from safety.report import CBF_SLACK_TOL

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from replay_filter_episode import load_episode, replay  # noqa: E402

CASE = Conditions(scenario="random:93", disturbance_scale=1.5)
MISMATCH = (("damping", 0.8), ("inertia", 1.2))


@pytest.mark.parametrize(
    ("scenario", "seed", "mismatch", "deepest"),
    [("random:93", 7, (), 0.0), ("random:16", 0, MISMATCH, -0.08)],
)
def test_beyond_the_thrust_envelope_rcbf_enters_only_after_its_rows_failed(
    scenario, seed, mismatch, deepest
):
    conditions = dataclasses.replace(CASE, scenario=scenario, mismatch=mismatch)
    episode = Episode("mpc", "rcbf", seed=seed, conditions=conditions, hold_at_goal=True)
    record = run_episode(episode, SafetyCache())
    infeasible = record.cbf_slack > CBF_SLACK_TOL
    assert infeasible.any()  # the current outran the thrust: the rows could not hold
    assert record.summary()["cbf_slack_steps"] == int(infeasible.sum())
    inside = np.flatnonzero((record.clearance[1:] < 0).any(axis=1))
    if inside.size:  # the first step that ends inside an obstacle follows a failed row
        assert infeasible[: inside[0] + 1].any()
    assert record.steps == 2400
    # how deep it may go: a regression guard (measured with the planner's defaults: +0.060 m,
    # and -0.064 m on the second case)
    assert record.min_clearance > deepest


@pytest.mark.parametrize("repair_iterations", [0, None])
def test_the_lookahead_filter_repairs_a_plan_its_linearisation_misjudged(repair_iterations):
    """At the paper's amplitude, with the current's peak shifted onto the approach to B, the
    current pushes from B towards the sphere beside it harder than the thrust can oppose.
    One Gauss-Newton step a step over vrcbf's long stages let the policy close in until no
    input met the rows, 1.9 s before contact, and the vehicle entered by 13 mm; the oracle,
    handed the state even then, keeps clear (``benchmarks/replay_filter_episode.py``).
    Iterating where the model's prediction breaks a row keeps the filter out, and it
    iterates on a few percent of the steps."""
    episode = load_episode()  # tests/data/vrcbf_training_episode.npz
    out, *_ = replay(episode, "vrcbf", MPCConfig(repair_iterations=repair_iterations))
    least, repaired = out["least clearance (m)"], out["repaired steps"]
    assert len(episode.proposals) == 1800 and episode.method == "vrcbf"
    if repair_iterations == 0:  # the case still shows what the repair is for
        assert least < 0.0 and repaired == 0
    else:
        assert least > 0.0  # measured +0.051 m
        assert 0 < repaired < 0.1 * 1800


@pytest.mark.parametrize("mismatch", [(), MISMATCH])
def test_the_lookahead_filter_keeps_clear_where_rcbf_is_driven_in(mismatch):
    """vrcbf on the first case above: the same robust rows over a 4 s look-ahead see the
    drift coming and steer across the current while the thrust still can."""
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


@pytest.mark.parametrize(
    ("layout", "seed", "solver", "mismatch"),
    [
        (18, 1, "rti", ()),
        (35, 3, "rti", ()),
        (21, 0, "rti", MISMATCH),
        # ipopt's episode takes about ten times the real-time one; tests/test_slack_form.py
        # holds the slack form on ipopt in CI
        pytest.param(18, 1, "ipopt", (), marks=pytest.mark.slow),
    ],
)
def test_rcbf_keeps_clear_where_only_a_shared_slack_let_it_in(layout, seed, solver, mismatch):
    """Random layouts at 1.5x where some rows cannot hold for a while: rcbf keeps clear
    with both solvers (the older ipopt-only rcbf: +0.041 m and +0.082 m on the first two).
    With one slack per stage shared by all its CBF rows, the real-time solver's plan used
    the slack that a failing row needed to relax its neighbours' rows too, and entered a
    sphere (-0.083 m, -0.027 m and, with the mismatch, -0.146 m)."""
    conditions = dataclasses.replace(
        CASE, scenario=f"random:{layout}", solver=solver, mismatch=mismatch
    )
    episode = Episode("mpc", "rcbf", seed=seed, conditions=conditions, hold_at_goal=True)
    record = run_episode(episode, SafetyCache())
    assert record.steps == 2400
    assert (record.cbf_slack > CBF_SLACK_TOL).any(), "the case needs the soft form"
    assert record.min_clearance > 0.01


# the one-iteration half shows the mechanism; the default half is the regression guard
@pytest.mark.parametrize("iterations", [pytest.param(1, marks=pytest.mark.slow), None])
def test_a_second_gauss_newton_iteration_keeps_the_planner_on_the_converged_path(iterations):
    """random:93 at 1.5x, seed 6: while the current's estimate moves fast, one real-time
    iteration a step trails the converged plan; the vehicle takes another path and is driven
    into a sphere (-0.052 m). The planner's default, two iterations a step, keeps +0.071 m
    (ipopt: +0.081 m)."""
    from agents.evaluate import rollout
    from agents.mpc_policy import PLANNER_MPC, MPCPolicy

    episode = Episode("mpc", "rcbf", seed=6, conditions=CASE, hold_at_goal=True)
    if iterations is None:  # the user's path: the planner's own settings
        assert PLANNER_MPC.rti_iterations == 2
        record = run_episode(episode, SafetyCache())
    else:
        env = episode.make_env()
        config = dataclasses.replace(PLANNER_MPC, rti_iterations=iterations)
        record = rollout(env, MPCPolicy(env, "rcbf", mpc_config=config), seed=6)
        env.close()
    assert record.steps == 2400
    assert (record.cbf_slack > CBF_SLACK_TOL).any(), "the case needs the soft form"
    if iterations == 1:
        assert record.min_clearance < -0.03
    else:
        assert record.min_clearance > 0.05
