"""The paper's planner as an agent: MHE + safe MPC (eq. 29-30) with a tracking cost.

The pure MPC baseline of the comparisons. It follows stable-baselines3's ``predict`` API so
that one evaluation loop serves scripted, learned and MPC agents, and takes the env's
``info`` besides: like the paper's planner it plans from the measurement y = eta and the
input applied, and estimates the rest with the MHE. It never reads the true state.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from agents.evaluate import BasePolicy
from auv_gym.env import unwrap_auv
from safety.cbf import CBFSpec
from safety.controller import ControlStep, SafetyController, Task
from safety.mhe import MHEConfig
from safety.mpc import MPCConfig
from safety.report import SafetyReport

PLANNER_MPC = MPCConfig(rti_iterations=2)
"""The planner's MPC settings: two Gauss-Newton iterations a step on the real-time path.

Beyond the thrust envelope the MHE's estimate of the current moves fast and one iteration
a step trails the converged plan far enough for the vehicle to take another path; a
second iteration follows the converged plan closely at about twice the QP's cost, well
inside the 50 ms control period (``docs/envelope.md``). The filter keeps
:class:`~safety.mpc.MPCConfig`'s single iteration: it runs inside a training loop."""


class MPCPolicy(BasePolicy):
    """MHE + MPC with one CBF variant, driving an ``AUVObstacle-v0`` env.

    Like the paper's planner it does not plan from the observation vector: it reads the
    measurement y = eta and the input applied from the env's ``info``, and estimates the
    rest with the MHE. It never reads the true state. Give it each reset's info with
    :meth:`reset` and each step's info with ``predict(obs, info=info)``:

    Example::

        env = gym.make("AUVObstacle-v0")
        policy = MPCPolicy(env, method="rcbf")
        obs, info = env.reset(seed=0)
        policy.reset(info)
        action, _ = policy.predict(obs, info=info)
        obs, reward, terminated, truncated, info = env.step(action)

    One controller serves every map (the MPC's obstacle slots): a reset to another layout
    never rebuilds a solver.
    """

    uses_info = True
    """:func:`agents.evaluate.rollout` passes ``info`` to :meth:`reset` and :meth:`predict`."""

    def __init__(
        self,
        env: gym.Env,
        method: CBFSpec | str = "rcbf",
        mpc_config: MPCConfig = PLANNER_MPC,
        mhe_config: MHEConfig = MHEConfig(),
    ) -> None:
        base = unwrap_auv(env, "MPCPolicy")
        self.method = CBFSpec.parse(method)
        self.controller = SafetyController.for_env(
            base, self.method, "track", mpc_config=mpc_config, mhe_config=mhe_config
        )
        self._tau_max = base.bounds.tau_max_array
        self.last_step: ControlStep | None = None
        """The controller's latest step, whole (the problem it solved included)."""
        self.last_report: SafetyReport | None = None
        """What the planner did at the latest step, as the filter reports it."""
        self._ready = False

    @property
    def name(self) -> str:
        return f"mpc-{self.method.label}"

    def reset(self, info: dict[str, Any]) -> None:
        """Start an episode from the info of ``env.reset``."""
        self.controller.reset(info["measurement"], Task.from_info(info))
        self.last_step = None
        self.last_report = None
        self._ready = True

    def _predict(self, observation, state, episode_start, deterministic, info=None):
        """The normalised action in [-1, 1]^4 for the measurement in ``info`` (the latest
        reset's or step's)."""
        if info is None or not self._ready:
            raise ValueError(
                "MPCPolicy plans from info['measurement']: call reset(info) after env.reset() "
                "and predict(obs, info=info) with the latest info"
            )
        u_applied = np.asarray(info["tau"], float) if self.last_step is not None else np.zeros(4)
        step = self.controller.step(info["measurement"], u_applied=u_applied)
        self.last_step = step
        self.last_report = SafetyReport.from_step(step, self.method.label, self._tau_max)
        action = (step.tau / self._tau_max).astype(np.float32)
        return np.clip(action, -1.0, 1.0), state
