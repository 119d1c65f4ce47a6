"""AUVObstacle-v0's options beyond the paper's: the reward terms and the reset options."""

from __future__ import annotations

import numpy as np
import pytest
from ppo_common import TINY, tiny_env


def test_a_larger_success_radius_ends_the_episode_sooner():
    """The env's goal_tolerance reset option (the curriculum's lever): B counts as reached
    within that radius in this episode only; the success bonus is paid there."""
    from agents.scripted import GoToGoalPolicy

    env = tiny_env(disturbance="none")
    policy = GoToGoalPolicy(env)

    def arrival(**options):
        obs, info = env.reset(seed=0, options=options or None)
        policy.reset()
        for k in range(400):
            obs, reward, terminated, _, info = env.step(policy.predict(obs)[0])
            if terminated:
                return k, info, reward
        raise AssertionError("B was not reached")

    k_wide, info_wide, bonus = arrival(goal_tolerance=1.0)
    assert info_wide["is_success"] and 0.9 < info_wide["distance_to_goal"] < 1.0
    assert bonus > 40.0  # the success bonus (50), paid at the wider radius
    k_scenario, info, _ = arrival()  # the option lasts one episode: TINY's 0.2 m again
    assert info["distance_to_goal"] < 0.2 and k_scenario > k_wide
    for bad in (0.0, -1.0, float("nan"), float("inf"), "1", True):
        with pytest.raises(ValueError, match="goal_tolerance"):
            env.reset(options={"goal_tolerance": bad})


def test_the_distance_reward_term_charges_the_distance_to_b():
    from auv_gym.env import AUVObstacleEnv, RewardWeights

    zero = dict(progress=0.0, effort=0.0, collision=0.0, success=0.0)
    env = AUVObstacleEnv(scenario=TINY, reward_weights=RewardWeights(**zero, distance=0.3))
    env.reset(seed=0)
    for _ in range(5):
        _, reward, _, _, info = env.step(np.array([0.5, 0.0, 0.0, 0.0], dtype=np.float32))
        assert reward == pytest.approx(-0.3 * info["distance_to_goal"], rel=1e-12)
    assert RewardWeights().distance == 0.0  # off by default: the env's reward is unchanged
    for bad, match in (
        (dict(distance=-0.1), "'distance' must be >= 0"),
        (dict(distance=float("nan")), "'distance' must be finite"),
        (dict(progress="10"), "'progress' must be a number"),
    ):
        with pytest.raises(ValueError, match=match):
            RewardWeights(**bad)


def test_the_proximity_term_is_a_bell_shaped_progress_that_telescopes():
    """w_x (phi(d_k) - phi(d_{k-1})), phi(d) = exp(-(d / rho)^2): per step against the
    distances the env reports, and over a run to B it sums to w_x (phi(d_end) - phi(d_0))."""
    from auv_gym.env import AUVObstacleEnv, RewardWeights

    zero = dict(progress=0.0, effort=0.0, collision=0.0, success=0.0)
    weights = RewardWeights(**zero, proximity=20.0, proximity_radius=0.4)
    env = AUVObstacleEnv(scenario=TINY, disturbance="none", reward_weights=weights)
    env.reset(seed=0)
    phi = lambda d: np.exp(-((d / 0.4) ** 2))  # noqa: E731
    d_prev = d0 = float(np.linalg.norm(TINY["goal"]))  # B from A, at rest
    total, terminated = 0.0, False
    for _ in range(400):
        _, reward, terminated, truncated, info = env.step(
            np.array([0.6, 0.0, 0.0, 0.0], dtype=np.float32)
        )
        d = info["distance_to_goal"]
        assert reward == pytest.approx(20.0 * (phi(d) - phi(d_prev)), abs=1e-12)
        total, d_prev = total + reward, d
        if terminated or truncated:
            break
    assert terminated and info["is_success"]
    assert total == pytest.approx(20.0 * (phi(d) - phi(d0)), abs=1e-9)
    assert RewardWeights().proximity == 0.0  # off by default
    with pytest.raises(ValueError, match="'proximity_radius' must be > 0 \\(m"):
        RewardWeights(proximity=1.0, proximity_radius=0.0)


def test_the_clearance_term_charges_the_shortfall_below_the_margin():
    """-w_m max(m - s_k, 0) with s_k the env's own min_clearance: zero far from the sphere,
    linear within the margin, and growing on inside it (where the collision term adds)."""
    from auv_gym.env import AUVObstacleEnv, RewardWeights

    zero = dict(progress=0.0, effort=0.0, collision=0.0, success=0.0)
    weights = RewardWeights(**zero, clearance=2.0, clearance_margin=0.4)
    env = AUVObstacleEnv(scenario=TINY, disturbance="none", reward_weights=weights)
    env.reset(seed=0)
    seen = {"far": 0, "near": 0, "inside": 0}
    for _ in range(200):  # straight at the sphere of TINY (0.7 m ahead, radius 0.3)
        _, reward, _, _, info = env.step(np.array([0.6, 0.0, 0.0, 0.0], dtype=np.float32))
        s = info["min_clearance"]
        assert reward == pytest.approx(-2.0 * max(0.4 - s, 0.0), abs=1e-12)
        seen["far" if s >= 0.4 else "near" if s >= 0.0 else "inside"] += 1
    assert all(seen.values()), seen  # the run crossed every regime of the term
    assert RewardWeights().clearance == 0.0  # off by default
    for bad, match in (
        (dict(clearance=-1.0), "'clearance' must be >= 0"),
        (dict(clearance=1.0, clearance_margin=0.0), "'clearance_margin' must be > 0 \\(m"),
    ):
        with pytest.raises(ValueError, match=match):
            RewardWeights(**bad)


def test_the_disturbance_reset_options_change_one_episode_and_keep_the_envs_own():
    """disturbance_scale multiplies the env's disturbance (gym.make's disturbance_scale
    included) and current_time_shift moves it in time, for one episode; env.disturbance
    stays the object gym.make built."""
    from auv_gym.disturbances import SinusoidalDisturbance

    paper = SinusoidalDisturbance()  # the env's default current, eq. (31)
    env = tiny_env(disturbance_scale=0.5)
    base = env.unwrapped
    own = base.disturbance
    _, info = env.reset(seed=0, options={"disturbance_scale": 0.4, "current_time_shift": 30.0})
    assert base.disturbance is own
    want = [0.4 * 0.5 * f for f in paper.force(30.0)[:3]]
    np.testing.assert_allclose(info["disturbance"][:3], want, rtol=1e-12)
    np.testing.assert_allclose(
        base.episode_disturbance.force(2.0)[:3],
        [0.2 * f for f in paper.force(32.0)[:3]],
        rtol=1e-12,
    )
    *_, info = env.step(np.zeros(4, dtype=np.float32))
    np.testing.assert_allclose(info["disturbance"][:3], want, rtol=1e-12)  # held from t = 0
    _, info = env.reset(seed=0)  # the options last one episode
    assert base.episode_disturbance is own and base.disturbance is own
    assert env.reset(seed=0, options={"disturbance_scale": 1.0})[1]["t"] == 0.0
    assert base.episode_disturbance is own  # a factor of 1 is the env's own disturbance
    for name in ("disturbance_scale", "current_time_shift"):
        for bad in (float("nan"), float("inf"), "1", True):
            with pytest.raises(ValueError, match=f"reset option '{name}' must be a finite"):
                env.reset(options={name: bad})
