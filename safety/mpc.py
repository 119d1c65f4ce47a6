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
from dataclasses import dataclass

import casadi as ca
import numpy as np

from auv_gym.dynamics import N_INPUTS, N_STATES
from safety.codegen import LAST, compiled_nlpsol
from safety.fastcall import RebuildsFunctions
from safety.ocp import (
    DEFAULT_SLOTS,
    N_SPEED_ROWS,
    SOLVERS,
    MPCConfig,
    MPCProblem,
    Parameters,
    ProblemSpec,
    StageModel,
)
from safety.rti import QP_SOLVED, RTISolver

__all__ = [
    "DEFAULT_SLOTS",
    "SOLVERS",
    "MPCConfig",
    "MPCProblem",
    "MPCSolution",
    "ProblemSpec",
    "SafeMPC",
]


IPOPT_OPTIONS = {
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
"""ipopt's options for a problem solved every control step from the previous solution: quiet,
warm-started (primal and dual), an adaptive barrier that starts small."""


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
    """RTI: the hard QP was infeasible (or DAQP failed on it) and the slack form was solved."""


class SafeMPC:
    """The MPC of eq. (30) with one of the CBF variants, built once.

    Example::

        mpc = SafeMPC(ProblemSpec(BLUEROV2_HEAVY, dt=0.05, method="rcbf", cost="filter"))
        solution = mpc.solve(problem)   # an MPCProblem
    """

    def __init__(self, spec: ProblemSpec) -> None:
        self.spec = spec
        self.slots = spec.config.obstacle_slots
        t0 = time.perf_counter()
        solver = _RTI if spec.config.solver == "rti" else _Ipopt
        self._solver: _Solver = solver(spec)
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


class _RTI(_Solver):
    def __init__(self, spec: ProblemSpec) -> None:
        self.filter = spec.cost == "filter"
        self.rti = RTISolver(spec)
        self.compiled = self.rti.compiled
        self.size = self.rti.size
        self._tau_max = spec.bounds.tau_max_array

    def reset(self) -> None:
        self.rti.reset()

    def solve(self, problem: MPCProblem) -> MPCSolution:
        p = self.rti.par.pack(problem)
        U, X, qp, iterations = self.rti.solve(p, u_guess=problem.u_prop if self.filter else None)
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

    OPTIONS = IPOPT_OPTIONS

    def __init__(self, spec: ProblemSpec) -> None:
        N, K = spec.config.horizon, spec.config.obstacle_slots
        self.spec, self.N, self.K = spec, N, K
        self._tau_max = spec.bounds.tau_max_array
        nlp = self._build()
        self._nw, self._ng = int(nlp["x"].numel()), int(nlp["g"].numel())
        self.size = {"variables": self._nw, "rows": self._ng}
        stage = N_STATES + N_INPUTS + K + 3
        base = np.arange(N)[:, None] * stage
        self._ix = np.vstack([base + np.arange(N_STATES), [N * stage + np.arange(N_STATES)]])
        self._iu = base + N_STATES + np.arange(N_INPUTS)
        self._isc = base + N_STATES + N_INPUTS + np.arange(K)
        self._isv = base + N_STATES + N_INPUTS + K + np.arange(3)
        shift = np.arange(self._nw)  # the previous solution moved one control period on
        shift[self._ix[:-1].ravel()] = self._ix[spec.shift_nodes()].ravel()
        shift[self._iu.ravel()] = self._iu[spec.shift_index()].ravel()
        self._shift = shift
        self.reset()

    def _build(self) -> dict:
        config = self.spec.config
        self.par = Parameters(self.K, forecast=self.spec.method.forecast)
        nlp = self._nlp(StageModel(self.spec, self.par))
        opts = dict(self.OPTIONS)
        opts["ipopt.max_iter"] = config.max_iterations
        opts["ipopt.tol"] = config.tolerance
        opts.update(config.solver_options)
        if config.compile:
            self.solver = compiled_nlpsol("safe_mpc", "ipopt", nlp, opts, config.toolchain)
            self.compiled = not LAST.get("fallback")
        else:
            self.solver = ca.nlpsol("safe_mpc", "ipopt", nlp, opts)
            self.compiled = False
        return nlp

    def _nlp(self, stage: StageModel) -> dict:
        """The NLP; sets the variable and row bounds."""
        N, K, par, config = self.N, self.K, stage.par, self.spec.config
        X = [ca.SX.sym(f"x{k}", N_STATES) for k in range(N + 1)]
        w, lbw, ubw, g, lbg, ubg = [], [], [], [], [], []
        J = ca.sumsqr(stage.terminal(X[N]))
        for k in range(N):
            u = ca.SX.sym(f"u{k}", N_INPUTS)
            s_c, s_v = ca.SX.sym(f"sc{k}", K), ca.SX.sym(f"sv{k}", 3)
            w += [X[k], u, s_c, s_v]
            lbw += [-np.inf] * N_STATES + list(-self._tau_max) + [0.0] * (K + 3)
            ubw += [np.inf] * N_STATES + list(self._tau_max) + [np.inf] * (K + 3)
            speed, cbf = stage.rows(X[k], X[k + 1], u, k)
            rows = [X[k + 1] - stage.step(X[k], u, k)]
            if k == 0:
                rows.append(X[0] - par["x0"])
            rows += [speed + ca.vertcat(s_v, s_v), cbf + s_c]
            g += rows
            n_eq = N_STATES * (2 if k == 0 else 1)
            lbg += [0.0] * (n_eq + N_SPEED_ROWS + K)
            ubg += [0.0] * n_eq + [np.inf] * (N_SPEED_ROWS + K)
            J += ca.sumsqr(stage.residual(k, X[k], u))
            J += config.cbf_slack_weight * ca.sum1(s_c) + config.speed_slack_weight * ca.sum1(s_v)
        w.append(X[N])
        lbw += [-np.inf] * N_STATES
        ubw += [np.inf] * N_STATES
        self._lbw, self._ubw = np.array(lbw), np.array(ubw)
        self._lbg, self._ubg = np.array(lbg), np.array(ubg)
        return {"x": ca.vertcat(*w), "p": par.vector, "f": J, "g": ca.vertcat(*g)}

    def reset(self) -> None:
        self._w0: np.ndarray | None = None
        self._lam_x0 = np.zeros(self._nw)
        self._lam_g0 = np.zeros(self._ng)

    def solve(self, problem: MPCProblem) -> MPCSolution:
        x0 = np.asarray(problem.x0, float)
        p = self.par.pack(problem)
        if self._w0 is None:
            w0 = np.zeros(self._nw)
            w0[self._ix] = x0
            if self.spec.cost == "filter":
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
