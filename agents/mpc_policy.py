"""The paper's planner as an agent: MHE + safe MPC (eq. 29-30) with a tracking cost.

The pure MPC baseline of the comparisons. It follows stable-baselines3's ``predict`` API so
that one evaluation loop serves scripted, learned and MPC agents, but it does not plan from
the observation vector: like the paper's planner it reads the env's measurement y = eta
(``info["measurement"]``, kept by the env as ``last_measurement``) and the input applied,
and estimates the rest with the MHE. It never reads the true state.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from auv_gym.env import AUVObstacleEnv
from safety.cbf import CBFSpec
from safety.controller import ControlStep, SafetyController
from safety.mhe import MHEConfig
from safety.mpc import MPCConfig


def unwrap_auv(env: gym.Env) -> AUVObstacleEnv:
    """The :class:`AUVObstacleEnv` under any wrappers, or a TypeError naming what was given."""
    base = getattr(env, "unwrapped", env)
    if not isinstance(base, AUVObstacleEnv):
        raise TypeError(
            f"expected an AUVObstacle-v0 env (possibly wrapped), got {type(base).__name__}"
        )
    return base


class MPCPolicy:
    """MHE + MPC with one CBF variant, driving an ``AUVObstacle-v0`` env.

    Example::

        env = gym.make("AUVObstacle-v0")
        policy = MPCPolicy(env, method="rcbf")
        obs, info = env.reset(seed=0)
        action, _ = policy.predict(obs)

    The controller resets itself when the env's step counter is back at zero (a new episode)
    and rebuilds its solvers if the number of obstacles changes.
    """

    def __init__(
        self,
        env: gym.Env,
        method: CBFSpec | str = "rcbf",
        mpc_config: MPCConfig = MPCConfig(),
        mhe_config: MHEConfig = MHEConfig(),
    ) -> None:
        self.env = unwrap_auv(env)
        self.spec = CBFSpec.parse(method)
        self.mpc_config = mpc_config
        self.mhe_config = mhe_config
        self._controllers: dict[int, SafetyController] = {}
        self.controller: SafetyController | None = None
        self.last_step: ControlStep | None = None
        self._episode_id: tuple[int, int] | None = None

    @property
    def name(self) -> str:
        return f"mpc-{self.spec.label}"

    def _controller_for(self, n_obstacles: int) -> SafetyController:
        # built lazily, inside the process that steps the env (e.g. a SubprocVecEnv worker)
        if n_obstacles not in self._controllers:
            self._controllers[n_obstacles] = SafetyController.for_env(
                self.env, self.spec, "track", self.mpc_config, self.mhe_config
            )
        return self._controllers[n_obstacles]

    def _sync_episode(self) -> None:
        env = self.env
        episode = (id(env.scenario), env.episode_count)
        if env.step_count == 0 or self._episode_id != episode or self.controller is None:
            centers, radii = env.safety_map()
            self.controller = self._controller_for(len(radii))
            self.controller.reset(
                env.last_measurement, env.scenario.goal, env.scenario.goal_heading, centers, radii
            )
            self._episode_id = episode
            self._first = True

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """The normalised action in [-1, 1]^4 for the env's current measurement."""
        self._sync_episode()
        env = self.env
        assert self.controller is not None
        if self._first:
            step = self.controller.step(env.last_measurement, u_applied=np.zeros(4))
            self._first = False
        else:
            step = self.controller.step(env.last_measurement, u_applied=env.last_tau)
        self.last_step = step
        action = (step.tau / env.bounds.tau_max_array).astype(np.float32)
        return np.clip(action, -1.0, 1.0), state
