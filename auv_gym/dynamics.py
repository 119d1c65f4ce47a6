"""The 4-DOF AUV model of the paper (Section II, eqs. 1-10), written once.

State ``x = [eta, eta_dot]`` with ``eta = [x, y, z, psi]`` earth-fixed (NED, z down) and
``eta_dot = J(psi) nu``, ``nu = [u, v, w, r]`` the body velocities. Input ``tau`` is the
body-frame generalised force; the perturbation ``p`` is an earth-frame generalised force on
eq. (7), so that ``eta_ddot += M(eta)^-1 p`` (eq. 10c).

Three evaluations of the same equations are offered, and tests hold them together:

* :func:`casadi_dynamics`: the body-frame form (1) in CasADi symbols, used by the MPC, the
  MHE and the safety filter (through :func:`casadi_discrete_model`, one RK4 step, eq. 29b/30b).
* :func:`casadi_control_affine`: the earth-frame control-affine form (9)-(10) built from
  eqs. (5)-(6); it gives ``f(x)`` and ``g(x)`` for the CBF conditions (15), (22), (27), and
  the map ``M(eta)^-1`` of the perturbation (eq. 10c, :func:`disturbance_acceleration`;
  its inverse, force from acceleration, is :func:`disturbance_force`).
* :func:`plant_step`: the plant, RK4 over the body form on plain-Python floats (a CasADi
  call costs tens of microseconds); a test holds it to :func:`rk4_step` over
  :func:`casadi_dynamics`.

The rotation J(psi) of eq. (2) is :func:`rotation_J` (matrices), :func:`earth_to_body` and
:func:`body_to_earth` (J^T and J on a vector's horizontal part); RK4 is :func:`rk4_step`.
They take floats, NumPy arrays or CasADi symbols, so the symbolic model and the numeric
helpers share them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca
import numpy as np

from auv_gym.params import VehicleParams

N_STATES = 8
N_INPUTS = 4

Vector4 = tuple[float, float, float, float]


def ssa(angle: float | np.ndarray) -> float | np.ndarray:
    """Smallest signed angle: wrap to [-pi, pi) (Fossen's ``ssa``)."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def _cos_sin(psi: Any) -> tuple[Any, Any]:
    if type(psi) is float:  # the env's per-step path first
        return math.cos(psi), math.sin(psi)
    if isinstance(psi, (ca.SX, ca.MX, ca.DM)):
        return ca.cos(psi), ca.sin(psi)
    if isinstance(psi, (np.ndarray, np.generic)):
        return np.cos(psi), np.sin(psi)
    return math.cos(psi), math.sin(psi)


def rotation_J(psi: Any) -> Any:
    """J(psi) of eq. (2): body velocities nu to earth-frame rates eta_dot.

    A 4 x 4 NumPy array for a float, a CasADi matrix for a symbol.
    """
    c, s = _cos_sin(psi)
    if isinstance(psi, (ca.SX, ca.MX, ca.DM)):
        J = type(psi).zeros(4, 4)
        J[0, 0], J[0, 1], J[1, 0], J[1, 1] = c, -s, s, c
        J[2, 2] = 1
        J[3, 3] = 1
        return J
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)


def earth_to_body(psi: Any, x: Any, y: Any) -> tuple[Any, Any]:
    """The horizontal part of J(psi)^T v (eq. 2): an earth-frame vector's (x, y) components
    in the body frame. J is orthogonal, so this is also J^-1. Floats, arrays or symbols."""
    c, s = _cos_sin(psi)
    return c * x + s * y, -s * x + c * y


def body_to_earth(psi: Any, x: Any, y: Any) -> tuple[Any, Any]:
    """The horizontal part of J(psi) v (eq. 2): a body-frame vector's (x, y) components in
    the earth frame; the inverse of :func:`earth_to_body`. Floats, arrays or symbols."""
    c, s = _cos_sin(psi)
    return c * x - s * y, s * x + c * y


def body_velocity(x: Any) -> Any:
    """nu = J(psi)^-1 eta_dot for a state (or a batch of states, last axis of size 8)."""
    if isinstance(x, (ca.SX, ca.MX, ca.DM)):
        u, v = earth_to_body(x[3], x[4], x[5])
        return ca.vertcat(u, v, x[6], x[7])
    x = np.asarray(x, dtype=float)
    u, v = earth_to_body(x[..., 3], x[..., 4], x[..., 5])
    return np.stack([u, v, x[..., 6], x[..., 7]], axis=-1)


# --------------------------------------------------------------------------------------------
# CasADi: the one symbolic model
# --------------------------------------------------------------------------------------------


def _casadi_C(nu: ca.SX, params: VehicleParams) -> ca.SX:
    """Coriolis-centripetal matrix of eq. (3)."""
    m11, m22 = params.inertia_diag[:2]
    u, v = nu[0], nu[1]
    C = ca.SX.zeros(4, 4)
    C[0, 3] = -m22 * v
    C[1, 3] = m11 * u
    C[3, 0] = m22 * v
    C[3, 1] = -m11 * u
    return C


def _casadi_D(nu: ca.SX, params: VehicleParams) -> ca.SX:
    """Damping matrix D(nu) = diag(-X_u - X_|u|u |u|, ...) (Section II)."""
    lin, quad = params.linear_damping, params.quadratic_damping
    return ca.diag(ca.vertcat(*[-lin[i] - quad[i] * ca.fabs(nu[i]) for i in range(4)]))


def _casadi_g(params: VehicleParams) -> ca.DM:
    """Restoring forces of eq. (4): g = [0, 0, -(G - B), 0]."""
    return ca.DM([0.0, 0.0, -(params.W - params.B), 0.0])


def casadi_dynamics(params: VehicleParams) -> ca.Function:
    """``xdot = F(x, tau, p)`` from the body-frame equations (1a)-(1b).

    ``M nu_dot = tau + J^T p - C(nu) nu - D(nu) nu - g`` and
    ``eta_ddot = J nu_dot + J_dot nu``, with the earth-frame perturbation p mapped to the body
    frame by J^T (the inverse of eq. 6e).
    """
    x = ca.SX.sym("x", N_STATES)
    tau = ca.SX.sym("tau", N_INPUTS)
    p = ca.SX.sym("p", N_INPUTS)
    psi, eta_dot = x[3], x[4:8]
    J = rotation_J(psi)
    nu = J.T @ eta_dot  # J is orthogonal: J^-1 = J^T
    M_inv = ca.diag(1.0 / ca.DM(params.inertia_diag))
    rhs = tau + J.T @ p - _casadi_C(nu, params) @ nu - _casadi_D(nu, params) @ nu
    nu_dot = M_inv @ (rhs - _casadi_g(params))
    J_dot = ca.jacobian(J, psi).reshape((4, 4)) * nu[3]
    eta_ddot = J @ nu_dot + J_dot @ nu
    return ca.Function(
        "auv_xdot", [x, tau, p], [ca.vertcat(eta_dot, eta_ddot)], ["x", "tau", "p"], ["xdot"]
    )


def casadi_control_affine(params: VehicleParams) -> ca.Function:
    """``(f, g, d_map) = FG(x)``: the control-affine form (9)-(10) built from eqs. (5)-(6).

    ``M(eta) = J^-T M J^-1`` (6a), ``C(eta_dot, eta) = J^-T [C(nu) - M J^-1 J_dot] J^-1`` (6b),
    ``D(eta_dot, eta) = J^-T D(nu) J^-1`` (6c); ``f = [x2, M(eta)^-1 (-C x2 - D x2 - g)]``,
    ``g = [0, M(eta)^-1 J^-T]`` (10a-b). ``x_dot = f + g tau + d_map p`` with
    ``d_map = [0, M(eta)^-1]``, the perturbation's map of eq. (10c).
    """
    x = ca.SX.sym("x", N_STATES)
    psi, x2 = x[3], x[4:8]
    J = rotation_J(psi)
    J_inv = J.T
    nu = J_inv @ x2
    M = ca.diag(ca.DM(params.inertia_diag))
    J_dot = ca.jacobian(J, psi).reshape((4, 4)) * nu[3]
    C_eta = J_inv.T @ (_casadi_C(nu, params) - M @ J_inv @ J_dot) @ J_inv
    D_eta = J_inv.T @ _casadi_D(nu, params) @ J_inv
    # M(eta) of (6a) is needed only through its inverse, J M^-1 J^T (J is orthogonal)
    M_eta_inv = J @ ca.diag(1.0 / ca.DM(params.inertia_diag)) @ J.T
    f_bar = M_eta_inv @ (-C_eta @ x2 - D_eta @ x2 - J_inv.T @ _casadi_g(params))
    g_bar = M_eta_inv @ J_inv.T
    f = ca.vertcat(x2, f_bar)
    g = ca.vertcat(ca.SX.zeros(4, 4), g_bar)
    d_map = ca.vertcat(ca.SX.zeros(4, 4), M_eta_inv)  # d(x1) = M(x1)^-1 p, eq. (10c)
    return ca.Function("auv_control_affine", [x], [f, g, d_map], ["x"], ["f", "g", "d_map"])


def disturbance_acceleration(
    states: np.ndarray, p: np.ndarray, params: VehicleParams
) -> np.ndarray:
    """d(x_1) = M(x_1)^-1 p of eq. (10c): a perturbation force as an earth-frame acceleration.

    ``states`` (T, 8) and ``p`` (T, 4) pair row by row; returns (T, 4). Evaluated through
    the ``d_map`` of :func:`casadi_control_affine`, the one implementation of (10c).
    """
    states = np.asarray(states, dtype=float).reshape(-1, N_STATES)
    p = np.asarray(p, dtype=float).reshape(-1, N_INPUTS)
    if states.shape[0] != p.shape[0]:
        raise ValueError(f"{states.shape[0]} states but {p.shape[0]} perturbations")
    if states.shape[0] == 0:
        return np.zeros((0, N_INPUTS))
    d_map = casadi_control_affine(params).map(states.shape[0])(states.T)[2]
    blocks = np.asarray(d_map)[N_INPUTS:].reshape(N_INPUTS, -1, N_INPUTS)  # 4 x T x 4
    return np.einsum("itj,tj->ti", blocks, p)


def disturbance_force(x: np.ndarray, d: np.ndarray, params: VehicleParams) -> np.ndarray:
    """p = M(x_1) d, the inverse of eq. (10c) (:func:`disturbance_acceleration`): the
    earth-frame force whose acceleration is ``d``, e.g. the current an estimate of
    M(eta)^-1 p stands for.

    ``x``: one state (8,) or eta (4,), of which only the heading is read; ``d`` (4,).
    M(eta) = J M J^T of (6a) (J is orthogonal); returns (4,) in N, N, N, N m.
    """
    J = rotation_J(float(x[3]))
    return J @ (params.inertia_diag * (J.T @ np.asarray(d, dtype=float)))


def rk4_step(fun: Callable[[Any, Any], Any], t: Any, x: Any, dt: Any) -> tuple[Any, tuple]:
    """One classical Runge-Kutta step of ``x_dot = fun(t, x)`` (CasADi or NumPy values).

    Returns ``x(t + dt)`` and the three intermediate stage states at which ``fun`` was
    evaluated after x (at t + dt/2, t + dt/2 and t + dt).
    """
    k1 = fun(t, x)
    x2 = x + 0.5 * dt * k1
    k2 = fun(t + 0.5 * dt, x2)
    x3 = x + 0.5 * dt * k2
    k3 = fun(t + 0.5 * dt, x3)
    x4 = x + dt * k3
    k4 = fun(t + dt, x4)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4), (x2, x3, x4)


def casadi_discrete_model(params: VehicleParams, dt: float) -> ca.Function:
    """``x_next = F_d(x, tau, w)``: one RK4 step over dt of ``x_dot = F(x, tau, 0) + w``.

    This is the discrete model f_d + g_d u of eqs. (29b) and (30b). ``w`` (8 values) is an
    additive term on x_dot held over the step: the MHE's estimate w_f (zero for a nominal
    model). Also returns the three RK4 stage states after x, where the MHE measures how h
    varies between samples (the truncation error of eq. 19).
    """
    F = casadi_dynamics(params)
    x = ca.SX.sym("x", N_STATES)
    tau = ca.SX.sym("tau", N_INPUTS)
    w = ca.SX.sym("w", N_STATES)
    zero_p = ca.SX.zeros(N_INPUTS)
    x_next, stages = rk4_step(lambda _t, xx: F(xx, tau, zero_p) + w, 0.0, x, dt)
    return ca.Function(
        "auv_rk4",
        [x, tau, w],
        [x_next, ca.horzcat(*stages)],
        ["x", "tau", "w"],
        ["x_next", "stages"],
    )


# --------------------------------------------------------------------------------------------
# Plain Python: the plant
# --------------------------------------------------------------------------------------------


class PlantConstants:
    """Constants of the scalar plant, unpacked once: the body-frame equations' coefficients
    for a vehicle, the control period ``dt`` (s) and the RK4 sub-steps per period."""

    __slots__ = ("inv_m", "m11", "m22", "lin", "quad", "g3", "dt", "n_substeps")

    def __init__(self, params: VehicleParams, dt: float, n_substeps: int = 1) -> None:
        if not (isinstance(n_substeps, int) and n_substeps >= 1):
            raise ValueError(f"n_substeps must be a positive integer, got {n_substeps!r}")
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        md = params.inertia_diag
        self.inv_m = tuple(float(1.0 / v) for v in md)
        self.m11, self.m22 = float(md[0]), float(md[1])
        self.lin = tuple(float(v) for v in params.linear_damping)
        self.quad = tuple(float(v) for v in params.quadratic_damping)
        self.g3 = float(-(params.W - params.B))
        self.dt = float(dt)
        self.n_substeps = n_substeps


def plant_step(
    x: Sequence[float],
    tau: Sequence[float],
    force: Callable[[float], Sequence[float]],
    t: float,
    k: PlantConstants,
) -> list[float]:
    """Integrate the plant from time t over one control period ``k.dt`` with
    ``k.n_substeps`` RK4 sub-steps of the body-frame equations (1), as :func:`casadi_dynamics`.

    ``force(t)`` gives the earth-frame perturbation p at time t (eq. 31); it is evaluated
    at every sub-step's RK4 stage times, so the plant sees the disturbance vary inside a
    control period, which the one-step discrete models of the MPC and MHE do not.

    This is the model's one fast copy: the body equations are written out on floats inside
    the loop over the RK4 stages, because a Python call per stage costs as much as the
    arithmetic (and a CasADi call tens of microseconds). ``tests/test_dynamics.py`` holds
    it to :func:`rk4_step` over :func:`casadi_dynamics` on random states, inputs and
    time-varying forces. The dynamics do not depend on the position, so a stage needs only
    the heading ``psi`` and the velocities ``eta_dot = (vx, vy, vz, r)``; from those, ``u, v``
    are the body velocities J^T eta_dot, ``f1..f4`` the right-hand side
    ``tau + J^T p - C(nu) nu - D(nu) nu - g``, and ``ax..ar`` the accelerations
    ``J nu_dot + J_dot nu``, with ``J_dot nu = r [-s u - c v, c u - s v, 0, 0]``.
    """
    h = k.dt / k.n_substeps
    h2, h6 = 0.5 * h, h / 6.0
    advance = (h2, h2, h)  # stage i + 1 starts at x + advance[i] * (stage i's derivative)
    x0, x1, x2, x3, x4, x5, x6, x7 = x
    tau0, tau1, tau2, tau3 = tau
    cos, sin = math.cos, math.sin
    l0, l1, l2, l3 = k.lin
    q0, q1, q2, q3 = k.quad
    im0, im1, im2, im3 = k.inv_m
    m11, m22, g3 = k.m11, k.m22, k.g3
    dm = m22 - m11
    for j in range(k.n_substeps):
        t0 = t + j * h
        p_mid = force(t0 + h2)
        # the stage state: heading psi and velocities (vx, vy, vz, r) = eta_dot
        psi, vx, vy, vz, r = x3, x4, x5, x6, x7
        stages = []
        for i, (px, py, pz, pn) in enumerate((force(t0), p_mid, p_mid, force(t0 + h))):
            c, s = cos(psi), sin(psi)
            u = c * vx + s * vy
            v = -s * vx + c * vy
            f1 = tau0 + c * px + s * py + m22 * v * r + (l0 + q0 * abs(u)) * u
            f2 = tau1 - s * px + c * py - m11 * u * r + (l1 + q1 * abs(v)) * v
            f3 = tau2 + pz + (l2 + q2 * abs(vz)) * vz - g3
            f4 = tau3 + pn - dm * u * v + (l3 + q3 * abs(r)) * r
            ud, vd = f1 * im0, f2 * im1
            ax = c * ud - s * vd + r * (-s * u - c * v)
            ay = s * ud + c * vd + r * (c * u - s * v)
            az = f3 * im2
            ar = f4 * im3
            stages.append((vx, vy, vz, r, ax, ay, az, ar))
            if i < 3:
                a = advance[i]
                psi, vx, vy, vz, r = x3 + a * r, x4 + a * ax, x5 + a * ay, x6 + a * az, x7 + a * ar
        (a0, a1, a2, a3, a4, a5, a6, a7), b, c_, e = stages
        x0 += h6 * (a0 + 2.0 * (b[0] + c_[0]) + e[0])
        x1 += h6 * (a1 + 2.0 * (b[1] + c_[1]) + e[1])
        x2 += h6 * (a2 + 2.0 * (b[2] + c_[2]) + e[2])
        x3 += h6 * (a3 + 2.0 * (b[3] + c_[3]) + e[3])
        x4 += h6 * (a4 + 2.0 * (b[4] + c_[4]) + e[4])
        x5 += h6 * (a5 + 2.0 * (b[5] + c_[5]) + e[5])
        x6 += h6 * (a6 + 2.0 * (b[6] + c_[6]) + e[6])
        x7 += h6 * (a7 + 2.0 * (b[7] + c_[7]) + e[7])
    return [x0, x1, x2, x3, x4, x5, x6, x7]


def kinetic_energy(x: np.ndarray, params: VehicleParams) -> float:
    """0.5 nu^T M nu, the kinetic energy including added mass."""
    nu = body_velocity(x)
    return float(0.5 * nu @ (params.inertia_diag * nu))
