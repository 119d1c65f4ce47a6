"""The evaluation loop shared by every agent."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import auv_gym  # noqa: F401
from agents.evaluate import rollout, run_episodes
from agents.mpc_policy import MPCPolicy, unwrap_auv
from agents.scripted import GoToGoalPolicy, RandomPolicy
from safety import SafetyFilter

FREE = {"start": [0, 0, 0, 0], "goal": [2.0, 0, 0], "obstacles": []}
ONE = {
    "start": [0, 0, 0, 0],
    "goal": [3.0, 0, 0],
    "duration": 4.0,
    "obstacles": [{"center": [1.5, 0.0, 0.0], "radius": 0.5}],
}


def test_rollout_without_obstacles():
    env = gym.make("AUVObstacle-v0", scenario=FREE, disturbance="none")
    rec = rollout(env, GoToGoalPolicy(env), seed=0)
    s = rec.summary()
    assert s["reached_goal"] and s["min_clearance"] is None and s["collisions"] == []
    json.dumps(s, allow_nan=False)  # valid JSON


def test_rollout_records_consistent_arrays():
    env = gym.make("AUVObstacle-v0", scenario=ONE, max_episode_steps=80)
    rec = rollout(env, RandomPolicy(env.action_space, seed=1), seed=0)
    T = rec.steps
    assert rec.states.shape == (T + 1, 8) and rec.tau.shape == (T, 4)
    assert rec.clearance.shape == (T + 1, 1)
    assert np.all(np.isnan(rec.solve_time)), "no safety layer: no solve times"
    np.testing.assert_allclose(
        rec.clearance[:, 0], np.linalg.norm(rec.states[:, :3] - [1.5, 0, 0], axis=1) - 0.5
    )


def test_rollout_reads_the_filter_report():
    env = SafetyFilter(gym.make("AUVObstacle-v0", scenario=ONE, max_episode_steps=40))
    rec = rollout(env, GoToGoalPolicy(env), seed=0)
    assert np.all(np.isfinite(rec.solve_time)) and rec.solver_ok.all()
    assert np.all(rec.e_h >= 0) and np.all(np.isfinite(rec.w_f))


def test_same_seed_same_rollout_for_the_mpc_planner():
    def run():
        env = gym.make("AUVObstacle-v0", scenario=ONE, max_episode_steps=30)
        return rollout(env, MPCPolicy(env, "dcbf:0.1"), seed=4).states

    np.testing.assert_array_equal(run(), run())


def test_rollout_rejects_non_policies_and_unreadable_envs():
    env = gym.make("AUVObstacle-v0", scenario=ONE)
    with pytest.raises(TypeError, match="predict"):
        rollout(env, object(), seed=0)
    with pytest.raises(TypeError, match="AUVObstacle-v0"):
        unwrap_auv(gym.make("CartPole-v1"))


def _square(x: int) -> int:
    return x * x


def test_run_episodes_keeps_order_in_processes():
    assert run_episodes(_square, list(range(6)), workers=2, progress=False) == [
        0,
        1,
        4,
        9,
        16,
        25,
    ]
