"""The typed safety report: one record per step for the filter and the planner, whose dict
view is ``info["filter"]``."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import auv_gym  # noqa: F401
from agents.evaluate import rollout
from agents.mpc_policy import MPCPolicy
from agents.scripted import GoToGoalPolicy
from safety import SafetyFilter
from safety.report import CBF_SLACK_TOL, SafetyReport

FILTER_KEYS = [  # the keys of info["filter"], in order: what Gymnasium users read
    "status", "success", "fallback", "solve_time", "mhe_time", "mpc_time", "mpc_iterations",
    "qp_iterations", "soft", "cbf_slack", "x_hat", "w_f", "e_h", "e_grad", "slots", "reach",
    "slot_overflow", "predicted_path", "clearance", "foresight", "warning", "proposed", "applied",
    "intervened", "failures",
    "interventions", "slot_overflows", "method", "env_reward",
]  # fmt: skip


@pytest.fixture(scope="module")
def filtered_steps():
    env = SafetyFilter(gym.make("AUVObstacle-v0"), method="rcbf", intervention_penalty=0.1)
    policy = GoToGoalPolicy(env)
    obs, _ = env.reset(seed=0)
    steps = []
    for _ in range(5):
        action, _ = policy.predict(obs)
        obs, reward, _, _, info = env.step(action)
        steps.append((env.last_report, info, reward))
    env.close()
    return steps


def _same(a: SafetyReport, b: SafetyReport) -> None:
    for f in dataclasses.fields(SafetyReport):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=f.name)
        else:
            assert x == y, f.name


def test_the_filters_info_is_the_dict_view_of_its_report(filtered_steps):
    for report, info, reward in filtered_steps:
        assert list(info["filter"]) == FILTER_KEYS
        assert report.layer == "filter" and report.method == "rcbf"
        _same(SafetyReport.from_info(info["filter"]), report)
        np.testing.assert_array_equal(info["filter"]["applied"], report.applied)
        penalty = 0.1 * float(np.sum((report.applied - report.proposed) ** 2))
        assert reward == pytest.approx(report.env_reward - penalty)
    assert [r.interventions for r, _, _ in filtered_steps] == sorted(
        r.interventions for r, _, _ in filtered_steps
    )


def test_the_clearance_is_the_estimates_to_the_nearest_robust_surface(filtered_steps):
    from auv_gym.scenario import make_scenario
    from safety.slots import robust_radius

    scenario = make_scenario("paper")
    centers = np.array([o.center for o in scenario.obstacles])
    radii = np.array([o.radius for o in scenario.obstacles])
    for report, _, _ in filtered_steps:
        shells = robust_radius(radii, report.e_h)
        want = np.min(np.linalg.norm(centers - report.x_hat[:3], axis=1) - shells)
        assert report.clearance == pytest.approx(want, abs=1e-12)


def test_rows_infeasible_reads_the_slack_against_the_tolerance(filtered_steps):
    report = filtered_steps[0][0]
    assert not dataclasses.replace(report, cbf_slack=0.0).rows_infeasible
    assert not dataclasses.replace(report, cbf_slack=CBF_SLACK_TOL).rows_infeasible
    assert dataclasses.replace(report, cbf_slack=2 * CBF_SLACK_TOL).rows_infeasible


def test_a_missing_entry_is_named(filtered_steps):
    view = dict(filtered_steps[0][1]["filter"])
    del view["w_f"]
    with pytest.raises(KeyError, match="w_f"):
        SafetyReport.from_info(view)


def test_the_planner_emits_the_same_report():
    env = gym.make("AUVObstacle-v0")
    policy = MPCPolicy(env, method="rcbf")
    record = rollout(env, policy, seed=0, max_steps=3)
    report = policy.last_report
    assert report.layer == "mpc" and report.proposed is None and not report.intervened
    tau_max = env.unwrapped.bounds.tau_max_array
    np.testing.assert_allclose(report.applied, record.tau[-1] / tau_max, rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(record.w_f[-1], report.w_f)
    assert record.solve_time[-1] == report.solve_time
    view = report.as_info()
    assert "proposed" not in view and "intervened" not in view
    assert list(view) == FILTER_KEYS[: FILTER_KEYS.index("proposed")]
    env.close()
