"""The safety filter: a Gymnasium wrapper that projects any proposed action onto the safe set.

Each step, the wrapper updates the MHE (eq. 29) with the latest measurement y = eta and the
input it applied, then solves the safe MPC of eq. (30) with the projection cost
``||(tau_0 - tau_prop) / tau_max||^2`` (plus a small regularisation on the rest of the
horizon) under the same model, input bounds, soft speed bounds and CBF rows as the planner.
It applies tau_0. A proposal that is already safe passes unchanged, up to solver tolerance.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import RecordConstructorArgs

from auv_gym.env import unwrap_auv
from safety.cbf import CBFSpec
from safety.compiled.controller import make_controller
from safety.controller import SafetyController, Task
from safety.mhe import MHEConfig
from safety.mpc import MPCConfig
from safety.report import SafetyReport

INTERVENTION_TOLERANCE = 1e-3
"""An applied action differing from the proposal by more than this (max-norm, in the
normalised action units) counts as an intervention."""


class SafetyFilter(gym.Wrapper, RecordConstructorArgs):
    """Project a policy's actions onto the safe set of an ``AUVObstacle-v0`` env.

    ## Description

    The MHE-based robust CBF safety layer of the paper (or any of its CBF variants) as a
    wrapper. It sees the measurement ``info["measurement"]`` and the inputs it applied,
    never the true state, unless ``oracle=True``. The action space is unchanged.

    ## Arguments

    * ``env``: an ``AUVObstacle-v0`` env, possibly wrapped (``gym.make`` wrappers are fine).
    * ``method``: ``"rcbf"`` (default, the paper's method), ``"cbf"``, ``"dcbf:GAMMA"``,
      ``"vrcbf"`` (the robust rows over a 4 s look-ahead), ``"dobcbf:GAMMA"`` (a
      disturbance-observer DCBF, a baseline); see :mod:`safety.cbf`.
    * ``mpc_config``, ``mhe_config``: solver and estimator settings; ``mpc_config.step``
      picks the compiled step (one C call a step, the default where it covers the
      problem) or the Python reference.
    * ``oracle``: use the true state instead of the MHE's state estimate.
    * ``intervention_penalty``: subtract ``penalty * ||a_applied - a_proposed||^2`` from the
      reward (default 0: the env's reward unchanged), so that a learner is taught to propose
      safe actions rather than lean on the filter.

    ## Info

    ``info["filter"]`` on every step: ``proposed`` and ``applied`` (normalised actions),
    ``intervened`` (bool), ``status``, ``success``, ``fallback`` (``None``,
    ``"shifted_plan"`` or ``"brake"`` after a solver failure), ``solve_time`` (s, MHE +
    projection; ``mhe_time``, ``mpc_time``), ``failures``, ``interventions`` and
    ``slot_overflows`` (counts this episode), ``cbf_slack``, ``soft`` (the QP needed its
    slacks), the estimates ``x_hat``, ``w_f``, ``e_h``, ``e_grad`` (per obstacle of the
    map), ``slots`` (the map indices the MPC held), ``reach`` (m the vehicle can move
    within the horizon), ``slot_overflow`` (an obstacle outside the slots was within
    reach), ``predicted_path`` ((N + 1, 3) positions of the plan), ``clearance`` (m, to the
    nearest robust surface), and the early warning: ``foresight`` (s ahead to the first
    predicted state whose rows could not hold, or ``None``) and ``warning`` (that state
    lies beyond the next one: the filter foresees a step it cannot keep safe).

    ## Rendering

    ``render()`` is the env's frame, unchanged: the filter emits what it did in
    ``info["filter"]`` and draws nothing. :class:`agents.overlay.FilterOverlay` draws it
    over the frames: ``FilterOverlay(SafetyFilter(gym.make("AUVObstacle-v0",
    render_mode="rgb_array")))``, and Gymnasium's ``RecordVideo`` outside that records them.

    ## Copies

    A filtered env pickles and deep-copies at any time (for process pools, cloudpickle,
    ``copy.deepcopy``): the copy keeps the estimator's window and bounds and the solver's
    warm start, and rebuilds its CasADi functions (from the compile cache).

    ## Example

    ```python
    import gymnasium as gym
    import auv_gym
    from safety import SafetyFilter

    env = SafetyFilter(gym.make("AUVObstacle-v0"), method="rcbf")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    info["filter"]["intervened"]
    ```
    """

    def __init__(
        self,
        env: gym.Env,
        method: str | CBFSpec = "rcbf",
        mpc_config: MPCConfig | None = None,
        mhe_config: MHEConfig | None = None,
        oracle: bool = False,
        intervention_penalty: float = 0.0,
    ) -> None:
        RecordConstructorArgs.__init__(
            self,
            method=method,
            mpc_config=mpc_config,
            mhe_config=mhe_config,
            oracle=oracle,
            intervention_penalty=intervention_penalty,
        )
        gym.Wrapper.__init__(self, env)
        base = unwrap_auv(env, "SafetyFilter (it reads the vehicle model, the map and y)")
        self.method = CBFSpec.parse(method)
        self.mpc_config = mpc_config or MPCConfig()
        self.mhe_config = mhe_config or MHEConfig()
        self.oracle = bool(oracle)
        if not (np.isfinite(intervention_penalty) and intervention_penalty >= 0):
            raise ValueError(f"intervention_penalty must be >= 0, got {intervention_penalty}")
        self.intervention_penalty = float(intervention_penalty)
        self.controller: SafetyController | None = None
        """Built at the first reset, inside the process that steps the env (e.g. a
        SubprocVecEnv worker); one controller serves every map (obstacle slots)."""
        self._tau_max = base.bounds.tau_max_array
        self._y = np.zeros(4)
        self._x_true = np.zeros(8)
        self._applied = np.zeros(4)
        self.failures = 0
        self.interventions = 0
        self.slot_overflows = 0
        self.total_failures = 0
        """Solver failures over the wrapper's lifetime (all episodes)."""
        self.last_report: SafetyReport | None = None
        """What the filter did at the latest step (``None`` before the first)."""

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        if self.controller is None:
            self.controller = make_controller(  # the compiled step, or Python's
                self.env.unwrapped,
                self.method,
                "filter",
                mpc_config=self.mpc_config,
                mhe_config=self.mhe_config,
            )
        self.controller.reset(info["measurement"], Task.from_info(info))
        self._y = np.asarray(info["measurement"], float)
        self._x_true = np.asarray(info["state"], float)
        self._applied = np.zeros(4)
        self.failures = 0
        self.interventions = 0
        self.slot_overflows = 0
        self.last_report = None
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self.controller is None:
            raise RuntimeError("SafetyFilter.step() called before reset()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (4,):
            raise ValueError(f"action must have shape (4,), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"action must be finite, got {a.tolist()}")
        a_prop = np.minimum(np.maximum(a, -1.0), 1.0)  # np.clip, without its overhead
        x_oracle = self._x_true if self.oracle else None
        step = self.controller.step(
            self._y, u_prop=a_prop * self._tau_max, u_applied=self._applied, x_oracle=x_oracle
        )
        a_safe = np.minimum(np.maximum(step.tau / self._tau_max, -1.0), 1.0)
        intervened = bool(np.abs(a_safe - a_prop).max() > INTERVENTION_TOLERANCE)
        self.interventions += intervened
        if not step.success:
            self.failures += 1
            self.total_failures += 1
        obs, reward, terminated, truncated, info = self.env.step(a_safe.astype(np.float32))
        if self.intervention_penalty:
            # teaches a learner to propose safe actions itself (the env's reward is kept in
            # info["filter"]["env_reward"])
            info_reward = reward
            reward = reward - self.intervention_penalty * float(np.sum((a_safe - a_prop) ** 2))
        else:
            info_reward = reward
        self.slot_overflows += step.slots.overflow
        self._y = np.asarray(info["measurement"], float)
        self._x_true = np.asarray(info["state"], float)
        self._applied = np.asarray(info["tau"], float)
        self.last_report = SafetyReport.from_step(
            step,
            self.method.label,
            self._tau_max,
            proposed=a_prop,
            applied=a_safe,
            intervened=intervened,
            failures=self.failures,
            interventions=self.interventions,
            slot_overflows=self.slot_overflows,
            env_reward=info_reward,
        )
        info["filter"] = self.last_report.as_info()
        return obs, reward, terminated, truncated, info
