"""Safety functions of spherical obstacles and the CBF conditions of the paper.

The safety function of obstacle n (centre c_n, radius r_n) is

    h_n(x) = ||p - c_n||^2 - r_n^2,       grad h_n(x) = [2 (p - c_n), 0, 0_4],

with p = x[0:3] the position, written once in :mod:`auv_gym.geometry` (re-exported here as
``safety_function`` and ``safety_gradient``). Its gradient has no velocity part, so
``grad h^T g(x) = 0``: the input never appears in a CBF row directly; it acts through the
model on the predicted states, which is why the rows are imposed at every stage of the
horizon (docs/design.md).

Three variants, the rows of the paper's Fig. 1, each written as ``row >= 0``, and one of ours:

* ``cbf`` (eq. 15/18, kappa(h) = h):
  ``grad h(x_i)^T x_dot_i + h(x_i)``, x_dot_i = f(x_i) + g(x_i) u_i the nominal model.
* ``dcbf`` (eq. 17): ``h(x_{i+1}) - h(x_i) + gamma h(x_i)``, 0 < gamma <= 1.
* ``rcbf`` (eqs. 25, 27, 28 with H = [h, h^3], alpha = [1, 1]):
  ``grad h_a(x_i)^T xi + kappa(h_a(x_i) - e_h) - ||xi|| e_grad_h``,
  ``xi = f(x_i) + w_f + (g(x_i) + w_g) u_i``, ``kappa(s) = alpha_1 s + alpha_2 s^3``.
  Eq. (27) writes ``(H(x) - e_h)^T alpha`` with a vector e_h; we implement the robust form
  of eq. (25), kappa(h_a - e_h), i.e. e_h inside every odd power, which is the worst case
  of -kappa(h_a + w_h) over |w_h| <= e_h that the proof of Theorem 1 takes. For alpha_2 = 0
  the two coincide.

* ``vrcbf`` (viability-aware rcbf): the rcbf rows, unchanged, imposed over a look-ahead of
  ``lookahead`` seconds instead of N dt, at the same number of stages: the first stage
  lasts one control period and the later ones grow geometrically (:meth:`CBFSpec.stage_durations`),
  and the model forecasts the current over them, ``w_f + t w_rate`` with w_rate the trend of
  the MHE's recent estimates (over 4 s a current of period 39 s turns by 0.6 rad: held
  constant, the far stages would see another current).
  The rcbf row is a condition on a state and its rate, not on a step, so it reads the same
  on a long stage. Where the current outruns the thrust, a 0.4 s horizon sees a sphere too
  late to steer around it, and the rows fail with no input left to meet them; seeing the
  drift seconds ahead, the plan moves across the current while it still can (the idea of
  viability and backup-set filters: keep a safe continuation, not only a safe next step).

And one baseline from the literature beside them:

* ``dobcbf`` (a disturbance-observer CBF in discrete time, after Das & Murray 2022 and
  Alan et al. 2023): the DCBF of eq. 17 on the safety function tightened by the observer's
  error bound, ``h_a(x_{i+1}) - e_h - (1 - gamma) (h_a(x_i) - e_h)``, predicted by the
  model with the observer's disturbance estimate w_f (here the MHE's, eq. 29). It has the
  estimate and its bound but neither the gradient bound nor the cubic class-K term of rcbf.

Every function works on NumPy arrays and on CasADi symbols alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from auv_gym.geometry import safety_function, safety_gradient

METHODS = ("cbf", "dcbf", "rcbf", "vrcbf", "dobcbf")

DEFAULT_LOOKAHEAD = 4.0
"""Seconds the ``vrcbf`` plan looks ahead (the paper's 8 x 0.05 s is 0.4 s)."""


@dataclass(frozen=True)
class CBFSpec:
    """Which CBF condition the MPC or filter imposes, and its constants."""

    method: str = "rcbf"
    """``"cbf"``, ``"dcbf"``, ``"rcbf"``, ``"vrcbf"`` or ``"dobcbf"``."""
    gamma: float = 0.1
    """Decay rate of the DCBF (eq. 17) and of ``dobcbf``, 0 < gamma <= 1."""
    alpha: tuple[float, ...] = (1.0, 1.0)
    """Coefficients of kappa(s) = sum_j alpha_j s^(2j-1) for the RCBF (eq. 28)."""
    lookahead: float = DEFAULT_LOOKAHEAD
    """Seconds the ``vrcbf`` plan covers (ignored by the other variants)."""

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"unknown CBF method {self.method!r}; choose one of {METHODS}")
        if not (0.0 < self.gamma <= 1.0):
            raise ValueError(f"gamma must lie in (0, 1] (eq. 17), got {self.gamma}")
        if not self.alpha or any(a < 0 for a in self.alpha) or self.alpha[0] <= 0:
            raise ValueError(f"alpha must be non-negative with alpha_1 > 0, got {self.alpha}")
        if not (np.isfinite(self.lookahead) and self.lookahead > 0):
            raise ValueError(f"lookahead must be positive (seconds), got {self.lookahead}")

    @property
    def robust(self) -> bool:
        """Whether the rows are the robust ones of eq. (25)."""
        return self.method in ("rcbf", "vrcbf")

    @property
    def observer(self) -> bool:
        """Whether the model predicts with the estimated disturbance w_f (eq. 29)."""
        return self.method in ("rcbf", "vrcbf", "dobcbf")

    @property
    def forecast(self) -> bool:
        """Whether the model forecasts the current over the look-ahead (``w_f + t w_rate``,
        the estimate's trend) instead of holding w_f: the look-ahead variant's."""
        return self.method == "vrcbf"

    @property
    def label(self) -> str:
        if self.method in ("dcbf", "dobcbf"):
            return f"{self.method}:{self.gamma:g}"
        if self.method == "vrcbf" and self.lookahead != DEFAULT_LOOKAHEAD:
            return f"vrcbf:{self.lookahead:g}"
        return self.method

    def stage_durations(self, dt: float, horizon: int) -> tuple[float, ...]:
        """Seconds of each of the ``horizon`` stages: ``dt`` each, or for ``vrcbf`` a
        geometric series from ``dt`` (the control period: the applied input is held over
        exactly the first stage) that sums to the look-ahead."""
        if self.method != "vrcbf" or horizon == 1 or self.lookahead <= dt * horizon:
            return (float(dt),) * horizon
        total = self.lookahead / dt  # sum_k r^k over the stages, r > 1: solve by bisection
        lo, hi = 1.0, total
        for _ in range(200):
            r = 0.5 * (lo + hi)
            lo, hi = (r, hi) if (r**horizon - 1.0) / (r - 1.0) < total else (lo, r)
        r = 0.5 * (lo + hi)
        return tuple(float(dt * r**k) for k in range(horizon))

    @classmethod
    def parse(cls, text: str | CBFSpec) -> CBFSpec:
        """``"cbf"``, ``"rcbf"``, ``"dcbf:0.05"`` and ``"dobcbf:0.1"`` (gamma after the
        colon), ``"vrcbf"``, ``"vrcbf:6"`` (the look-ahead in seconds) -> CBFSpec."""
        if isinstance(text, CBFSpec):
            return text
        name, _, arg = str(text).partition(":")
        if name in ("dcbf", "dobcbf", "vrcbf"):
            field = "lookahead" if name == "vrcbf" else "gamma"
            try:
                return cls(name, **({field: float(arg)} if arg else {}))
            except ValueError as exc:
                raise ValueError(f"bad method {text!r}: {exc}") from None
        if arg:
            raise ValueError(f"method {name!r} takes no argument, got {text!r}")
        return cls(name)


def kappa(s: Any, alpha: tuple[float, ...]) -> Any:
    """kappa(s) = sum_j alpha_j s^(2j-1): the odd-power class-K polynomial of eq. (28)."""
    out = 0.0
    for j, a in enumerate(alpha):
        out = out + a * s ** (2 * j + 1)
    return out


def cbf_row(x: Any, x_dot: Any, center: Any, radius: Any) -> Any:
    """Continuous-time condition (15) at a sample, kappa(h) = h: ``>= 0`` is safe."""
    return _dot(safety_gradient(x, center), x_dot) + safety_function(x[0:3], center, radius)


def dcbf_row(x: Any, x_next: Any, center: Any, radius: Any, gamma: float) -> Any:
    """Discrete-time condition (17): ``h(x_{i+1}) - h(x_i) + gamma h(x_i) >= 0``."""
    h0 = safety_function(x[0:3], center, radius)
    return safety_function(x_next[0:3], center, radius) - h0 + gamma * h0


RATE_NORM_EPS = 1e-6
"""Smoothing of ||xi|| in the robust row: sqrt(||xi||^2 + eps^2), differentiable at 0."""


class RobustObstacle(NamedTuple):
    """A sphere of the map h_a with the bounds of Assumption 1 the robust row needs:
    |h - h_a| <= e_h and ||grad h - grad h_a|| <= e_grad (the MHE's estimates, eq. 29d)."""

    center: Any
    radius: Any
    e_h: Any
    e_grad: Any


def rcbf_row(
    x: Any, xi: Any, obstacle: RobustObstacle, alpha: tuple[float, ...] = (1.0, 1.0)
) -> Any:
    """Approximate robust condition (25)/(27): ``>= 0`` is robustly safe.

    ``xi = f(x) + w_f + (g(x) + w_g) u`` is the estimated state derivative; ||xi|| is
    smoothed by :data:`RATE_NORM_EPS` so that the row is differentiable.
    """
    center, radius, e_h, e_grad = obstacle
    h = safety_function(x[0:3], center, radius)
    norm = _sqrt(_dot(xi, xi) + RATE_NORM_EPS**2)
    return _dot(safety_gradient(x, center), xi) + kappa(h - e_h, alpha) - norm * e_grad


def dob_dcbf_row(x: Any, x_next: Any, obstacle: RobustObstacle, gamma: float) -> Any:
    """The disturbance-observer DCBF: eq. (17) on ``h_a - e_h``, ``>= 0`` is safe; x_next is
    predicted with the observer's estimate w_f."""
    center, radius, e_h, _ = obstacle
    h0 = safety_function(x[0:3], center, radius) - e_h
    return safety_function(x_next[0:3], center, radius) - e_h - h0 + gamma * h0


def _dot(a: Any, b: Any) -> Any:
    if isinstance(a, (ca.SX, ca.MX, ca.DM)) or isinstance(b, (ca.SX, ca.MX, ca.DM)):
        return ca.dot(a, b)
    return float(np.dot(np.asarray(a, dtype=float), np.asarray(b, dtype=float)))


def _sqrt(v: Any) -> Any:
    return ca.sqrt(v) if isinstance(v, (ca.SX, ca.MX, ca.DM)) else float(np.sqrt(v))


__all__ = [
    "CBFSpec",
    "METHODS",
    "RATE_NORM_EPS",
    "RobustObstacle",
    "cbf_row",
    "dcbf_row",
    "dob_dcbf_row",
    "kappa",
    "rcbf_row",
    "safety_function",
    "safety_gradient",
]
