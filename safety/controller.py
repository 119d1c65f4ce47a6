"""The safety layer in the loop: MHE (eq. 29) followed by the safe MPC (eq. 30).

:class:`SafetyController` is what both the paper's planner (:class:`agents.MPCPolicy`,
cost ``"track"``) and the safety filter (:class:`safety.SafetyFilter`, cost ``"filter"``)
run every control step. It sees measurements y = eta and the inputs it applied, never the
true state.

A failed solve never raises: the controller falls back to the next input of the last
feasible plan (shifted by the steps since it was made), or, when that plan is used up, to a
braking input that opposes the estimated body velocity. Every fallback is counted and
reported in the step's info.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from auv_gym.dynamics import body_velocity
from safety.cbf import CBFSpec
from safety.mhe import MHE, MHEConfig, MHEEstimate
from safety.mpc import MPCConfig, MPCProblem, MPCSolution, ProblemSpec, SafeMPC
from safety.ocp import CBF_SLACK_TOL
from safety.slots import ReachBound, SlotSelection, select_slots

TREND_STEPS = 20
"""Estimates (1 s) over which a forecasting variant fits the trend of w_f (least squares)."""

TREND_MAX = 0.5
"""m/s^3: the largest trend of w_f's translational part a forecast believes. A current's
acceleration changes far slower (the paper's at 1.75x: about 0.2 m/s^3 at 0.16 rad/s); a
step in the proposal makes the estimate jump, and its slope extrapolated over seconds
would predict a current that is not there."""

BRAKE_TIME_CONSTANT = 0.5
"""Seconds: the braking fallback applies tau = -M nu / T, clipped to the bounds."""


@dataclass
class ControlStep:
    """What one step of the safety layer did."""

    tau: np.ndarray
    success: bool
    status: str
    fallback: str | None
    """``None``, ``"shifted_plan"`` or ``"brake"``."""
    estimate: MHEEstimate
    solution: MPCSolution
    slots: SlotSelection
    """The obstacles the MPC held this step, and the reach bound."""
    problem: MPCProblem
    """What the MPC was given (to replay a step with another solver)."""
    solve_time: float
    """MHE + MPC seconds."""
    cbf_slack: float
    """Largest CBF slack of the plan (0 when every row holds)."""
    foresight: float | None = None
    """Seconds ahead to the first predicted state whose CBF rows needed slack in this plan
    (``None`` when every row held)."""
    warning: bool = False
    """The early warning: a later state's rows could not hold while the next state's did,
    i.e. the filter foresees, ``foresight`` seconds ahead, a step it cannot keep safe."""


@dataclass(frozen=True)
class Task:
    """What a run asks of the safety layer: the goal, and the obstacle map it believes."""

    goal: np.ndarray
    """p_B (3)."""
    goal_heading: float
    centers: np.ndarray
    """(n, 3), any n."""
    radii: np.ndarray
    heading_weight: float = 1.0
    """Weight of the heading error in the planner's cost."""

    def __post_init__(self) -> None:
        centers = np.asarray(self.centers, float).reshape(-1, 3)
        radii = np.asarray(self.radii, float).reshape(-1)
        if centers.shape[0] != radii.shape[0]:
            raise ValueError(
                f"a map needs one radius per centre, got {centers.shape[0]} centres and "
                f"{radii.shape[0]} radii"
            )
        object.__setattr__(self, "centers", centers)
        object.__setattr__(self, "radii", radii)
        object.__setattr__(self, "goal", np.asarray(self.goal, float).reshape(3))

    @classmethod
    def from_info(cls, info: dict[str, Any]) -> Task:
        """The task of an ``AUVObstacle-v0`` episode, from its reset's info."""
        scenario = info["scenario"]
        return cls(
            goal=scenario.goal,
            goal_heading=scenario.goal_heading,
            centers=info["map"]["centers"],
            radii=info["map"]["radii"],
            heading_weight=scenario.heading_weight,
        )


class SafetyController:
    """MHE + safe MPC for one problem (vehicle, CBF variant, cost, bounds), every map.

    Args:
        spec: the MPC's problem (:class:`~safety.ocp.ProblemSpec`); the vehicle there is
            the nominal model (the plant may differ: model mismatch).
            ``spec.config.compile`` compiles the MHE's functions too.
        mhe_config: see :class:`MHEConfig`.

    The MPC holds ``spec.config.obstacle_slots`` obstacles; every step the nearest fill them
    (:mod:`safety.slots`), so :meth:`reset` takes a map with any number of spheres and never
    rebuilds a solver. :meth:`for_env` builds one for an env.
    """

    def __init__(self, spec: ProblemSpec, mhe_config: MHEConfig = MHEConfig()) -> None:
        self.spec = spec
        self.method = spec.method
        self.vehicle = spec.vehicle
        self.bounds = spec.bounds
        if spec.config.compile and not mhe_config.compile:  # one switch compiles both
            mhe_config = dataclasses.replace(mhe_config, compile=True)
        self.mhe = MHE(spec.vehicle, spec.dt, mhe_config)
        self.mpc = SafeMPC(spec)
        self.reach = ReachBound(spec.vehicle, spec.bounds, spec.lookahead)
        self._tau_max = spec.bounds.tau_max_array
        self._stage_ends = np.cumsum(spec.stage_durations)
        self.failures = 0
        self.slot_overflows = 0
        self.steps = 0
        self._plan: np.ndarray | None = None
        self._plan_age = 0
        self._u_prev = np.zeros(4)
        self._w_history: list[np.ndarray] = []
        """The last :data:`TREND_STEPS` estimates of w_f, for a forecasting variant."""
        self.task = Task(np.zeros(3), 0.0, np.zeros((0, 3)), np.zeros(0))

    @classmethod
    def for_env(
        cls,
        env: Any,
        method: CBFSpec | str,
        cost: str,
        *,
        mpc_config: MPCConfig = MPCConfig(),
        mhe_config: MHEConfig = MHEConfig(),
    ) -> SafetyController:
        """A controller for an ``AUVObstacleEnv``'s nominal vehicle, period and bounds."""
        spec = ProblemSpec(env.vehicle, env.dt, method, cost, env.bounds, mpc_config)
        return cls(spec, mhe_config)

    def reset(self, y0: np.ndarray, task: Task) -> None:
        """Start a run at measurement y0 (at rest) on ``task``."""
        self.task = task
        self.mhe.reset(y0)
        self.mpc.reset()
        self._plan, self._plan_age = None, 0
        self._u_prev = np.zeros(4)
        self._w_history = []
        self.failures = 0
        self.slot_overflows = 0
        self.steps = 0

    def _w_trend(self, w_f: np.ndarray) -> np.ndarray:
        """The rate of change of w_f (per second): the least-squares slope of its last
        :data:`TREND_STEPS` estimates, of the translational accelerations only (the rate
        part is held near zero by the MHE's prior, the yaw moment is noise), each within
        +-:data:`TREND_MAX`; zero until the window is full."""
        self._w_history.append(np.asarray(w_f, float).copy())
        del self._w_history[:-TREND_STEPS]
        rate = np.zeros_like(w_f)
        if len(self._w_history) == TREND_STEPS:
            t = (np.arange(TREND_STEPS) - (TREND_STEPS - 1) / 2) * self.spec.dt
            W = np.asarray(self._w_history)[:, 4:7]
            rate[4:7] = np.clip(t @ (W - W.mean(axis=0)) / (t @ t), -TREND_MAX, TREND_MAX)
        return rate

    def step(
        self,
        y: np.ndarray,
        u_prop: np.ndarray | None = None,
        u_applied: np.ndarray | None = None,
        x_oracle: np.ndarray | None = None,
    ) -> ControlStep:
        """One control step: update the MHE with y_k and the input applied since y_{k-1}
        (``u_applied``, by default the one this controller returned last), solve the MPC,
        and return the input to apply now (N, N, N, N m). ``u_prop`` is the proposal a
        filter projects. ``x_oracle``, when given, replaces the MHE's state estimate with
        the true state (an explicit oracle, for ablations); the MHE still runs for w_f and
        the bounds."""
        t0 = time.perf_counter()
        if u_applied is not None:
            self._u_prev = np.asarray(u_applied, float).reshape(4)
        task = self.task
        est = self.mhe.update(y, self._u_prev, task.centers, task.radii)
        if x_oracle is not None:
            est.x_hat = np.asarray(x_oracle, float).reshape(8).copy()
        slots = select_slots(
            task.centers, task.radii, est, self.mpc.slots, self.reach(est.x_hat, est.w_f)
        )
        self.slot_overflows += slots.overflow
        problem = MPCProblem(
            x0=est.x_hat,
            goal=task.goal,
            goal_heading=task.goal_heading,
            centers=slots.centers,
            radii=slots.radii,
            active=slots.active,
            w_f=est.w_f,
            e_h=slots.e_h,
            e_grad=slots.e_grad,
            u_prop=np.zeros(4) if u_prop is None else np.asarray(u_prop, float),
            heading_weight=task.heading_weight,
            w_rate=self._w_trend(est.w_f) if self.method.forecast else None,
        )
        sol = self.mpc.solve(problem)
        fallback = None
        if sol.success:
            tau = sol.u0
            self._plan, self._plan_age = sol.U.copy(), 0
        else:
            self.failures += 1
            self._plan_age += 1
            age = self._plan_age * self.spec.dt
            stage = None if self._plan is None else self.spec.stage_at(age)
            if stage is not None:
                tau, fallback = self._plan[:, stage], "shifted_plan"
            else:
                nu = body_velocity(est.x_hat)
                tau = -self.vehicle.inertia_diag * nu / BRAKE_TIME_CONSTANT
                fallback = "brake"
            tau = np.clip(tau, -self._tau_max, self._tau_max)
        self._u_prev = np.asarray(tau, float).copy()
        self.steps += 1
        active = slots.index.shape[0]
        per_stage = sol.cbf_slack[:, :active].max(axis=1) if active else np.zeros(1)
        slack = float(per_stage.max())
        failing = np.flatnonzero(per_stage > CBF_SLACK_TOL)
        foresight = float(self._stage_ends[failing[0]]) if failing.size else None
        return ControlStep(
            tau=self._u_prev.copy(),
            success=sol.success,
            status=sol.status,
            fallback=fallback,
            estimate=est,
            solution=sol,
            slots=slots,
            problem=problem,
            solve_time=time.perf_counter() - t0,
            cbf_slack=slack,
            foresight=foresight,
            warning=bool(failing.size and failing[0] > 0),
        )
