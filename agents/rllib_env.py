"""The filtered env under RLlib: training beyond one machine.

:func:`register` registers :data:`ENV_NAME` with Ray Tune's registry. RLlib's env runners
(one process each, on any node of the cluster) call :func:`make_filtered_env` with the
algorithm's ``env_config``, so each runner builds its own env and its own
:class:`~safety.filter.SafetyFilter` (CasADi solvers included) where it runs; nothing
unpicklable leaves the runner. Needs the ``ray`` extra (``pip install -e ".[ray]"``)::

    import ray
    from ray.rllib.algorithms.ppo import PPOConfig

    from agents.rllib_env import register

    ray.init()  # or ray.init(address="auto") on a cluster
    config = (
        PPOConfig()
        .environment(register(), env_config={"method": "rcbf", "max_episode_steps": 600})
        .env_runners(num_env_runners=2)
    )
    algo = config.build_algo()
    print(algo.train()["env_runners"]["episode_return_mean"])
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

ENV_NAME = "AUVObstacleFiltered-v0"
"""The name RLlib finds the filtered env under."""

FILTER_KEYS = ("method", "intervention_penalty", "use_filter")


def make_filtered_env(config: Mapping[str, Any] | None = None):
    """``SafetyFilter(gym.make("AUVObstacle-v0", **env_kwargs), method=...)``.

    ``config``: RLlib's ``env_config`` (an ``EnvContext``): ``method`` (default ``rcbf``),
    ``intervention_penalty`` (0), ``use_filter`` (True; False gives the bare env), and any
    keyword of ``AUVObstacle-v0`` (``scenario``, ``disturbance_scale``,
    ``max_episode_steps``, ...).
    """
    import gymnasium as gym

    import auv_gym  # noqa: F401  (registers AUVObstacle-v0 in this runner's process)
    from safety.filter import SafetyFilter

    kwargs = dict(config or {})
    method = kwargs.pop("method", "rcbf")
    penalty = float(kwargs.pop("intervention_penalty", 0.0))
    use_filter = bool(kwargs.pop("use_filter", True))
    env = gym.make("AUVObstacle-v0", **kwargs)
    if not use_filter:
        return env
    return SafetyFilter(env, method=method, intervention_penalty=penalty)


def register(name: str = ENV_NAME) -> str:
    """Register the filtered env with Ray Tune under ``name``; returns the name, for
    ``AlgorithmConfig.environment(name, env_config=...)``."""
    try:
        from ray.tune.registry import register_env
    except ImportError:
        raise ImportError(
            "RLlib needs the ray extra: pip install -c constraints.txt -e '.[ray]'"
        ) from None
    register_env(name, make_filtered_env)
    return name
