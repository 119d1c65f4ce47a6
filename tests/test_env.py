"""AUVObstacle-v0: API conformance, determinism, info, termination, errors, rendering."""

from __future__ import annotations

import dataclasses
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import auv_gym  # noqa: F401  (registers AUVObstacle-v0)
from auv_gym.env import AUVObstacleEnv, RewardWeights
from auv_gym.params import BLUEROV2_HEAVY

ENV_ID = "AUVObstacle-v0"

# straight along +x from the origin into a sphere whose surface is 1 m ahead
CORRIDOR = {
    "name": "corridor",
    "start": (0.0, 0.0, 0.0, 0.0),
    "goal": (6.0, 0.0, 0.0),
    "obstacles": [{"center": (2.0, 0.0, 0.0), "radius": 1.0}],
}
NEUTRAL = dataclasses.replace(BLUEROV2_HEAVY, name="neutral", B=BLUEROV2_HEAVY.W)
FULL_AHEAD = np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32)


def _rollout(env: gym.Env, seed: int, n: int = 200):
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    out = [(obs, 0.0, np.zeros(8))]
    for _ in range(n):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        out.append((obs, reward, info["state"]))
        if terminated or truncated:
            break
    return out


def test_gymnasium_check_env_without_warnings() -> None:
    env = gym.make(ENV_ID)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env.unwrapped)
    env.close()


def test_sb3_check_env_without_warnings() -> None:
    env = AUVObstacleEnv()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env, warn=True)
    assert [str(w.message) for w in caught] == []


def test_registration() -> None:
    env = gym.make(ENV_ID)
    assert env.spec.max_episode_steps == 2400
    assert isinstance(env.unwrapped, AUVObstacleEnv)
    assert 2400 * env.unwrapped.dt == pytest.approx(env.unwrapped.scenario.duration)
    env.close()


def test_same_seed_same_rollout_bit_for_bit() -> None:
    a = _rollout(gym.make(ENV_ID), seed=7)
    b = _rollout(gym.make(ENV_ID), seed=7)
    assert len(a) == len(b) == 201
    for (oa, ra, sa), (ob, rb, sb) in zip(a, b, strict=True):
        assert oa.tobytes() == ob.tobytes()
        assert ra == rb
        assert sa.tobytes() == sb.tobytes()


def test_different_seeds_different_yaw_noise() -> None:
    env = AUVObstacleEnv()
    zero = np.zeros(4, dtype=np.float32)
    finals, moments = [], []
    for seed in (0, 1):
        env.reset(seed=seed)
        for _ in range(50):
            _, _, _, _, info = env.step(zero)
        finals.append(info["state"])
        moments.append(info["disturbance"][3])
    assert moments[0] != moments[1]
    assert not np.array_equal(finals[0], finals[1])
    assert abs(finals[0][3] - finals[1][3]) > 0.0  # the yaw differs


def test_info_keys_and_types() -> None:
    env = AUVObstacleEnv()
    _, info = env.reset(seed=0)
    assert set(info) >= {"map", "scenario"}
    np.testing.assert_array_equal(info["map"]["centers"], env.scenario.centers)
    _, _, _, _, info = env.step(np.zeros(4, dtype=np.float32))
    n = len(env.scenario.obstacles)
    expected = {
        "t": float,
        "state": np.ndarray,
        "measurement": np.ndarray,
        "tau": np.ndarray,
        "disturbance": np.ndarray,
        "h": np.ndarray,
        "clearance": np.ndarray,
        "min_clearance": float,
        "cost": float,
        "collision": bool,
        "collisions": list,
        "is_success": bool,
        "distance_to_goal": float,
    }
    for key, kind in expected.items():
        assert isinstance(info[key], kind), (key, type(info[key]))
    assert info["t"] == pytest.approx(0.05)
    assert info["state"].shape == (8,) and info["measurement"].shape == (4,)
    assert info["h"].shape == info["clearance"].shape == (n,)
    np.testing.assert_array_equal(info["measurement"], info["state"][:4])  # no noise by default
    assert info["min_clearance"] == pytest.approx(info["clearance"].min())
    assert info["distance_to_goal"] == pytest.approx(
        np.linalg.norm(info["state"][:3] - np.array(env.scenario.goal))
    )


def test_h_and_clearance_consistent() -> None:
    import casadi as ca

    from auv_gym.geometry import safety_function, sphere_safety

    env = AUVObstacleEnv()
    env.reset(seed=0)
    env.action_space.seed(0)
    centers, radii = env.scenario.centers, env.scenario.radii
    p_sym = ca.SX.sym("p", 3)
    h_sym = ca.Function("h", [p_sym], [safety_function(p_sym, centers[0], radii[0])])
    for _ in range(100):
        _, _, _, _, info = env.step(env.action_space.sample())
        p = info["state"][:3]
        d = np.linalg.norm(p - centers, axis=1)
        np.testing.assert_allclose(info["h"], d**2 - radii**2, rtol=0, atol=1e-9)
        np.testing.assert_allclose(info["clearance"], d - radii, rtol=0, atol=1e-12)
        assert np.all(np.sign(info["h"]) == np.sign(info["clearance"]))
        # the env's fast copy is the reference h_n (NumPy and CasADi)
        reference = [safety_function(p, c, r) for c, r in zip(centers, radii, strict=True)]
        np.testing.assert_allclose(info["h"], reference, rtol=1e-14, atol=1e-12)
        assert float(h_sym(p)) == pytest.approx(reference[0], rel=1e-14, abs=1e-12)
    h, clearance = sphere_safety([0.0, 0.0, 0.0], [(3.0, 4.0, 0.0)], [2.0])
    assert h == [21.0] and clearance == [3.0]


def test_observation_is_in_the_body_frame() -> None:
    from auv_gym.dynamics import body_velocity, rotation_J

    env = AUVObstacleEnv()
    obs, _ = env.reset(seed=0)
    env.action_space.seed(3)
    goal, psi_goal = np.array(env.scenario.goal), env.scenario.goal_heading
    for _ in range(60):
        obs, _, _, _, info = env.step(env.action_space.sample())
        x = info["state"]
        J = rotation_J(float(x[3]))
        rel_goal = np.r_[goal - x[:3], 0.0]
        np.testing.assert_allclose(obs[0:3], (J.T @ rel_goal)[:3], atol=1e-5)
        np.testing.assert_allclose(
            obs[3:5], [np.sin(psi_goal - x[3]), np.cos(psi_goal - x[3])], atol=1e-6
        )
        np.testing.assert_allclose(obs[5:9], body_velocity(x), atol=1e-6)
        nearest = np.argsort(info["clearance"])[:3]
        for j, n in enumerate(nearest):
            rel = np.r_[env.scenario.centers[n] - x[:3], 0.0]
            np.testing.assert_allclose(obs[9 + 4 * j : 12 + 4 * j], (J.T @ rel)[:3], atol=1e-5)
            assert obs[12 + 4 * j] == pytest.approx(info["clearance"][n], abs=1e-5)


def _one_term(**weights: float) -> RewardWeights:
    zero = {"progress": 0.0, "effort": 0.0, "collision": 0.0, "success": 0.0}
    return RewardWeights(**{**zero, **weights})


def test_reward_progress_term_is_the_distance_gained() -> None:
    env = AUVObstacleEnv(reward_weights=_one_term(progress=2.5))
    _, info = env.reset(seed=0)
    env.action_space.seed(0)
    goal = np.array(env.scenario.goal)
    d_prev = np.linalg.norm(info["state"][:3] - goal)
    rewards = []
    for _ in range(80):
        _, reward, _, _, info = env.step(env.action_space.sample())
        d = np.linalg.norm(info["state"][:3] - goal)
        assert reward == pytest.approx(2.5 * (d_prev - d), rel=1e-9, abs=1e-12)
        rewards.append(reward)
        d_prev = d
    assert any(r > 0 for r in rewards) and any(r < 0 for r in rewards)  # it moved both ways


def test_reward_effort_term_is_the_squared_clipped_action() -> None:
    env = AUVObstacleEnv(reward_weights=_one_term(effort=0.3))
    env.reset(seed=0)
    for action in ([0.5, -0.25, 0.0, 1.0], [3.0, -2.0, 0.1, 0.0], [0.0, 0.0, 0.0, 0.0]):
        a = np.array(action, dtype=np.float32)
        _, reward, _, _, _ = env.step(a)
        clipped = np.clip(a.astype(np.float64), -1.0, 1.0)
        assert reward == pytest.approx(-0.3 * float(clipped @ clipped), rel=1e-12, abs=0)


def test_reward_collision_term_counts_steps_inside() -> None:
    env = AUVObstacleEnv(
        scenario=CORRIDOR, disturbance="none", reward_weights=_one_term(collision=4.0)
    )
    env.reset(seed=0)
    rewards, inside = [], []
    for _ in range(300):
        _, reward, _, _, info = env.step(FULL_AHEAD)
        rewards.append(reward)
        inside.append(info["clearance"][0] < 0.0)
    np.testing.assert_array_equal(rewards, np.where(inside, -4.0, 0.0))
    assert 0 < sum(inside) < 300


def test_reward_is_the_documented_sum() -> None:
    # the default weights, all four terms at once, on a run that enters a sphere on its way
    # (a P law on the position, first to a point inside the sphere, then to B) and arrives
    from auv_gym.dynamics import rotation_J

    near = {
        "start": (0.0, 0.0, 0.0, 0.0),
        "goal": (1.0, 0.0, 0.0),
        "obstacles": [{"center": (0.5, 0.5, 0.0), "radius": 0.35}],
    }
    env = AUVObstacleEnv(scenario=near, disturbance="none", terminate_on_goal=False)
    w = env.reward_weights
    _, info = env.reset(seed=0)
    goal = np.array(near["goal"])
    d_prev, arrived_before = np.linalg.norm(info["state"][:3] - goal), False
    steps_inside, arrivals = 0, 0
    for k in range(300):
        x = info["state"]
        target = np.array([0.5, 0.3, 0.0]) if k < 100 else goal
        J = rotation_J(float(x[3]))
        e_body, v_body = (J.T @ np.r_[target - x[:3], 0.0])[:3], (J.T @ x[4:8])[:3]
        a = np.r_[np.clip(3.0 * e_body - 8.0 * v_body, -1, 1), 0.0].astype(np.float32)
        _, reward, _, _, info = env.step(a)
        d = np.linalg.norm(info["state"][:3] - goal)
        cost = 1.0 if info["min_clearance"] < 0.0 else 0.0
        first = bool(d < env.scenario.goal_tolerance and not arrived_before)
        arrived_before |= first
        a64 = a.astype(np.float64)
        expected = (
            w.progress * (d_prev - d)
            - w.effort * float(a64 @ a64)
            - w.collision * cost
            + w.success * first
        )
        assert reward == pytest.approx(expected, rel=1e-9, abs=1e-12)
        assert info["cost"] == cost
        steps_inside += int(cost)
        arrivals += first
        d_prev = d
    assert steps_inside > 10 and arrivals == 1  # every term was exercised, success once


def test_collision_recorded_not_terminal_by_default() -> None:
    env = AUVObstacleEnv(scenario=CORRIDOR, disturbance="none")
    obs, _ = env.reset(seed=0)
    costs, clearances, terminated = [], [], False
    for _ in range(400):
        obs, reward, terminated, truncated, info = env.step(FULL_AHEAD)
        assert env.observation_space.contains(obs)
        costs.append(info["cost"])
        clearances.append(info["clearance"][0])
        assert info["collision"] == (info["cost"] == 1.0)
        if terminated:
            break
    costs, clearances = np.array(costs), np.array(clearances)
    assert not terminated
    assert np.any(clearances < 0.0)  # it did drive into the sphere
    np.testing.assert_array_equal(costs == 1.0, clearances < 0.0)  # cost 1 exactly inside
    assert set(np.unique(costs)) == {0.0, 1.0}
    assert info["collisions"] == [0]
    # leaving the sphere keeps the record; the step reward carries -1 per step inside
    assert obs[12] == pytest.approx(clearances[-1], abs=1e-5)


def test_terminate_on_collision() -> None:
    env = AUVObstacleEnv(scenario=CORRIDOR, disturbance="none", terminate_on_collision=True)
    env.reset(seed=0)
    steps = 0
    for steps in range(1, 401):  # noqa: B007  (read after the loop)
        _, _, terminated, _, info = env.step(FULL_AHEAD)
        if terminated:
            break
    assert terminated and info["collision"] and info["clearance"][0] < 0.0
    assert info["clearance"][0] > -0.05  # it stopped on the first step inside
    assert 1 < steps < 400


def test_terminates_at_goal() -> None:
    near = {
        "start": (0.0, 0.0, 0.0, 0.0),
        "goal": (0.15, 0.0, 0.0),
        "obstacles": [{"center": (5.0, 5.0, 0.0), "radius": 1.0}],
    }
    env = AUVObstacleEnv(scenario=near, disturbance="none")
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))
    assert terminated and not truncated and info["is_success"]
    assert reward == pytest.approx(env.reward_weights.success, abs=0.1)
    off = AUVObstacleEnv(scenario=near, disturbance="none", terminate_on_goal=False)
    off.reset(seed=0)
    _, _, terminated, _, info = off.step(np.zeros(4, dtype=np.float32))
    assert not terminated and info["is_success"]


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (np.array([np.nan, 0, 0, 0], dtype=np.float32), "action must be finite"),
        (np.array([0, np.inf, 0, 0]), "action must be finite"),
        (np.zeros(3, dtype=np.float32), r"action must have shape \(4,\), got \(3,\)"),
        (np.zeros((2, 4)), r"action must have shape \(4,\), got \(2, 4\)"),
        ([0.0, 0.0, 0.0, 0.0, 0.0], r"shape \(4,\)"),
    ],
)
def test_bad_action_raises(action, message: str) -> None:
    env = AUVObstacleEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)


def test_out_of_range_action_is_clipped() -> None:
    env = AUVObstacleEnv()
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([5.0, -5.0, 0.5, 2.0]))
    np.testing.assert_allclose(info["tau"], [20.0, -15.0, 10.0, 1.0])


def test_observation_always_within_space() -> None:
    env = AUVObstacleEnv(disturbance_scale=3.0)
    env.action_space.seed(1)
    obs, _ = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    for _ in range(1500):
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        if terminated or truncated:
            obs, _ = env.reset()


def test_render_rgb_array_is_a_picture() -> None:
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(20):
        env.step(env.action_space.sample())
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.shape[0] > 200
    colours = np.unique(frame.reshape(-1, 3), axis=0)
    assert len(colours) > 50
    assert (frame < 250).any(axis=2).mean() > 0.05  # not blank white
    again = env.render()
    assert again.shape == frame.shape
    env.close()


def test_render_without_mode_warns() -> None:
    env = AUVObstacleEnv()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


def test_model_mismatch_changes_trajectory() -> None:
    states = []
    for mismatch in (None, {"inertia": 1.3, "damping": 0.7}):
        env = AUVObstacleEnv(model_mismatch=mismatch)
        env.reset(seed=0)
        for _ in range(40):
            _, _, _, _, info = env.step(FULL_AHEAD)
        states.append(info["state"])
    assert np.linalg.norm(states[0][:3] - states[1][:3]) > 1e-2


def test_no_disturbance_neutral_buoyancy_stays_still() -> None:
    env = AUVObstacleEnv(disturbance="none", vehicle=NEUTRAL)
    env.reset(seed=0)
    for _ in range(400):
        _, _, _, _, info = env.step(np.zeros(4, dtype=np.float32))
    np.testing.assert_allclose(info["state"][:4], env.scenario.start, atol=1e-12)
    np.testing.assert_allclose(info["state"][4:], 0.0, atol=1e-12)
    # with the real vehicle (W > B) it sinks: z grows (NED, z down)
    heavy = AUVObstacleEnv(disturbance="none")
    heavy.reset(seed=0)
    for _ in range(400):
        _, _, _, _, info = heavy.step(np.zeros(4, dtype=np.float32))
    assert info["state"][2] > 0.01


def test_measurement_noise() -> None:
    env = AUVObstacleEnv(measurement_noise=0.05)
    env.reset(seed=0)
    errors = []
    for _ in range(300):
        _, _, _, _, info = env.step(np.zeros(4, dtype=np.float32))
        errors.append(info["measurement"] - info["state"][:4])
    assert np.std(errors) == pytest.approx(0.05, rel=0.1)


def test_constructor_validation() -> None:
    with pytest.raises(ValueError, match="render_mode must be one of"):
        AUVObstacleEnv(render_mode="ascii")
    with pytest.raises(ValueError, match="n_substeps must be a positive integer"):
        AUVObstacleEnv(n_substeps=0)
    with pytest.raises(ValueError, match="measurement_noise"):
        AUVObstacleEnv(measurement_noise=-1.0)


def test_make_vec_sync() -> None:
    envs = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync")
    obs, _ = envs.reset(seed=[0, 1])
    assert obs.shape == (2, 21)
    actions = np.zeros((2, 4), dtype=np.float32)
    obs, reward, terminated, truncated, info = envs.step(actions)
    assert obs.shape == (2, 21) and reward.shape == (2,)
    assert info["state"].shape == (2, 8)
    envs.close()


def test_time_and_path_bookkeeping() -> None:
    env = AUVObstacleEnv()
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.zeros(4, dtype=np.float32))
    assert env.t == pytest.approx(0.5)
    assert env.path.shape == (11, 3)
    np.testing.assert_array_equal(env.path[-1], env.state[:3])
    assert math.isclose(env.path[0][0], env.scenario.start[0])
