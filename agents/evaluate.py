"""One evaluation loop for every agent: scripted, learned, or the MPC planner.

Any object with stable-baselines3's ``predict(obs, state, episode_start, deterministic)`` is a
:class:`Policy`. :func:`rollout` runs one episode and records what the comparisons report
and plot: the true path, the inputs, the safety layer's estimates and timings when there is
one (an :class:`~agents.mpc_policy.MPCPolicy`, or a :class:`~safety.filter.SafetyFilter` in
the env's wrapper stack), clearances and collisions.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np

from agents.backend import BackendSpec
from auv_gym.dynamics import disturbance_acceleration
from safety.report import CBF_SLACK_TOL, SafetyReport


@runtime_checkable
class Policy(Protocol):
    """Anything that maps an observation to an action, SB3-style."""

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]: ...


class BasePolicy:
    """:class:`Policy`'s ``predict`` written once, as stable-baselines3's ``BasePolicy`` does:
    an agent gives ``_predict(observation, state, episode_start, deterministic)`` and returns
    ``(action, state)``; keyword extras (the MPC planner's ``info``) pass through to it."""

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
        **extra: Any,
    ) -> tuple[np.ndarray, Any]:
        """The action for ``observation`` (and the recurrent ``state``, passed on)."""
        return self._predict(observation, state, episode_start, deterministic, **extra)

    def _predict(self, observation, state, episode_start, deterministic, **extra):
        raise NotImplementedError(f"{type(self).__name__} must implement _predict")


@dataclass
class EpisodeRecord:
    """Per-step arrays of one episode (length T, or T + 1 for the states)."""

    t: np.ndarray
    states: np.ndarray
    """True states, (T + 1, 8), from the reset."""
    tau: np.ndarray
    """Applied inputs, (T, 4)."""
    clearance: np.ndarray
    """(T + 1, n_obstacles) m."""
    rewards: np.ndarray
    costs: np.ndarray
    """The env's ``info["cost"]`` per step, (T,): 1.0 for a step that ends inside an
    obstacle, else 0.0 (safety-gymnasium's constraint signal, not an objective value)."""
    disturbance: np.ndarray
    """The true perturbation p of each step, (T, 4): ``info["disturbance"]``, the force the
    plant integrated over step k (at the step's start; its yaw noise is held over the step)."""
    disturbance_accel: np.ndarray
    """The same as an acceleration, M(eta_k)^-1 p_k (eq. 10c) at the step's start state and
    with the plant's inertia, (T, 4): the truth the MHE's w_f[4:8] estimates (Fig. 3)."""
    solve_time: np.ndarray
    """Seconds per step spent in the safety layer (MHE + MPC), NaN without one."""
    solver_ok: np.ndarray
    intervened: np.ndarray
    cbf_slack: np.ndarray
    """Largest slack the safety layer's CBF rows took this step, (T,): 0 where every row held,
    > 0 where no input within the bounds met them (the filter then applies the input of least
    violation; its guarantee lapses there), NaN without a safety layer."""
    w_f: np.ndarray
    e_h: np.ndarray
    e_grad: np.ndarray
    time_to_goal: float | None
    collisions: list[int]
    steps: int
    extra: dict[str, Any] = field(default_factory=dict)
    foresight: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """Seconds ahead to the first predicted state whose rows could not hold, (T,): NaN where
    every row held or without a safety layer."""
    warning: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    """The safety layer's early warning per step, (T,) (:attr:`SafetyReport.warning`)."""

    @property
    def warning_lead(self) -> float | None:
        """Seconds from the start of the run of warnings to the first step whose next-state
        rows could not hold (0.0 when that step came unwarned; ``None`` when none came)."""
        failing_now = np.isfinite(self.foresight) & ~self.warning
        if not failing_now.any():
            return None
        first = int(np.argmax(failing_now))
        start = first
        while start > 0 and self.warning[start - 1]:
            start -= 1
        return float(self.t[first] - self.t[start])

    @property
    def min_clearance(self) -> float:
        return float(self.clearance.min()) if self.clearance.size else math.inf

    @property
    def min_clearance_per_obstacle(self) -> list[float]:
        return self.clearance.min(axis=0).tolist() if self.clearance.shape[0] else []

    @property
    def collided(self) -> bool:
        return bool(self.collisions)

    @property
    def collision_points(self) -> np.ndarray:
        inside = (self.clearance < 0).any(axis=1)
        return self.states[inside, :3]

    def summary(self) -> dict[str, Any]:
        st = self.solve_time[np.isfinite(self.solve_time)]
        return {
            "collided": self.collided,
            "collisions": list(self.collisions),
            "min_clearance": self.min_clearance if math.isfinite(self.min_clearance) else None,
            "min_clearance_per_obstacle": self.min_clearance_per_obstacle,
            "reached_goal": self.time_to_goal is not None,
            "time_to_goal": self.time_to_goal,
            "steps": self.steps,
            "return": float(self.rewards.sum()),
            "cost": float(self.costs.sum()),
            "interventions": int(self.intervened.sum()),
            "solver_failures": int((~self.solver_ok).sum()),
            "cbf_slack_steps": int((self.cbf_slack > CBF_SLACK_TOL).sum()),
            "warning_steps": int(self.warning.sum()),
            "warning_lead": self.warning_lead,
            "solve_ms_median": float(np.median(st) * 1e3) if st.size else None,
            "solve_ms_p95": float(np.percentile(st, 95) * 1e3) if st.size else None,
        }


def _safety_report(policy: Any, info: dict[str, Any]) -> SafetyReport | None:
    """The safety layer's report of this step: a filter's (``info["filter"]``), the MPC
    planner's (``policy.last_report``), or ``None`` without a safety layer."""
    if "filter" in info:
        return SafetyReport.from_info(info["filter"])
    return getattr(policy, "last_report", None)


def _safety_arrays(reports: Sequence[SafetyReport | None], n_obs: int) -> dict[str, np.ndarray]:
    """The :class:`EpisodeRecord` arrays of the safety layer's reports, one per step; a step
    without a safety layer has no estimate, no solve and nothing to intervene (NaN, True,
    False)."""

    def column(name: str, missing: Any) -> np.ndarray:
        return np.array([missing if r is None else getattr(r, name) for r in reports])

    T, no_bound = len(reports), np.full(n_obs, math.nan)
    return {
        "solve_time": column("solve_time", math.nan).astype(float),
        "solver_ok": column("success", True).astype(bool),
        "intervened": column("intervened", False).astype(bool),
        "cbf_slack": column("cbf_slack", math.nan).astype(float),
        "foresight": np.array(
            [math.nan if r is None or r.foresight is None else r.foresight for r in reports]
        ),
        "warning": column("warning", False).astype(bool),
        "w_f": column("w_f", np.full(8, math.nan)).reshape(T, 8),
        "e_h": column("e_h", no_bound).reshape(T, n_obs),
        "e_grad": column("e_grad", no_bound).reshape(T, n_obs),
    }


def rollout(
    env: gym.Env,
    policy: Policy,
    seed: int,
    max_steps: int | None = None,
    deterministic: bool = True,
) -> EpisodeRecord:
    """Run one episode of ``policy`` on ``env`` from ``reset(seed=seed)``."""
    if not isinstance(policy, Policy):
        raise TypeError(f"policy must have a predict(obs, ...) method, got {type(policy).__name__}")
    base = env.unwrapped
    obs, info = env.reset(seed=seed)
    uses_info = getattr(policy, "uses_info", False)
    if uses_info:
        policy.reset(info)
    elif hasattr(policy, "reset"):
        policy.reset()
    states, clear = [info["state"]], [info["clearance"]]
    taus, rewards, costs, forces = [], [], [], []
    reports: list[SafetyReport | None] = []
    ts = []
    time_to_goal = None
    n_obs = len(info["clearance"])
    steps = 0
    episode_start = np.ones(1, dtype=bool)
    state = None
    limit = max_steps if max_steps is not None else math.inf
    while steps < limit:
        extra = {"info": info} if uses_info else {}
        action, state = policy.predict(
            obs, state=state, episode_start=episode_start, deterministic=deterministic, **extra
        )
        episode_start = np.zeros(1, dtype=bool)
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        forces.append(info["disturbance"])  # what the plant integrated over this step
        states.append(info["state"])
        taus.append(info["tau"])
        clear.append(info["clearance"])
        rewards.append(reward)
        costs.append(info["cost"])
        ts.append(info["t"])
        reports.append(_safety_report(policy, info))
        if info["is_success"] and time_to_goal is None:
            time_to_goal = float(info["t"])
        if terminated or truncated:
            break
    states, forces = np.asarray(states), np.asarray(forces).reshape(-1, 4)
    return EpisodeRecord(
        t=np.asarray(ts),
        states=states,
        tau=np.asarray(taus).reshape(-1, 4),
        clearance=np.asarray(clear).reshape(len(clear), n_obs),
        rewards=np.asarray(rewards),
        costs=np.asarray(costs),
        disturbance=forces,
        disturbance_accel=disturbance_acceleration(states[:-1], forces, base.plant_vehicle),
        **_safety_arrays(reports, n_obs),
        time_to_goal=time_to_goal,
        collisions=sorted(set(info["collisions"])),
        steps=steps,
    )


def run_episodes(
    fn: Callable[[Any], Any],
    runs: Sequence[Any],
    engine: BackendSpec = BackendSpec(),
    progress: bool = True,
) -> list[Any]:
    """``[fn(run) for run in runs]`` on the backend ``engine`` describes (by default the one
    :func:`agents.backend.make_backend` picks, with one worker per core, at most one per
    run), in order, with a progress bar. Each worker builds its own solvers once and reuses
    them. The first run that raised is re-raised here, with the worker's traceback as its
    cause."""
    from tqdm import tqdm

    from agents.backend import make_backend

    workers = engine.workers or min(len(runs), os.cpu_count() or 1)
    results: list[Any] = [None] * len(runs)
    engine = make_backend(engine.kind, workers, engine.address)
    try:
        with tqdm(total=len(runs), desc="episodes", disable=not progress, unit="run") as bar:
            for outcome in engine.imap(fn, runs):
                outcome.raise_error()
                results[outcome.index] = outcome.result
                bar.update(1)
    finally:
        engine.close()
    return results
