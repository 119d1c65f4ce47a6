"""The safety filter for vector envs: N envs' proposals projected in one call.

:class:`VectorSafetyFilter` wraps a synchronous vector env of ``AUVObstacle-v0`` (e.g.
``gym.make_vec("AUVObstacle-v0", num_envs=16, vectorization_mode="sync")``) and, each step,
filters every env's proposal in ONE call into the compiled step: a C loop over the envs'
states (estimator window, warm start, slots; :func:`safety.compiled.controller.step_many`).
Each env sees what a :class:`~safety.filter.SafetyFilter` of its own would do: the same
applied actions, rewards and ``info["filter"]`` (in the vector info format, with its
``_filter`` mask), including Gymnasium 1.x's autoreset (an env whose episode ended is
reset at the next step, which applies no action and filters nothing for it);
``tests/test_vector_filter.py`` holds the two to 1e-12.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper

from auv_gym.env import unwrap_auv
from safety.cbf import CBFSpec
from safety.compiled.controller import CompiledController, make_controller, step_many
from safety.controller import Task
from safety.filter import INTERVENTION_TOLERANCE
from safety.mhe import MHEConfig
from safety.mpc import MPCConfig
from safety.report import SafetyReport


def _task(base: Any) -> Task:
    """The task of an env's current episode, read from the env (the vector env's stacked
    reset infos cannot hold maps of different sizes)."""
    return Task.from_info(
        {"scenario": base.scenario, "map": {"centers": base.map_centers, "radii": base.map_radii}}
    )


class FilterBank:
    """The state of N envs' filters and their step in one call: what
    :class:`VectorSafetyFilter` (Gymnasium) and :class:`~safety.compiled.sb3.VecSafetyFilter`
    (stable-baselines3) share.

    ``plants`` holds, per env, anything with the env's ``vehicle``, ``dt`` and ``bounds``
    (an ``AUVObstacleEnv``); all must be equal. A step is :meth:`project` (the proposals of
    the envs in ``live`` to the actions the envs apply) and, once the envs stepped,
    :meth:`record` (their measurements, applied inputs and rewards to the filters' records);
    :meth:`reset` starts env ``i``'s filter on a new episode.
    """

    def __init__(
        self,
        plants: list[Any],
        method: str | CBFSpec,
        mpc_config: MPCConfig | None,
        mhe_config: MHEConfig | None,
        intervention_penalty: float,
        wrapper: str,
    ) -> None:
        if not (np.isfinite(intervention_penalty) and intervention_penalty >= 0):
            raise ValueError(f"intervention_penalty must be >= 0, got {intervention_penalty}")
        first = plants[0]
        for b in plants[1:]:
            if (b.vehicle, b.dt, b.bounds) != (first.vehicle, first.dt, first.bounds):
                raise ValueError(f"{wrapper} needs envs of one vehicle, period and bounds")
        self.method = CBFSpec.parse(method)
        self.mpc_config = mpc_config or MPCConfig()
        self.mhe_config = mhe_config or MHEConfig()
        self.intervention_penalty = float(intervention_penalty)
        self.controllers = [
            make_controller(
                b, self.method, "filter", mpc_config=self.mpc_config, mhe_config=self.mhe_config
            )
            for b in plants
        ]
        self.compiled = all(isinstance(c, CompiledController) for c in self.controllers)
        """Whether the envs are filtered by one batched C call (else one Python step each)."""
        n = len(plants)
        self.num_envs = n
        self._tau_max = first.bounds.tau_max_array
        self._y = np.zeros((n, 4))
        self._applied = np.zeros((n, 4))
        self._pending: tuple | None = None
        self.failures = np.zeros(n, dtype=int)
        self.interventions = np.zeros(n, dtype=int)
        self.slot_overflows = np.zeros(n, dtype=int)

    def reset(self, i: int, measurement: np.ndarray, task: Task) -> None:
        self.controllers[i].reset(measurement, task)
        self._y[i] = measurement
        self._applied[i] = 0.0
        self.failures[i] = self.interventions[i] = self.slot_overflows[i] = 0

    def project(self, actions: Any, live: np.ndarray) -> np.ndarray:
        """The float32 actions the envs apply: the proposals (clipped to [-1, 1]) projected
        for the envs in ``live`` (indices), passed through for the others."""
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, 4):
            raise ValueError(f"actions must have shape ({self.num_envs}, 4), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("actions must be finite")
        a_prop = np.clip(a, -1.0, 1.0)
        u_prop = a_prop * self._tau_max
        if self.compiled:
            controllers = [self.controllers[i] for i in live]
            steps = step_many(controllers, self._y[live], self._applied[live], u_prop[live])
        else:
            steps = [
                self.controllers[i].step(self._y[i], u_prop=u_prop[i], u_applied=self._applied[i])
                for i in live
            ]
        env_actions = a_prop.astype(np.float32)
        safe = intervened = penalties = None
        if len(live):
            taus = np.array([st.tau for st in steps])
            safe = np.clip(taus / self._tau_max, -1.0, 1.0)
            env_actions[live] = safe.astype(np.float32)
            gap = safe - a_prop[live]
            intervened = np.max(np.abs(gap), axis=1) > INTERVENTION_TOLERANCE
            penalties = np.sum(gap**2, axis=1)
        self._pending = (live, steps, a_prop, safe, intervened, penalties)
        return env_actions

    def record(
        self, rewards: np.ndarray, measurements: Any, taus: Any
    ) -> list[tuple[int, dict[str, Any]]]:
        """After the envs applied :meth:`project`'s actions: each live env's
        ``info["filter"]`` as ``(env index, info)``; ``rewards`` (float64, one per env) get
        the intervention penalty in place. ``measurements`` and ``taus`` are the envs'
        ``info["measurement"]`` and ``info["tau"]``, indexable by env."""
        if self._pending is None:
            raise RuntimeError("FilterBank.record() called before project()")
        live, steps, a_prop, safe, intervened, penalties = self._pending
        self._pending = None
        reports: list[tuple[int, dict]] = []
        for j, (i, st) in enumerate(zip(live, steps, strict=True)):
            self._y[i] = measurements[i]
            self._applied[i] = taus[i]
            self.interventions[i] += intervened[j]
            self.failures[i] += not st.success
            self.slot_overflows[i] += st.slots.overflow
            env_reward = float(rewards[i])
            if self.intervention_penalty:
                rewards[i] = env_reward - self.intervention_penalty * float(penalties[j])
            report = SafetyReport.from_step(
                st,
                self.method.label,
                self._tau_max,
                proposed=a_prop[i],
                applied=safe[j],
                intervened=bool(intervened[j]),
                failures=int(self.failures[i]),
                interventions=int(self.interventions[i]),
                slot_overflows=int(self.slot_overflows[i]),
                env_reward=env_reward,
            )
            reports.append((i, report.as_info()))
        return reports


class VectorSafetyFilter(VectorWrapper):
    """Project the proposals of a synchronous ``AUVObstacle-v0`` vector env onto the safe set.

    ## Arguments

    * ``env``: a :class:`gymnasium.vector.SyncVectorEnv` of ``AUVObstacle-v0`` envs (its
      sub-envs must share the vehicle, period and bounds), in the default ``NEXT_STEP``
      autoreset mode.
    * ``method``, ``mpc_config``, ``mhe_config``, ``intervention_penalty``: as for
      :class:`~safety.filter.SafetyFilter` (no oracle). Where the compiled step does not
      cover the problem, each env runs the Python step (same results, slower).

    ## Example

    ```python
    import gymnasium as gym
    import auv_gym
    from safety import VectorSafetyFilter

    envs = VectorSafetyFilter(gym.make_vec("AUVObstacle-v0", num_envs=16), method="rcbf")
    obs, infos = envs.reset(seed=0)
    obs, rewards, terminated, truncated, infos = envs.step(envs.action_space.sample())
    infos["filter"]["intervened"]  # (16,), with the mask infos["filter"]["_intervened"]
    ```
    """

    def __init__(
        self,
        env: VectorEnv,
        method: str | CBFSpec = "rcbf",
        mpc_config: MPCConfig | None = None,
        mhe_config: MHEConfig | None = None,
        intervention_penalty: float = 0.0,
    ) -> None:
        super().__init__(env)
        envs = getattr(env.unwrapped, "envs", None)
        if envs is None:
            raise TypeError(
                "VectorSafetyFilter needs a synchronous vector env (SyncVectorEnv, "
                f"vectorization_mode='sync'), got {type(env.unwrapped).__name__}"
            )
        mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        if mode != AutoresetMode.NEXT_STEP:
            raise ValueError(f"VectorSafetyFilter supports the NEXT_STEP autoreset, got {mode}")
        self.bases = [unwrap_auv(e, "VectorSafetyFilter (it reads each env's model and map)")
                      for e in envs]  # fmt: skip
        self.bank = FilterBank(
            self.bases, method, mpc_config, mhe_config, intervention_penalty, "VectorSafetyFilter"
        )
        self.method = self.bank.method
        self.compiled = self.bank.compiled
        """Whether the envs are filtered by one batched C call (else one Python step each)."""
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._ready = False

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        obs, infos = self.env.reset(seed=seed, options=options)
        mask = (options or {}).get("reset_mask", np.ones(self.num_envs, dtype=bool))
        for i in np.flatnonzero(mask):
            self._reset_env(i, infos)
        self._autoreset[mask] = False
        self._ready = True
        return obs, infos

    def _reset_env(self, i: int, infos: dict[str, Any]) -> None:
        self.bank.reset(i, np.asarray(infos["measurement"][i], float), _task(self.bases[i]))

    def step(self, actions: Any) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict]:
        if not self._ready:
            raise RuntimeError("VectorSafetyFilter.step() called before reset()")
        env_actions = self.bank.project(actions, np.flatnonzero(~self._autoreset))
        obs, rewards, terminated, truncated, infos = self.env.step(env_actions)
        rewards = np.array(rewards, dtype=np.float64)
        reports = self.bank.record(rewards, infos["measurement"], infos["tau"])
        if "filter" in infos:  # an inner wrapper's own "filter" key: merge env by env
            add_info = self.env.unwrapped._add_info
            for i, info in reports:
                add_info(infos, {"filter": info}, i)
        elif reports:
            infos["filter"], infos["_filter"] = stack_infos(reports, self.num_envs)
        for i in np.flatnonzero(self._autoreset):  # reset by the vector env at this step
            self._reset_env(i, infos)
        self._autoreset = np.logical_or(terminated, truncated)
        return obs, rewards, terminated, truncated, infos


def stack_infos(infos: list[tuple[int, dict]], num_envs: int) -> tuple[dict, np.ndarray]:
    """The vector-info form of per-env dicts of plain values (``(env index, info)`` in
    increasing index order), as ``VectorEnv._add_info`` builds it env by env: per key an
    array typed by the first env's value (a scalar's type, an array's shape and dtype, else
    objects) and its ``_key`` mask; returns it with the mask of the envs present. One pass
    per key instead of one generic merge per env and key."""
    mask = np.zeros(num_envs, dtype=np.bool_)
    index = [i for i, _ in infos]
    mask[index] = True
    out: dict[str, Any] = {}
    for key, first in infos[0][1].items():
        if type(first) in (int, float, bool) or issubclass(type(first), np.number):
            array = np.zeros(num_envs, dtype=type(first))
        elif isinstance(first, np.ndarray):
            array = np.zeros((num_envs, *first.shape), dtype=first.dtype)
        else:
            array = np.full(num_envs, fill_value=None, dtype=object)
        for i, info in infos:
            array[i] = info[key]
        out[key], out[f"_{key}"] = array, mask.copy()
    return out, mask
