"""WorkerVecEnv: several envs per worker process, exactly a DummyVecEnv over all of them."""

from __future__ import annotations

import dataclasses
import zipfile

import gymnasium as gym
import numpy as np
import pytest
from ppo_common import TINY, tiny_settings
from stable_baselines3.common.vec_env import DummyVecEnv

from agents.ppo.trainer import train
from agents.ppo.vec_env import WorkerVecEnv


def _tiny(rank: int):
    def thunk() -> gym.Env:
        env = gym.make("AUVObstacle-v0", scenario=TINY, max_episode_steps=15 + 4 * rank)
        env.action_space.seed(rank)
        return env

    return thunk


def _broken() -> gym.Env:
    raise OSError("no such map: reef.yaml")


def _rollout(venv, steps: int = 40) -> list:
    venv.seed(5)
    out = [venv.reset(), [dict(i) for i in venv.reset_infos]]
    rng = np.random.default_rng(0)
    for _ in range(steps):
        out.append(venv.step(rng.uniform(-1, 1, (venv.num_envs, 4)).astype(np.float32)))
        out.append([dict(i) for i in venv.reset_infos])
    return out


def _same(a, b) -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            _same(a[k], b[k])
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _same(x, y)
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and np.array_equal(a, b)
    else:
        assert a == b


@pytest.mark.parametrize("n_workers", [1, 2, 3])
def test_three_envs_over_workers_step_exactly_as_one_dummy_vec_env(n_workers):
    # episodes of 15, 19 and 23 steps: autoresets at different steps in different workers
    thunks = [_tiny(i) for i in range(3)]
    expected = _rollout(DummyVecEnv(thunks))
    venv = WorkerVecEnv(thunks, n_workers=n_workers, start_method="fork")
    try:
        assert [len(g) for g in venv.groups] == {1: [3], 2: [2, 1], 3: [1, 1, 1]}[n_workers]
        got = _rollout(venv)
        _same(got, expected)  # obs, float32 rewards, dones, infos with terminal_observation
        assert any("terminal_observation" in i for step in got[2::2] for i in step[3])
        assert venv.env_method("get_wrapper_attr", "spec", indices=[2])[0].max_episode_steps == 23
        assert [s.max_episode_steps for s in venv.get_attr("spec")] == [15, 19, 23]
        venv.set_attr("marker", 7, indices=1)
        assert venv.get_attr("marker", indices=[1]) == [7]
        with pytest.raises(IndexError, match=r"env indices must lie in 0\.\.2, got \[3\]"):
            venv.get_attr("marker", indices=[3])
    finally:
        venv.close()
    assert venv.closed and not any(p.is_alive() for p in venv.processes)


def test_a_training_over_two_workers_gives_the_dummy_vec_envs_model(tmp_path):
    base = dataclasses.replace(tiny_settings(tmp_path, use_filter=False), n_envs=4)
    dummy = train(dataclasses.replace(base, out=str(tmp_path / "dummy")))
    workers = train(
        dataclasses.replace(base, vec_env="subproc", n_workers=2, out=str(tmp_path / "w"))
    )
    with zipfile.ZipFile(dummy) as a, zipfile.ZipFile(workers) as b:
        assert a.read("policy.pth") == b.read("policy.pth")


def test_bad_worker_counts_and_failing_envs_raise_clear_errors():
    with pytest.raises(ValueError, match=r"n_workers must be an integer in 1\.\.2, got 3"):
        WorkerVecEnv([_tiny(0), _tiny(1)], n_workers=3, start_method="fork")
    with pytest.raises(ValueError, match="n_workers must be a positive integer"):
        dataclasses.replace(tiny_settings(".", use_filter=False), n_workers=0).validate()
    with pytest.raises(RuntimeError, match=r"worker 1 raised:(.|\n)*no such map: reef\.yaml"):
        WorkerVecEnv([_tiny(0), _broken], n_workers=2, start_method="fork")
    venv = WorkerVecEnv([_tiny(0), _tiny(1)], n_workers=2, start_method="fork")
    try:
        venv.reset()
        with pytest.raises(RuntimeError, match=r"worker 0 raised:(.|\n)*action must"):
            venv.step(np.array([[np.nan] * 4, [0.0] * 4], dtype=np.float32))
        obs = venv.reset()  # the workers live on after an env's error
        assert obs.shape == (2, venv.observation_space.shape[0])
    finally:
        venv.close()
