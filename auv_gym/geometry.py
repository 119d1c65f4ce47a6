"""The safety function of a spherical obstacle, written once (paper Section III, eq. 11).

The safety function of obstacle n (centre c_n, radius r_n) is

    h_n(x) = ||p - c_n||^2 - r_n^2,       grad h_n(x) = [2 (p - c_n), 0, 0_4],

with p = x[0:3] the position: positive outside the sphere, so the safe set is h_n >= 0
(eq. 11). Its gradient has no velocity part, so ``grad h^T g(x) = 0`` for the input matrix
g of eq. (10b): the input never appears in a CBF row directly (docs/design.md, "CBF rows").

:func:`safety_function` and :func:`safety_gradient` take NumPy arrays or CasADi symbols and
are the reference: the CBF rows of :mod:`safety.cbf` are built on them. The env evaluates
every obstacle at every step on plain floats with :func:`sphere_safety`, the one fast copy,
which a test holds to :func:`safety_function`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np

_SYMBOLIC = (ca.SX, ca.MX, ca.DM)


def safety_function(p: Any, center: Any, radius: Any) -> Any:
    """h = ||p - c||^2 - r^2 for a sphere (positive outside).

    On NumPy values it broadcasts over leading axes (the last axis holds x, y, z): points
    of shape (m, 1, 3) against centres (n, 3) and radii (n,) give h of shape (m, n). A
    single point and sphere give a float.
    """
    d = p - center
    if isinstance(d, _SYMBOLIC):
        return ca.dot(d, d) - radius**2
    d = np.asarray(d, dtype=float)
    h = np.einsum("...i,...i->...", d, d) - np.asarray(radius, dtype=float) ** 2
    return float(h) if h.ndim == 0 else h


def safety_gradient(x: Any, center: Any) -> Any:
    """grad h with respect to the full state x = [eta, eta_dot] (8 entries)."""
    if isinstance(x, _SYMBOLIC):
        return ca.vertcat(2.0 * (x[0:3] - center), ca.DM.zeros(5))
    x = np.asarray(x, dtype=float)
    grad = np.zeros(8)
    grad[0:3] = 2.0 * (x[0:3] - np.asarray(center, dtype=float))
    return grad


def sphere_safety(
    position: Sequence[float],
    centers: Sequence[Sequence[float]],
    radii: Sequence[float],
) -> tuple[list[float], list[float]]:
    """``(h, clearance)`` of every sphere at one position, on plain floats.

    ``h[n]`` is :func:`safety_function` of sphere n and ``clearance[n] = ||p - c_n|| - r_n``
    (m, negative inside). The env's per-step copy: a NumPy call per obstacle would cost more
    than the arithmetic.
    """
    px, py, pz = position[0], position[1], position[2]
    sqrt = math.sqrt
    h, clearance = [], []
    for (cx, cy, cz), r in zip(centers, radii, strict=True):
        d2 = (px - cx) ** 2 + (py - cy) ** 2 + (pz - cz) ** 2
        h.append(d2 - r * r)
        clearance.append(sqrt(d2) - r)
    return h, clearance


__all__ = ["safety_function", "safety_gradient", "sphere_safety"]
