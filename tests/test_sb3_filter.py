"""VecSafetyFilter (stable-baselines3) against N separate SafetyFilters inside a DummyVecEnv.

Short episodes (30 steps) make every env end and autoreset inside SB3's step several times,
so the comparison covers a filter restarting on the new episode's reset info.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import auv_gym  # noqa: F401
from auv_gym.scenario import random_scenario
from safety import SafetyFilter, VecSafetyFilter

TIMES = ("solve_time", "mhe_time", "mpc_time")
LAYOUT = random_scenario(np.random.default_rng(4), 4)


def short() -> gym.Env:
    return gym.make("AUVObstacle-v0", scenario=LAYOUT, max_episode_steps=30)


def filtered_short() -> gym.Env:
    return SafetyFilter(short(), "rcbf", intervention_penalty=0.5)


def compare(a, b, tol: float = 1e-12, path: str = "") -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for key in a:
            if key not in TIMES:
                compare(a[key], b[key], tol, f"{path}.{key}")
    elif isinstance(a, (np.ndarray, float)) and not isinstance(a, bool):
        np.testing.assert_allclose(a, b, rtol=0, atol=tol, err_msg=path)
    else:
        assert a == b, (path, a, b)


@pytest.mark.parametrize("vec_cls", [DummyVecEnv, SubprocVecEnv])
def test_one_batched_call_gives_what_separate_filters_give(vec_cls):
    n, steps = 4, 100
    rng = np.random.default_rng(0)
    proposals = rng.uniform(-1, 1, (steps, n, 4)).astype(np.float32)
    proposals[:, :2, :2] = 1.0  # two envs at full thrust: the speed bound's rows correct them
    ref = DummyVecEnv([filtered_short] * n)
    kwargs = {"start_method": "fork"} if vec_cls is SubprocVecEnv else {}
    vec = VecSafetyFilter(vec_cls([short] * n, **kwargs), "rcbf", intervention_penalty=0.5)
    try:
        assert vec.compiled
        ref.seed(7)
        vec.seed(7)
        np.testing.assert_array_equal(ref.reset(), vec.reset())
        resets = corrected = 0
        for k in range(steps):
            oa, ra, da, ia = ref.step(proposals[k])
            ob, rb, db, ib = vec.step(proposals[k])
            np.testing.assert_array_equal(oa, ob)
            np.testing.assert_array_equal(da, db)
            # SB3 VecEnvs keep rewards in float32 (DummyVecEnv) before the penalty is taken
            np.testing.assert_allclose(ra, rb, rtol=1e-6, atol=1e-6)
            for x, y in zip(ia, ib, strict=True):
                fa, fb = x.pop("filter"), y.pop("filter")
                corrected += fb["intervened"]
                np.testing.assert_allclose(fa.pop("env_reward"), fb.pop("env_reward"), rtol=1e-6)
                compare(fa, fb)
                compare(x, y)
            resets += int(db.sum())
        assert resets >= n  # every env autoreset at least once
        assert corrected > 0  # the projection was exercised, not only passed through
    finally:
        vec.close()


def test_the_sb3_filter_refuses_what_it_cannot_wrap():
    with pytest.raises(TypeError, match="VecEnv of AUVObstacle-v0 envs"):
        VecSafetyFilter(DummyVecEnv([lambda: gym.make("CartPole-v1")]))
    with pytest.raises(ValueError, match="intervention_penalty must be >= 0"):
        VecSafetyFilter(DummyVecEnv([short]), intervention_penalty=-1.0)
    vec = VecSafetyFilter(DummyVecEnv([short] * 2))
    with pytest.raises(RuntimeError, match="before reset"):
        vec.step(np.zeros((2, 4), np.float32))
    vec.reset()
    with pytest.raises(ValueError, match=r"actions must have shape \(2, 4\)"):
        vec.step(np.zeros((3, 4), np.float32))
    with pytest.raises(ValueError, match="actions must be finite"):
        vec.step(np.full((2, 4), np.nan, np.float32))
