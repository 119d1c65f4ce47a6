"""Real-time iteration (RTI) for the safe MPC of eq. (30): one Gauss-Newton SQP step a step.

At each control step the problem of :mod:`safety.ocp` is linearised around the previous
plan shifted by one control period (one stage on a uniform grid), condensed onto the
inputs, and one quadratic program is solved; its full step is taken (the RTI scheme of
Diehl et al., what acados calls SQP-RTI):

    min_dU  1/2 dU^T H dU + f^T dU (+ w^T s)
    s.t.    g(U) + J_g(U) dU (+ s) >= 0,   -tau_max <= U + dU <= tau_max   (s >= 0)

with ``U`` the 4 x N inputs, ``g`` the speed and CBF rows of every stage, ``H = 2 J_r^T
J_r`` and ``f = 2 J_r^T r`` the Gauss-Newton model of the sum-of-squares cost. States are
eliminated by single shooting (x_0 is fixed, so the QP has 4 N = 32 variables): one
CasADi function returns ``H, f, g, J_g`` and the predicted states, generated as C and
compiled once per problem (:mod:`safety.codegen`).

Soft rows, exactly: the QP is first solved with every row hard. When it is infeasible (or
DAQP fails on it otherwise: near the edge of feasibility the active rows can be nearly
dependent, and the active set cycles), it is solved again with the slacks of eq. (30): one
non-negative slack for every CBF row and one for each speed axis (both signs of its bound),
as the ipopt form of :mod:`safety.mpc` has them, under the L1 weights of
:class:`~safety.mpc.MPCConfig`. An exact penalty: a feasible problem gets zero slack and an
infeasible one is still solved, with its violation visible in the slacks. A slack shared by
several rows would let one row that cannot hold relax the others for free.

The QP solver is DAQP (a dual active-set method for dense QPs), warm-started with the
previous active set shifted by one stage. ``benchmarks/bench_safety.py`` measures the step
against ipopt and the alternatives that were tried.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import daqp
import numpy as np

from auv_gym.dynamics import N_INPUTS, N_STATES
from safety.cbf import RATE_NORM_EPS
from safety.codegen import compiled_function
from safety.fastcall import BufferedFunction, RebuildsFunctions
from safety.ocp import N_SPEED_ROWS, REPAIR_TOL, Parameters, ProblemSpec, StageModel

INF = 1e30
"""What DAQP reads as an absent bound."""

TINY = 1e-200
"""Magnitudes below this are set to zero (subnormal numbers are slow to compute with)."""


QP_SOLVED = 1


@dataclass
class QPResult:
    """One QP of an RTI step."""

    dU: np.ndarray
    exitflag: int
    iterations: int
    soft: bool
    """Whether the slack form was solved (the hard QP was infeasible, or DAQP failed on it)."""
    cbf_violation: np.ndarray
    """Per stage, the largest violation of a linearised CBF row after the step (>= 0)."""
    speed_violation: np.ndarray


def condensed_functions(
    spec: ProblemSpec, par: Parameters
) -> tuple[ca.Function, ca.Function, ca.Function | None]:
    """The compiled pieces of an RTI step, functions of the inputs U (4 x N) and the
    parameters p:

    * ``qp: (U, p) -> (H, f, g, J_g^T)``, the condensed Gauss-Newton QP data (the row
      Jacobian transposed, so that its column-major buffer reads as the row-major J_g the
      QP solver takes);
    * ``rollout: (U, p) -> X``, the predicted states (8 x N + 1);
    * for the robust variant ``rates: (U, p) -> (xi, J_xi)``, each stage's xi (8 x N) and
      its Jacobian, for the curvature of the rows' ``-e_grad ||xi||`` terms (see
      :meth:`RTISolver._norm_curvature`); ``None`` otherwise.

    Common subexpressions are merged (``casadi.cse``) before code generation, which cuts
    the QP function to about a third of its run time.
    """
    N = spec.config.horizon
    stage = StageModel(spec, par)
    U = ca.SX.sym("U", N_INPUTS, N)
    x = par["x0"]
    states, residuals, rows, rates = [x], [], [], []
    for k in range(N):
        u = U[:, k]
        x_next = stage.step(x, u, k)
        rows += stage.rows(x, x_next, u, k)  # stage by stage: 6 speed rows, then K CBF rows
        rates.append(stage.rate(x_next, u, float(stage.ends[k])))
        residuals.append(stage.residual(k, x, u))
        x = x_next
        states.append(x)
    residuals.append(stage.terminal(x))
    r, g, u_vec = ca.vertcat(*residuals), ca.vertcat(*rows), ca.vec(U)
    J_r = ca.jacobian(r, u_vec)
    H = 2.0 * ca.mtimes(J_r.T, J_r)
    f = 2.0 * ca.mtimes(J_r.T, r)
    outputs = ca.cse([ca.densify(H), ca.densify(f), g, ca.densify(ca.jacobian(g, u_vec).T)])
    qp = ca.Function("rti_qp", [U, par.vector], outputs, ["U", "p"], ["H", "f", "g", "J_gT"])
    X = ca.cse([ca.horzcat(*states)])
    rollout = ca.Function("rti_rollout", [U, par.vector], X, ["U", "p"], ["X"])
    rates_fn = None
    if spec.method.robust:
        xi = ca.horzcat(*rates)
        outputs = ca.cse([xi, ca.densify(ca.jacobian(ca.vec(xi), u_vec))])
        rates_fn = ca.Function("rti_rates", [U, par.vector], outputs, ["U", "p"], ["xi", "J_xi"])
    return qp, rollout, rates_fn


N_SPEED_AXES = N_SPEED_ROWS // 2
"""The speed rows bound each axis from both sides; one slack serves both (as in ipopt's form)."""


def soft_slack_map(horizon: int, slots: int) -> np.ndarray:
    """E of the slack form's rows ``J_g dU + E s >= -g``: the slacks ``s`` are every stage's
    K CBF slacks (stage by stage), then every stage's 3 speed-axis slacks; each CBF row has
    its own slack, each speed row that of its axis."""
    rows_per_stage = N_SPEED_ROWS + slots
    E = np.zeros((rows_per_stage * horizon, (slots + N_SPEED_AXES) * horizon))
    for k in range(horizon):
        top = k * rows_per_stage
        for i in range(N_SPEED_ROWS):
            E[top + i, horizon * slots + k * N_SPEED_AXES + i % N_SPEED_AXES] = 1.0
        for j in range(slots):
            E[top + N_SPEED_ROWS + j, k * slots + j] = 1.0
    return E


class RTISolver(RebuildsFunctions):
    """Condensed Gauss-Newton RTI with DAQP, built once for a problem.

    ``solve(p)`` returns the planned inputs (4 x N), the predicted states and the QP's
    report; ``reset()`` forgets the linearisation point (a new run). A pickled copy keeps
    the linearisation point and the active set, and rebuilds its functions.
    """

    _functions = ("par", "_qp", "_rollout", "_rates")

    def __init__(self, spec: ProblemSpec) -> None:
        config = spec.config
        self.spec = spec
        horizon, slots = config.horizon, config.obstacle_slots
        self.N, self.K = horizon, slots
        self._shift = spec.shift_index()
        """The previous plan's stage each stage's warm start takes (one stage on)."""
        self._repair = spec.repair_iterations
        self._build()
        self._tau_max = spec.bounds.tau_max_array
        self._rows_per_stage = N_SPEED_ROWS + slots
        n, m = N_INPUTS * horizon, self._rows_per_stage * horizon
        self._n, self._m = n, m
        self.size = {"variables": n, "rows": m}
        """Of the hard QP; the slack form adds (K + 3) N variables."""
        self._lb_u = -np.tile(self._tau_max, horizon)
        self._ub_u = np.tile(self._tau_max, horizon)
        self._E = soft_slack_map(horizon, slots)
        n_s = self._E.shape[1]
        self._n_s = n_s
        self._slack_cost = np.r_[
            np.full(horizon * slots, config.cbf_slack_weight),
            np.full(n_s - horizon * slots, config.speed_slack_weight),
        ]
        self._sense = np.zeros(n + m, dtype=np.int32)
        self._sense_soft = np.zeros(n + n_s + m, dtype=np.int32)
        self._lower, self._upper = np.empty(n + m), np.full(n + m, INF)
        self._lower_soft = np.zeros(n + n_s + m)
        self._upper_soft = np.full(n + n_s + m, INF)
        self._H_soft = np.zeros((n + n_s, n + n_s))
        # a small curvature on the slacks keeps the QP strictly convex for DAQP
        self._H_soft[n:, n:] = 1e-6 * np.max(self._slack_cost) * np.eye(n_s)
        self.reset()

    def _build(self) -> None:
        config = self.spec.config
        self.par = Parameters(self.K, forecast=self.spec.method.forecast)
        functions = condensed_functions(self.spec, self.par)
        t0 = time.perf_counter()
        self.compiled = False
        if config.compile:
            compiled = [
                None if fn is None else compiled_function(fn, config.toolchain) for fn in functions
            ]
            self.compiled = compiled[0] is not functions[0]
            functions = compiled
        self.build_time = time.perf_counter() - t0
        qp, rollout, rates = (None if fn is None else BufferedFunction(fn) for fn in functions)
        self._qp, self._rollout, self._rates = qp, rollout, rates

    def reset(self) -> None:
        """Forget the linearisation point and the active set."""
        self._U: np.ndarray | None = None
        self._lam: np.ndarray | None = None

    def _shift_duals(self, lam: np.ndarray) -> np.ndarray:
        # DAQP orders its multipliers as the input bounds (4 per stage), then the rows (per
        # stage): each stage's block takes that of the stage that covered its time
        out = np.empty_like(lam)
        for block, size in (
            (slice(0, self._n), N_INPUTS),
            (slice(self._n, None), self._rows_per_stage),
        ):
            out[block] = lam[block].reshape(self.N, size)[self._shift].ravel()
        return out

    def _norm_curvature(self, U: np.ndarray, p: np.ndarray) -> np.ndarray | None:
        """The convex part of the robust rows' curvature, sum_k w_k J_k^T (d^2 ||xi_k||) J_k,
        with w_k = sum_n lambda_n e_grad_n over stage k's CBF rows; None when no robust
        row was active in the last QP (most steps).

        The rcbf row subtracts e_grad ||xi||, and a norm is convex: with the row's
        multiplier lambda >= 0 its curvature enters the Lagrangian's Hessian as the
        positive semi-definite ``lambda e_grad d^2 ||xi||`` (a generalised Gauss-Newton
        Hessian). Without it the full-step iteration cycles in the yaw input wherever a
        robust row is active, since the Gauss-Newton Hessian of the cost does not see how
        a yaw moment moves ||xi||.
        """
        N = self.N
        lam_rows = np.abs(self._lam[self._n :]).reshape(N, self._rows_per_stage)[:, N_SPEED_ROWS:]
        w = lam_rows @ self.par.value(p, "e_grad")
        active = np.flatnonzero(w > 0.0)
        if active.size == 0:
            return None
        xi, J_xi = self._rates(U, p)
        J = J_xi.reshape(N_STATES, N, self._n, order="F")[:, active]  # (8, k, n)
        x = xi[:, active]
        norm = np.sqrt(np.einsum("ik,ik->k", x, x) + RATE_NORM_EPS**2)
        Jx = np.einsum("ik,ikj->kj", x, J)
        c = w[active] / norm
        return np.einsum("k,ikj,ikl->jl", c, J, J) - np.einsum("k,kj,kl->jl", c / norm**2, Jx, Jx)

    def _rows_broken(self, U: np.ndarray, p: np.ndarray) -> bool:
        """Whether a CBF row of the nonlinear prediction from inputs U is below -REPAIR_TOL.

        At an active row the linearisation's second-order error leaves a small violation of
        either sign; the tolerance lets that pass, so that only a plan that misjudged where
        its stages end is iterated. The trigger is the prediction alone: a softened QP
        (rows that could not all hold) whose prediction keeps them within the tolerance is
        not iterated."""
        g = self._qp(U, p)[2][:, 0].reshape(self.N, self._rows_per_stage)
        return bool(g[:, N_SPEED_ROWS:].min() < -REPAIR_TOL)

    def qp_data(self, U: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, ...]:
        """Copies of the Gauss-Newton QP at inputs U: H, f, g and J_g (no curvature term)."""
        H, f, g, J_gT = self._qp(U, p)
        return H.copy(), f[:, 0].copy(), g[:, 0].copy(), J_gT.T.copy()

    def _qp_step(self, U: np.ndarray, p: np.ndarray, lam0: np.ndarray | None) -> QPResult:
        """Solve the QP at U (the Hessian with the robust rows' curvature, when active)."""
        n = self._n
        H, f, g, J_gT = self._qp(U, p)
        H = H.T  # symmetric: the row-major view of the column-major buffer
        if self._rates is not None and self._lam is not None:
            curvature = self._norm_curvature(U, p)
            if curvature is not None:
                H = H + curvature
        f, g = f[:, 0], g[:, 0]
        A = J_gT.T  # the row-major J_g, without a copy
        u_vec = U.ravel(order="F")
        lower, upper = self._lower, self._upper
        np.subtract(self._lb_u, u_vec, out=lower[:n])
        np.subtract(self._ub_u, u_vec, out=upper[:n])
        np.negative(g, out=lower[n:])
        dU, _, flag, info = daqp.solve(H, f, A, upper, lower, self._sense, dual_start=lam0)
        soft = False
        iterations = int(info["iterations"])
        lam = info["lam"]
        if flag != QP_SOLVED:  # infeasible, or DAQP cycled on nearly dependent active rows
            soft = True
            n_s = self._n_s
            H_s = self._H_soft
            H_s[:n, :n] = H
            lower_s, upper_s = self._lower_soft, self._upper_soft
            lower_s[:n], upper_s[:n] = lower[:n], upper[:n]
            lower_s[n + n_s :] = lower[n:]
            f_s = np.concatenate([f, self._slack_cost])
            A_s = np.hstack([A, self._E])
            z, _, flag, info = daqp.solve(H_s, f_s, A_s, upper_s, lower_s, self._sense_soft)
            iterations += int(info["iterations"])
            dU = z[:n]
            lam = np.concatenate([info["lam"][:n], info["lam"][n + n_s :]])
        if flag == QP_SOLVED:
            lam[np.abs(lam) < TINY] = 0.0
            self._lam = lam
        else:
            self._lam = None
        violation = np.maximum(-(g + A @ dU), 0.0).reshape(self.N, self._rows_per_stage)
        return QPResult(
            dU=dU,
            exitflag=int(flag),
            iterations=iterations,
            soft=soft,
            cbf_violation=violation[:, N_SPEED_ROWS:],
            speed_violation=violation[:, :N_SPEED_ROWS],
        )

    def solve(
        self, p: np.ndarray, u_guess: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, QPResult, int]:
        """One RTI step: ``rti_iterations`` Gauss-Newton steps, or on a cold start up to
        ``cold_iterations`` until the step is small. On a warm step whose plan breaks a CBF
        row of the nonlinear prediction, up to
        :attr:`~safety.ocp.ProblemSpec.repair_iterations` more, until the rows hold.

        Returns (U, X, last QP, Gauss-Newton iterations). ``u_guess`` (4,) seeds a cold
        start (the filter seeds it with the proposal); otherwise the plan of the last step,
        shifted by one stage, is the linearisation point and its active set the QP's start.
        """
        tau_max = self._tau_max[:, None]
        if self._U is None:
            U = np.zeros((N_INPUTS, self.N), order="F")
            if u_guess is not None:
                U[:, :] = np.clip(u_guess, -self._tau_max, self._tau_max)[:, None]
            lam0, iterations = None, self.spec.config.cold_iterations
        else:
            U = np.asfortranarray(self._U[:, self._shift])
            lam0 = None if self._lam is None else self._shift_duals(self._lam)
            iterations = self.spec.config.rti_iterations
        repair = self._repair if self._U is not None else 0
        it = 0
        while it < iterations:
            it += 1
            qp = self._qp_step(U, p, lam0)
            if qp.exitflag != QP_SOLVED:
                self.reset()
                return U, self._rollout(U, p)[0].copy(), qp, it
            step = qp.dU.reshape(N_INPUTS, self.N, order="F")
            # DAQP leaves subnormal numbers (~1e-319) where a step is zero; fed back into
            # the compiled functions they cost ~10x in floating-point assists
            step[np.abs(step) < TINY] = 0.0
            U = np.clip(U + step, -tau_max, tau_max)
            lam0 = self._lam
            if np.max(np.abs(step) / tau_max) < self.spec.config.tolerance:
                break
            if it == iterations and repair and self._rows_broken(U, p):
                iterations, repair = iterations + 1, repair - 1
        self._U = U
        return U, self._rollout(U, p)[0].copy(), qp, it
