"""GoToGoalPolicy and RandomPolicy: reach B on free water, collide on the paper layout."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import auv_gym  # noqa: F401
from agents.evaluate import Policy, rollout
from agents.scripted import GoToGoalGains, GoToGoalPolicy, RandomPolicy

FREE_WATER = {
    "name": "free",
    "start": [0.0, 0.0, 0.0, 0.3],
    "goal": [2.5, -1.5, 0.5],
    "obstacles": [],
    "duration": 60.0,
}


def test_policies_follow_the_policy_protocol():
    env = gym.make("AUVObstacle-v0")
    assert isinstance(GoToGoalPolicy(env), Policy)
    assert isinstance(RandomPolicy(env.action_space, seed=0), Policy)


def _run(env: gym.Env, policy, seed: int, max_steps: int) -> dict:
    """A plain loop (agents.evaluate.rollout cannot record a layout without obstacles)."""
    obs, info = env.reset(seed=seed)
    speeds, steps, start = [], 0, np.ones(1, dtype=bool)
    while steps < max_steps:
        action, _ = policy.predict(obs, episode_start=start)
        start = np.zeros(1, dtype=bool)
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        speeds.append(np.abs(obs[5:8]).max())
        if terminated or truncated:
            break
    return {
        "steps": steps,
        "success": info["is_success"],
        "t": info["t"],
        "collisions": info["collisions"],
        "max_speed": max(speeds),
    }


@pytest.mark.parametrize("disturbance", ["none", "paper"])
def test_go_to_goal_reaches_b_on_free_water(disturbance):
    env = gym.make("AUVObstacle-v0", scenario=FREE_WATER, disturbance=disturbance)
    out = _run(env, GoToGoalPolicy(env), seed=0, max_steps=1200)
    assert out["success"], f"did not reach B in {out['steps']} steps"
    assert out["t"] < 40.0  # 3 m at <= 0.18 m/s plus the approach
    assert not out["collisions"]
    # the reference speed stays below the filter's 0.2 m/s soft bound
    assert out["max_speed"] < 0.2


def test_go_to_goal_collides_on_the_paper_scenario_without_a_filter():
    env = gym.make("AUVObstacle-v0")
    rec = rollout(env, GoToGoalPolicy(env), seed=0, max_steps=300)
    assert rec.collided, "the straight line A-B cuts 0.45 m into O2: it must hit it"
    assert 1 in rec.collisions  # O2
    assert rec.min_clearance < -0.2


def test_go_to_goal_is_deterministic_and_acts_within_bounds():
    env = gym.make("AUVObstacle-v0")
    paths = []
    for _ in range(2):
        rec = rollout(env, GoToGoalPolicy(env), seed=3, max_steps=100)
        paths.append(rec.states)
        assert np.all(np.abs(rec.tau) <= env.unwrapped.bounds.tau_max_array + 1e-9)
    np.testing.assert_array_equal(paths[0], paths[1])


def test_go_to_goal_batches_like_single_envs():
    """In a vector env each row keeps its own integrators."""
    env = gym.make("AUVObstacle-v0")
    obs_a, _ = env.reset(seed=0)
    for _ in range(20):
        obs_a, *_ = env.step(np.array([0.5, -0.3, 0.2, 0.1], dtype=np.float32))
    obs_b, _ = env.reset(seed=1)
    single_a, single_b, batch = GoToGoalPolicy(env), GoToGoalPolicy(env), GoToGoalPolicy(env)
    for _ in range(5):
        a, _ = single_a.predict(obs_a)
        b, _ = single_b.predict(obs_b)
        ab, _ = batch.predict(np.stack([obs_a, obs_b]))
        assert ab.shape == (2, 4) and ab.dtype == np.float32
        np.testing.assert_allclose(ab[0], a)
        np.testing.assert_allclose(ab[1], b)


def test_episode_start_resets_the_integrators():
    env = gym.make("AUVObstacle-v0")
    obs, _ = env.reset(seed=0)
    policy = GoToGoalPolicy(env, GoToGoalGains(k_i=1000.0))
    first, _ = policy.predict(obs, episode_start=np.array([True]))
    for _ in range(10):
        policy.predict(obs)
    later, _ = policy.predict(obs)
    again, _ = policy.predict(obs, episode_start=np.array([True]))
    assert not np.allclose(first, later)
    np.testing.assert_allclose(first, again)


def test_random_policy_is_reproducible_and_within_bounds():
    env = gym.make("AUVObstacle-v0")
    obs, _ = env.reset(seed=0)
    p1, p2 = RandomPolicy(env.action_space, seed=7), RandomPolicy(env.action_space, seed=7)
    a1 = np.array([p1.predict(obs)[0] for _ in range(200)])
    a2 = np.array([p2.predict(obs)[0] for _ in range(200)])
    np.testing.assert_array_equal(a1, a2)
    assert a1.shape == (200, 4) and a1.dtype == np.float32
    assert np.all(a1 >= -1.0) and np.all(a1 <= 1.0)
    assert a1.std(axis=0).min() > 0.4  # uniform on [-1, 1]: std 0.577
    other = np.array([RandomPolicy(env.action_space, seed=8).predict(obs)[0]])
    assert not np.allclose(other[0], a1[0])
    batch, _ = p1.predict(np.stack([obs, obs, obs]))
    assert batch.shape == (3, 4)


def test_random_policy_rejects_a_discrete_space():
    with pytest.raises(TypeError, match="Box"):
        RandomPolicy(gym.spaces.Discrete(3), seed=0)


def test_the_velocity_loop_integrates_the_error_and_clamps_the_integrator():
    """tau = k_v e + I, I += k_i e dt, |I| <= tau_max, per axis and per env of a batch."""
    from agents.scripted import VelocityLoop

    loop = VelocityLoop(k_v=[2.0, 4.0], k_i=[1.0, 10.0], tau_max=[3.0, 1.0], dt=0.5)
    v_ref = np.array([[1.0, 1.0], [0.0, -1.0]])
    v = np.zeros((2, 2))
    first = loop(v_ref, v)  # I = 0.5 e k_i, second axis clamped at 1
    np.testing.assert_allclose(first, [[2.5, 5.0], [0.0, -5.0]])
    second = loop(v_ref, v)
    np.testing.assert_allclose(second, [[3.0, 5.0], [0.0, -5.0]])
    np.testing.assert_allclose(loop.integral, [[1.0, 1.0], [0.0, -1.0]])
    loop.reset(np.array([True, False]))
    np.testing.assert_allclose(loop.integral, [[0.0, 0.0], [0.0, -1.0]])
    with pytest.raises(ValueError, match="vectors of one length"):
        VelocityLoop(k_v=[1.0], k_i=[1.0, 1.0], tau_max=[1.0])
    with pytest.raises(ValueError, match="must be positive"):
        VelocityLoop(k_v=[1.0], k_i=[1.0], tau_max=[0.0])
