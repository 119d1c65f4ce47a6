"""The SafetyFilter wrapper."""

from __future__ import annotations

import functools

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import auv_gym  # noqa: F401
from safety import SafetyFilter
from safety.mpc import MPCConfig

OPEN_WATER = {
    "start": [0.0, 0.0, 0.0, 0.0],
    "goal": [6.0, 0.0, 0.0],
    "obstacles": [{"center": [0.0, 6.0, 0.0], "radius": 0.5}],
}
WALL = {
    "start": [0.0, 0.0, 0.0, 0.0],
    "goal": [6.0, 0.0, 0.0],
    "obstacles": [{"center": [2.0, 0.0, 0.0], "radius": 0.8}],
}


def test_safe_proposal_passes_unchanged():
    env = SafetyFilter(gym.make("AUVObstacle-v0", scenario=OPEN_WATER, disturbance="none"))
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(40):
        # small actions keep the speed far below the 0.2 m/s bound
        a = (rng.uniform(-1, 1, size=4) * np.array([0.05, 0.05, 0.05, 0.2])).astype(np.float32)
        _, _, _, _, info = env.step(a)
        f = info["filter"]
        assert f["success"]
        np.testing.assert_allclose(f["applied"], a, atol=1e-4)
        assert not f["intervened"]


def test_unsafe_proposal_is_changed_and_collision_avoided():
    full_ahead = np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32)
    raw = gym.make("AUVObstacle-v0", scenario=WALL, disturbance="none", terminate_on_goal=False)
    raw.reset(seed=0)
    raw_min = min(raw.step(full_ahead)[4]["min_clearance"] for _ in range(400))
    assert raw_min < 0.0, "without the filter, full ahead drives into the sphere"
    env = SafetyFilter(
        gym.make("AUVObstacle-v0", scenario=WALL, disturbance="none", terminate_on_goal=False)
    )
    env.reset(seed=0)
    infos = [env.step(full_ahead)[4] for _ in range(400)]
    assert min(i["min_clearance"] for i in infos) > 0.0
    assert sum(i["filter"]["intervened"] for i in infos) > 10
    assert infos[-1]["filter"]["failures"] == 0
    keys = {
        "proposed",
        "applied",
        "intervened",
        "status",
        "solve_time",
        "x_hat",
        "w_f",
        "e_h",
        "e_grad",
        "failures",
        "fallback",
    }
    assert keys <= set(infos[-1]["filter"])


def test_bad_actions_raise_clear_errors():
    env = SafetyFilter(gym.make("AUVObstacle-v0", scenario=OPEN_WATER))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0, 0, 0]))


def test_filter_refuses_an_env_it_cannot_read():
    with pytest.raises(TypeError, match="SafetyFilter .* needs an AUVObstacle-v0 env"):
        SafetyFilter(gym.make("CartPole-v1"))


def test_step_before_reset_raises():
    env = SafetyFilter(gym.make("AUVObstacle-v0", scenario=OPEN_WATER))
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(np.zeros(4))


@pytest.mark.parametrize("solver", ["rti", "ipopt"])
def test_solver_failure_inside_the_filter_falls_back_and_counts(solver, monkeypatch):
    if solver == "rti":  # DAQP reports its iteration limit at every QP
        import safety.rti

        real = safety.rti.daqp.solve
        monkeypatch.setattr(
            safety.rti.daqp, "solve", lambda *a, **k: (*real(*a, **k)[:2], -4, real(*a, **k)[3])
        )
        config = MPCConfig(step="python")  # the Python step calls the patched solver
    else:  # ipopt stops after one iteration
        config = MPCConfig(solver="ipopt", max_iterations=1)
    env = SafetyFilter(gym.make("AUVObstacle-v0", scenario=WALL), mpc_config=config)
    env.reset(seed=0)
    for _ in range(5):
        _, _, _, _, info = env.step(np.ones(4, dtype=np.float32))
        assert not info["filter"]["success"]
        assert info["filter"]["fallback"] in ("shifted_plan", "brake")
    assert info["filter"]["failures"] == 5 and env.total_failures == 5


def _filtered_wall():
    return SafetyFilter(gym.make("AUVObstacle-v0", scenario=WALL))


def _proposals(n_steps: int) -> np.ndarray:
    """Per step and env: full ahead for env 0 (the wall makes the filter intervene), a
    seeded random walk for env 1."""
    rng = np.random.default_rng(11)
    walk = np.clip(np.cumsum(rng.normal(0.0, 0.2, size=(n_steps, 4)), axis=0), -1, 1)
    ahead = np.tile([1.0, 0.1, 0.0, 0.0], (n_steps, 1))
    return np.stack([ahead, walk], axis=1).astype(np.float32)  # (steps, envs, 4)


@functools.lru_cache(maxsize=2)
def _single_env_projections(n_steps: int, seeds: tuple[int, ...]) -> np.ndarray:
    """What the filter applies to :func:`_proposals`, env by env, each alone in this process."""
    proposals = _proposals(n_steps)
    applied = np.zeros_like(proposals, dtype=np.float64)
    for i, seed in enumerate(seeds):
        env = _filtered_wall()
        env.reset(seed=seed)
        for k, a in enumerate(proposals[:, i]):
            applied[k, i] = env.step(a)[4]["filter"]["applied"]
        env.close()
    return applied


@pytest.mark.parametrize("vec_cls", [DummyVecEnv, SubprocVecEnv])
def test_filter_in_sb3_vector_envs_projects_as_a_single_env_does(vec_cls):
    # same seeds, same proposals: each sub-env's filter (solvers built in its own worker for
    # SubprocVecEnv) applies what a lone filtered env applies
    n_steps = 40
    proposals = _proposals(n_steps)
    kwargs = {"start_method": "fork"} if vec_cls is SubprocVecEnv else {}
    venv = vec_cls([_filtered_wall, _filtered_wall], **kwargs)
    venv.seed(5)  # env i is reset with seed 5 + i
    venv.reset()
    applied = np.zeros_like(proposals, dtype=np.float64)
    for k in range(n_steps):
        _, _, dones, infos = venv.step(proposals[k])
        assert not dones.any()
        applied[k] = [info["filter"]["applied"] for info in infos]
    venv.close()
    np.testing.assert_allclose(applied, _single_env_projections(n_steps, (5, 6)), atol=1e-12)
    # the projection did something: env 0 was held off the wall
    assert np.max(np.abs(applied[:, 0] - proposals[:, 0])) > 0.05


def test_filter_with_gym_make_vec_projects_as_a_single_env_does():
    n_steps = 40
    proposals = _proposals(n_steps)
    venv = gym.make_vec(
        "AUVObstacle-v0",
        num_envs=2,
        vectorization_mode="sync",
        wrappers=[SafetyFilter],
        scenario=WALL,
    )
    venv.reset(seed=5)  # env i is reset with seed 5 + i
    applied = np.zeros_like(proposals, dtype=np.float64)
    for k in range(n_steps):
        _, _, _, _, infos = venv.step(proposals[k])
        assert infos["_filter"].all()
        applied[k] = infos["filter"]["applied"]
    venv.close()
    np.testing.assert_allclose(applied, _single_env_projections(n_steps, (5, 6)), atol=1e-12)


def test_filter_is_deterministic_given_a_seed():
    def run():
        env = SafetyFilter(gym.make("AUVObstacle-v0", scenario=WALL))
        env.reset(seed=3)
        return np.array([env.step(np.array([1, 0.2, 0, 0], np.float32))[0] for _ in range(30)])

    np.testing.assert_array_equal(run(), run())


def test_map_error_changes_the_safety_map_only():
    from auv_gym.env import MapError

    kw = dict(scenario=WALL, disturbance="none")
    exact = gym.make("AUVObstacle-v0", **kw).unwrapped
    noisy = gym.make("AUVObstacle-v0", map_error=MapError(0.1, 0.05), **kw).unwrapped
    _, info_exact = exact.reset(seed=0)
    _, info_noisy = noisy.reset(seed=0)
    np.testing.assert_allclose(noisy.safety_map()[1], exact.safety_map()[1] * 1.1)
    assert not np.allclose(noisy.safety_map()[0], exact.safety_map()[0])
    np.testing.assert_array_equal(info_noisy["h"], info_exact["h"])  # the truth is unchanged
    noisy.reset(seed=0)
    centers_again = noisy.safety_map()[0]
    noisy.reset(seed=0)
    np.testing.assert_array_equal(noisy.safety_map()[0], centers_again)  # seeded


def test_filter_keeps_clear_of_an_enlarged_map():
    from auv_gym.env import MapError

    env = SafetyFilter(
        gym.make(
            "AUVObstacle-v0",
            scenario=WALL,
            disturbance="none",
            map_error=MapError(radius_scale_error=0.25),
            terminate_on_goal=False,
        )
    )
    env.reset(seed=0)
    worst = min(
        env.step(np.array([1.0, 0, 0, 0], np.float32))[4]["min_clearance"] for _ in range(300)
    )
    assert worst > 0.15, "the filter keeps the map's 0.2 m larger sphere out, so >= ~0.2 m"


def test_oracle_filter_uses_the_true_state():
    env = SafetyFilter(gym.make("AUVObstacle-v0", scenario=WALL), oracle=True)
    env.reset(seed=0)
    for _ in range(5):
        before = env.unwrapped.state
        _, _, _, _, info = env.step(np.array([1.0, 0, 0, 0], np.float32))
        np.testing.assert_array_equal(info["filter"]["x_hat"], before)


def test_intervention_penalty_lowers_the_reward_by_the_projection():
    def run(penalty):
        env = SafetyFilter(
            gym.make("AUVObstacle-v0", scenario=WALL, disturbance="none"),
            intervention_penalty=penalty,
        )
        env.reset(seed=0)
        return [env.step(np.array([1.0, 0.0, 0.0, 0.0], np.float32)) for _ in range(40)]

    plain, penalised = run(0.0), run(2.0)
    for (_, r0, *_), (_, r1, _, _, i1) in zip(plain, penalised, strict=True):
        f = i1["filter"]
        gap = float(np.sum((f["applied"] - f["proposed"]) ** 2))
        assert r1 == pytest.approx(r0 - 2.0 * gap)
        assert f["env_reward"] == pytest.approx(r0)
    assert any(i["filter"]["intervened"] for *_, i in penalised)
    with pytest.raises(ValueError, match="intervention_penalty"):
        SafetyFilter(gym.make("AUVObstacle-v0"), intervention_penalty=-1.0)
