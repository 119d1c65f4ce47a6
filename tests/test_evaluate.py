"""The evaluation loop shared by every agent."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import auv_gym  # noqa: F401
from agents.backend import BackendSpec
from agents.evaluate import rollout, run_episodes
from agents.mpc_policy import MPCPolicy
from agents.scripted import GoToGoalPolicy, RandomPolicy
from agents.wrappers import ActionRepeat
from auv_gym.disturbances import ConstantCurrent, SinusoidalDisturbance
from auv_gym.env import unwrap_auv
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
    with pytest.raises(TypeError, match="MPCPolicy needs an AUVObstacle-v0 env .* CartPoleEnv"):
        MPCPolicy(gym.make("CartPole-v1"))
    with pytest.raises(TypeError, match="^this needs an AUVObstacle-v0 env"):
        unwrap_auv(gym.make("CartPole-v1"))


def _square(x: int) -> int:
    return x * x


def test_run_episodes_keeps_order_in_processes():
    assert run_episodes(_square, list(range(6)), BackendSpec(workers=2), progress=False) == [
        0,
        1,
        4,
        9,
        16,
        25,
    ]


class _RecordingDisturbance(SinusoidalDisturbance):
    """The paper's disturbance, logging the forces asked for in each control step."""

    def reset(self, rng):
        super().reset(rng)
        self.steps = []  # steps[k]: the (t, p) evaluated after begin_step of step k

    def begin_step(self, t, rng):
        super().begin_step(t, rng)
        self.steps.append([])

    def force(self, t):
        p = super().force(t)
        if self.steps:
            self.steps[-1].append((t, p))
        return p


def test_recorded_disturbance_is_what_the_plant_integrated():
    dist = _RecordingDisturbance()
    env = gym.make("AUVObstacle-v0", scenario=ONE, disturbance=dist, max_episode_steps=60)
    rec = rollout(env, RandomPolicy(env.action_space, seed=2), seed=5)
    dt = env.unwrapped.dt
    assert len(dist.steps) == rec.steps
    for k, calls in enumerate(dist.steps):
        times = [t for t, _ in calls]
        assert min(times) == pytest.approx(k * dt) and max(times) == pytest.approx((k + 1) * dt)
        # the force at the step's start, and the yaw noise of step k itself (not k - 1's),
        # which the plant held over every stage of the step
        np.testing.assert_array_equal(rec.disturbance[k], calls[0][1])
        assert {p[3] for _, p in calls} == {rec.disturbance[k][3]}
    assert len({p[3] for p in rec.disturbance}) == rec.steps  # a new draw every step
    # as an acceleration (eq. 10c): yaw and heave are p_4 / m_44 and p_3 / m_33
    m = env.unwrapped.plant_vehicle.inertia_diag
    np.testing.assert_allclose(rec.disturbance_accel[:, 3], rec.disturbance[:, 3] / m[3])
    np.testing.assert_allclose(rec.disturbance_accel[:, 2], rec.disturbance[:, 2] / m[2])


class _Hold:
    """Proposes no thrust at all."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.zeros(4, dtype=np.float32), None


def test_steps_where_the_cbf_rows_cannot_hold_are_counted_before_the_collision():
    """A current of 40 N (twice the surge thrust) onto a 1.5 m sphere: no input within the
    bounds keeps the vehicle out. The filter's rows take slack before the vehicle enters,
    the record counts those steps, and they come before the first step inside."""
    wall = {
        "start": [0, 0, 0, 0],
        "goal": [-3.0, 0, 0],
        "obstacles": [{"center": [2.5, 0.0, 0.0], "radius": 1.5}],
    }
    pushed = SafetyFilter(
        gym.make(
            "AUVObstacle-v0",
            scenario=wall,
            disturbance=ConstantCurrent((40.0, 0.0, 0.0, 0.0)),
            max_episode_steps=120,
        )
    )
    rec = rollout(pushed, _Hold(), seed=0)
    s = rec.summary()
    assert rec.collided and s["cbf_slack_steps"] > 0
    first_slack = np.flatnonzero(rec.cbf_slack > 0)[0]
    first_inside = np.flatnonzero(rec.clearance[1:, 0] < 0)[0]
    assert first_slack < first_inside
    # training counts the same steps through an action repeat (decisions of 5 steps)
    held = ActionRepeat(pushed, 5)
    held.reset(seed=0)
    counted = 0
    for _ in range(24):
        *_, info = held.step(np.zeros(4, dtype=np.float32))
        counted += info["repeat"]["cbf_slack_steps"]
    assert counted == s["cbf_slack_steps"]
    calm = SafetyFilter(
        gym.make("AUVObstacle-v0", scenario=wall, disturbance="none", max_episode_steps=120)
    )
    rec = rollout(calm, _Hold(), seed=0)
    assert rec.summary()["cbf_slack_steps"] == 0 and np.all(rec.cbf_slack == 0)
    bare = gym.make("AUVObstacle-v0", scenario=wall, disturbance="none", max_episode_steps=10)
    rec = rollout(bare, _Hold(), seed=0)
    assert np.all(np.isnan(rec.cbf_slack)) and rec.summary()["cbf_slack_steps"] == 0
