"""Vehicle parameters and input bounds of the 4-DOF AUV (paper Section II, eq. 32).

All quantities in SI units, Fossen's notation (SNAME 1950): ``X_udot`` is the added-mass
derivative of the surge force with respect to ``u_dot``, ``X_u`` the linear and ``X_uu`` the
quadratic (``X_{|u|u}``) damping derivative, and so on.

Two presets are provided:

* :data:`BLUEROV2_HEAVY` (default): the documented BlueROV2 Heavy of von Benzon et al.,
  "An Open-Source Benchmark Simulator: Control of a BlueROV2 Underwater Robot",
  J. Mar. Sci. Eng. 10(12):1898, 2022. The paper's model parameters come from its
  reference [13], which our copy does not carry; docs/design.md explains why this fully
  actuated vehicle replaces it.
* :data:`NPS_AUV_RESCALED`: the NPS AUV II coefficients rescaled to a small vehicle, as in
  the public example of the paper's research group, but with dissipative (negative) damping
  derivatives and B = 534 N. Under the paper's disturbance this vehicle is pushed far off its
  path by every controller; it is offered for comparison, not as the paper's setting.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

GRAVITY = 9.81  # m/s^2
RHO_WATER = 1000.0  # kg/m^3


@dataclass(frozen=True)
class VehicleParams:
    """Rigid-body, added-mass and damping parameters of the 4-DOF model (eqs. 1-4)."""

    name: str
    m: float
    """Total mass (kg)."""
    Iz: float
    """Moment of inertia about the z axis (kg m^2)."""
    X_udot: float
    Y_vdot: float
    Z_wdot: float
    N_rdot: float
    """Added-mass derivatives (kg, kg m^2 for N_rdot); negative by convention."""
    X_u: float
    Y_v: float
    Z_w: float
    N_r: float
    """Linear damping derivatives (N s/m, N m s/rad); <= 0 for a dissipative vehicle."""
    X_uu: float
    Y_vv: float
    Z_ww: float
    N_rr: float
    """Quadratic damping derivatives X_{|u|u}, ... (N s^2/m^2, N m s^2/rad^2); <= 0."""
    W: float
    """Weight G = m g (N)."""
    B: float
    """Buoyancy (N)."""

    @property
    def inertia_diag(self) -> np.ndarray:
        """Diagonal of M = M_RB + M_A: [m - X_udot, m - Y_vdot, m - Z_wdot, Iz - N_rdot]."""
        return np.array(
            [
                self.m - self.X_udot,
                self.m - self.Y_vdot,
                self.m - self.Z_wdot,
                self.Iz - self.N_rdot,
            ]
        )

    @property
    def linear_damping(self) -> np.ndarray:
        return np.array([self.X_u, self.Y_v, self.Z_w, self.N_r])

    @property
    def quadratic_damping(self) -> np.ndarray:
        return np.array([self.X_uu, self.Y_vv, self.Z_ww, self.N_rr])

    def scaled(
        self, *, inertia: float = 1.0, damping: float = 1.0, buoyancy: float = 1.0
    ) -> VehicleParams:
        """The same vehicle with scaled parameters: the model mismatch of eq. (8).

        ``inertia`` scales m, Iz and the added masses, i.e. M and C (Delta M, Delta C of
        eq. 8); ``damping`` all damping derivatives (Delta D); ``buoyancy`` the buoyancy B
        (Delta g). The weight W is left alone: the BlueROV2 is trimmed within 1 N of neutral,
        and a W scaled with the mass by 1.2 would make it 27 N heavy, more than the 20 N heave
        thrust; the restoring term has its own knob.
        """
        for label, value in (("inertia", inertia), ("damping", damping), ("buoyancy", buoyancy)):
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"scale {label!r} must be a positive finite number, got {value!r}")
        f = dataclasses.asdict(self)
        for key in ("m", "Iz", "X_udot", "Y_vdot", "Z_wdot", "N_rdot"):
            f[key] *= inertia
        for key in ("X_u", "Y_v", "Z_w", "N_r", "X_uu", "Y_vv", "Z_ww", "N_rr"):
            f[key] *= damping
        f["B"] *= buoyancy
        f["name"] = f"{self.name}*(inertia={inertia:g}, damping={damping:g}, buoyancy={buoyancy:g})"
        return VehicleParams(**f)


@dataclass(frozen=True)
class InputBounds:
    """Symmetric bounds on tau = [X, Y, Z, N] (eq. 32) and on body speeds |u|, |v|, |w|.

    The paper bounds tau1, tau2, tau4; it gives no bound on the heave force tau3, and
    docs/design.md fixes |tau3| <= 20 N. The speed bounds are soft constraints of the planner
    and the filter (eq. 30e-f), not of the plant.
    """

    tau_max: tuple[float, float, float, float] = (20.0, 15.0, 20.0, 1.0)
    """Largest |tau_i| (N, N, N, N m)."""
    speed_max: float = 0.2
    """Largest |u|, |v|, |w| (m/s)."""

    @property
    def tau_max_array(self) -> np.ndarray:
        return np.asarray(self.tau_max, dtype=np.float64)


BLUEROV2_HEAVY = VehicleParams(
    name="bluerov2_heavy",
    m=13.5,
    Iz=0.37,
    X_udot=-6.3567,
    Y_vdot=-7.1206,
    Z_wdot=-18.6863,
    N_rdot=-0.2215,
    X_u=-13.7,
    Y_v=0.0,
    Z_w=-33.0,
    N_r=0.0,
    X_uu=-141.0,
    Y_vv=-217.0,
    Z_ww=-190.0,
    N_rr=-1.5,
    W=13.5 * GRAVITY,
    B=RHO_WATER * GRAVITY * 0.0134,
)

# NPS AUV II (Healey & Lienard 1993) as rescaled in the research group's public CasADi
# example of this model (m = 54.54 kg, G = 535 N), with two corrections that docs/design.md
# records: every damping derivative made dissipative (the example has X_u, N_r and all
# quadratic terms positive, i.e. anti-damping), and B = 534 N (the example's 53.4 N would
# sink the vehicle at 49 m/s^2 against the 0.2 m/s speed bound).
NPS_AUV_RESCALED = VehicleParams(
    name="nps_auv_rescaled",
    m=54.54,
    Iz=13.587,
    X_udot=-7.6e-3,
    Y_vdot=-5.5e-2,
    Z_wdot=-2.4e-1,
    N_rdot=-3.4e-3,
    X_u=-2e-3,
    Y_v=-1e-1,
    Z_w=-3e-1,
    N_r=-3e-2,
    X_uu=-2.3e-2,
    Y_vv=-5.3e-2,
    Z_ww=-1.7e-1,
    N_rr=-2.9e-3,
    W=535.0,
    B=534.0,
)

VEHICLES: dict[str, VehicleParams] = {
    BLUEROV2_HEAVY.name: BLUEROV2_HEAVY,
    NPS_AUV_RESCALED.name: NPS_AUV_RESCALED,
}


def get_vehicle(vehicle: str | VehicleParams) -> VehicleParams:
    """Resolve a preset name (see :data:`VEHICLES`) or pass a :class:`VehicleParams` through."""
    if isinstance(vehicle, VehicleParams):
        return vehicle
    try:
        return VEHICLES[vehicle]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown vehicle preset {vehicle!r}; choose one of {sorted(VEHICLES)}"
        ) from None
