"""VectorSafetyFilter against N separate SafetyFilters inside a SyncVectorEnv.

Short episodes (30 steps) make every env end and autoreset several times, so the comparison
covers Gymnasium 1.x's next-step autoreset: the step that resets an env applies no action
and carries no ``info["filter"]`` for it (its ``_filter`` mask is False).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import auv_gym  # noqa: F401
from auv_gym.scenario import random_scenario
from safety import MPCConfig, SafetyFilter
from safety.compiled.vector import VectorSafetyFilter

TIMES = ("solve_time", "mhe_time", "mpc_time")
LAYOUT = random_scenario(np.random.default_rng(4), 4)


def short() -> gym.Env:
    return gym.make("AUVObstacle-v0", scenario=LAYOUT, max_episode_steps=30)


def reference(n: int, method: str) -> gym.vector.SyncVectorEnv:
    return gym.vector.SyncVectorEnv([lambda: SafetyFilter(short(), method)] * n)


def compare_infos(a: dict, b: dict, tol: float = 1e-12) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if key in TIMES or key.lstrip("_") in TIMES:
            continue
        x, y = a[key], b[key]
        if isinstance(x, dict):
            compare_infos(x, y, tol)
        elif x.dtype == object:
            assert len(x) == len(y)
            for u, v in zip(x, y, strict=True):
                if isinstance(u, np.ndarray):
                    np.testing.assert_allclose(u, v, rtol=0, atol=tol)
                else:
                    assert u == v or (u is None and v is None), (key, u, v)
        elif x.dtype.kind in "fc":
            np.testing.assert_allclose(x, y, rtol=0, atol=tol * max(1.0, np.abs(x).max()))
        else:
            np.testing.assert_array_equal(x, y, err_msg=key)


@pytest.mark.parametrize("method", ["rcbf"])
def test_one_batched_call_gives_what_separate_filters_give(method):
    n, steps = 4, 100
    rng = np.random.default_rng(0)
    proposals = rng.uniform(-1, 1, (steps, n, 4)).astype(np.float32)
    ref = reference(n, method)
    vec = VectorSafetyFilter(gym.vector.SyncVectorEnv([short] * n), method)
    assert vec.compiled
    oa, ia = ref.reset(seed=7)
    ob, ib = vec.reset(seed=7)
    np.testing.assert_array_equal(oa, ob)
    resets = 0
    for k in range(steps):
        oa, ra, ta, ua, ia = ref.step(proposals[k])
        ob, rb, tb, ub, ib = vec.step(proposals[k])
        np.testing.assert_allclose(oa, ob, rtol=0, atol=1e-5)  # float32 observations
        np.testing.assert_allclose(ra, rb, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(ta, tb)
        np.testing.assert_array_equal(ua, ub)
        compare_infos(ia, ib)
        resets += int(np.sum(~ib.get("_filter", np.zeros(n, bool))))
    assert resets >= n  # every env autoreset at least once


def test_the_vector_filter_refuses_what_it_cannot_wrap():
    with pytest.raises(TypeError, match="needs an AUVObstacle-v0 env"):
        VectorSafetyFilter(gym.make_vec("CartPole-v1", num_envs=2, vectorization_mode="sync"))
    with pytest.raises(TypeError, match="synchronous vector env"):
        VectorSafetyFilter(
            gym.make_vec("CartPole-v1", num_envs=2, vectorization_mode="vector_entry_point")
        )
    with pytest.raises(ValueError, match="NEXT_STEP"):
        VectorSafetyFilter(
            gym.make_vec(
                "AUVObstacle-v0",
                num_envs=2,
                vectorization_mode="sync",
                vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP},
            )
        )


def test_the_python_step_serves_a_vector_env_too():
    """Where the C step is not used, each env runs its own Python step."""
    vec = VectorSafetyFilter(
        gym.vector.SyncVectorEnv([short] * 2), "rcbf", MPCConfig(step="python")
    )
    assert not vec.compiled
    vec.reset(seed=0)
    _, _, _, _, infos = vec.step(np.zeros((2, 4), np.float32))
    assert infos["_filter"].all() and infos["filter"]["success"].all()
