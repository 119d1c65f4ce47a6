"""The safety-filtered env of RLlib, and one PPO iteration on it (agents/rllib_env.py)."""

from __future__ import annotations

import importlib.util
import os

import numpy as np
import pytest

needs_ray = pytest.mark.skipif(
    importlib.util.find_spec("ray") is None, reason="the ray extra is not installed"
)


def test_filtered_env_for_rllib_is_the_filter_over_the_env():
    from agents.rllib_env import make_filtered_env
    from safety.filter import SafetyFilter

    env = make_filtered_env({"method": "cbf", "max_episode_steps": 3, "disturbance_scale": 0.5})
    assert isinstance(env, SafetyFilter)
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        obs, _, terminated, truncated, info = env.step(np.zeros(4, np.float32))
    assert truncated and info["filter"]["method"] == "cbf"
    assert env.observation_space.contains(obs)
    assert env.unwrapped.disturbance.scale == 0.5
    bare = make_filtered_env({"use_filter": False})
    assert not isinstance(bare, SafetyFilter)


@needs_ray
@pytest.mark.slow
def test_rllib_trains_one_ppo_iteration_with_the_filter_in_each_env_runner():
    import ray
    from ray.rllib.algorithms.ppo import PPOConfig

    from agents.rllib_env import register

    ray.init(num_cpus=2, include_dashboard=False)
    try:
        config = (
            PPOConfig()
            .environment(register(), env_config={"method": "rcbf", "max_episode_steps": 100})
            .env_runners(num_env_runners=1, rollout_fragment_length=200)
            .training(train_batch_size_per_learner=200, minibatch_size=100, num_epochs=1)
            .debugging(seed=0)
        )
        algo = config.build_algo()
        result = algo.train()
        assert result["num_env_steps_sampled_lifetime"] >= 200
        assert np.isfinite(result["env_runners"]["episode_return_mean"])

        def probe(runner):
            env = runner.env.unwrapped.envs[0]
            names = []
            while hasattr(env, "env"):
                names.append(type(env).__name__)
                env = env.env
            return os.getpid(), names

        ((pid, names),) = algo.env_runner_group.foreach_env_runner(probe, local_env_runner=False)
        assert pid != os.getpid() and "SafetyFilter" in names  # built inside the runner
        algo.stop()
    finally:
        ray.shutdown()
