"""PPO-Lagrangian (agents/ppo/lagrangian.py): the dual ascent, the penalised reward, the
wrapper that applies it, and a tiny training that updates lambda from the episodes' cost."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from ppo_common import TINY, progress_rows, tiny_settings

from agents.ppo.envs import EnvRole, make_env
from agents.ppo.lagrangian import (
    CostPenalty,
    LagrangeMultiplier,
    decision_cost,
    penalised_reward,
)
from agents.ppo.settings import TrainSettings
from agents.ppo.trainer import train
from agents.wrappers import ActionRepeat

GRAZE = {**TINY, "name": "graze", "obstacles": [{"center": [0.5, 0.0, 0.0], "radius": 0.39}]}
"""An obstacle 0.11 m ahead of A: the untrained policy's first episodes enter it."""


def adam_ascent(lam: float, lr: float, costs, limit: float) -> list[float]:
    """The reference: Adam (Kingma & Ba 2015, beta1 0.9, beta2 0.999, eps 1e-8) on the loss
    -lambda (J_c - d), projected onto lambda >= 0 after each step."""
    m = v = 0.0
    out = []
    for t, cost in enumerate(costs, start=1):
        g = -(cost - limit)
        m, v = 0.9 * m + 0.1 * g, 0.999 * v + 0.001 * g * g
        m_hat, v_hat = m / (1 - 0.9**t), v / (1 - 0.999**t)
        lam = max(0.0, lam - lr * m_hat / (np.sqrt(v_hat) + 1e-8))
        out.append(lam)
    return out


def test_dual_ascent_against_a_reference_adam():
    lam = LagrangeMultiplier(limit=5.0, lr=0.1)
    costs = [25.0, 10.0, 300.0, 0.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 40.0]
    got = [lam.update(c, decisions=10 * (k + 1)) for k, c in enumerate(costs)]
    assert got == pytest.approx(adam_ascent(0.0, 0.1, costs, 5.0), abs=1e-12)
    assert got[0] == pytest.approx(0.1)  # Adam's first step is lr, whatever the violation
    assert max(np.diff([0.0, *got])) <= 0.1 + 1e-9  # a cost of 300 moves it by lr at most
    assert lam.history[:2] == [(10, 25.0, pytest.approx(got[0])), (20, 10.0, pytest.approx(got[1]))]


def test_lambda_never_goes_negative():
    rng = np.random.default_rng(0)
    lam = LagrangeMultiplier(limit=5.0, lr=0.3, value=1.0)
    for cost in rng.exponential(5.0, size=500):
        assert lam.update(float(cost)) >= 0.0
    assert min(v for _, _, v in lam.history) == 0.0  # it reached the bound and held there


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(limit=-1.0, lr=0.1), "limit must be a finite number >= 0"),
        (dict(limit=5.0, lr=0.0), "lr must be positive"),
        (dict(limit=5.0, lr=0.1, value=-0.5), "value must be a finite number >= 0"),
    ],
)
def test_multiplier_refuses_bad_settings(kwargs, message):
    with pytest.raises(ValueError, match=message):
        LagrangeMultiplier(**kwargs)


def test_penalised_reward():
    assert penalised_reward(1.0, 0.0, 0.0) == 1.0
    assert penalised_reward(1.0, 5.0, 0.0) == 1.0  # lambda 0: the reward alone
    assert penalised_reward(1.0, 1.0, 2.0) == pytest.approx((1.0 - 2.0) / 3.0)
    assert penalised_reward(0.5, 5.0, 1.0) == pytest.approx((0.5 - 5.0) / 2.0)
    # a large lambda: the reward's weight fades, the cost's tends to -c
    assert penalised_reward(1.0, 1.0, 1e6) == pytest.approx(-1.0, abs=1e-5)


def test_the_cost_of_a_decision_is_the_sum_over_its_repeated_steps():
    assert decision_cost({"cost": 1.0}) == 1.0
    assert decision_cost({"cost": 1.0, "repeat": {"cost": 4.0}}) == 4.0
    assert decision_cost({}) == 0.0


def test_cost_penalty_wrapper_penalises_each_decision_and_reports_the_episode_cost():
    base = gym.make("AUVObstacle-v0", scenario=GRAZE, max_episode_steps=40)
    env = CostPenalty(ActionRepeat(base, 4), 0.0)
    env.set_lagrange_multiplier(0.5)
    env.reset(seed=0)
    total, costs = 0.0, 0.0
    full_ahead = np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32)
    for _ in range(10):
        _, reward, terminated, truncated, info = env.step(full_ahead)
        cost = info["repeat"]["cost"]
        costs += cost
        total += cost
        expected = (info["reward_unpenalised"] - 0.5 * cost) / 1.5
        assert reward == pytest.approx(expected)
        if terminated or truncated:
            break
    assert terminated or truncated
    assert costs > 0  # full ahead from A into the sphere
    assert info["episode_cost"] == pytest.approx(total)
    with pytest.raises(ValueError, match="finite number >= 0"):
        env.set_lagrange_multiplier(-1.0)


def test_the_penalty_sits_outside_the_monitor_and_not_in_ghost_pretraining(tmp_path):
    settings = tiny_settings(tmp_path, use_filter=False)
    settings.cost_limit = 5.0
    env = make_env(settings, role=EnvRole())()
    assert isinstance(env, CostPenalty)
    assert type(env.env).__name__ == "Monitor"
    assert not isinstance(make_env(settings, role=EnvRole(evaluation=True))(), CostPenalty)
    settings.use_filter, settings.pretrain_fraction = True, 0.5
    settings.pretrain_ignore_obstacles = True  # ghosts in pre-training
    assert not isinstance(make_env(settings, role=EnvRole(use_filter=False))(), CostPenalty)
    settings.pretrain_ignore_obstacles = False
    assert isinstance(make_env(settings, role=EnvRole(use_filter=False))(), CostPenalty)


@pytest.mark.parametrize(
    "changes, message",
    [
        (dict(cost_limit=-1.0), "cost_limit must be a number of steps >= 0"),
        (dict(cost_limit=5.0, algorithm="sac"), "cost_limit .PPO-Lagrangian. needs algorithm"),
        (dict(lagrangian_lr=0.0), "lagrangian_lr must be positive"),
        (dict(lagrangian_init=-0.1), "lagrangian_init must be >= 0"),
    ],
)
def test_settings_refuse_bad_lagrangian_values(changes, message):
    with pytest.raises(ValueError, match=message):
        TrainSettings(**changes).validate()


def test_the_run_name_says_lagrangian():
    assert TrainSettings().run_name(1000) == "ppo_rcbf-filter_paper_s0_1000"
    name = TrainSettings(use_filter=False, cost_limit=5.0).run_name(1000)
    assert name == "ppo_no-filter_lag5_paper_s0_1000"
    name = TrainSettings(cost_limit=5, lagrangian_lr=0.05, lagrangian_init=1.0).run_name(10)
    assert name.startswith("ppo_rcbf-filter_lag5-lr0.05-init1_")


def test_tiny_lagrangian_training_updates_lambda_from_the_episode_costs(tmp_path):
    settings = tiny_settings(tmp_path, use_filter=False)
    settings.scenario = GRAZE
    settings.total_timesteps = 384
    settings.terminate_on_collision = False
    settings.reward_weights = {"collision": 0.0}  # the cost enters through lambda only
    settings.cost_limit, settings.lagrangian_lr, settings.lagrangian_init = 1.0, 0.1, 0.2
    model = train(settings)
    saved = json.loads((model.parent / "settings.json").read_text())
    (phase,) = saved["phases"]
    history = phase["lagrange_multiplier_history"]
    assert len(history) == 3  # one update per rollout of 2 x 64 steps, each ending episodes
    costs = [entry["mean_episode_cost"] for entry in history]
    want = adam_ascent(0.2, 0.1, costs, 1.0)  # the projected dual ascent, step by step
    assert [entry["lagrange_multiplier"] for entry in history] == pytest.approx(want)
    assert phase["lagrange_multiplier_final"] == pytest.approx(want[-1])
    assert phase["steps_inside_obstacles"] > 0
    rows = progress_rows(model.parent)
    assert [float(r["safety/lagrange_multiplier"]) for r in rows] == pytest.approx(
        [e["lagrange_multiplier"] for e in history]
    )
    assert [float(r["safety/episode_cost"]) for r in rows] == pytest.approx(
        [e["mean_episode_cost"] for e in history]
    )
    assert "_lag1-lr0.1-init0.2_" in model.parent.name and saved["cost_limit"] == 1.0
