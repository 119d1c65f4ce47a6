"""The safety filter for stable-baselines3 VecEnvs: N envs' proposals projected in one call.

:class:`VecSafetyFilter` is a :class:`~stable_baselines3.common.vec_env.VecEnvWrapper` over a
VecEnv of ``AUVObstacle-v0`` envs (a ``DummyVecEnv``, ``SubprocVecEnv`` or any other). The
filters run in the learner's process, every env's step in one call into the compiled step
(:class:`~safety.compiled.vector.FilterBank`); the envs may live in worker processes, since
all the filter reads of them is what their infos carry (``info["measurement"]``,
``info["tau"]``, and the reset info's map and scenario) and, once, their vehicle, period and
bounds (``VecEnv.get_attr``). Each env sees what a :class:`~safety.filter.SafetyFilter` of its
own would do: the same applied actions, rewards and ``info["filter"]``, through SB3's
autoreset (an env whose episode ended is reset inside the step, and its filter starts on the
new episode's reset info); ``tests/test_sb3_filter.py`` holds the two to 1e-12.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from auv_gym.params import InputBounds, VehicleParams
from safety.cbf import CBFSpec
from safety.compiled.vector import FilterBank
from safety.controller import Task
from safety.mhe import MHEConfig
from safety.mpc import MPCConfig


@dataclass(frozen=True)
class _Plant:
    """What a filter is built from: the env's nominal vehicle, control period and bounds."""

    vehicle: VehicleParams
    dt: float
    bounds: InputBounds


def _plants(venv: VecEnv) -> list[_Plant]:
    try:
        columns = [venv.get_attr(name) for name in ("vehicle", "dt", "bounds")]
    except AttributeError as exc:
        raise TypeError(
            "VecSafetyFilter needs a VecEnv of AUVObstacle-v0 envs (it reads each env's "
            f"vehicle, dt and bounds): {exc}"
        ) from exc
    return [_Plant(*values) for values in zip(*columns, strict=True)]


class VecSafetyFilter(VecEnvWrapper):
    """Project the proposals of a stable-baselines3 VecEnv of ``AUVObstacle-v0`` envs onto the
    safe set.

    ## Arguments

    * ``venv``: a VecEnv of ``AUVObstacle-v0`` envs (sharing vehicle, period and bounds), with
      the env's thrust action in [-1, 1]; wrap it before ``VecNormalize`` and the like.
    * ``method``, ``mpc_config``, ``mhe_config``, ``intervention_penalty``: as for
      :class:`~safety.filter.SafetyFilter` (no oracle). Where the compiled step does not
      cover the problem, each env runs the Python step (same results, slower).

    ## Example

    ```python
    import gymnasium as gym
    import auv_gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv
    from safety import VecSafetyFilter

    venv = VecSafetyFilter(DummyVecEnv([lambda: gym.make("AUVObstacle-v0")] * 8), "rcbf")
    PPO("MlpPolicy", venv).learn(10_000)   # every env step projected, 8 envs per C call
    ```
    """

    def __init__(
        self,
        venv: VecEnv,
        method: str | CBFSpec = "rcbf",
        mpc_config: MPCConfig | None = None,
        mhe_config: MHEConfig | None = None,
        intervention_penalty: float = 0.0,
    ) -> None:
        super().__init__(venv)
        self.bank = FilterBank(
            _plants(venv), method, mpc_config, mhe_config, intervention_penalty, "VecSafetyFilter"
        )
        self.method = self.bank.method
        self.compiled = self.bank.compiled
        """Whether the envs are filtered by one batched C call (else one Python step each)."""
        self._all = np.arange(self.num_envs)
        self._ready = False

    def _reset_env(self, i: int, info: dict[str, Any]) -> None:
        if "measurement" not in info:
            raise TypeError(
                "VecSafetyFilter needs the AUVObstacle-v0 env's reset info (its measurement, "
                f"map and scenario); env {i}'s has {sorted(info)}"
            )
        self.bank.reset(i, np.asarray(info["measurement"], float), Task.from_info(info))

    def reset(self) -> VecEnvObs:
        obs = self.venv.reset()
        for i, info in enumerate(self.venv.reset_infos):
            self._reset_env(i, info)
        self.reset_infos = self.venv.reset_infos
        self._ready = True
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        if not self._ready:
            raise RuntimeError("VecSafetyFilter.step() called before reset()")
        self.venv.step_async(self.bank.project(actions, self._all))

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        filtered = np.array(rewards, dtype=np.float64)
        reports = self.bank.record(
            filtered, [info["measurement"] for info in infos], [info["tau"] for info in infos]
        )
        for i, report in reports:
            infos[i]["filter"] = report
        self.reset_infos = self.venv.reset_infos
        for i in np.flatnonzero(dones):  # reset inside the VecEnv's step: a new episode
            self._reset_env(i, self.reset_infos[i])
        return obs, filtered.astype(np.asarray(rewards).dtype), dones, infos


__all__ = ["VecSafetyFilter"]
