"""The ``AUVObstacle-v0`` environment: the paper's AUV among spherical obstacles."""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from auv_gym.disturbances import Disturbance, TimeShiftedDisturbance, make_disturbance
from auv_gym.dynamics import PlantConstants, earth_to_body, plant_step, ssa
from auv_gym.geometry import sphere_safety
from auv_gym.params import InputBounds, VehicleParams, get_vehicle
from auv_gym.scenario import Scenario, Sphere, make_scenario

if TYPE_CHECKING:
    from auv_gym.render import Snapshot

DT = 0.05
"""Control period (s), the paper's sampling time."""

N_NEAREST = 3
"""Obstacles described in the observation, nearest first."""

N_OWN = 9
"""Entries of the observation about the vehicle and B, before the obstacle slots."""

POS_CLIP = 20.0
VEL_CLIP = 2.0
CLEARANCE_CLIP = 20.0


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward (see the env docstring for the formula)."""

    progress: float = 10.0
    """Per metre of distance to B gained in a step."""
    effort: float = 0.01
    """Per unit of ||a||^2 (a the normalised action)."""
    collision: float = 1.0
    """Per step spent inside an obstacle."""
    success: float = 50.0
    """Once, on first reaching B."""
    distance: float = 0.0
    """Per step, per metre of distance to B after the step (a penalty; off by default). Unlike
    the progress term, whose sum over an episode depends only on where it starts and ends, it
    rewards being near B at every step, and with ``terminate_on_goal`` arriving sooner."""
    proximity: float = 0.0
    """Weight of a second progress term, ``w_x (phi(d_k) - phi(d_{k-1}))`` with the bell
    ``phi(d) = exp(-(d / proximity_radius)^2)``: steep within about a radius of B, flat far
    from it, so the last decimetres pay as much as metres of the linear term. Like that term it
    telescopes (its sum over an episode is ``w_x (phi(d_end) - phi(d_0))``), so it cannot be
    earned by loitering near B (off by default)."""
    proximity_radius: float = 0.5
    """Width (m) of the proximity term's bell."""
    clearance: float = 0.0
    """Per step, per metre by which the clearance to the nearest true obstacle falls short of
    ``clearance_margin`` (a penalty, off by default): a cost that begins before contact, so that
    a policy learns to keep its distance rather than only to avoid the inside of a sphere."""
    clearance_margin: float = 0.5
    """Clearance (m) below which the clearance term starts to cost."""

    def __post_init__(self) -> None:
        for name in (
            "progress",
            "effort",
            "collision",
            "success",
            "distance",
            "proximity",
            "proximity_radius",
            "clearance",
            "clearance_margin",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ValueError(f"reward weight {name!r} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"reward weight {name!r} must be finite, got {value!r}")
        if self.distance < 0:
            raise ValueError(
                f"reward weight 'distance' must be >= 0 (a penalty on the distance to B), "
                f"got {self.distance!r}"
            )
        if self.clearance < 0:
            raise ValueError(
                f"reward weight 'clearance' must be >= 0 (a penalty near obstacles), "
                f"got {self.clearance!r}"
            )
        if self.clearance_margin <= 0:
            raise ValueError(
                f"'clearance_margin' must be > 0 (m, where the clearance term starts), "
                f"got {self.clearance_margin!r}"
            )
        if self.proximity_radius <= 0:
            raise ValueError(
                f"'proximity_radius' must be > 0 (m, the proximity term's width), "
                f"got {self.proximity_radius!r}"
            )


@dataclass(frozen=True)
class MapError:
    """Errors of the obstacle map given to the safety layer (the imperfect h_a, Section IV).

    The true obstacles stay as the scenario says; the map's radii are scaled by
    ``1 + radius_scale_error`` and its centres shifted by ``center_error`` (m), drawn once per
    reset from N(0, center_error^2) per axis.
    """

    radius_scale_error: float = 0.0
    center_error: float = 0.0


_EMPTY_SLOT = [0.0, 0.0, 0.0, CLEARANCE_CLIP]
_DEFAULT_BOUNDS = InputBounds()
_DEFAULT_WEIGHTS = RewardWeights()


def _validated_action(action: Any) -> list[float]:
    """The action as 4 floats clipped to [-1, 1]; a clear error for a bad shape or a NaN."""
    if isinstance(action, np.ndarray) and action.shape == (4,):
        values = action.tolist()
    else:
        arr = np.asarray(action, dtype=np.float64)
        if arr.shape != (4,):
            raise ValueError(f"action must have shape (4,), got {arr.shape}")
        values = arr.tolist()
    # a sum of four finite float64 values is finite; any NaN or inf makes it NaN or inf
    if not math.isfinite(values[0] + values[1] + values[2] + values[3]):
        raise ValueError(f"action must be finite, got {values}")
    return [-1.0 if v < -1.0 else 1.0 if v > 1.0 else float(v) for v in values]


class AUVObstacleEnv(gym.Env):
    """
    ## Description

    A 4-DOF autonomous underwater vehicle (surge, sway, heave, yaw) must travel from a start A
    to a goal B among spherical obstacles while a slow ocean current and a noisy yaw moment
    push it around. This is the simulation setting of "Safe MPC-based Motion Planning of AUVs
    Using MHE-based Approximate Robust Control Barrier Functions" (Section VI).

    The plant integrates the body-frame model (eqs. 1-4) with ``n_substeps`` RK4 sub-steps per
    control period of 0.05 s and evaluates the disturbance at every sub-step stage, so that the
    one-step RK4 models inside the safety layer carry a real truncation error (the paper's
    premise). The input is held over the period (eq. 16).

    ## Action Space

    ``Box(-1, 1, (4,), float32)``, scaled linearly to the input bounds of eq. (32):

    | Num | Action | Scaled to | Unit |
    |-----|--------|-----------|------|
    | 0 | surge force tau_1 | [-20, 20] | N |
    | 1 | sway force tau_2 | [-15, 15] | N |
    | 2 | heave force tau_3 | [-20, 20] | N |
    | 3 | yaw moment tau_4 | [-1, 1] | N m |

    Actions outside [-1, 1] are clipped; a NaN, infinite or wrongly shaped action raises.

    ## Observation Space

    ``Box(float32)`` of shape ``(9 + 4 * 3,)``, every entry clipped to finite bounds:

    | Num | Observation | Bounds |
    |-----|-------------|--------|
    | 0-2 | goal B minus position, in the body frame (yaw-rotated) | [-20, 20] m |
    | 3-4 | sin, cos of the heading error psi_B - psi | [-1, 1] |
    | 5-8 | body velocities u, v, w, r | [-2, 2] m/s, rad/s |
    | 9 + 4j ... 11 + 4j | j-th nearest obstacle centre minus position, body frame | [-20, 20] m |
    | 12 + 4j | clearance to that obstacle's surface (negative inside) | [-20, 20] m |

    With fewer than 3 obstacles, missing slots read (0, 0, 0, 20).

    ## Rewards

    ``r_k = w_p (d_{k-1} - d_k) + w_x (phi(d_k) - phi(d_{k-1})) - w_d d_k - w_e ||a_k||^2 -
    w_c c_k - w_m max(m - s_k, 0) + w_s [first arrival at B]``, with d the distance to B,
    ``phi(d) = exp(-(d / rho)^2)``, a_k the clipped normalised action, c_k = 1 while inside any
    true obstacle after the step (else 0), s_k the clearance to the nearest true obstacle and
    the weights of :class:`RewardWeights` (defaults w_p = 10 per m, w_x = 0, rho = 0.5 m,
    w_d = 0, w_e = 0.01, w_c = 1, w_m = 0, m = 0.5 m, w_s = 50). ``c_k`` is also given as
    ``info["cost"]``: safety-gymnasium's name for the constraint signal a safe-RL method
    bounds, not an objective value (the safety layer's objective is its "cost function"; see
    docs/design.md, "Names").

    ## Starting State

    The scenario's start eta_A at rest. Only the disturbance's noise (and a random scenario or
    map error, when chosen) depend on the seed.

    ## Episode End

    * Termination: on reaching B (distance < the scenario's ``goal_tolerance``, or the
      ``goal_tolerance`` reset option) when ``terminate_on_goal`` (default); on entering an
      obstacle when ``terminate_on_collision`` (default off: the collision is recorded in
      ``info`` and the run goes on, as in the paper's Fig. 1).
    * Truncation: after the scenario's duration (120 s = 2400 steps), set through
      ``max_episode_steps`` at registration for the default scenario.

    ## Info

    Every step: ``t`` (s), ``state`` (true x = [eta, eta_dot]), ``measurement`` (y = eta, with
    measurement noise if set), ``tau`` (applied, N), ``disturbance`` (the earth-frame force
    p of eq. 31 at the start of the step just integrated, with that step's yaw noise, which
    the plant holds over the step; the sinusoid it evaluates at every RK4 stage), ``h``
    (h_n = ||p - c_n||^2 - r_n^2 for each true obstacle), ``clearance`` (m, per obstacle),
    ``min_clearance``, ``cost`` (c_k above), ``collision`` (bool), ``collisions`` (indices
    entered so far),
    ``is_success`` (reached B during this episode), ``distance_to_goal``. ``reset`` also gives
    ``map`` (the obstacle centres and radii given to a safety layer, possibly with errors) and
    ``scenario``.

    ## Arguments

    ```python
    import gymnasium as gym
    import auv_gym

    env = gym.make("AUVObstacle-v0", scenario="paper", disturbance="paper",
                   vehicle="bluerov2_heavy", render_mode="rgb_array")
    ```

    * ``scenario``: ``"paper"``, ``"diagonal"``, ``"random"``, a dict, a ``.json`` / ``.yaml``
      path, or a :class:`~auv_gym.scenario.Scenario`. A random one is drawn at every reset.
    * ``disturbance``: ``"paper"`` (eq. 31), ``"none"``, ``"constant"``, or a
      :class:`~auv_gym.disturbances.Disturbance`; ``disturbance_scale`` multiplies it.
    * ``vehicle``: ``"bluerov2_heavy"`` (default) or ``"nps_auv_rescaled"``, or
      :class:`~auv_gym.params.VehicleParams`: the *nominal* model the safety layer uses.
    * ``model_mismatch``: ``dict(inertia=..., damping=..., buoyancy=...)`` scale factors of the
      plant against the nominal vehicle (off by default).
    * ``map_error``: a :class:`MapError` for the map handed to the safety layer.
    * ``n_substeps`` (default 2): plant RK4 sub-steps per control period.
    * ``measurement_noise`` (default 0): std of Gaussian noise on y (m, rad).
    * ``terminate_on_goal`` (True), ``terminate_on_collision`` (False), ``reward_weights``.

    ``reset(options=...)`` takes ``scenario`` (a new scenario spec, kept for later resets),
    ``goal_tolerance`` (m, a positive number: the radius around B that counts as reaching it
    in this episode only, e.g. for a curriculum that shrinks it during training; the episode's
    ``info["scenario"]`` carries it), and two options on the disturbance of this episode only:
    ``disturbance_scale`` (a finite factor on the env's disturbance, on top of the
    ``disturbance_scale`` given to ``gym.make``, e.g. for a curriculum that ramps the current
    up) and ``current_time_shift`` (s, finite: the disturbance as it would be that much later,
    to start at another phase of a periodic current; the env's ``t`` still starts at 0).
    ``env.disturbance`` stays the one ``gym.make`` built; ``env.episode_disturbance`` is the
    one the episode runs with.

    ## Version History

    * v0: initial release.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 20}

    def __init__(  # noqa: PLR0913 - gym.make's keyword-only options, documented above
        self,
        *,
        scenario: str | Scenario | dict[str, Any] | Path = "paper",
        disturbance: str | Disturbance | None = "paper",
        disturbance_scale: float = 1.0,
        vehicle: str | VehicleParams = "bluerov2_heavy",
        model_mismatch: dict[str, float] | None = None,
        map_error: MapError | None = None,
        bounds: InputBounds = _DEFAULT_BOUNDS,
        n_substeps: int = 2,
        measurement_noise: float = 0.0,
        terminate_on_goal: bool = True,
        terminate_on_collision: bool = False,
        reward_weights: RewardWeights = _DEFAULT_WEIGHTS,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        if not (isinstance(n_substeps, int) and n_substeps >= 1):
            raise ValueError(f"n_substeps must be a positive integer, got {n_substeps!r}")
        if measurement_noise < 0:
            raise ValueError(f"measurement_noise must be >= 0, got {measurement_noise}")
        self.render_mode = render_mode
        self._scenario_spec = scenario
        self.scenario: Scenario = (
            make_scenario(scenario)
            if scenario != "random"
            else make_scenario("random", np.random.default_rng(0))
        )
        self.disturbance = make_disturbance(disturbance, disturbance_scale)
        self.vehicle = get_vehicle(vehicle)
        self.plant_vehicle = (
            self.vehicle.scaled(**model_mismatch) if model_mismatch else self.vehicle
        )
        self.bounds = bounds
        self.map_error = map_error or MapError()
        self.dt = DT
        self.n_substeps = n_substeps
        self.measurement_noise = float(measurement_noise)
        self.terminate_on_goal = terminate_on_goal
        self.terminate_on_collision = terminate_on_collision
        self.reward_weights = reward_weights
        self._k = PlantConstants(self.plant_vehicle, self.dt, n_substeps)
        self._tau_scale = tuple(float(v) for v in bounds.tau_max)

        self.action_space = spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
        n_obs = N_OWN + 4 * N_NEAREST
        high = np.full(n_obs, POS_CLIP, dtype=np.float32)
        high[3:5] = 1.0
        high[5:9] = VEL_CLIP
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self._obs_low, self._obs_high = -high, high

        self._state = [0.0] * 8
        self._t = 0.0
        self._steps = 0
        self._path: list[tuple[float, float, float]] = []
        self._collisions: set[int] = set()
        self._reached = False
        self._last_p = (0.0, 0.0, 0.0, 0.0)
        self._renderer = None
        self._set_geometry(self.scenario)
        self.map_centers, self.map_radii = self._centers.copy(), self._radii.copy()

    # ----------------------------------------------------------------------------------------
    def _set_geometry(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self._centers = scenario.centers
        self._radii = scenario.radii
        self._centers_t = [tuple(float(v) for v in c) for c in self._centers]
        self._radii_t = [float(r) for r in self._radii]
        self._goal = tuple(scenario.goal)
        self._goal_tol = scenario.goal_tolerance
        self._n_empty = max(0, N_NEAREST - len(self._radii_t))

    @property
    def step_count(self) -> int:
        """Control steps since the last reset."""
        return self._steps

    @property
    def state(self) -> np.ndarray:
        """The true state x = [eta, eta_dot] (a copy)."""
        return np.array(self._state)

    @property
    def t(self) -> float:
        return self._t

    @property
    def path(self) -> np.ndarray:
        return np.array(self._path).reshape(-1, 3)

    def safety_map(self) -> tuple[np.ndarray, np.ndarray]:
        """The obstacle centres and radii given to a safety layer (h_a: may carry map errors)."""
        return self.map_centers.copy(), self.map_radii.copy()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        if "scenario" in options:
            self._scenario_spec = options["scenario"]
        if self._scenario_spec == "random":
            scenario = make_scenario("random", self.np_random)
        else:
            scenario = make_scenario(self._scenario_spec)
        tolerance = options.get("goal_tolerance")
        if tolerance is not None:
            if (
                isinstance(tolerance, bool)
                or not isinstance(tolerance, numbers.Real)
                or not (math.isfinite(tolerance) and tolerance > 0)
            ):
                raise ValueError(
                    f"reset option 'goal_tolerance' must be a positive finite number (m), "
                    f"got {tolerance!r}"
                )
            scenario = dataclasses.replace(scenario, goal_tolerance=float(tolerance))
        for name in ("disturbance_scale", "current_time_shift"):
            value = options.get(name)
            if value is not None and (
                isinstance(value, bool)
                or not isinstance(value, numbers.Real)
                or not math.isfinite(value)
            ):
                raise ValueError(f"reset option {name!r} must be a finite number, got {value!r}")
        disturbance = self.disturbance  # gym.make's, never replaced: the options wrap it
        if options.get("disturbance_scale") is not None:
            disturbance = make_disturbance(disturbance, float(options["disturbance_scale"]))
        if options.get("current_time_shift") is not None:
            disturbance = TimeShiftedDisturbance(disturbance, float(options["current_time_shift"]))
        self.episode_disturbance = disturbance
        self._set_geometry(scenario)
        err = self.map_error
        self.map_radii = self._radii * (1.0 + err.radius_scale_error)
        self.map_centers = self._centers + (
            self.np_random.normal(0.0, err.center_error, size=self._centers.shape)
            if err.center_error > 0
            else 0.0
        )
        start = self.scenario.start
        self._state = [start[0], start[1], start[2], start[3], 0.0, 0.0, 0.0, 0.0]
        self._t = 0.0
        self._steps = 0
        self._collisions = set()
        self._reached = False
        self.episode_disturbance.reset(self.np_random)
        self._last_p = self.episode_disturbance.force(0.0)
        self._path = [tuple(self._state[:3])]
        self._dist = math.dist(self._state[:3], self._goal)
        h, clearance = self._safety()
        info = self._info(h, clearance, cost=0.0, tau=(0.0, 0.0, 0.0, 0.0))
        info["map"] = {"centers": self.map_centers.copy(), "radii": self.map_radii.copy()}
        info["scenario"] = self.scenario
        if self.render_mode == "human":
            self.render()
        return self._obs(clearance), info

    def _safety(self) -> tuple[list[float], list[float]]:
        """h_n and the clearance of every true obstacle at the current position."""
        return sphere_safety(self._state, self._centers_t, self._radii_t)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = _validated_action(action)
        s = self._tau_scale
        tau = (a[0] * s[0], a[1] * s[1], a[2] * s[2], a[3] * s[3])

        self.episode_disturbance.begin_step(self._t, self.np_random)
        self._last_p = self.episode_disturbance.force(self._t)
        self._state = plant_step(self._state, tau, self.episode_disturbance.force, self._t, self._k)
        self._steps += 1
        self._t = self._steps * self.dt
        position = (self._state[0], self._state[1], self._state[2])
        self._path.append(position)

        h, clearance = self._safety()
        inside = min(clearance) < 0.0 if clearance else False
        cost = 1.0 if inside else 0.0
        if inside:
            self._collisions.update(i for i, c in enumerate(clearance) if c < 0.0)
        dist = math.dist(position, self._goal)
        w = self.reward_weights
        effort = a[0] * a[0] + a[1] * a[1] + a[2] * a[2] + a[3] * a[3]
        reward = w.progress * (self._dist - dist) - w.effort * effort - w.collision * cost
        if w.distance:
            reward -= w.distance * dist
        if w.clearance and clearance:
            reward -= w.clearance * max(w.clearance_margin - min(clearance), 0.0)
        if w.proximity:
            r2 = w.proximity_radius * w.proximity_radius
            reward += w.proximity * (
                math.exp(-dist * dist / r2) - math.exp(-self._dist * self._dist / r2)
            )
        self._dist = dist
        arrived = dist < self._goal_tol
        if arrived and not self._reached:
            reward += w.success
            self._reached = True
        terminated = (arrived and self.terminate_on_goal) or (
            inside and self.terminate_on_collision
        )
        info = self._info(h, clearance, cost, tau)
        if self.render_mode == "human":
            self.render()
        return self._obs(clearance), float(reward), bool(terminated), False, info

    def _info(self, h, clearance, cost, tau) -> dict[str, Any]:
        state = np.array(self._state)
        y = state[:4].copy()
        if self.measurement_noise > 0:
            y = y + self.np_random.normal(0.0, self.measurement_noise, size=4)
        return {
            "t": self._t,
            "state": state,
            "measurement": y,
            "tau": np.array(tau),
            "disturbance": np.array(self._last_p),
            "h": np.array(h),
            "clearance": np.array(clearance),
            "min_clearance": min(clearance) if clearance else math.inf,
            "cost": cost,
            "collision": cost > 0.0,
            "collisions": sorted(self._collisions) if self._collisions else [],
            "is_success": self._reached,
            "distance_to_goal": self._dist,
        }

    def _obs(self, clearance: list[float]) -> np.ndarray:
        x = self._state
        psi = x[3]
        px, py, pz = x[0], x[1], x[2]
        gx, gy = earth_to_body(psi, self._goal[0] - px, self._goal[1] - py)
        u, v = earth_to_body(psi, x[4], x[5])
        err = self.scenario.goal_heading - psi
        obs = [gx, gy, self._goal[2] - pz, math.sin(err), math.cos(err), u, v, x[6], x[7]]
        order = sorted(range(len(clearance)), key=clearance.__getitem__)[:N_NEAREST]
        centers = self._centers_t
        for i in order:
            cx, cy, cz = centers[i]
            dx, dy = earth_to_body(psi, cx - px, cy - py)
            obs += (dx, dy, cz - pz, clearance[i])
        if self._n_empty:
            obs += _EMPTY_SLOT * self._n_empty
        out = np.array(obs, dtype=np.float32)
        np.maximum(out, self._obs_low, out=out)  # clipped in place, as out.clip(low, high),
        return np.minimum(out, self._obs_high, out=out)  # without its overhead

    # ----------------------------------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        """What a frame of the present moment shows (:class:`~auv_gym.render.Snapshot`): the
        scenario, the path so far, the true state, t, the current's force and the obstacles
        entered."""
        from auv_gym.render import Snapshot

        return Snapshot(
            scenario=self.scenario,
            path=self.path,
            state=self.state,
            t=self._t,
            disturbance=np.array(self._last_p),
            collisions=sorted(self._collisions),
        )

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode to make()")
            return None
        from auv_gym.render import Renderer

        if self._renderer is None:
            human = self.render_mode == "human"
            self._renderer = Renderer(human=human, fps=self.metadata["render_fps"])
        frame = self._renderer.draw(self.snapshot())
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


__all__ = ["AUVObstacleEnv", "DT", "MapError", "RewardWeights", "Sphere", "ssa"]


def unwrap_auv(env: gym.Env, needed_by: str = "this") -> AUVObstacleEnv:
    """The :class:`AUVObstacleEnv` under any wrappers, or a TypeError that names who needs it
    (``needed_by``, e.g. ``"SafetyFilter"``) and what was given instead."""
    base = getattr(env, "unwrapped", env)
    if not isinstance(base, AUVObstacleEnv):
        raise TypeError(
            f"{needed_by} needs an AUVObstacle-v0 env (possibly wrapped), got {type(base).__name__}"
        )
    return base
