"""The safe MPC problem of eq. (30), written once in CasADi symbols for every solver.

The problem over a horizon of N steps of dt, for K obstacle slots (see :mod:`safety.slots`):

    min   sum_k ||r_k(x_k, u_k)||^2 + ||r_N(x_N)||^2 + w_c^T sigma_c + w_v^T sigma_v   (30a)
    s.t.  x_{k+1} = F_d(x_k, u_k, w)      one RK4 step; w = w_f for rcbf, else 0     (30b)
          x_0 = x_hat                     the MHE's estimate                         (30c)
          |u_k| <= tau_max                hard input bounds                          (30d)
          speed_max -+ nu_b(x_{k+1}) + sigma_v >= 0     soft speed bounds           (30e-f)
          CBF_n(x_k, x_{k+1}, u_k) + sigma_c >= 0       soft CBF rows, per slot     (30g)

This module holds the pieces every solver shares, so that each equation has one source:

* :class:`Parameters`: the layout of the parameter vector (state estimate, goal, the K
  slots with their centres, radii, activity flags and robust bounds, w_f, the proposal,
  the heading weight), with :meth:`Parameters.pack` to fill it from NumPy values.
* :func:`stage_rows`: the speed rows and the K CBF rows that concern x_{k+1}. A row at
  stage 0 (x_0 = x_hat) cannot be influenced, so the rows start at x_1; the DCBF rows link
  x_k and x_{k+1}; in the continuous-form rows the input is u_k, held over the step into
  x_{k+1} (it enters only through the predicted state, since grad h^T g = 0). An inactive
  slot's row is the constant 1: always satisfied, zero derivative.
* :func:`stage_residual` and :func:`terminal_residual`: the cost as a sum of squares, so that
  the exact and the Gauss-Newton Hessian of the cost coincide. ``"track"`` (the planner):
  ``l = w_p ||p - p_B||^2 + w_psi (psi - psi_B)^2 + q_v ||eta_dot||^2 + u^T R u`` and
  ``V_f = terminal_scale * l_x(x_N)``. ``"filter"``: ``||(u_0 - u_prop) / tau_max||^2 +
  epsilon sum_{k>=1} ||u_k / tau_max||^2``, the closest input to the proposal that keeps a
  safe continuation.

Which model predicts: the robust variant (``rcbf``) carries the MHE's w_f in F_d, so the
estimated disturbance reaches the predicted states; the nominal ``cbf`` and ``dcbf`` predict
with the nominal model, as in the paper's comparison (docs/design.md, "Safety layer").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from auv_gym.dynamics import N_INPUTS, N_STATES
from safety.cbf import CBFSpec, cbf_row, dcbf_row, rcbf_row

N_SPEED_ROWS = 6
"""+-u, +-v, +-w of the body velocity at each stage (30e-f)."""

COSTS = ("track", "filter")


@dataclass(frozen=True)
class CostWeights:
    """Weights of the stage and terminal costs (30a)."""

    position: float = 1.0
    velocity: float = 0.5
    inputs: tuple[float, float, float, float] = (1e-5, 1e-5, 1e-5, 1e-2)
    terminal_scale: float = 10.0
    filter_regularisation: float = 1e-3


class Parameters:
    """The parameter vector of the problem: symbols to build with, ``pack`` to fill.

    Entries, in order: ``x0`` (8), ``goal`` (p_B and psi_B, 4), ``centers`` (3 K, slot by
    slot), ``radii`` (K), ``active`` (K, 1 or 0), ``w_f`` (8), ``e_h`` (K), ``e_grad`` (K),
    ``u_prop`` (4), ``heading_weight`` (1).
    """

    def __init__(self, slots: int) -> None:
        self.slots = K = slots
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

    def pack(
        self,
        *,
        x0: np.ndarray,
        goal: np.ndarray,
        goal_heading: float,
        centers: np.ndarray,
        radii: np.ndarray,
        active: np.ndarray,
        w_f: np.ndarray,
        e_h: np.ndarray,
        e_grad: np.ndarray,
        u_prop: np.ndarray,
        heading_weight: float,
    ) -> np.ndarray:
        """The numeric vector. ``centers`` is (K, 3); psi_B is brought within pi of x0's
        heading so that the quadratic heading cost turns the short way."""
        psi_goal = x0[3] + math.remainder(goal_heading - x0[3], 2 * math.pi)
        out = np.empty(self.size)
        values = {
            "x0": x0,
            "goal": np.r_[goal, psi_goal],
            "centers": np.asarray(centers, float).reshape(self.slots, 3),
            "radii": radii,
            "active": active,
            "w_f": w_f,
            "e_h": e_h,
            "e_grad": e_grad,
            "u_prop": u_prop,
            "heading_weight": heading_weight,
        }
        for name, value in values.items():
            out[self._slices[name]] = np.ravel(value)
        return out


def body_speed(x: ca.SX) -> ca.SX:
    """[u, v, w]: the body-frame translational velocity of a state."""
    psi = x[3]
    c, s = ca.cos(psi), ca.sin(psi)
    return ca.vertcat(c * x[4] + s * x[5], -s * x[4] + c * x[5], x[6])


def estimated_rate(F_c: ca.Function, par: Parameters, x: ca.SX, u: ca.SX) -> ca.SX:
    """xi = f(x) + g(x) u + w_f: the estimated state derivative of the robust row (eq. 25)."""
    return F_c(x, u, ca.SX.zeros(N_INPUTS)) + par["w_f"]


def stage_rows(
    spec: CBFSpec,
    F_c: ca.Function,
    par: Parameters,
    x: ca.SX,
    x_next: ca.SX,
    u: ca.SX,
    speed_max: float,
) -> tuple[ca.SX, ca.SX]:
    """The rows ``>= 0`` on x_{k+1}: the 6 speed rows and the K CBF rows (30e-g)."""
    nu = body_speed(x_next)
    speed = ca.vertcat(speed_max - nu, speed_max + nu)
    C, R, active = par["centers"], par["radii"], par["active"]
    e_h, e_grad = par["e_h"], par["e_grad"]
    zero_p = ca.SX.zeros(N_INPUTS)
    rows = []
    for n in range(par.slots):
        if spec.method == "cbf":
            row = cbf_row(x_next, F_c(x_next, u, zero_p), C[:, n], R[n])
        elif spec.method == "dcbf":
            row = dcbf_row(x, x_next, C[:, n], R[n], spec.gamma)
        else:
            xi = estimated_rate(F_c, par, x_next, u)
            row = rcbf_row(x_next, xi, C[:, n], R[n], e_h[n], e_grad[n], spec.alpha)
        rows.append(active[n] * row + (1 - active[n]))
    return speed, ca.vertcat(*rows)


def _state_residual(par: Parameters, x: ca.SX, weights: CostWeights) -> ca.SX:
    goal = par["goal"]
    return ca.vertcat(
        math.sqrt(weights.position) * (x[0:3] - goal[0:3]),
        ca.sqrt(par["heading_weight"]) * (x[3] - goal[3]),
        math.sqrt(weights.velocity) * x[4:8],
    )


def stage_residual(
    cost: str,
    k: int,
    par: Parameters,
    x: ca.SX,
    u: ca.SX,
    weights: CostWeights,
    tau_max: np.ndarray,
) -> ca.SX:
    """r_k with l(x_k, u_k) = ||r_k||^2."""
    if cost == "track":
        return ca.vertcat(_state_residual(par, x, weights), np.sqrt(np.asarray(weights.inputs)) * u)
    if k == 0:
        return (u - par["u_prop"]) / tau_max
    return math.sqrt(weights.filter_regularisation) * u / tau_max


def terminal_residual(cost: str, par: Parameters, x: ca.SX, weights: CostWeights) -> ca.SX:
    """r_N with V_f(x_N) = ||r_N||^2 (none for the filter)."""
    if cost == "track":
        return math.sqrt(weights.terminal_scale) * _state_residual(par, x, weights)
    return ca.SX(0, 1)
