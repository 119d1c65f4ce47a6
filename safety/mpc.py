"""The safe MPC of eq. (30), as a goal-tracking planner or as a safety filter.

:class:`SafeMPC` is built once per (vehicle, CBF variant, cost, configuration) and solved
every control step with new parameter values: the state estimate, the goal, the robust
bounds and the obstacles in its K slots (:mod:`safety.slots`), so one built problem serves
every map. The problem itself, its rows and its costs are written once in
:mod:`safety.ocp`; two solvers take it:

* ``"rti"`` (the default): one Gauss-Newton SQP step per control step on a condensed QP,
  solved by DAQP, rows kept soft by an exact L1 penalty (:mod:`safety.rti`).
* ``"ipopt"``: the exact reference, the multiple-shooting NLP solved to convergence with an
  exact Hessian, warm-started with the previous primal and dual solution.

Both compile their functions to C when ``MPCConfig.compile`` is set (the default; cached,
with a warned fallback to CasADi's virtual machine; :mod:`safety.codegen`).
``benchmarks/bench_safety.py`` compares them with each other and with plainer formulations.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from auv_gym.dynamics import N_INPUTS, N_STATES, casadi_discrete_model, casadi_dynamics
from auv_gym.params import InputBounds, VehicleParams
from safety import codegen
from safety.cbf import CBFSpec
from safety.codegen import compiled_nlpsol
from safety.fastcall import RebuildsFunctions
from safety.ocp import (
    COSTS,
    N_SPEED_ROWS,
    CostWeights,
    Parameters,
    stage_residual,
    stage_rows,
    terminal_residual,
)
from safety.rti import QP_SOLVED, RTISolver

SOLVERS = ("rti", "ipopt")

DEFAULT_SLOTS = 8
"""Obstacle slots: twice the obstacles of every built-in scenario."""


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
    """Flags for the compiler (part of the cache key)."""

    def __post_init__(self) -> None:
        if self.solver not in SOLVERS:
            raise ValueError(f"unknown solver {self.solver!r}; choose one of {SOLVERS}")
        if self.horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {self.horizon}")
        if self.obstacle_slots < 1:
            raise ValueError(f"obstacle_slots must be >= 1, got {self.obstacle_slots}")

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


@dataclass
class MPCSolution:
    u0: np.ndarray
    """First input tau_0 (N, N, N, N m)."""
    X: np.ndarray
    """Predicted states, 8 x (N + 1)."""
    U: np.ndarray
    """Planned inputs, 4 x N."""
    cbf_slack: np.ndarray
    """CBF row violations, N x K (0 where a row holds)."""
    speed_slack: np.ndarray
    success: bool
    status: str
    solve_time: float
    iterations: int
    """ipopt's iterations, or RTI's Gauss-Newton steps."""
    qp_iterations: int = 0
    """RTI: the active-set iterations of the last QP."""
    soft: bool = False
    """RTI: the hard rows were infeasible and the slack form was solved."""


class SafeMPC:
    """The MPC of eq. (30) with one of the CBF variants, built once.

    Example::

        mpc = SafeMPC(BLUEROV2_HEAVY, dt=0.05, method="rcbf", cost="filter")
        solution = mpc.solve(problem)   # an MPCProblem
    """

    def __init__(
        self,
        vehicle: VehicleParams,
        dt: float,
        method: CBFSpec | str = "rcbf",
        cost: str = "track",
        bounds: InputBounds = InputBounds(),
        config: MPCConfig = MPCConfig(),
    ) -> None:
        if cost not in COSTS:
            raise ValueError(f"cost must be one of {COSTS}, got {cost!r}")
        self.method = CBFSpec.parse(method)
        self.cost = cost
        self.config = config
        self.bounds = bounds
        self.N = config.horizon
        self.slots = config.obstacle_slots
        t0 = time.perf_counter()
        if config.solver == "rti":
            self._solver: _Solver = _RTI(vehicle, dt, self.method, cost, bounds, config)
        else:
            self._solver = _Ipopt(vehicle, dt, self.method, cost, bounds, config)
        self.compiled = self._solver.compiled
        self.size: dict[str, int] = self._solver.size
        """Variables and rows of the built problem (no map can change them)."""
        self.build_time = time.perf_counter() - t0
        """Seconds to create the solver (including any compilation)."""
        self.last: MPCSolution | None = None

    def reset(self) -> None:
        """Forget the warm start (a new run)."""
        self._solver.reset()
        self.last = None

    def solve(self, problem: MPCProblem) -> MPCSolution:
        if np.shape(problem.centers) != (self.slots, 3):
            raise ValueError(
                f"this MPC holds {self.slots} obstacle slots, got centers of shape "
                f"{np.shape(problem.centers)}"
            )
        t0 = time.perf_counter()
        solution = self._solver.solve(problem)
        solution.solve_time = time.perf_counter() - t0
        self.last = solution
        return solution


class _Solver:
    compiled: bool
    size: dict[str, int]

    def reset(self) -> None: ...

    def solve(self, problem: MPCProblem) -> MPCSolution: ...


def _pack(par: Parameters, problem: MPCProblem) -> np.ndarray:
    return par.pack(
        x0=np.asarray(problem.x0, float),
        goal=problem.goal,
        goal_heading=problem.goal_heading,
        centers=problem.centers,
        radii=problem.radii,
        active=problem.active,
        w_f=problem.w_f,
        e_h=problem.e_h,
        e_grad=problem.e_grad,
        u_prop=problem.u_prop,
        heading_weight=problem.heading_weight,
    )


class _RTI(_Solver):
    def __init__(self, vehicle, dt, method, cost, bounds, config: MPCConfig) -> None:
        self.cost = cost
        self.rti = RTISolver(
            vehicle,
            dt,
            method,
            cost,
            bounds,
            config.weights,
            config.horizon,
            config.obstacle_slots,
            cbf_slack_weight=config.cbf_slack_weight,
            speed_slack_weight=config.speed_slack_weight,
            cold_iterations=config.cold_iterations,
            warm_iterations=config.rti_iterations,
            tolerance=config.tolerance,
            compile=config.compile,
            compiler=config.compiler,
            compile_flags=tuple(config.compile_flags),
        )
        self.compiled = self.rti.compiled
        self.size = self.rti.size
        self._tau_max = bounds.tau_max_array

    def reset(self) -> None:
        self.rti.reset()

    def solve(self, problem: MPCProblem) -> MPCSolution:
        p = _pack(self.rti.par, problem)
        seed = problem.u_prop if self.cost == "filter" else None
        U, X, qp, iterations = self.rti.solve(p, u_guess=seed)
        success = qp.exitflag == QP_SOLVED and bool(np.all(np.isfinite(U)))
        return MPCSolution(
            u0=np.clip(U[:, 0], -self._tau_max, self._tau_max),
            X=X,
            U=U,
            cbf_slack=qp.cbf_violation,
            speed_slack=qp.speed_violation,
            success=success,
            status="solved" + (" (soft)" if qp.soft else "") if success else f"qp {qp.exitflag}",
            solve_time=0.0,
            iterations=iterations,
            qp_iterations=qp.iterations,
            soft=qp.soft,
        )


class _Ipopt(RebuildsFunctions, _Solver):
    """The multiple-shooting NLP of eq. (30), solved to convergence by ipopt.

    Variables stage by stage, ``[x_k, u_k, sigma_c,k (K), sigma_v,k (3)]`` for k < N, then
    x_N; every row that concerns x_{k+1} is written on that variable (the same solution as
    through F_d(x_k, u_k), with a smaller Hessian). One speed slack per axis serves both
    signs of the bound.
    """

    _functions = ("par", "solver")

    OPTIONS = {
        "print_time": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.acceptable_tol": 1e-4,
        "ipopt.acceptable_iter": 5,
        "ipopt.warm_start_init_point": "yes",
        "ipopt.warm_start_bound_push": 1e-6,
        "ipopt.warm_start_mult_bound_push": 1e-6,
        "ipopt.mu_init": 1e-2,
        "ipopt.mu_strategy": "adaptive",
    }

    def __init__(self, vehicle, dt, method, cost, bounds, config: MPCConfig) -> None:
        N, K = config.horizon, config.obstacle_slots
        self.cost, self.N, self.K = cost, N, K
        self._tau_max = bounds.tau_max_array
        self._problem = (vehicle, dt, method, cost, bounds, config)
        nlp = self._build()
        self._nw, self._ng = int(nlp["x"].numel()), int(nlp["g"].numel())
        self.size = {"variables": self._nw, "rows": self._ng}
        stage = N_STATES + N_INPUTS + K + 3
        base = np.arange(N)[:, None] * stage
        self._ix = np.vstack([base + np.arange(N_STATES), [N * stage + np.arange(N_STATES)]])
        self._iu = base + N_STATES + np.arange(N_INPUTS)
        self._isc = base + N_STATES + N_INPUTS + np.arange(K)
        self._isv = base + N_STATES + N_INPUTS + K + np.arange(3)
        shift = np.arange(self._nw)  # the previous solution moved one stage forward
        shift[self._ix[:-1].ravel()] = self._ix[1:].ravel()
        shift[self._iu[:-1].ravel()] = self._iu[1:].ravel()
        self._shift = shift
        self.reset()

    def _build(self) -> dict:
        vehicle, dt, method, cost, bounds, config = self._problem
        self.par = Parameters(self.K)
        nlp, self._lbw, self._ubw, self._lbg, self._ubg = self._nlp(
            vehicle, dt, method, cost, bounds, config, self.par
        )
        opts = dict(self.OPTIONS)
        opts["ipopt.max_iter"] = config.max_iterations
        opts["ipopt.tol"] = config.tolerance
        opts.update(config.solver_options)
        if config.compile:
            self.solver = compiled_nlpsol(
                "safe_mpc", "ipopt", nlp, opts, config.compiler, tuple(config.compile_flags)
            )
            self.compiled = not codegen.LAST.get("fallback")
        else:
            self.solver = ca.nlpsol("safe_mpc", "ipopt", nlp, opts)
            self.compiled = False
        return nlp

    @staticmethod
    def _nlp(vehicle, dt, method, cost, bounds, config, par):
        N, K = config.horizon, par.slots
        F_d = casadi_discrete_model(vehicle, dt)
        F_c = casadi_dynamics(vehicle)
        tau_max, weights = bounds.tau_max_array, config.weights
        w_model = par["w_f"] if method.robust else ca.SX.zeros(N_STATES)
        X = [ca.SX.sym(f"x{k}", N_STATES) for k in range(N + 1)]
        w, lbw, ubw, g, lbg, ubg = [], [], [], [], [], []
        J = ca.sumsqr(terminal_residual(cost, par, X[N], weights))
        for k in range(N):
            u = ca.SX.sym(f"u{k}", N_INPUTS)
            s_c, s_v = ca.SX.sym(f"sc{k}", K), ca.SX.sym(f"sv{k}", 3)
            w += [X[k], u, s_c, s_v]
            lbw += [-np.inf] * N_STATES + list(-tau_max) + [0.0] * (K + 3)
            ubw += [np.inf] * N_STATES + list(tau_max) + [np.inf] * (K + 3)
            speed, cbf = stage_rows(method, F_c, par, X[k], X[k + 1], u, bounds.speed_max)
            rows = [X[k + 1] - F_d(X[k], u, w_model)[0]]
            if k == 0:
                rows.append(X[0] - par["x0"])
            rows += [speed + ca.vertcat(s_v, s_v), cbf + s_c]
            g += rows
            n_eq = N_STATES * (2 if k == 0 else 1)
            lbg += [0.0] * (n_eq + N_SPEED_ROWS + K)
            ubg += [0.0] * n_eq + [np.inf] * (N_SPEED_ROWS + K)
            J += ca.sumsqr(stage_residual(cost, k, par, X[k], u, weights, tau_max))
            J += config.cbf_slack_weight * ca.sum1(s_c) + config.speed_slack_weight * ca.sum1(s_v)
        w.append(X[N])
        lbw += [-np.inf] * N_STATES
        ubw += [np.inf] * N_STATES
        nlp = {"x": ca.vertcat(*w), "p": par.vector, "f": J, "g": ca.vertcat(*g)}
        return nlp, np.array(lbw), np.array(ubw), np.array(lbg), np.array(ubg)

    def reset(self) -> None:
        self._w0: np.ndarray | None = None
        self._lam_x0 = np.zeros(self._nw)
        self._lam_g0 = np.zeros(self._ng)

    def solve(self, problem: MPCProblem) -> MPCSolution:
        x0 = np.asarray(problem.x0, float)
        p = _pack(self.par, problem)
        if self._w0 is None:
            w0 = np.zeros(self._nw)
            w0[self._ix] = x0
            if self.cost == "filter":
                w0[self._iu[0]] = np.clip(problem.u_prop, -self._tau_max, self._tau_max)
        else:
            w0 = self._w0[self._shift]
            w0[self._ix[0]] = x0
        try:
            sol = self.solver(
                x0=w0,
                p=p,
                lbx=self._lbw,
                ubx=self._ubw,
                lbg=self._lbg,
                ubg=self._ubg,
                lam_x0=self._lam_x0,
                lam_g0=self._lam_g0,
            )
            stats = self.solver.stats()
            status = str(stats.get("return_status", "unknown"))
            success = bool(stats.get("success", False)) or status == "Solved_To_Acceptable_Level"
            w = np.asarray(sol["x"]).ravel()
            if not np.all(np.isfinite(w)):
                success, w = False, w0
            iterations = int(stats.get("iter_count", -1))
        except RuntimeError as exc:  # a CasADi evaluation error: reported, never raised
            status, success, w, iterations, sol = f"error: {exc}", False, w0, -1, None
        if success:
            self._w0 = w
            self._lam_x0 = np.asarray(sol["lam_x"]).ravel()
            self._lam_g0 = np.asarray(sol["lam_g"]).ravel()
        U = w[self._iu].T
        return MPCSolution(
            u0=np.clip(U[:, 0], -self._tau_max, self._tau_max),
            X=w[self._ix].T,
            U=U,
            cbf_slack=w[self._isc],
            speed_slack=w[self._isv],
            success=success,
            status=status,
            solve_time=0.0,
            iterations=iterations,
        )
