"""Wrappers that shape what a learner sees and does on ``AUVObstacle-v0`` (docs/design.md,
"Learning").

* :class:`ActionRepeat`: one decision held for ``repeat`` control steps of 0.05 s. A
  :class:`~safety.filter.SafetyFilter` inside still projects at every 0.05 s step.
* :class:`VelocityCommand`: the action is a body-velocity and yaw-rate command, tracked by a
  fixed PI loop (:class:`~agents.scripted.VelocityLoop`) at every 0.05 s step.
* :class:`GoalDirection`: appends the unit direction to B and the log of its distance.
* :class:`ObstacleBlind`: drops the obstacle slots from the observation.
* :class:`CurrentObservation`: appends what the safety layer's MHE knows about the current,
  the acceleration part of its estimate w_f (eq. 29), rotated into the body frame. Behind a
  filter it reads ``info["filter"]["w_f"]``; without one it runs its own MHE on the same
  measurements, so a policy sees the same quantity with and without the filter.
* :class:`Curriculum`: at each reset, a disturbance scale that ramps up over the first
  env steps, a share of random layouts, and a success radius around B that shrinks.

The wrappers that end a learner's episode behind the filter are in
:mod:`agents.episode_ends`.

They keep Gymnasium's API (spaces, ``info``) and compose in the order
``SafetyFilter -> VelocityCommand -> ObstacleBlind -> GoalDirection -> CurrentObservation
-> ActionRepeat`` (inner to outer).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from agents.scripted import GoToGoalGains, VelocityLoop
from auv_gym.dynamics import earth_to_body
from auv_gym.env import N_NEAREST, N_OWN, unwrap_auv
from auv_gym.scenario import Scenario, make_scenario, random_scenario
from safety.report import SafetyReport, rows_infeasible

CURRENT_CLIP = 3.0
"""Bound of the appended current estimate (m/s^2, rad/s^2); the paper's current peaks at
about 1.2 m/s^2 on the default vehicle."""


GOAL_DISTANCE_FLOOR = 0.01
"""Distance (m) below which :class:`GoalDirection`'s log distance is held."""
GOAL_LOG_DISTANCE_MAX = 3.0
"""Bound of :class:`GoalDirection`'s log10 distance (1 km)."""


class ActionRepeat(gym.Wrapper):
    """Apply each action for ``repeat`` steps (or until the episode ends); sum the rewards.

    ``info`` is the last step's, with ``info["repeat"]``: ``steps`` taken, and over them
    ``cost`` (steps inside an obstacle), ``interventions``, ``solver_failures``,
    ``cbf_slack_steps`` (steps whose CBF rows could not hold), ``warning_steps`` (steps the
    filter warned of rows it foresaw failing) and ``solve_time`` (s) of a
    safety filter inside (0 without one), ``cbf_breach`` (the sum of a
    :class:`~agents.cbf_cost.CBFCost` inside, 0 without one) and ``collision`` (any step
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
        interventions = failures = slack_steps = warning_steps = steps = 0
        solve_time = breach = 0.0
        collision = False
        for _ in range(self.repeat):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            steps += 1
            cost += float(info.get("cost", 0.0))
            collision |= bool(info.get("collision", False))
            breach += float(info.get("cbf_breach", 0.0))
            report = info.get("filter")  # the plain dict of a SafetyReport, read as it is
            if report is not None:
                interventions += bool(report["intervened"])
                failures += not report["success"]
                slack_steps += rows_infeasible(float(report["cbf_slack"]))
                warning_steps += bool(report["warning"])
                solve_time += float(report["solve_time"])
            if terminated or truncated:
                break
        info["repeat"] = {
            "steps": steps,
            "cost": cost,
            "interventions": interventions,
            "solver_failures": failures,
            "cbf_slack_steps": slack_steps,
            "warning_steps": warning_steps,
            "solve_time": solve_time,
            "cbf_breach": breach,
            "collision": collision,
        }
        return obs, total, terminated, truncated, info


@dataclass(frozen=True)
class VelocityTracking:
    """The command range and the fixed PI loop of :class:`VelocityCommand` (SI units)."""

    speed_max: float = 0.25
    """Largest norm of the commanded body velocity (u, v, w) (m/s)."""
    speed_max_open: float | None = None
    """Largest commanded speed (m/s) in open water: the bound on the norm grows linearly from
    ``speed_max`` at contact with the nearest obstacle (the clearance of the observation's
    first slot, the map's) to this at ``open_clearance`` and beyond, so that a policy may
    cross open water fast and must come slowly to a sphere; None: ``speed_max`` everywhere."""
    open_clearance: float = 1.0
    """Clearance (m) from which ``speed_max_open`` applies."""
    yaw_rate_max: float = 0.1
    """Largest commanded yaw rate (rad/s); the yaw moment (1 N m) turns the vehicle slowly."""
    k_v: float = GoToGoalGains.k_v
    """Proportional gain of surge, sway and heave (N per m/s): the go-to-goal law's."""
    k_i: float = GoToGoalGains.k_i
    """Integral gain of surge, sway and heave (N per m/s per s): the go-to-goal law's."""
    k_r: float = 10.0
    """Proportional gain of the yaw rate (N m per rad/s)."""
    k_i_r: float = 2.0
    """Integral gain of the yaw rate (N m per rad/s per s)."""

    def __post_init__(self) -> None:
        for name in ("speed_max", "yaw_rate_max", "k_v", "k_r"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"VelocityTracking.{name} must be positive, got {value!r}")
        for name in ("k_i", "k_i_r"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"VelocityTracking.{name} must be >= 0, got {value!r}")
        if not (math.isfinite(self.open_clearance) and self.open_clearance > 0):
            raise ValueError(
                f"VelocityTracking.open_clearance must be positive, got {self.open_clearance!r}"
            )
        fast = self.speed_max_open
        if fast is not None and not (math.isfinite(fast) and fast >= self.speed_max):
            raise ValueError(
                f"VelocityTracking.speed_max_open must be at least speed_max ({self.speed_max!r}"
                f" m/s) or None, got {fast!r}"
            )

    def speed_bound(self, clearance: float) -> float:
        """The largest commanded speed (m/s) at ``clearance`` (m) from the nearest obstacle."""
        if self.speed_max_open is None:
            return self.speed_max
        share = min(max(clearance / self.open_clearance, 0.0), 1.0)
        return self.speed_max + share * (self.speed_max_open - self.speed_max)


class VelocityCommand(gym.Wrapper):
    """The policy commands a body velocity; a fixed PI loop turns it into thrust.

    The action a in [-1, 1]^4 is the reference ``[u, v, w]_ref = s a[0:3]`` (scaled back onto
    the ball of radius s when longer) and ``r_ref = yaw_rate_max a[3]``, with s the bound of
    :meth:`VelocityTracking.speed_bound` at the observation's nearest clearance
    (``speed_max`` unless ``speed_max_open`` is set).
    At every 0.05 s step :class:`~agents.scripted.VelocityLoop` (the go-to-goal law's velocity
    loop, with a yaw-rate axis) computes tau from the measured body velocities (entries 5-8 of
    the observation) and passes ``tau / tau_max``, clipped to [-1, 1], to the env (or the
    filter) inside. An :class:`ActionRepeat` outside holds the command, not the thrust: the
    loop still runs at every step. Its integrators hold the vehicle against the current when
    the command is zero.

    The loop knows nothing of B or of the obstacles: where to go is the policy's to learn.
    ``info["velocity_command"]`` holds the reference ``[u, v, w, r]`` of the step.

    Example::

        env = VelocityCommand(SafetyFilter(gym.make("AUVObstacle-v0")))
        obs, info = env.reset(seed=0)
        obs, reward, terminated, truncated, info = env.step(np.array([1.0, 0, 0, 0]))

    Wrap it around the env (or its filter and curriculum), inside :class:`ObstacleBlind`,
    :class:`GoalDirection`, :class:`CurrentObservation` and :class:`ActionRepeat`: it needs
    the env's own observation.
    """

    def __init__(self, env: gym.Env, tracking: VelocityTracking | None = None) -> None:
        base = unwrap_auv(env, type(self).__name__)
        box = env.observation_space
        if not (isinstance(box, spaces.Box) and box.shape == (N_OWN + 4 * N_NEAREST,)):
            raise TypeError(
                f"VelocityCommand needs AUVObstacle-v0's observation of {N_OWN + 4 * N_NEAREST}"
                f" entries (wrap it inside the observation wrappers), got {box!r}"
            )
        super().__init__(env)
        self.tracking = t = tracking or VelocityTracking()
        self.tau_max = np.asarray(base.bounds.tau_max, dtype=np.float64)
        self.loop = VelocityLoop(
            [t.k_v, t.k_v, t.k_v, t.k_r], [t.k_i, t.k_i, t.k_i, t.k_i_r], self.tau_max, dt=base.dt
        )
        self._velocity: np.ndarray | None = None
        self._clearance = math.inf

    def command(self, action: Any, clearance: float = math.inf) -> np.ndarray:
        """The reference ``[u, v, w, r]`` (m/s, rad/s) of a normalised action, at ``clearance``
        (m) from the nearest obstacle."""
        a = np.asarray(action, dtype=np.float64).reshape(4)
        a = np.minimum(np.maximum(a, -1.0), 1.0)  # np.clip, without its overhead
        t = self.tracking
        bound = t.speed_bound(clearance)
        v_ref = bound * a[:3]
        speed = math.sqrt(float(v_ref @ v_ref))  # np.linalg.norm's arithmetic
        if speed > bound:
            v_ref *= bound / speed
        return np.concatenate((v_ref, [t.yaw_rate_max * a[3]]))

    def _observe(self, obs: Any) -> None:
        self._velocity = np.asarray(obs[5:9], dtype=np.float64)
        self._clearance = float(obs[N_OWN + 3])  # the nearest obstacle's slot comes first

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.loop.reset()
        self._observe(obs)
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self._velocity is None:
            raise RuntimeError("VelocityCommand.step() called before reset()")
        reference = self.command(action, self._clearance)
        tau = self.loop(reference[None], self._velocity[None])[0]
        thrust = np.minimum(np.maximum(tau / self.tau_max, -1.0), 1.0).astype(np.float32)
        obs, reward, terminated, truncated, info = self.env.step(thrust)
        self._observe(obs)
        info["velocity_command"] = reference
        return obs, reward, terminated, truncated, info


class ObstacleBlind(gym.ObservationWrapper):
    """Drop the obstacle slots from ``AUVObstacle-v0``'s observation: the policy sees the goal,
    its heading error and its velocities (the first 9 entries), and no obstacle.

    For a learner behind a safety filter that owns the obstacles, as the go-to-goal law
    does: what it learns then cannot depend on a layout, so it carries over to layouts it
    never saw. Wrap it directly around the env (or the filter), inside
    :class:`CurrentObservation`.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        box = env.observation_space
        if not (isinstance(box, spaces.Box) and box.shape == (N_OWN + 4 * N_NEAREST,)):
            raise TypeError(
                f"ObstacleBlind needs AUVObstacle-v0's observation of {N_OWN + 4 * N_NEAREST}"
                f" entries, got {box!r}"
            )
        self.observation_space = spaces.Box(box.low[:N_OWN], box.high[:N_OWN], dtype=box.dtype)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return np.asarray(observation)[:N_OWN]


class GoalDirection(gym.ObservationWrapper):
    """Append the direction to B and the log of its distance to the observation.

    The first three entries of ``AUVObstacle-v0``'s observation are e, B minus the position
    in the body frame (m). Near B they shrink to a few centimetres, and a policy must act on
    them with a steep gain to arrive; normalised by their spread over an episode (metres),
    they all but vanish. This wrapper appends ``e / |e|`` (3 entries, unit length; zero at B)
    and ``log10(max(|e|, 0.01 m))``, which keep their size at every distance.

    Wrap it around the env, its filter or the policy-side action wrappers, before
    :class:`CurrentObservation`.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        box = env.observation_space
        if not (isinstance(box, spaces.Box) and len(box.shape) == 1 and box.shape[0] >= N_OWN):
            raise TypeError(f"GoalDirection needs AUVObstacle-v0's observation, got {box!r}")
        low = np.array([-1.0, -1.0, -1.0, math.log10(GOAL_DISTANCE_FLOOR)], dtype=box.dtype)
        high = np.array([1.0, 1.0, 1.0, GOAL_LOG_DISTANCE_MAX], dtype=box.dtype)
        self.observation_space = spaces.Box(
            np.concatenate([box.low, low]), np.concatenate([box.high, high]), dtype=box.dtype
        )

    def observation(self, observation: np.ndarray) -> np.ndarray:
        obs = np.asarray(observation, dtype=np.float32)
        e = obs[:3].astype(np.float64)
        d = float(np.linalg.norm(e))
        direction = e / d if d > 0 else np.zeros(3)
        log_d = min(math.log10(max(d, GOAL_DISTANCE_FLOOR)), GOAL_LOG_DISTANCE_MAX)
        return np.concatenate([obs, np.append(direction, log_d).astype(np.float32)])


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
        self._base = unwrap_auv(env, type(self).__name__)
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
            extra[:] = (*earth_to_body(psi, ax, ay), az, ar)  # the current in body axes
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
        if self.source == "truth":
            w_f = self._true_w_f(info)
        elif "filter" in info:
            w_f = SafetyReport.from_info(info["filter"]).w_f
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


def _check_radius(name: str, value: float | None, optional: bool = False) -> None:
    if value is None and optional:
        return
    if value is None or not (math.isfinite(value) and value > 0):
        kind = "a positive number (m) or None" if optional else "positive (m)"
        raise ValueError(f"{name} must be {kind}, got {value!r}")


@dataclass(frozen=True)
class CurriculumSchedule:
    """What :class:`Curriculum` draws at each reset. Step counts are control steps of one env
    (divide a total budget by the number of envs)."""

    scale: float = 1.0
    """The factor on the env's own disturbance once the ramp is over (1: the disturbance as
    ``gym.make`` built it, its ``disturbance_scale`` included)."""
    start_scale: float = 0.0
    """The factor on the env's disturbance at step 0 of the ramp."""
    ramp_steps: int = 0
    """Length of the linear ramp from ``start_scale`` to ``scale`` (0: no ramp)."""
    random_fraction: float = 0.0
    """Share of episodes on a random layout instead of the wrapper's scenario."""
    goal_tolerance_start: float | None = None
    """First success radius around B (m) of the geometric schedule (None: no schedule)."""
    goal_tolerance_end: float = 0.2
    """Last success radius of the schedule (m)."""
    goal_tolerance_steps: int = 0
    """Length of the radius schedule; after it the scenario's own radius applies."""
    random_start_fraction: float = 0.0
    """Share of episodes that start at rest somewhere on the way from A to B (a random point
    near the segment, clear of every obstacle by the scenario's margin, with a random heading
    within 90 degrees of A's) and at a random time of the current (a shift of up to the
    scenario's duration): the policy sees the end of the task in every such episode instead
    of only once it has learnt the way there."""

    def __post_init__(self) -> None:
        for name in ("ramp_steps", "goal_tolerance_steps"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("random_fraction", "random_start_fraction"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {getattr(self, name)}")
        _check_radius("goal_tolerance_start", self.goal_tolerance_start, optional=True)
        _check_radius("goal_tolerance_end", self.goal_tolerance_end)

    def scale_at(self, step: int) -> float:
        """The disturbance scale of an episode starting at ``step``."""
        if self.ramp_steps == 0 or step >= self.ramp_steps:
            return self.scale
        return self.start_scale + (self.scale - self.start_scale) * step / self.ramp_steps

    def goal_tolerance_at(self, step: int) -> float | None:
        """``r0 (r1 / r0)^(k / K)`` at step k < K; None (the scenario's radius) after it."""
        r0, r1, k_end = (
            self.goal_tolerance_start,
            self.goal_tolerance_end,
            self.goal_tolerance_steps,
        )
        if r0 is None or k_end == 0 or step >= k_end:
            return None
        return r0 * (r1 / r0) ** (step / k_end)


class Curriculum(gym.Wrapper):
    """Draw each episode's disturbance, layout, start and success radius at reset, as
    ``schedule`` (a :class:`CurriculumSchedule`) says.

    * The factor on the env's disturbance (its ``disturbance_scale`` reset option) ramps
      linearly over the first ``schedule.ramp_steps`` steps.
    * With probability ``random_fraction`` an episode runs on a random layout (drawn from
      this wrapper's ``seed``), otherwise on ``scenario``.
    * With probability ``random_start_fraction`` it starts on the way to B, at a random time
      of the current (the env's ``current_time_shift`` reset option; its ``t`` still starts
      at 0).
    * The radius around B that counts as reaching it (the env's ``goal_tolerance`` reset
      option) follows the schedule's geometric shrink, or a radius set from outside with
      :meth:`set_goal_tolerance` (the training's success-driven curriculum,
      :class:`~agents.ppo.callbacks.GoalToleranceCallback`).
    * ``start_step``: steps this env's schedule has already run (a later training phase goes
      on where the earlier one stopped, instead of starting the ramps again).

    Everything drawn reaches the env through ``reset(options=...)``; the env's own objects
    (its disturbance, as ``gym.make`` built it) are never replaced. ``info["curriculum"]`` at
    reset says what was drawn; every step's ``info`` carries the episode's ``goal_tolerance``
    (None: the scenario's).
    """

    def __init__(
        self,
        env: gym.Env,
        scenario: Any = "paper",
        schedule: CurriculumSchedule | None = None,
        seed: int | None = None,
        start_step: int = 0,
    ) -> None:
        if start_step < 0:
            raise ValueError(f"start_step must be >= 0, got {start_step}")
        super().__init__(env)
        unwrap_auv(env, type(self).__name__)  # the reset options below are AUVObstacle-v0's
        self.scenario = scenario
        self.schedule = schedule or CurriculumSchedule()
        self.steps = int(start_step)
        self._goal_tolerance: float | None = None
        self._set_tolerance: float | None = None
        self._tolerance_is_set = False
        self._rng = np.random.default_rng(seed)

    def current_scale(self) -> float:
        """The disturbance scale of an episode starting now."""
        return self.schedule.scale_at(self.steps)

    def set_goal_tolerance(self, tolerance: float | None) -> None:
        """Use ``tolerance`` (m; None: the scenario's own) from the next reset on, instead of
        the step schedule."""
        _check_radius("goal tolerance", tolerance, optional=True)
        self._set_tolerance = None if tolerance is None else float(tolerance)
        self._tolerance_is_set = True

    def current_goal_tolerance(self) -> float | None:
        """The success radius (m) of an episode starting now; None: the scenario's own."""
        if self._tolerance_is_set:
            return self._set_tolerance
        return self.schedule.goal_tolerance_at(self.steps)

    def _scenario(self) -> tuple[Scenario, bool]:
        """This episode's layout, and whether its start was moved on the way to B."""
        sch = self.schedule
        if self._rng.random() < sch.random_fraction:
            scenario = random_scenario(self._rng)
        else:
            scenario = make_scenario(self.scenario)
        if self._rng.random() < sch.random_start_fraction:
            moved = self._start_on_the_way(scenario)
            if moved is not None:
                return moved, True
        return scenario, False

    def _start_on_the_way(self, scenario: Scenario, tries: int = 100) -> Scenario | None:
        a, b = np.array(scenario.start[:3]), np.array(scenario.goal)
        spread = np.array([1.0, 1.0, 0.5])  # m: about the vehicle's drift off the line
        for _ in range(tries):
            p = a + self._rng.uniform(0.0, 1.0) * (b - a) + self._rng.normal(0.0, 1.0, 3) * spread
            if np.linalg.norm(p - b) < 2.0 * scenario.goal_tolerance:
                continue
            psi = scenario.start[3] + self._rng.uniform(-math.pi / 2, math.pi / 2)
            try:
                return dataclasses.replace(scenario, start=(*p.tolist(), psi))
            except ValueError:  # inside, or too close to, an obstacle: draw again
                continue
        return None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        scale = self.current_scale()
        options = dict(kwargs.pop("options", None) or {})
        moved = False
        if "scenario" not in options:
            options["scenario"], moved = self._scenario()
        options.setdefault("disturbance_scale", scale)
        if moved:
            options["current_time_shift"] = float(
                self._rng.uniform(0.0, options["scenario"].duration)
            )
        tolerance = self.current_goal_tolerance()
        if tolerance is not None:
            options.setdefault("goal_tolerance", tolerance)
        self._goal_tolerance = options.get("goal_tolerance")
        obs, info = self.env.reset(options=options, **kwargs)
        info["curriculum"] = {
            "disturbance_scale": options["disturbance_scale"],
            "random_layout": info["scenario"].name == "random",
            "goal_tolerance": self._goal_tolerance,
            "start": info["scenario"].start if moved else None,
            "current_time_shift": options.get("current_time_shift", 0.0),
        }
        info["goal_tolerance"] = self._goal_tolerance
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        self.steps += 1
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["goal_tolerance"] = self._goal_tolerance
        return obs, reward, terminated, truncated, info


__all__ = [
    "ActionRepeat",
    "CURRENT_CLIP",
    "CurrentObservation",
    "Curriculum",
    "CurriculumSchedule",
    "ObstacleBlind",
]
