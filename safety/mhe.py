"""Moving horizon estimation of the state and the RCBF parameters (paper eq. 29).

Given the last ``N_MHE + 1`` measurements ``y_i = eta_i`` and the ``N_MHE`` inputs applied
between them, the MHE estimates the current state x_hat_k (the velocities are not measured),
the augmented perturbation w_f and, per obstacle, the bounds e_h and e_grad_h of Assumption 1.

Eq. (29) as printed is degenerate: w_f appears only in the CBF constraint (29c), so the
measurements cannot identify it, and the penalty L_n drives the bounds to zero. Our reading
(docs/design.md, "MHE: reading of eq. (29)"):

* **w_f** (8 values, an additive term on x_dot, constant over the window) enters the
  prediction model (29b): ``x_{i+1} = F_d(x_i, u_i, w_f)``, one RK4 step of
  ``f(x) + g(x) u + w_f``. It is identified from y = eta and lumps the external disturbance
  M(eta)^-1 p of eq. (10c), the model mismatch delta of eq. (8) and the truncation error.
  Its acceleration part (entries 4-7) is the estimate of d(x_1) = M(x_1)^-1 p; its rate part
  (entries 0-3) is kept near zero by a prior, since it is hard to tell from an initial
  velocity error over a short window.
* **w_g** is fixed at zero: with the applied inputs known and w_f free, a w_g constant over
  the window is not separable from w_f under the slowly varying inputs of a rollout.
* **u_i**: the applied inputs are known exactly in simulation, so the input term of (29a)
  is taken with R_E -> infinity (u_i = u_bar_i).
* **e_h^n, e_grad_h^n**: the smallest non-negative bounds (29d) that cover, over the window,
  (i) how h_n and grad h_n vary between samples along the estimated trajectory (at the RK4
  stage states: the truncation error w_h, w_grad_h of eq. 19) and (ii) the mismatch between
  h_n at the measured position and at the estimated one (the imperfect safety function of
  Section IV). With the weight W of L_n taken large, the quadratic penalty picks exactly the
  largest such deviation, so we evaluate that maximum after the fit (a lexicographic
  solution: fit first, then the tightest bounds), which avoids bending the state estimate
  to shrink the bounds. Two additions make the bounds usable in closed loop: they are held
  as the largest value over the last ``bound_memory`` updates (2 s), and e_h has a floor
  ``e_h_floor`` for what no measurement shows, the accuracy of the map h_a itself (Section
  IV's imperfect safety function); without it a vehicle holding station against an obstacle
  sees e_h -> 0 and rests on the surface, where the yaw noise pushes it a millimetre in.
* The CBF constraint (29c) is not imposed on the past trajectory: the bounds are minimised,
  so (29c) could only bind by distorting the estimate of what happened. It is imposed on
  the future, in the MPC (30g).

The window's least-squares problem (29a) with the model as an equality constraint is solved
in single-shooting form (decision: x_{k-N}, w_f) by Gauss-Newton iterations on a
CasADi-generated residual and Jacobian: the problem has 16 unknowns and no inequality, and
one warm-started Gauss-Newton iteration per update (``MHEConfig.max_iterations``) takes
about 0.2 ms, reported by benchmarks/bench_safety.py.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.linalg.lapack import dposv

from auv_gym.dynamics import N_INPUTS, N_STATES, casadi_discrete_model, ssa
from auv_gym.params import VehicleParams
from safety.fastcall import BufferedFunction, RebuildsFunctions


@dataclass(frozen=True)
class MHEConfig:
    """Weights and horizon of the MHE (29a). Weights are inverse variances."""

    horizon: int = 8
    """N_MHE: number of intervals in the window (the paper's 8)."""
    q_measurement: float = 1e4
    """Q_E on y = eta (1/m^2, 1/rad^2): a 1 cm standard deviation."""
    a_position: float = 1e2
    """Arrival weight A on the positions and heading at k - N."""
    a_velocity: float = 1e2
    """Arrival weight A on the velocities at k - N."""
    a_disturbance: float = 1.0
    """Arrival weight A_d on the change of the acceleration part of w_f."""
    a_rate_prior: float = 1e4
    """Weight pulling the rate part of w_f (entries 0-3) to zero."""
    e_h_floor: float = 0.05
    """Smallest e_h (m^2): the part of Assumption 1 that the data cannot show, i.e. the
    accuracy of the obstacle map h_a itself. 0.05 m^2 is about 3 cm on a 0.8 m sphere."""
    e_grad_floor: float = 0.0
    """Smallest e_grad_h (m)."""
    bound_memory: int = 40
    """The bounds are the largest per-window values over this many past updates (2 s), so
    that a lull inside the 8-step window does not shrink them to nothing."""
    compile: bool = False
    """Compile the residual and bound functions to C (cached, see :mod:`safety.codegen`)."""
    max_iterations: int = 1
    """Gauss-Newton iterations per update, at most. One, from the previous window's
    solution shifted by a step, is the real-time form: on the closed loop of
    ``benchmarks/bench_safety.py`` it stays within 4e-5 (x_hat), 1.3e-4 (w_f) and 3e-7 m^2
    (e_h) of the converged fit (2.2 iterations on average), at half the cost."""
    tolerance: float = 1e-10
    """Stop when the step's squared norm falls below this."""


@dataclass
class MHEEstimate:
    """What one MHE update returns."""

    x_hat: np.ndarray
    """Estimated current state x_hat_k (8)."""
    w_f: np.ndarray
    """Estimated augmented perturbation on x_dot (8); entries 4-7 estimate M(eta)^-1 p."""
    e_h: np.ndarray
    """Bound on the safety-function error, per obstacle (h units, m^2)."""
    e_grad: np.ndarray
    """Bound on the gradient error, per obstacle (m)."""
    cost: float
    iterations: int
    solve_time: float
    """Seconds spent in the update."""
    success: bool


class MHE(RebuildsFunctions):
    """The moving horizon estimator of eq. (29), built once for a vehicle.

    The fit does not depend on the obstacles; the bounds (29d) are computed for every
    obstacle of the map it is given, so one estimator serves every map.

    Example::

        mhe = MHE(BLUEROV2_HEAVY, dt=0.05)
        mhe.reset(y0)
        est = mhe.update(y, tau_applied, centers, radii)

    A pickled copy keeps the window, the warm start and the bound memory, and rebuilds its
    functions.
    """

    _functions = ("_residual", "_trajectory")

    def __init__(
        self,
        vehicle: VehicleParams,
        dt: float,
        config: MHEConfig = MHEConfig(),
    ) -> None:
        if config.horizon < 1:
            raise ValueError(f"MHE horizon must be >= 1, got {config.horizon}")
        if config.bound_memory < 1 or config.max_iterations < 1:
            raise ValueError(
                "MHE bound_memory and max_iterations must be >= 1, got "
                f"{config.bound_memory} and {config.max_iterations}"
            )
        self.config = config
        self.dt = dt
        self.vehicle = vehicle
        self._N = config.horizon
        self._build()
        self.reset(np.zeros(4))

    def _build(self) -> None:
        config, N = self.config, self._N
        F = casadi_discrete_model(self.vehicle, self.dt)

        z = ca.SX.sym("z", 2 * N_STATES)
        Y = ca.SX.sym("Y", 4, N + 1)
        U = ca.SX.sym("U", N_INPUTS, N)
        x_tilde = ca.SX.sym("x_tilde", N_STATES)
        w_tilde = ca.SX.sym("w_tilde", N_STATES)
        x, w = z[:N_STATES], z[N_STATES:]
        sq = np.sqrt
        res = []
        a_sqrt = ca.DM([sq(config.a_position)] * 4 + [sq(config.a_velocity)] * 4)
        d_arr = x - x_tilde
        d_arr[3] = ca.atan2(ca.sin(d_arr[3]), ca.cos(d_arr[3]))
        res.append(a_sqrt * d_arr)
        res.append(sq(config.a_rate_prior) * w[0:4])
        res.append(sq(config.a_disturbance) * (w[4:8] - w_tilde[4:8]))
        states, stages = [x], []
        for i in range(N + 1):
            err = Y[:, i] - x[0:4]
            err[3] = ca.atan2(ca.sin(err[3]), ca.cos(err[3]))
            res.append(sq(config.q_measurement) * err)
            if i < N:
                x_next, st = F(x, U[:, i], w)
                stages.append(st)
                x = x_next
                states.append(x)
        r = ca.vertcat(*res)
        J = ca.jacobian(r, z)
        # the Gauss-Newton normal equations: every direction of z carries an arrival or
        # prior weight, so J^T J is positive definite
        self._residual = ca.Function(
            "mhe_normal_equations",
            [z, Y, U, x_tilde, w_tilde],
            ca.cse([ca.sumsqr(r), ca.mtimes(J.T, r), ca.densify(ca.mtimes(J.T, J))]),
        )
        # the window's states and the RK4 stage states of every interval (8 x 3N)
        self._trajectory = ca.Function(
            "mhe_trajectory", [z, U], ca.cse([ca.horzcat(*states), ca.horzcat(*stages)])
        )
        if config.compile:
            from safety.codegen import compiled_function

            self._residual = compiled_function(self._residual)
            self._trajectory = compiled_function(self._trajectory)
        self._residual = BufferedFunction(self._residual)
        self._trajectory = BufferedFunction(self._trajectory)

    def _window_bounds(
        self, X: np.ndarray, S: np.ndarray, centers: np.ndarray, radii: np.ndarray
    ) -> tuple[np.ndarray, float]:
        """(29d) over this window: per obstacle, the largest |h(a) - h(b)| over the pairs
        (RK4 stage position, the interval's start) and (measured, estimated position);
        and the largest change of grad h between stage and start (the same for every
        sphere, since grad h = 2 (p - c)).

        For a sphere, h(a) - h(b) = (a - b).(a + b) - 2 (a - b).c (the radius cancels), so
        every obstacle costs one product with the pairs' differences instead of two
        evaluations of :func:`~auv_gym.geometry.safety_function` per pair (6x less at 100
        obstacles); a test holds it to the definition."""
        N = self._N
        starts = np.repeat(X[0:3, :N].T, 3, axis=0)  # (3N, 3), matching S's columns
        a = np.vstack([S[0:3].T, self._Y[0:3].T])
        b = np.vstack([starts, X[0:3].T])
        d = a - b
        if centers.shape[0]:
            dh = np.einsum("ij,ij->i", d, a + b)[:, None] - 2.0 * (d @ centers.T)
            e_h = np.abs(dh).max(axis=0)
        else:
            e_h = np.zeros(0)
        e_grad = 2.0 * float(np.sqrt(np.square(d[: 3 * N]).sum(axis=1).max()))
        return e_h, e_grad

    def reset(self, y0: np.ndarray, x0: np.ndarray | None = None) -> None:
        """Start a new run at rest at measurement y0 (or at state x0 when given).

        The window is prefilled with y0 and zero inputs: the vehicle is taken to have been
        at rest there, which the env's start satisfies.
        """
        y0 = np.asarray(y0, dtype=float).reshape(4)
        self._Y = np.tile(y0[:, None], (1, self._N + 1))
        self._U = np.zeros((N_INPUTS, self._N))
        x_start = np.concatenate([y0, np.zeros(4)]) if x0 is None else np.asarray(x0, float)
        self._z = np.concatenate([x_start, np.zeros(N_STATES)])
        self._x_tilde = x_start.copy()
        self._w_tilde = np.zeros(N_STATES)
        self._X = np.tile(x_start[:, None], (1, self._N + 1))
        self.last: MHEEstimate | None = None
        self._e_hist = np.zeros((self.config.bound_memory, 0))
        """The per-window bounds of the last ``bound_memory`` updates, per obstacle (a ring
        buffer; rows not yet written are zero, which no maximum of bounds >= 0 notices)."""
        self._g_hist = np.zeros(self.config.bound_memory)
        self._updates = 0

    def update(
        self, y: np.ndarray, u_applied: np.ndarray, centers: np.ndarray, radii: np.ndarray
    ) -> MHEEstimate:
        """Shift the window by the newest measurement y_k and the input applied since y_{k-1}."""
        t0 = time.perf_counter()
        y = np.asarray(y, dtype=float).reshape(4)
        # Keep psi continuous along the window so residuals stay small across +-pi.
        y = y.copy()
        y[3] = self._Y[3, -1] + ssa(y[3] - self._Y[3, -1])
        self._Y = np.column_stack([self._Y[:, 1:], y])
        self._U = np.column_stack([self._U[:, 1:], np.asarray(u_applied, float).reshape(4)])
        # Arrival cost reference and warm start: the previous estimate of x_{k-N}.
        self._x_tilde = self._X[:, 1].copy()
        self._w_tilde = self._z[N_STATES:].copy()
        z = np.concatenate([self._x_tilde, self._w_tilde])
        cost, iterations, ok = np.inf, 0, True
        for iterations in range(1, self.config.max_iterations + 1):  # noqa: B007
            cost_k, g, H = self._residual(z, self._Y, self._U, self._x_tilde, self._w_tilde)
            cost = float(cost_k[0, 0])
            _, step, info = dposv(H, -g[:, 0])  # Cholesky: J^T J is positive definite
            if info != 0:  # not expected (see above); never raise
                step = np.linalg.lstsq(H, -g[:, 0], rcond=None)[0]
            z = z + step
            if float(step @ step) < self.config.tolerance:
                break
        if not np.all(np.isfinite(z)):
            ok = False
            z = np.concatenate([self._x_tilde, self._w_tilde])
        self._z = z
        centers = np.asarray(centers, float).reshape(-1, 3)
        radii = np.asarray(radii, float).reshape(-1)
        X, S = self._trajectory(z, self._U)
        self._X = X.copy()  # the buffers are reused by the next call
        e_h, e_g = self._window_bounds(self._X, S, centers, radii)
        if self._e_hist.shape[1] != radii.shape[0]:  # a new map: its history starts now
            self._e_hist = np.zeros((self.config.bound_memory, radii.shape[0]))
            self._g_hist[:] = 0.0
        row = self._updates % self.config.bound_memory
        self._e_hist[row], self._g_hist[row] = e_h, e_g
        self._updates += 1
        e_h = np.maximum(self._e_hist.max(axis=0), self.config.e_h_floor)
        e_g = np.full(radii.shape[0], max(self._g_hist.max(), self.config.e_grad_floor))
        x_hat = self._X[:, -1].copy()
        est = MHEEstimate(
            x_hat=x_hat,
            w_f=z[N_STATES:].copy(),
            e_h=e_h,
            e_grad=e_g,
            cost=cost,
            iterations=iterations,
            solve_time=time.perf_counter() - t0,
            success=ok,
        )
        self.last = est
        return est
