"""Obstacle slots: the K obstacles the MPC holds, and a bound that says the rest cannot matter.

The MPC of eq. (30) is built for a fixed number K of obstacle slots, so that one problem
serves every map. Each step the K nearest obstacles by clearance fill the slots (unused
slots are inactive). Leaving an obstacle out is safe when the vehicle cannot reach it
within the horizon T = N dt, whatever input it applies. The bound:

The kinetic energy E = 1/2 nu^T M nu changes as dE/dt = nu^T (tau + J^T p - g) - nu^T D nu,
because the Coriolis term does no work (nu^T C(nu) nu = 0 for the C of eq. 3) and damping
only dissipates (D(nu) >= 0). With s = sqrt(2 E), Cauchy-Schwarz in the M-norm gives

    ds/dt <= b,    b = ||M^-1/2 (|tau_max| + |g|)|| + ||M^1/2 J^T d_hat|| * margin,

where d_hat = w_f[4:8] is the MHE's estimate of M(eta)^-1 p (so J^T p = M J^T d_hat), taken
with a safety margin for its error (the rotation J^T is bounded by giving surge and sway
the larger of their inertias). Since ||[u, v, w]|| <= s / sqrt(m_min) with m_min the
smallest translational inertia, the vehicle moves at most

    reach = (s_0 T + b T^2 / 2) / sqrt(m_min)

in T. An obstacle left out of the slots is unreachable when its clearance to the surface
the filter keeps (radius sqrt(r^2 + e_h), :func:`robust_radius`, the robust margin of
eq. 25) exceeds ``reach``; otherwise the step reports a slot overflow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from auv_gym.dynamics import body_velocity
from auv_gym.params import InputBounds, VehicleParams
from safety.mhe import MHEEstimate

DISTURBANCE_MARGIN = 2.0
"""Factor on the estimated disturbance in the reach bound (its estimate may lag)."""

PARKED_OFFSET = 1e2
"""An empty slot's centre sits this far (m) from the vehicle: its row is inactive anyway,
and its values stay moderate."""


@dataclass(frozen=True)
class SlotSelection:
    """Which obstacles of the map fill the slots this step."""

    index: np.ndarray
    """(n_used,) map indices, nearest first."""
    centers: np.ndarray
    """(K, 3) slot centres (parked far away for empty slots)."""
    radii: np.ndarray
    """(K,)."""
    active: np.ndarray
    """(K,) 1.0 for a filled slot."""
    e_h: np.ndarray
    """(K,) the robust bound of each slot's obstacle."""
    e_grad: np.ndarray
    """(K,)."""
    reach: float
    """m: the farthest the vehicle can move within the horizon."""
    nearest_left_out: float
    """m: clearance of the nearest obstacle not in a slot (inf if none)."""
    nearest: float = np.inf
    """m: the estimated position's clearance to the nearest obstacle's robust surface
    (radius :func:`robust_radius`), the first slot's; inf without obstacles."""

    @property
    def overflow(self) -> bool:
        """An obstacle outside the slots could be reached within the horizon."""
        return self.nearest_left_out <= self.reach


class ReachBound:
    """``reach(x_hat, w_f)``: the distance bound above, constants unpacked once."""

    def __init__(self, vehicle: VehicleParams, bounds: InputBounds, horizon_time: float) -> None:
        m = np.asarray(vehicle.inertia_diag, float)
        g = np.array([0.0, 0.0, abs(vehicle.W - vehicle.B), 0.0])
        self._m = m
        self._m_xy = float(max(m[0], m[1]))
        self._b_input = float(np.linalg.norm((bounds.tau_max_array + g) / np.sqrt(m)))
        self._sqrt_m_min = float(np.sqrt(m[:3].min()))
        self._T = float(horizon_time)

    def __call__(self, x_hat: np.ndarray, w_f: np.ndarray) -> float:
        nu = body_velocity(x_hat)
        s0 = float(np.sqrt(nu @ (self._m * nu)))
        # ||M^1/2 J^T d|| without the rotation: surge and sway take the larger inertia
        d = w_f[4:8]
        d_energy = self._m_xy * (d[0] ** 2 + d[1] ** 2) + self._m[2] * d[2] ** 2
        d_energy += self._m[3] * d[3] ** 2
        b = self._b_input + DISTURBANCE_MARGIN * float(np.sqrt(d_energy))
        T = self._T
        return (s0 * T + 0.5 * b * T * T) / self._sqrt_m_min


def robust_radius(radii: np.ndarray, e_h: np.ndarray) -> np.ndarray:
    """The radius sqrt(r^2 + e_h) of the shell ||p - c||^2 = r^2 + e_h that the robust CBF's
    margin keeps the vehicle out of (eq. 25), per obstacle; a negative e_h counts as 0."""
    return np.sqrt(radii**2 + np.maximum(e_h, 0.0))


def select_slots(
    centers: np.ndarray,
    radii: np.ndarray,
    estimate: MHEEstimate,
    slots: int,
    reach: float,
) -> SlotSelection:
    """The ``slots`` obstacles of the map nearest to the estimated position, by clearance
    to their robust surface, with the estimate's bounds."""
    position, e_h, e_grad = estimate.x_hat[0:3], estimate.e_h, estimate.e_grad
    n = radii.shape[0]
    clearance = np.linalg.norm(centers - position, axis=1) - robust_radius(radii, e_h)
    if n > slots:
        index = np.argpartition(clearance, slots)[:slots]
        left_out = np.ones(n, bool)
        left_out[index] = False
        nearest_left_out = float(clearance[left_out].min())
    else:
        index = np.arange(n)
        nearest_left_out = np.inf
    index = index[np.argsort(clearance[index])]
    k = index.shape[0]
    C = np.empty((slots, 3))
    C[:k] = centers[index]
    C[k:] = position + np.array([PARKED_OFFSET, 0.0, 0.0])
    R = np.ones(slots)
    R[:k] = radii[index]
    active = np.zeros(slots)
    active[:k] = 1.0
    eh = np.zeros(slots)
    eh[:k] = e_h[index]
    eg = np.zeros(slots)
    eg[:k] = e_grad[index]
    return SlotSelection(
        index=index,
        centers=C,
        radii=R,
        active=active,
        e_h=eh,
        e_grad=eg,
        reach=float(reach),
        nearest_left_out=nearest_left_out,
        nearest=float(clearance[index[0]]) if k else np.inf,
    )
