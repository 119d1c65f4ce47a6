"""The safe MPC of eq. (30), as a goal-tracking planner or as a safety filter.

One nonlinear program, built once per (vehicle, map size, CBF variant, cost) and solved each
control step with new parameter values and a warm start:

    min   V_f(x_N) + sum_{i<N} l(x_i, u_i) + sum_i w^T sigma_i                    (30a)
    s.t.  x_{i+1} = F_d(x_i, u_i, w_f)          one RK4 step of 0.05 s            (30b)
          x_0 = x_hat_k,  d = d_hat_k           from the MHE                      (30c)
          |tau_j| <= tau_max_j                  hard input bounds                 (30d)
          |u_i|, |v_i|, |w_i| <= 0.2 + sigma    soft speed bounds                 (30e-f)
          CBF_n(x_i, u_{i-1}) >= -sigma         soft CBF rows, i = 1..N           (30g)

* ``w_f`` enters the prediction model only for the robust variant (``rcbf``): that is how the
  MHE's estimate of the disturbance reaches the predicted states (DESIGN.md: "the robust
  one carries the estimated disturbance in its model"). The nominal ``cbf`` and ``dcbf``
  variants predict with the nominal model, as in the paper's comparison.
* The CBF rows are those of :mod:`safety.cbf`. Because grad h has no velocity part, the rows
  constrain predicted states; they are imposed at stages 1..N (the row at stage 0 depends on
  x_hat_k only and cannot be influenced). The DCBF rows link stages i and i + 1, i = 0..N-1.
  For ipopt every row on x_{i+1} is written on that variable; for fatrop, through
  x_{i+1} = F_d(x_i, u_i), which keeps the problem stage-wise (the same solution, a larger
  Hessian). In the rcbf row the input is u_i, held over the step into x_{i+1} (it enters
  only through ||xi||, since grad h^T g = 0).
* All rows are soft with L1 penalties (an exact penalty: a feasible solution has zero
  slack), so the problem is always feasible and a violation is visible in the slacks.
* Cost ``"track"`` (the planner): ``l = ||p - p_B||^2 + w_psi (psi - psi_B)^2 +
  q_v ||eta_dot||^2 + u^T R u``, ``V_f = terminal_scale * l_x(x_N)``.
  Cost ``"filter"``: ``||(u_0 - u_prop) / tau_max||^2 + epsilon sum_{i>=1} ||u_i / tau_max||^2``:
  the closest input to the proposal that keeps a safe continuation.

The solver is ipopt with an exact Hessian (the default) or fatrop; see
``benchmarks/bench_safety.py`` for the measurements behind that choice. With
``MPCConfig(compile=True)`` the NLP's functions are generated as C, compiled once per
distinct problem (gcc -O1, about 25 s for N = 8 and 4 obstacles) into a cache and loaded on
later builds (:mod:`safety.codegen`). Measured on closed-loop rollouts of the default
scenario (300-400 steps, rcbf and dcbf:0.1, no failures in any configuration): compiled
ipopt 3.8 ms median per solve against 6.3 ms uncompiled, with the same iterations (median
4; bench_safety.py); fatrop compiled 6.2 ms (15 iterations: it takes no dual warm start);
sqpmethod + qrqp failed 47 of 300 solves ("search direction becomes too small") with a p95
of 3.6 s; a Gauss-Newton Hessian (the cost's only) made ipopt run to its iteration limit on
the cubic rcbf rows. -O0 code was slower
than CasADi's SX virtual machine (11.7 ms), -O2 takes twice as long to compile. ipopt
options (mu_init 1e-3..1e-5, monotone mu, no NLP scaling, smaller warm-start pushes,
bound_relax_factor 0, MUMPS scaling/ordering, spral) left the iteration count unchanged or
raised it and gave no difference above the noise of this machine, so the defaults stay.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from auv_gym.dynamics import N_INPUTS, N_STATES, casadi_discrete_model, casadi_dynamics
from auv_gym.params import InputBounds, VehicleParams
from safety import codegen
from safety.cbf import CBFSpec, cbf_row, dcbf_row, rcbf_row
from safety.codegen import compiled_nlpsol

N_SPEED = 3  # soft bounds on |u|, |v|, |w|


@dataclass(frozen=True)
class MPCConfig:
    """Horizon, weights and solver of the MPC (eq. 30)."""

    horizon: int = 8
    """N_MPC (the paper's 8)."""
    position_weight: float = 1.0
    """Weight of ||p - p_B||^2 in l."""
    velocity_weight: float = 0.5
    """q_v, weight of ||eta_dot||^2 in l."""
    input_weights: tuple[float, float, float, float] = (1e-5, 1e-5, 1e-5, 1e-2)
    """Diagonal of R (per N^2, N^2 m^2)."""
    terminal_scale: float = 10.0
    """V_f = terminal_scale * (state part of l)."""
    cbf_slack_weight: float = 1e4
    """L1 penalty on CBF slacks (30e)."""
    speed_slack_weight: float = 1e3
    """L1 penalty on speed slacks."""
    filter_regularisation: float = 1e-3
    """epsilon: weight of the later inputs in the filter cost."""
    solver: str = "ipopt"
    """``"ipopt"``, ``"fatrop"`` or ``"sqpmethod"``."""
    qpsol: str = "qrqp"
    """QP solver inside ``sqpmethod``."""
    hessian: str = "exact"
    """``"exact"`` or ``"gauss-newton"`` (the cost's Hessian only)."""
    max_iterations: int = 100
    tolerance: float = 1e-6
    solver_options: dict = field(default_factory=dict)
    """Extra options passed to ``casadi.nlpsol`` (merged over the defaults)."""
    compile: bool = False
    """Generate C for the NLP's functions, compile it once per distinct problem into the
    cache (``$AUV_SAFE_GYM_CACHE``, default ``~/.cache/auv-safe-gym``) and load the library
    on later builds (:mod:`safety.codegen`). Falls back to the uncompiled solver, with a
    warning, if the compiler is missing or fails."""
    compiler: str = "gcc"
    """C compiler used when ``compile`` is set."""
    compile_flags: tuple[str, ...] = ("-O1",)
    """Flags for the compiler (part of the cache key)."""


@dataclass
class MPCSolution:
    u0: np.ndarray
    """First input tau_0 (N, N, N, N m)."""
    X: np.ndarray
    """Predicted states, 8 x (N + 1)."""
    U: np.ndarray
    """Planned inputs, 4 x N."""
    cbf_slack: np.ndarray
    """CBF slacks, N x n_obstacles."""
    speed_slack: np.ndarray
    success: bool
    status: str
    solve_time: float
    iterations: int
    cost: float


class SafeMPC:
    """The MPC of eq. (30) with one of the CBF variants, built once.

    ``solve(x0, goal, goal_heading, centers, radii, w_f, e_h, e_grad, u_prop)`` sets the
    parameters, warm-starts from the shifted previous solution and solves.
    """

    def __init__(
        self,
        vehicle: VehicleParams,
        dt: float,
        n_obstacles: int,
        cbf: CBFSpec | str = "rcbf",
        cost: str = "track",
        bounds: InputBounds = InputBounds(),
        config: MPCConfig = MPCConfig(),
        heading_weight: float = 1.0,
    ) -> None:
        if cost not in ("track", "filter"):
            raise ValueError(f"cost must be 'track' or 'filter', got {cost!r}")
        self.cbf = CBFSpec.parse(cbf)
        self.cost_kind = cost
        self.config = config
        self.bounds = bounds
        self.n_obs = n_obstacles
        self.dt = dt
        N, nx, nu, no = config.horizon, N_STATES, N_INPUTS, n_obstacles
        self.N = N
        F_d = casadi_discrete_model(vehicle, dt)
        F_c = casadi_dynamics(vehicle)
        tau_max = bounds.tau_max_array

        # Parameters
        p_x0 = ca.SX.sym("x0", nx)
        p_goal = ca.SX.sym("goal", 4)  # p_B and psi_B
        p_C = ca.SX.sym("C", 3, max(no, 1))
        p_R = ca.SX.sym("R", max(no, 1))
        p_w = ca.SX.sym("w_f", nx)
        p_eh = ca.SX.sym("e_h", max(no, 1))
        p_eg = ca.SX.sym("e_grad", max(no, 1))
        p_uprop = ca.SX.sym("u_prop", nu)
        p_hw = ca.SX.sym("heading_weight")
        params = [p_x0, p_goal, ca.vec(p_C), p_R, p_w, p_eh, p_eg, p_uprop, p_hw]
        self._param_sizes = [int(p.numel()) for p in params]
        P = ca.vertcat(*params)

        w_model = p_w if self.cbf.robust else ca.SX.zeros(nx)
        zero_p = ca.SX.zeros(nu)

        # Decision variables, stage-wise for fatrop's structure detection:
        # [x_k, u_k, sc_k, sv_k] for k < N, then x_N. Every row that concerns x_{k+1} is
        # written at stage k through x_{k+1} = F_d(x_k, u_k), so that all constraints are
        # stage-local (the dynamics gap makes this equivalent to imposing them on x_{k+1}).
        X = [ca.SX.sym(f"x{i}", nx) for i in range(N + 1)]
        U = [ca.SX.sym(f"u{i}", nu) for i in range(N)]
        S_c = [ca.SX.sym(f"sc{i}", no) for i in range(N)]
        S_v = [ca.SX.sym(f"sv{i}", N_SPEED) for i in range(N)]
        w_list, lbw, ubw = [], [], []
        g_list, lbg, ubg = [], [], []
        inf = np.inf

        def add_var(v: ca.SX, lo: np.ndarray, hi: np.ndarray) -> None:
            w_list.append(v)
            lbw.extend(np.broadcast_to(lo, v.shape[0]).tolist())
            ubw.extend(np.broadcast_to(hi, v.shape[0]).tolist())

        def add_con(c: ca.SX, lo: float, hi: float) -> None:
            g_list.append(c)
            lbg.extend([lo] * c.shape[0])
            ubg.extend([hi] * c.shape[0])

        Q_in = ca.DM(config.input_weights)
        J = 0
        speed_max = bounds.speed_max
        for k in range(N + 1):
            add_var(X[k], -inf, inf)
            e_p = X[k][0:3] - p_goal[0:3]
            e_psi = X[k][3] - p_goal[3]
            l_x = (
                config.position_weight * ca.sumsqr(e_p)
                + p_hw * e_psi**2
                + config.velocity_weight * ca.sumsqr(X[k][4:8])
            )
            if k == N:
                if cost == "track":
                    J += config.terminal_scale * l_x
                break
            add_var(U[k], -tau_max, tau_max)
            add_var(S_c[k], 0.0, inf)
            add_var(S_v[k], 0.0, inf)
            x_next = F_d(X[k], U[k], w_model)[0]
            # constraint order for fatrop: [gap_k, path constraints of stage k]
            add_con(X[k + 1] - x_next, 0.0, 0.0)
            if k == 0:
                add_con(X[0] - p_x0, 0.0, 0.0)
            # soft speed bounds on the body velocities of x_{k+1} (30e-f)
            # fatrop needs stage-local rows, written on F_d(x_k, u_k); ipopt takes them on the
            # variable x_{k+1}, which gives the same solution with a far smaller Hessian.
            x_row = x_next if config.solver == "fatrop" else X[k + 1]
            psi = x_row[3]
            c, s = ca.cos(psi), ca.sin(psi)
            nu_b = ca.vertcat(c * x_row[4] + s * x_row[5], -s * x_row[4] + c * x_row[5], x_row[6])
            add_con(nu_b - speed_max - S_v[k], -inf, 0.0)
            add_con(-nu_b - speed_max - S_v[k], -inf, 0.0)
            # CBF rows on x_{k+1} (30g); u_k is the input held over the step into x_{k+1}
            rows = []
            for n in range(no):
                c_n, r_n = p_C[:, n], p_R[n]
                if self.cbf.method == "cbf":
                    rows.append(cbf_row(x_row, F_c(x_row, U[k], zero_p), c_n, r_n))
                elif self.cbf.method == "dcbf":
                    rows.append(dcbf_row(X[k], x_row, c_n, r_n, self.cbf.gamma))
                else:
                    xi = F_c(x_row, U[k], zero_p) + p_w
                    rows.append(rcbf_row(x_row, xi, c_n, r_n, p_eh[n], p_eg[n], self.cbf.alpha))
            if no:
                add_con(ca.vertcat(*rows) + S_c[k], 0.0, inf)
                J += config.cbf_slack_weight * ca.sum1(S_c[k])
            J += config.speed_slack_weight * ca.sum1(S_v[k])
            if cost == "track":
                J += l_x + ca.sum1(Q_in * U[k] ** 2)
            else:
                du = (U[k] - (p_uprop if k == 0 else 0)) / tau_max
                J += (1.0 if k == 0 else config.filter_regularisation) * ca.sumsqr(du)

        nlp = {"x": ca.vertcat(*w_list), "p": P, "f": J, "g": ca.vertcat(*g_list)}
        self._lbw, self._ubw = np.array(lbw), np.array(ubw)
        self._lbg, self._ubg = np.array(lbg), np.array(ubg)
        opts = self._options(config)
        if config.hessian == "gauss-newton":
            # The cost is quadratic in (x, u) with linear slack terms, so its Hessian is
            # constant; dropping the constraints' curvature gives the Gauss-Newton Hessian.
            xs, lam_f, lam_g = nlp["x"], ca.SX.sym("lam_f"), ca.SX.sym("lam_g", nlp["g"].numel())
            H = ca.triu(ca.hessian(J, xs)[0]) * lam_f
            opts["hess_lag"] = ca.Function(
                "gn_hess",
                [xs, P, lam_f, lam_g],
                [H],
                ["x", "p", "lam_f", "lam_g"],
                ["triu_hess_gamma_x_x"],
            )
        if config.solver == "fatrop":
            opts["equality"] = [bool(lo == hi) for lo, hi in zip(lbg, ubg, strict=True)]
        t_build = time.perf_counter()
        if config.compile:
            extra = [opts["hess_lag"]] if "hess_lag" in opts else None
            self.solver = compiled_nlpsol(
                "safe_mpc",
                config.solver,
                nlp,
                opts,
                config.compiler,
                tuple(config.compile_flags),
                extra_key=extra,
            )
            self.compiled = not codegen.LAST.get("fallback")
        else:
            self.solver = ca.nlpsol("safe_mpc", config.solver, nlp, opts)
            self.compiled = False
        self.build_time = time.perf_counter() - t_build
        """Seconds to create the solver (including any compilation)."""
        self._nw = int(nlp["x"].numel())
        self._ng = int(nlp["g"].numel())
        # index maps to read the solution back
        sizes = []
        for i in range(N + 1):
            sizes.append(("x", i, nx))
            if i < N:
                sizes += [("u", i, nu), ("sc", i, no), ("sv", i, N_SPEED)]
        self._index: dict[tuple[str, int], slice] = {}
        k = 0
        for kind, i, size in sizes:
            self._index[(kind, i)] = slice(k, k + size)
            k += size
        idx = self._index

        def stack(kind: str, n: int) -> np.ndarray:
            return np.array(
                [np.arange(idx[(kind, i)].start, idx[(kind, i)].stop) for i in range(n)], dtype=int
            ).reshape(n, -1)

        self._ix, self._iu = stack("x", N + 1), stack("u", N)
        self._isc, self._isv = stack("sc", N), stack("sv", N)
        shift = np.arange(self._nw)
        for i in range(N + 1):
            shift[self._ix[i]] = self._ix[min(i + 1, N)]
            if i < N:
                shift[self._iu[i]] = self._iu[min(i + 1, N - 1)]
        self._shift = shift
        self._heading_weight = heading_weight
        self.reset()

    @staticmethod
    def _options(config: MPCConfig) -> dict:
        if config.solver == "ipopt":
            opts = {
                "print_time": False,
                "ipopt.print_level": 0,
                "ipopt.sb": "yes",
                "ipopt.max_iter": config.max_iterations,
                "ipopt.tol": config.tolerance,
                "ipopt.acceptable_tol": 1e-4,
                "ipopt.acceptable_iter": 5,
                "ipopt.warm_start_init_point": "yes",
                "ipopt.warm_start_bound_push": 1e-6,
                "ipopt.warm_start_mult_bound_push": 1e-6,
                "ipopt.mu_init": 1e-2,
                "ipopt.mu_strategy": "adaptive",
            }
        elif config.solver == "fatrop":
            opts = {
                "print_time": False,
                "structure_detection": "auto",
                "fatrop.print_level": 0,
                "fatrop.max_iter": config.max_iterations,
                "fatrop.tol": config.tolerance,
            }
        elif config.solver == "sqpmethod":
            opts = {
                "print_time": False,
                "print_header": False,
                "print_iteration": False,
                "print_status": False,
                "qpsol": config.qpsol,
                "max_iter": config.max_iterations,
                "tol_pr": config.tolerance,
                "tol_du": config.tolerance,
                "error_on_fail": False,
            }
            if config.qpsol == "qrqp":
                opts["qpsol_options"] = {
                    "print_iter": False,
                    "print_header": False,
                    "error_on_fail": False,
                }
            elif config.qpsol == "hpipm":
                opts["qpsol_options"] = {"error_on_fail": False, "hpipm.iter_max": 100}
            elif config.qpsol == "osqp":
                opts["qpsol_options"] = {"error_on_fail": False, "osqp.verbose": False}
        else:
            raise ValueError(
                f"unknown solver {config.solver!r}; choose 'ipopt', 'fatrop' or 'sqpmethod'"
            )
        opts.update(config.solver_options)
        return opts

    def reset(self) -> None:
        """Forget the warm start (a new run)."""
        self._w0: np.ndarray | None = None
        self._lam_x0 = np.zeros(self._nw)
        self._lam_g0 = np.zeros(self._ng)
        self.last: MPCSolution | None = None

    def _params(
        self, x0, goal, goal_heading, centers, radii, w_f, e_h, e_grad, u_prop
    ) -> np.ndarray:
        no = max(self.n_obs, 1)
        C = np.zeros((3, no))
        R = np.full(no, 1e-3)
        if self.n_obs:
            C[:, : self.n_obs] = np.asarray(centers, float).reshape(-1, 3).T
            R[: self.n_obs] = np.asarray(radii, float)
        else:
            C[:, 0] = 1e6
        # bring psi_B within pi of the current heading, so the quadratic cost turns the short way
        psi_goal = x0[3] + math.remainder(goal_heading - x0[3], 2 * math.pi)
        eh = np.zeros(no)
        eg = np.zeros(no)
        if self.n_obs:
            eh[: self.n_obs] = e_h
            eg[: self.n_obs] = e_grad
        parts = [
            x0,
            np.r_[np.asarray(goal, float), psi_goal],
            C.T.ravel(),
            R,
            w_f,
            eh,
            eg,
            u_prop,
            [self._heading_weight],
        ]
        return np.concatenate([np.asarray(p, float).ravel() for p in parts])

    def _initial_guess(self, x0: np.ndarray) -> np.ndarray:
        if self._w0 is None:
            w = np.zeros(self._nw)
            w[self._ix] = x0
            return w
        w = self._w0[self._shift]  # the previous solution shifted by one stage
        w[self._ix[0]] = x0
        return w

    def solve(
        self,
        x0: np.ndarray,
        goal: np.ndarray,
        goal_heading: float,
        centers: np.ndarray,
        radii: np.ndarray,
        w_f: np.ndarray | None = None,
        e_h: np.ndarray | None = None,
        e_grad: np.ndarray | None = None,
        u_prop: np.ndarray | None = None,
    ) -> MPCSolution:
        no = self.n_obs
        x0 = np.asarray(x0, float)
        w_f = np.zeros(N_STATES) if w_f is None else w_f
        e_h = np.zeros(no) if e_h is None else e_h
        e_grad = np.zeros(no) if e_grad is None else e_grad
        u_prop = np.zeros(N_INPUTS) if u_prop is None else u_prop
        p = self._params(x0, goal, goal_heading, centers, radii, w_f, e_h, e_grad, u_prop)
        w0 = self._initial_guess(x0)
        if self.cost_kind == "filter" and self._w0 is None:
            w0[self._index[("u", 0)]] = np.clip(
                u_prop, -self.bounds.tau_max_array, self.bounds.tau_max_array
            )
        t0 = time.perf_counter()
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
            success = bool(stats.get("success", False)) or status in (
                "Solve_Succeeded",
                "Solved_To_Acceptable_Level",
            )
            w = np.asarray(sol["x"]).ravel()
            if not np.all(np.isfinite(w)):
                success, w = False, w0
            iterations = int(stats.get("iter_count", -1))
            cost = float(sol["f"])
        except RuntimeError as exc:  # a CasADi evaluation error: reported, never raised
            status, success, w, iterations, cost = f"error: {exc}", False, w0, -1, math.nan
            sol = None
        elapsed = time.perf_counter() - t0
        if success:
            self._w0 = w
            self._lam_x0 = np.asarray(sol["lam_x"]).ravel()
            self._lam_g0 = np.asarray(sol["lam_g"]).ravel()
        X, U = w[self._ix].T, w[self._iu].T
        sc, sv = w[self._isc], w[self._isv]
        tau_max = self.bounds.tau_max_array
        u0 = np.clip(U[:, 0], -tau_max, tau_max)
        solution = MPCSolution(
            u0=u0,
            X=X,
            U=U,
            cbf_slack=sc,
            speed_slack=sv,
            success=success,
            status=status,
            solve_time=elapsed,
            iterations=iterations,
            cost=cost,
        )
        self.last = solution
        return solution
