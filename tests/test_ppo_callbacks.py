"""The safety metrics a run logs and the success-driven curriculum of the success radius."""

from __future__ import annotations

import dataclasses
import types

import numpy as np
import pytest
from stable_baselines3.common.logger import configure

from agents.ppo.callbacks import SafetyMetricsCallback
from safety.report import SafetyReport

NEUTRAL = SafetyReport(
    method="rcbf", layer="filter", applied=np.zeros(4), proposed=np.zeros(4), intervened=False,
    success=True, status="Solve_Succeeded", fallback=None, cbf_slack=0.0, x_hat=np.zeros(8),
    w_f=np.zeros(8), e_h=np.zeros(1), e_grad=np.zeros(1), predicted_path=np.zeros((9, 3)),
    slots=np.zeros(1, int), reach=1.0, slot_overflow=False, clearance=1.0, solve_time=0.0,
    mhe_time=0.0, mpc_time=0.0, mpc_iterations=1, qp_iterations=3, soft=False, failures=0,
    interventions=0, slot_overflows=0, env_reward=0.0,
)  # fmt: skip


def _filter(**fields) -> dict:
    """A filter's ``info["filter"]`` with ``fields`` changed from a step that did nothing."""
    return dataclasses.replace(NEUTRAL, **fields).as_info()


def test_safety_callback_computes_the_rates():
    cb = SafetyMetricsCallback()
    logger = configure(None, [])
    cb.model = types.SimpleNamespace(logger=logger)
    step = {"cost": 0.0, "filter": _filter(intervened=True), "collisions": [], "cbf_breach": 0.3}
    hit = {
        "cost": 1.0,
        "filter": _filter(success=False, interventions=3, cbf_slack=0.2),
        "collisions": [0],
    }
    goal = {
        "cost": 0.0,
        "filter": _filter(interventions=1),
        "collisions": [],
        "is_success": True,
    }
    for infos, dones in (([step, hit], [False, True]), ([goal, step], [True, False])):
        cb.locals = {"infos": infos, "dones": np.array(dones)}
        cb._on_step()
    cb._on_rollout_end()
    got = logger.name_to_value
    assert got["safety/cost_rate"] == pytest.approx(0.25)
    assert got["safety/cbf_breach_rate"] == pytest.approx(0.15)  # two steps of 0.3 in four
    assert got["safety/intervention_rate"] == pytest.approx(0.5)
    assert got["safety/solver_failure_rate"] == pytest.approx(0.25)
    assert got["safety/episode_success_rate"] == pytest.approx(0.5)
    assert got["safety/episode_collision_rate"] == pytest.approx(0.5)
    assert got["safety/episode_interventions"] == pytest.approx(2.0)
    assert cb.history[-1]["safety/episodes"] == 2.0
    assert got["safety/collision_episodes_total"] == 1.0 and got["safety/env_steps"] == 4.0
    assert got["safety/cbf_slack_steps_total"] == 1.0  # the step whose rows took slack
    assert got["safety/safe_resets_total"] == 0.0
    reset = dict(step, filter=_filter(cbf_slack=0.2), safe_reset=True)
    cb.locals = {"infos": [reset, dict(step, safe_reset=True)], "dones": np.array([True, False])}
    cb._on_step()  # only an episode that ended so counts
    cb._on_rollout_end()
    assert got["safety/safe_resets_total"] == 1.0 and got["safety/collision_episodes_total"] == 1.0
    assert got["safety/filtered_collision_episodes_total"] == 1.0
    alone = {"cost": 1.0, "collisions": [0]}  # an env of the phase without the filter
    cb.locals = {
        "infos": [alone, dict(goal, filter=_filter(interventions=4))],
        "dones": np.array([True, True]),
    }
    cb._on_step()
    cb._on_rollout_end()
    assert got["safety/collision_episodes_total"] == 2.0
    assert got["safety/filtered_collision_episodes_total"] == 1.0  # behind the filter only
    assert got["safety/episode_interventions"] == 4.0  # per episode behind the filter
    assert got["safety/env_steps"] == 8.0
    # a decision held for 5 steps (ActionRepeat) counts its 5 steps
    held = dict(
        step,
        repeat={
            "steps": 5,
            "cost": 2.0,
            "interventions": 4,
            "solver_failures": 1,
            "cbf_slack_steps": 2,
            "solve_time": 0.5,
            "cbf_breach": 1.0,
        },
    )
    cb.locals = {"infos": [held], "dones": np.array([False])}
    cb._on_step()
    cb._on_rollout_end()
    assert got["safety/intervention_rate"] == pytest.approx(0.8)
    assert got["safety/cost_rate"] == pytest.approx(0.4)
    assert got["safety/cbf_breach_rate"] == pytest.approx(0.2)  # the decision's sum, per step
    assert got["safety/solver_failure_rate"] == pytest.approx(0.2)
    assert got["safety/cost_total"] == 4.0 and got["safety/env_steps"] == 13.0
    assert got["safety/filter_time_s"] == pytest.approx(0.5)
    assert got["safety/cbf_slack_steps_total"] == 4.0


def test_the_success_driven_curriculum_shrinks_after_enough_successes():
    from agents.ppo.callbacks import GOAL_TOLERANCE_WINDOW, GoalToleranceCallback

    calls = []
    cb = GoalToleranceCallback(start=1.0, end=0.5, threshold=0.6)
    env = types.SimpleNamespace(env_method=lambda *a: calls.append(a))
    cb.model = types.SimpleNamespace(get_env=lambda: env)

    def finish(successes: int, failures: int, radius: float = None) -> None:
        radius = cb.tolerance if radius is None else radius
        infos = [{"goal_tolerance": radius, "is_success": True}] * successes
        infos += [{"goal_tolerance": radius, "is_success": False}] * failures
        cb.locals = {"infos": infos, "dones": np.ones(len(infos), dtype=bool)}
        cb._on_step()

    cb._on_training_start()
    assert calls == [("set_goal_tolerance", 1.0)]
    finish(5, 4)  # 9 episodes: too few to decide
    assert cb.tolerance == 1.0
    finish(1, 0, radius=2.0)  # an episode begun at another radius does not count
    assert cb.tolerance == 1.0
    finish(1, 0)  # 6 of 10 reached B: shrink by the factor
    assert cb.tolerance == pytest.approx(0.8) and calls[-1] == ("set_goal_tolerance", 0.8)
    finish(5, 5)  # 5 of 10: below the threshold
    assert cb.tolerance == pytest.approx(0.8)
    finish(GOAL_TOLERANCE_WINDOW, 0)
    assert cb.tolerance == pytest.approx(0.64)
    for _ in range(3):
        finish(GOAL_TOLERANCE_WINDOW, 0)
    assert [r for _, r in cb.changes] == pytest.approx([0.8, 0.64, 0.512, 0.5])  # not below end


def test_old_phase_records_count_every_collision_of_a_filtered_phase_as_behind_the_filter():
    from agents.ppo.trainer import filtered_collision_episodes

    assert filtered_collision_episodes({"use_filter": True, "collision_episodes": 3}) == 3
    assert filtered_collision_episodes({"use_filter": False, "collision_episodes": 3}) == 0
    mixed = {"use_filter": True, "collision_episodes": 5, "filtered_collision_episodes": 1}
    assert filtered_collision_episodes(mixed) == 1
