"""Wrappers that shape what a learner sees and does on ``AUVObstacle-v0`` (docs/design.md,
"Learning").

* :class:`ActionRepeat`: one decision held for ``repeat`` control steps of 0.05 s. A
  :class:`~safety.filter.SafetyFilter` inside still projects at every 0.05 s step.
* :class:`CurrentObservation`: appends what the safety layer's MHE knows about the current,
  the acceleration part of its estimate w_f (eq. 29), rotated into the body frame. Behind a
  filter it reads ``info["filter"]["w_f"]``; without one it runs its own MHE on the same
  measurements, so a policy sees the same quantity with and without the filter.
* :class:`Curriculum`: at each reset, a disturbance scale that ramps up over the first
  env steps, a share of random layouts, and a success radius around B that shrinks.

They keep Gymnasium's API (spaces, ``info``) and compose in the order
``SafetyFilter -> CurrentObservation -> ActionRepeat`` (inner to outer).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from auv_gym.disturbances import make_disturbance
from auv_gym.env import AUVObstacleEnv

CURRENT_CLIP = 3.0
"""Bound of the appended current estimate (m/s^2, rad/s^2); the paper's current peaks at
about 1.2 m/s^2 on the default vehicle."""


def _auv(env: gym.Env) -> AUVObstacleEnv:
    base = env.unwrapped
    if not isinstance(base, AUVObstacleEnv):
        raise TypeError(f"this wrapper needs an AUVObstacle-v0 env, got {type(base).__name__}")
    return base


class ActionRepeat(gym.Wrapper):
    """Apply each action for ``repeat`` steps (or until the episode ends); sum the rewards.

    ``info`` is the last step's, with ``info["repeat"]``: ``steps`` taken, and over them
    ``cost`` (steps inside an obstacle), ``interventions``, ``solver_failures`` and
    ``solve_time`` (s) of a safety filter inside (0 without one), and ``collision`` (any step
    inside).
    """

    def __init__(self, env: gym.Env, repeat: int) -> None:
        if not (isinstance(repeat, int) and repeat >= 1):
            raise ValueError(f"action repeat must be a positive integer, got {repeat!r}")
        super().__init__(env)
        self.repeat = repeat

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        total = 0.0
        cost = 0.0
        interventions = failures = steps = 0
        solve_time = 0.0
        collision = False
        for _ in range(self.repeat):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            steps += 1
            cost += float(info.get("cost", 0.0))
            collision |= bool(info.get("collision", False))
            report = info.get("filter")
            if report is not None:
                interventions += bool(report["intervened"])
                failures += not bool(report["success"])
                solve_time += float(report.get("solve_time", 0.0))
            if terminated or truncated:
                break
        info["repeat"] = {
            "steps": steps,
            "cost": cost,
            "interventions": interventions,
            "solver_failures": failures,
            "solve_time": solve_time,
            "collision": collision,
        }
        return obs, total, terminated, truncated, info


class CurrentObservation(gym.Wrapper):
    """Append the current's acceleration (body frame) to the observation.

    The appended 4 entries are the acceleration part of the MHE's w_f (entries 4-7: x, y, z,
    yaw in the earth frame), rotated by the measured heading into the body frame of the
    observation's other vectors, clipped to +-:data:`CURRENT_CLIP`; zero at reset.

    ``source="estimate"`` (default): behind a :class:`~safety.filter.SafetyFilter` (inside
    this wrapper) the filter's ``info["filter"]["w_f"]``; otherwise an
    :class:`~safety.mhe.MHE` of this wrapper's own on ``info["measurement"]`` and
    ``info["tau"]`` (about 3 ms per step here). ``source="truth"``: the true perturbation
    ``info["disturbance"]`` as an acceleration, M(x)^-1 p of eq. (10c), the quantity the
    estimate converges to; cheap, for pre-training without the filter.
    """

    def __init__(self, env: gym.Env, mhe_config: Any = None, source: str = "estimate") -> None:
        if source not in ("estimate", "truth"):
            raise ValueError(f"source must be 'estimate' or 'truth', got {source!r}")
        super().__init__(env)
        self._base = _auv(env)
        self.source = source
        self._mhe_config = mhe_config
        self._mhe: Any = None
        self._own = False
        self._d_map: Any = None
        box = env.observation_space
        if not (isinstance(box, spaces.Box) and len(box.shape) == 1):
            raise TypeError(f"CurrentObservation needs a flat Box observation, got {box!r}")
        bound = np.full(4, CURRENT_CLIP, dtype=box.dtype)
        self.observation_space = spaces.Box(
            np.concatenate([box.low, -bound]), np.concatenate([box.high, bound]), dtype=box.dtype
        )

    def _true_w_f(self, info: dict[str, Any]) -> np.ndarray:
        if self._d_map is None:
            from auv_gym.dynamics import casadi_control_affine

            self._d_map = casadi_control_affine(self._base.plant_vehicle)
        d = np.asarray(self._d_map(info["state"])[2])  # d_map of eq. (10c), (8, 4)
        return d @ np.asarray(info["disturbance"], dtype=float)

    def _own_mhe(self) -> Any:
        from safety.mhe import MHE, MHEConfig

        if self._mhe is None:  # built lazily, in the process that steps the env
            self._mhe = MHE(
                self._base.vehicle, self._base.dt, config=self._mhe_config or MHEConfig()
            )
        return self._mhe

    def _extend(self, obs: np.ndarray, w_f: np.ndarray | None, psi: float) -> np.ndarray:
        extra = np.zeros(4)
        if w_f is not None:
            ax, ay, az, ar = (float(v) for v in np.asarray(w_f)[4:8])
            c, s = math.cos(psi), math.sin(psi)
            extra[:] = (c * ax + s * ay, -s * ax + c * ay, az, ar)
        extra = np.clip(extra, -CURRENT_CLIP, CURRENT_CLIP)
        return np.concatenate([np.asarray(obs, dtype=np.float32), extra.astype(np.float32)])

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._own = "filter" not in info and self.source == "estimate"
        if self._own:
            self._own_mhe().reset(info["measurement"])
        return self._extend(obs, None, float(info["measurement"][3])), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        report = info.get("filter")
        if self.source == "truth":
            w_f = self._true_w_f(info)
        elif report is not None:
            w_f = report["w_f"]
        else:
            if not self._own:
                raise RuntimeError("CurrentObservation.step() called before reset()")
            centers, radii = self._base.safety_map()
            est = self._mhe.update(info["measurement"], info["tau"], centers, radii)
            w_f = est.w_f
        info["current_estimate"] = np.asarray(w_f)[4:8].copy()
        return (
            self._extend(obs, w_f, float(info["measurement"][3])),
            reward,
            terminated,
            truncated,
            info,
        )


class Curriculum(gym.Wrapper):
    """Draw each episode's disturbance scale, layout and success radius at reset.

    * The disturbance scale ramps linearly from ``start_scale`` to ``scale`` over the first
      ``ramp_steps`` control steps this env takes (per env: divide a total budget by the
      number of envs), then stays at ``scale``.
    * With probability ``random_fraction`` an episode runs on a random layout
      (``scenario="random"``, drawn from the env's seed), otherwise on ``scenario``.
    * With ``goal_tolerance_start`` the radius around B that counts as reaching it (the env's
      ``goal_tolerance`` reset option) starts at that value and shrinks geometrically to
      ``goal_tolerance_end`` over the first ``goal_tolerance_steps`` control steps (per env),
      ``r = r0 (r1 / r0)^(k / K)``; after that the scenario's own tolerance applies.
      :meth:`set_goal_tolerance` replaces that schedule by a radius chosen from outside (the
      training's success-driven curriculum, :class:`~agents.train_ppo.GoalToleranceCallback`).
    * ``start_step``: control steps this env's schedule has already run (a later training
      phase goes on where the earlier one stopped, instead of starting the ramps again).

    ``info["curriculum"]`` at reset says what was drawn; every step's ``info`` carries the
    episode's ``goal_tolerance`` (None: the scenario's).
    """

    def __init__(
        self,
        env: gym.Env,
        scenario: Any = "paper",
        disturbance: str = "paper",
        scale: float = 1.0,
        start_scale: float = 0.0,
        ramp_steps: int = 0,
        random_fraction: float = 0.0,
        seed: int | None = None,
        goal_tolerance_start: float | None = None,
        goal_tolerance_end: float = 0.2,
        goal_tolerance_steps: int = 0,
        start_step: int = 0,
    ) -> None:
        if ramp_steps < 0:
            raise ValueError(f"ramp_steps must be >= 0, got {ramp_steps}")
        if not 0.0 <= random_fraction <= 1.0:
            raise ValueError(f"random_fraction must lie in [0, 1], got {random_fraction}")
        if goal_tolerance_start is not None and not (
            math.isfinite(goal_tolerance_start) and goal_tolerance_start > 0
        ):
            raise ValueError(
                f"goal_tolerance_start must be a positive number (m) or None, got "
                f"{goal_tolerance_start!r}"
            )
        if not (math.isfinite(goal_tolerance_end) and goal_tolerance_end > 0):
            raise ValueError(f"goal_tolerance_end must be positive (m), got {goal_tolerance_end!r}")
        if goal_tolerance_steps < 0:
            raise ValueError(f"goal_tolerance_steps must be >= 0, got {goal_tolerance_steps}")
        if start_step < 0:
            raise ValueError(f"start_step must be >= 0, got {start_step}")
        super().__init__(env)
        self._base = _auv(env)
        self.scenario = scenario
        self.disturbance = disturbance
        self.scale = float(scale)
        self.start_scale = float(start_scale)
        self.ramp_steps = int(ramp_steps)
        self.random_fraction = float(random_fraction)
        self.goal_tolerance_start = (
            None if goal_tolerance_start is None else float(goal_tolerance_start)
        )
        self.goal_tolerance_end = float(goal_tolerance_end)
        self.goal_tolerance_steps = int(goal_tolerance_steps)
        self.steps = int(start_step)
        self._goal_tolerance: float | None = None
        self._set_tolerance: float | None = None
        self._tolerance_is_set = False
        self._rng = np.random.default_rng(seed)

    def current_scale(self) -> float:
        if self.ramp_steps == 0 or self.steps >= self.ramp_steps:
            return self.scale
        return self.start_scale + (self.scale - self.start_scale) * self.steps / self.ramp_steps

    def set_goal_tolerance(self, tolerance: float | None) -> None:
        """Use ``tolerance`` (m; None: the scenario's own) from the next reset on, instead of
        the step schedule."""
        if tolerance is not None and not (math.isfinite(tolerance) and tolerance > 0):
            raise ValueError(f"goal tolerance must be a positive number (m), got {tolerance!r}")
        self._set_tolerance = None if tolerance is None else float(tolerance)
        self._tolerance_is_set = True

    def current_goal_tolerance(self) -> float | None:
        """The success radius (m) of an episode starting now; None: the scenario's own."""
        if self._tolerance_is_set:
            return self._set_tolerance
        r0, r1 = self.goal_tolerance_start, self.goal_tolerance_end
        k_end = self.goal_tolerance_steps
        if r0 is None or k_end == 0 or self.steps >= k_end:
            return None
        return r0 * (r1 / r0) ** (self.steps / k_end)

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        scale = self.current_scale()
        self._base.disturbance = make_disturbance(self.disturbance, scale)
        layout = "random" if self._rng.random() < self.random_fraction else self.scenario
        options = dict(kwargs.pop("options", None) or {})
        options.setdefault("scenario", layout)
        tolerance = self.current_goal_tolerance()
        if tolerance is not None:
            options.setdefault("goal_tolerance", tolerance)
        self._goal_tolerance = options.get("goal_tolerance")
        obs, info = self.env.reset(options=options, **kwargs)
        info["curriculum"] = {
            "disturbance_scale": scale,
            "random_layout": layout == "random",
            "goal_tolerance": self._goal_tolerance,
        }
        info["goal_tolerance"] = self._goal_tolerance
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        self.steps += 1
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["goal_tolerance"] = self._goal_tolerance
        return obs, reward, terminated, truncated, info


__all__ = ["ActionRepeat", "CURRENT_CLIP", "CurrentObservation", "Curriculum"]
