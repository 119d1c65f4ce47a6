"""The safe MPC problem of eq. (30), written once in CasADi symbols for every solver.

The problem over a horizon of N steps of dt, for K obstacle slots (see :mod:`safety.slots`):

    min   sum_k ||r_k(x_k, u_k)||^2 + ||r_N(x_N)||^2 + w_c^T sigma_c + w_v^T sigma_v   (30a)
    s.t.  x_{k+1} = F_d(x_k, u_k, w)      one RK4 step; w = w_f for rcbf, else 0     (30b)
          x_0 = x_hat                     the MHE's estimate                         (30c)
          |u_k| <= tau_max                hard input bounds                          (30d)
          speed_max -+ nu_b(x_{k+1}) + sigma_v >= 0     soft speed bounds           (30e-f)
          CBF_n(x_k, x_{k+1}, u_k) + sigma_c >= 0       soft CBF rows, per slot     (30g)

This module holds the pieces every solver shares, so that each equation has one source:

* :class:`MPCConfig` (horizon, weights, slots, solver) and :class:`ProblemSpec`, what makes
  a built problem (vehicle, dt, CBF variant, cost, bounds, configuration);
  :class:`MPCProblem`, the values of one solve.
* :class:`Parameters`: the layout of the parameter vector (state estimate, goal, the K
  slots with their centres, radii, activity flags and robust bounds, w_f, the proposal,
  the heading weight), with :meth:`Parameters.pack` to fill it from an :class:`MPCProblem`.
* :meth:`StageModel.rows`: the speed rows and the K CBF rows that concern x_{k+1}. A row at
  stage 0 (x_0 = x_hat) cannot be influenced, so the rows start at x_1; the DCBF rows link
  x_k and x_{k+1}; in the continuous-form rows the input is u_k, held over the step into
  x_{k+1} (it enters only through the predicted state, since grad h^T g = 0). An inactive
  slot's row is the constant 1: always satisfied, zero derivative.
* :meth:`StageModel.residual` and :meth:`StageModel.terminal`: the cost as a sum of squares, so that
  the exact and the Gauss-Newton Hessian of the cost coincide. ``"track"`` (the planner):
  ``l = w_p ||p - p_B||^2 + w_psi (psi - psi_B)^2 + q_v ||eta_dot||^2 + u^T R u`` and
  ``V_f = terminal_scale * l_x(x_N)``. ``"filter"``: ``||(u_0 - u_prop) / tau_max||^2 +
  epsilon sum_{k>=1} ||u_k / tau_max||^2``, the closest input to the proposal that keeps a
  safe continuation.

Which model predicts: the robust variant (``rcbf``, and ``vrcbf``, ``dobcbf``) carries the
MHE's w_f in F_d, so the estimated disturbance reaches the predicted states; the nominal
``cbf`` and ``dcbf`` predict with the nominal model, as in the paper's comparison
(docs/design.md, "Safety layer"). A look-ahead variant (``vrcbf``) stretches the later
stages (:meth:`ProblemSpec.stage_durations`); the paper's variants keep N stages of dt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from auv_gym.dynamics import (
    N_INPUTS,
    N_STATES,
    casadi_discrete_model,
    casadi_dynamics,
    earth_to_body,
)
from auv_gym.params import InputBounds, VehicleParams
from safety.cbf import CBFSpec, RobustObstacle, cbf_row, dcbf_row, dob_dcbf_row, rcbf_row
from safety.codegen import Compiler

N_SPEED_ROWS = 6
"""+-u, +-v, +-w of the body velocity at each stage (30e-f)."""

COSTS = ("track", "filter")

SOLVERS = ("rti", "ipopt")

STEPS = ("auto", "compiled", "python")
"""Who runs the filter's step: ``"python"`` (the reference,
:class:`~safety.controller.SafetyController`), ``"compiled"`` (one C call a step,
:mod:`safety.compiled`; a warning where it cannot run) or ``"auto"`` (compiled where it
covers the problem, else Python without a word)."""

CBF_SLACK_TOL = 1e-6
"""A CBF slack above this counts as a row that could not be met (solver tolerance)."""

DEFAULT_SLOTS = 8
"""Obstacle slots: twice the obstacles of every built-in scenario."""

REPAIR_ITERATIONS = 4
"""RTI's further Gauss-Newton iterations at most, for the filter on a stretched grid, where
the nonlinear prediction breaks a CBF row (:meth:`ProblemSpec.repair_iterations`)."""

REPAIR_TOL = 1e-2
"""A CBF row of the nonlinear prediction below -this counts as broken (m^2/s, the rows' unit:
1 m from a sphere's centre, an approach 5 mm/s faster than the row allows)."""


@dataclass(frozen=True)
class MPCConfig:
    """Horizon, weights and solver of the MPC (eq. 30)."""

    horizon: int = 8
    """N_MPC (the paper's 8)."""
    obstacle_slots: int = DEFAULT_SLOTS
    """K: the nearest obstacles the problem holds (:mod:`safety.slots`)."""
    position_weight: float = 1.0
    """Weight of ||p - p_B||^2 in l."""
    velocity_weight: float = 0.5
    """q_v, weight of ||eta_dot||^2 in l."""
    input_weights: tuple[float, float, float, float] = (1e-5, 1e-5, 1e-5, 1e-2)
    """Diagonal of R (per N^2, N^2 m^2)."""
    terminal_scale: float = 10.0
    """V_f = terminal_scale * (state part of l)."""
    cbf_slack_weight: float = 1e4
    """L1 penalty on CBF slacks (30g)."""
    speed_slack_weight: float = 1e3
    """L1 penalty on speed slacks (30e-f)."""
    filter_regularisation: float = 1e-3
    """epsilon: weight of the later inputs in the filter cost."""
    solver: str = "rti"
    """``"rti"`` (real-time iteration, DAQP) or ``"ipopt"`` (the exact reference)."""
    max_iterations: int = 100
    """ipopt's iteration limit."""
    tolerance: float = 1e-6
    """ipopt's tolerance; for RTI, the step size (relative to tau_max) that ends the
    Gauss-Newton iterations of a cold start."""
    cold_iterations: int = 10
    """RTI: Gauss-Newton iterations at most on a cold start (after a reset or a failure)."""
    rti_iterations: int = 1
    """RTI: Gauss-Newton iterations at most per warm step (1: the real-time iteration;
    more converge further at more cost; ``benchmarks/bench_safety.py --iterations``)."""
    repair_iterations: int | None = None
    """RTI: Gauss-Newton iterations at most, beyond ``rti_iterations``, on a warm step whose
    plan breaks a CBF row of the nonlinear prediction by more than :data:`REPAIR_TOL` (the
    linearised rows held, the model's do not); they stop once the rows hold. None: the
    grid's default (:meth:`ProblemSpec.repair_iterations`)."""
    solver_options: dict = field(default_factory=dict)
    """Extra options passed to ``casadi.nlpsol`` (ipopt; merged over the defaults)."""
    compile: bool = True
    """Generate C for the problem's functions, compile it once per distinct problem into the
    cache (``$AUV_SAFE_GYM_CACHE``, default ``~/.cache/auv-safe-gym``) and load the library
    on later builds (:mod:`safety.codegen`). Falls back to the uncompiled functions, with a
    warning, if the compiler is missing or fails."""
    compiler: str = "gcc"
    """C compiler used when ``compile`` is set."""
    compile_flags: tuple[str, ...] = ("-O1",)
    """Flags for the compiler (part of the cache key). Measured on the RTI step's QP
    function (x86-64, gcc 12, after common-subexpression elimination): 42 us at -O1 (a 16 s
    compile), 36 us with -march=native, 22 us at -O2 -march=native but a 5-minute compile."""
    step: str = "auto"
    """Who runs the filter's step (:data:`STEPS`). The compiled step gives the Python step's
    numbers (to 1e-12 in closed loop) at a tenth of its time; it covers the RTI solver with
    the cbf, dcbf and rcbf rows and the filter's cost (``benchmarks/bench_safety.py``)."""

    def __post_init__(self) -> None:
        if self.solver not in SOLVERS:
            raise ValueError(f"unknown solver {self.solver!r}; choose one of {SOLVERS}")
        if self.step not in STEPS:
            raise ValueError(f"unknown step {self.step!r}; choose one of {STEPS}")
        if self.horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {self.horizon}")
        if self.obstacle_slots < 1:
            raise ValueError(f"obstacle_slots must be >= 1, got {self.obstacle_slots}")
        if self.repair_iterations is not None and self.repair_iterations < 0:
            raise ValueError(f"repair_iterations must be >= 0, got {self.repair_iterations}")

    @property
    def toolchain(self) -> Compiler:
        """The compiler and flags, as :mod:`safety.codegen` takes them."""
        return Compiler(self.compiler, tuple(self.compile_flags))

    @property
    def weights(self) -> CostWeights:
        return CostWeights(
            position=self.position_weight,
            velocity=self.velocity_weight,
            inputs=self.input_weights,
            terminal_scale=self.terminal_scale,
            filter_regularisation=self.filter_regularisation,
        )


@dataclass(frozen=True)
class CostWeights:
    """Weights of the stage and terminal costs (30a)."""

    position: float = 1.0
    velocity: float = 0.5
    inputs: tuple[float, float, float, float] = (1e-5, 1e-5, 1e-5, 1e-2)
    terminal_scale: float = 10.0
    filter_regularisation: float = 1e-3


@dataclass(frozen=True)
class ProblemSpec:
    """What makes a built problem: change a field and it is another problem."""

    vehicle: VehicleParams
    dt: float
    method: CBFSpec
    cost: str
    """``"track"`` (the planner) or ``"filter"`` (project a proposal)."""
    bounds: InputBounds = InputBounds()
    config: MPCConfig = MPCConfig()

    def __post_init__(self) -> None:
        if self.cost not in COSTS:
            raise ValueError(f"cost must be one of {COSTS}, got {self.cost!r}")
        object.__setattr__(self, "method", CBFSpec.parse(self.method))

    @property
    def stage_durations(self) -> tuple[float, ...]:
        """Seconds of each stage: dt each, except for a look-ahead variant (``vrcbf``)."""
        return self.method.stage_durations(self.dt, self.config.horizon)

    @property
    def uniform(self) -> bool:
        """Whether every stage lasts one control period (the paper's grid)."""
        return len(set(self.stage_durations)) == 1

    @property
    def repair_iterations(self) -> int:
        """RTI's Gauss-Newton iterations beyond ``rti_iterations`` where the nonlinear
        prediction breaks a row (:attr:`MPCConfig.repair_iterations`). By default
        :data:`REPAIR_ITERATIONS` for the filter on a stretched grid (``vrcbf``), whose later
        stages last up to a second and more, so that one linearisation misjudges where they
        end. No repair on the paper's grid of dt, whose step stays the paper's real-time
        iteration, and none for the planner's cost: it takes two iterations a step
        (``agents.mpc_policy.PLANNER_MPC``), and its tracking cost holds the plan on active
        rows, where the check would fire on a tenth of the steps for the second-order error
        alone."""
        if self.config.repair_iterations is not None:
            return self.config.repair_iterations
        return REPAIR_ITERATIONS if self.cost == "filter" and not self.uniform else 0

    @property
    def lookahead(self) -> float:
        """Seconds the plan covers."""
        if self.uniform:
            return self.config.horizon * self.dt
        return float(sum(self.stage_durations))

    def shift_index(self) -> np.ndarray:
        """For each stage of the next step's plan, the stage of this step's plan that covers
        the same time (the warm start moved one control period forward; the last repeats)."""
        durations = self.stage_durations
        N = len(durations)
        if self.uniform:
            return np.minimum(np.arange(1, N + 1), N - 1)
        starts = np.concatenate([[0.0], np.cumsum(durations)[:-1]])
        return np.minimum(np.searchsorted(starts, starts + self.dt + 1e-9, side="right") - 1, N - 1)

    def shift_nodes(self) -> np.ndarray:
        """For the first N state nodes of the next step's plan, the node of this step's plan
        at the same time or just after it (node N keeps its own)."""
        durations = self.stage_durations
        N = len(durations)
        if self.uniform:
            return np.arange(1, N + 1)
        nodes = np.concatenate([[0.0], np.cumsum(durations)])
        return np.minimum(np.searchsorted(nodes, nodes[:-1] + self.dt - 1e-9, side="left"), N)

    def stage_at(self, t: float) -> int | None:
        """The stage of a plan made t seconds ago that covers now (None past its end)."""
        durations = self.stage_durations
        if self.uniform:
            k = round(t / self.dt)
            return k if k < len(durations) else None
        ends = np.cumsum(durations)
        k = int(np.searchsorted(ends, t + 1e-9, side="right"))
        return k if k < len(ends) else None


@dataclass(frozen=True)
class MPCProblem:
    """The values of one solve: everything that changes from step to step."""

    x0: np.ndarray
    """State estimate x_hat (8)."""
    goal: np.ndarray
    """p_B (3)."""
    goal_heading: float
    centers: np.ndarray
    """(K, 3): the obstacles in the slots (any values where ``active`` is 0)."""
    radii: np.ndarray
    """(K,)."""
    active: np.ndarray
    """(K,): 1 for a slot that holds an obstacle, 0 for an empty one."""
    w_f: np.ndarray
    """Estimated perturbation on x_dot (8)."""
    e_h: np.ndarray
    """(K,) robust bound on h per slot (eq. 25)."""
    e_grad: np.ndarray
    """(K,) robust bound on grad h per slot."""
    u_prop: np.ndarray
    """The proposal a filter projects (4; zeros for the planner)."""
    heading_weight: float = 1.0
    w_rate: np.ndarray | None = None
    """Estimated rate of change of w_f (8), for a variant that forecasts the current
    (``vrcbf``); ``None``: held constant."""


class Parameters:
    """The parameter vector of the problem: symbols to build with, ``pack`` to fill.

    Entries, in order: ``x0`` (8), ``goal`` (p_B and psi_B, 4), ``centers`` (3 K, slot by
    slot), ``radii`` (K), ``active`` (K, 1 or 0), ``w_f`` (8), ``e_h`` (K), ``e_grad`` (K),
    ``u_prop`` (4), ``heading_weight`` (1); with ``forecast``, then ``w_rate`` (8), the
    estimated rate of change of w_f (a look-ahead variant's linear forecast of the current).
    """

    def __init__(self, slots: int, forecast: bool = False) -> None:
        self.slots = K = slots
        self.forecast = forecast
        sizes = {
            "x0": N_STATES,
            "goal": 4,
            "centers": 3 * K,
            "radii": K,
            "active": K,
            "w_f": N_STATES,
            "e_h": K,
            "e_grad": K,
            "u_prop": N_INPUTS,
            "heading_weight": 1,
        }
        if forecast:
            sizes["w_rate"] = N_STATES
        self.vector = ca.SX.sym("p", sum(sizes.values()))
        self._slices: dict[str, slice] = {}
        start = 0
        for name, size in sizes.items():
            self._slices[name] = slice(start, start + size)
            start += size
        self.size = start

    def __getitem__(self, name: str) -> ca.SX:
        part = self.vector[self._slices[name]]
        return ca.reshape(part, 3, self.slots) if name == "centers" else part

    def value(self, p: np.ndarray, name: str) -> np.ndarray:
        """The entry ``name`` of a packed vector."""
        return p[self._slices[name]]

    def pack(self, problem: MPCProblem) -> np.ndarray:
        """The numeric vector of one solve. psi_B is brought within pi of x0's heading so
        that the quadratic heading cost turns the short way."""
        x0 = problem.x0
        out = np.empty(self.size)
        sl = self._slices
        out[sl["x0"]] = x0
        goal = out[sl["goal"]]
        goal[:3] = problem.goal
        goal[3] = x0[3] + math.remainder(problem.goal_heading - x0[3], 2 * math.pi)
        out[sl["centers"]] = np.ravel(problem.centers)  # (K, 3) row by row: 3 x K by column
        for name in ("radii", "active", "w_f", "e_h", "e_grad", "u_prop"):
            out[sl[name]] = getattr(problem, name)
        out[sl["heading_weight"]] = problem.heading_weight
        if self.forecast:
            out[sl["w_rate"]] = 0.0 if problem.w_rate is None else problem.w_rate
        return out


def body_speed(x: ca.SX) -> ca.SX:
    """[u, v, w]: the body-frame translational velocity of a state."""
    u, v = earth_to_body(x[3], x[4], x[5])
    return ca.vertcat(u, v, x[6])


MAX_SUBSTEP = 0.25
"""Seconds: a stage longer than the control period is integrated by RK4 sub-steps no longer
than this (the model's fastest time constant is well above it)."""


class StageModel:
    """One stage of the problem in symbols: the model step, the rows and the cost terms."""

    def __init__(self, spec: ProblemSpec, par: Parameters) -> None:
        self.spec, self.par = spec, par
        self.F_d = casadi_discrete_model(spec.vehicle, spec.dt)
        self.durations = spec.stage_durations
        self._substeps: dict[float, tuple[ca.Function, int]] = {}
        for d in set(self.durations) - {spec.dt}:
            m = max(1, math.ceil(d / MAX_SUBSTEP - 1e-9))
            self._substeps[d] = (casadi_discrete_model(spec.vehicle, d / m), m)
        self.F_c = casadi_dynamics(spec.vehicle)
        self.tau_max = spec.bounds.tau_max_array
        self.weights = spec.config.weights
        self._w_model = par["w_f"] if spec.method.observer else ca.SX.zeros(N_STATES)
        self.ends = np.cumsum(self.durations)
        """Seconds from now to the end of each stage."""

    def _w(self, t: float) -> ca.SX:
        """The disturbance term of the model t seconds ahead: w_f, or with a forecast,
        ``w_f + t w_rate``."""
        if not self.par.forecast or t == 0.0:
            return self._w_model
        return self._w_model + t * self.par["w_rate"]

    def step(self, x: ca.SX, u: ca.SX, k: int = 0) -> ca.SX:
        """x_{k+1} = F_d(x_k, u_k, w) (30b) over stage k: w = w_f for the variants with an
        observer (rcbf, vrcbf, dobcbf), else 0; one RK4 step of dt, or RK4 sub-steps over a
        longer stage."""
        duration = self.durations[k]
        start = float(self.ends[k] - duration)
        if duration == self.spec.dt:
            return self.F_d(x, u, self._w(start))[0]
        F, m = self._substeps[duration]
        for j in range(m):  # the forecast held over each sub-step, from its start
            x = F(x, u, self._w(start + j * duration / m))[0]
        return x

    def rate(self, x: ca.SX, u: ca.SX, t: float = 0.0) -> ca.SX:
        """xi = f(x) + g(x) u + w_f: the estimated state derivative of the robust row (25),
        t seconds ahead (where the current is forecast)."""
        w = self.par["w_f"]
        if self.par.forecast and t != 0.0:
            w = w + t * self.par["w_rate"]
        return self.F_c(x, u, ca.SX.zeros(N_INPUTS)) + w

    def rows(self, x: ca.SX, x_next: ca.SX, u: ca.SX, k: int = 0) -> tuple[ca.SX, ca.SX]:
        """The rows ``>= 0`` on x_{k+1} (stage k): the 6 speed rows and the K CBF rows
        (30e-g)."""
        par, method = self.par, self.spec.method
        speed_max = self.spec.bounds.speed_max
        nu = body_speed(x_next)
        speed = ca.vertcat(speed_max - nu, speed_max + nu)
        C, R, active = par["centers"], par["radii"], par["active"]
        e_h, e_grad = par["e_h"], par["e_grad"]
        # the state derivative at x_{k+1} is shared by the stage's rows (built once: SX
        # does not merge repeated subexpressions by itself)
        if method.method == "cbf":
            x_dot = self.F_c(x_next, u, ca.SX.zeros(N_INPUTS))
        elif method.robust:
            xi = self.rate(x_next, u, float(self.ends[k]))
        rows = []
        for n in range(par.slots):
            if method.method == "cbf":
                row = cbf_row(x_next, x_dot, C[:, n], R[n])
            elif method.method == "dcbf":
                row = dcbf_row(x, x_next, C[:, n], R[n], method.gamma)
            elif method.method == "dobcbf":
                obstacle = RobustObstacle(C[:, n], R[n], e_h[n], e_grad[n])
                row = dob_dcbf_row(x, x_next, obstacle, method.gamma)
            else:
                obstacle = RobustObstacle(C[:, n], R[n], e_h[n], e_grad[n])
                row = rcbf_row(x_next, xi, obstacle, method.alpha)
            rows.append(active[n] * row + (1 - active[n]))
        return speed, ca.vertcat(*rows)

    def _state_residual(self, x: ca.SX) -> ca.SX:
        goal, w = self.par["goal"], self.weights
        return ca.vertcat(
            math.sqrt(w.position) * (x[0:3] - goal[0:3]),
            ca.sqrt(self.par["heading_weight"]) * (x[3] - goal[3]),
            math.sqrt(w.velocity) * x[4:8],
        )

    def residual(self, k: int, x: ca.SX, u: ca.SX) -> ca.SX:
        """r_k with l(x_k, u_k) = ||r_k||^2; a stage longer than dt weighs by its duration
        (the sum approximates the integral of l over the look-ahead)."""
        if self.spec.cost == "track":
            inputs = np.sqrt(np.asarray(self.weights.inputs))
            r = ca.vertcat(self._state_residual(x), inputs * u)
            duration = self.durations[k]
            return r if duration == self.spec.dt else math.sqrt(duration / self.spec.dt) * r
        if k == 0:
            return (u - self.par["u_prop"]) / self.tau_max
        return math.sqrt(self.weights.filter_regularisation) * u / self.tau_max

    def terminal(self, x: ca.SX) -> ca.SX:
        """r_N with V_f(x_N) = ||r_N||^2 (none for the filter)."""
        if self.spec.cost == "track":
            return math.sqrt(self.weights.terminal_scale) * self._state_residual(x)
        return ca.SX(0, 1)
