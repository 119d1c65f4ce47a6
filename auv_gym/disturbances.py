"""External disturbances: the earth-frame generalised force p of eq. (7).

The paper's perturbation (eq. 31) is ``p = [20 sin(0.08 t), 20 sin(0.08 t), 10 sin(0.08 t),
N(0, 0.1^2)]``: a slow sinusoidal current force on x, y, z and a white-noise yaw moment.
t is the time since reset. The noise term is drawn from the env's ``np_random`` once per
control step and held over it (a zero-order hold, like the input).

A disturbance is a small object with two methods, seeded from the env:

* ``begin_step(t, rng)``: draw whatever is random for the control step starting at t;
* ``force(t)``: p at time t within that step (the plant evaluates it at its RK4 stages).

They compose with ``+`` and scale with ``*`` (``--disturbance-scale``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np


class Disturbance:
    """Base class: zero force. Subclasses override :meth:`force` and :meth:`begin_step`."""

    def reset(self, rng: np.random.Generator) -> None:
        """Start a new episode (t = 0)."""

    def begin_step(self, t: float, rng: np.random.Generator) -> None:
        """Draw the random part held over the control step that starts at t."""

    def force(self, t: float) -> tuple[float, float, float, float]:
        return (0.0, 0.0, 0.0, 0.0)

    def __call__(self, t: float) -> tuple[float, float, float, float]:
        return self.force(t)

    def __add__(self, other: Disturbance) -> Disturbance:
        return SumDisturbance((self, other))

    def __mul__(self, scale: float) -> Disturbance:
        return ScaledDisturbance(self, float(scale))

    __rmul__ = __mul__


@dataclass
class NoDisturbance(Disturbance):
    """p = 0: the sanity-check setting of the safety layer."""


@dataclass
class SinusoidalDisturbance(Disturbance):
    """``p_i = a_i sin(omega t + phase)`` on x, y, z, plus a held Gaussian yaw moment (eq. 31).

    The defaults are the paper's values. ``direction`` rotates the horizontal part of the
    force about the z axis by that angle (rad), to study currents from other headings.
    """

    amplitude: tuple[float, float, float] = (20.0, 20.0, 10.0)
    """Force amplitudes on x, y, z (N, earth frame)."""
    omega: float = 0.08
    """Angular frequency (rad/s)."""
    phase: float = 0.0
    """Phase at t = 0 (rad)."""
    direction: float = 0.0
    """Rotation of the horizontal force about z (rad)."""
    yaw_noise_std: float = 0.1
    """Standard deviation of the yaw moment p_4 (N m), drawn once per control step."""
    _noise: float = field(default=0.0, init=False, repr=False)

    def __post_init__(self) -> None:
        if len(self.amplitude) != 3:
            raise ValueError(f"amplitude must have 3 entries (x, y, z), got {self.amplitude!r}")
        if self.yaw_noise_std < 0:
            raise ValueError(f"yaw_noise_std must be >= 0, got {self.yaw_noise_std}")
        c, s = math.cos(self.direction), math.sin(self.direction)
        ax, ay, az = (float(a) for a in self.amplitude)
        self._a = (c * ax - s * ay, s * ax + c * ay, az)

    def reset(self, rng: np.random.Generator) -> None:
        self._noise = 0.0

    def begin_step(self, t: float, rng: np.random.Generator) -> None:
        self._noise = float(rng.normal(0.0, self.yaw_noise_std)) if self.yaw_noise_std else 0.0

    def force(self, t: float) -> tuple[float, float, float, float]:
        s = math.sin(self.omega * t + self.phase)
        a = self._a
        return (a[0] * s, a[1] * s, a[2] * s, self._noise)


@dataclass
class ConstantCurrent(Disturbance):
    """A constant earth-frame force (N, N, N, N m): a steady current's drag, lumped."""

    value: tuple[float, float, float, float] = (5.0, 5.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if len(self.value) != 4:
            raise ValueError(f"value must have 4 entries (x, y, z, yaw), got {self.value!r}")
        self._v = tuple(float(v) for v in self.value)

    def force(self, t: float) -> tuple[float, float, float, float]:
        return self._v  # type: ignore[return-value]


@dataclass
class SumDisturbance(Disturbance):
    """The sum of several disturbances."""

    parts: Sequence[Disturbance] = ()

    def reset(self, rng: np.random.Generator) -> None:
        for part in self.parts:
            part.reset(rng)

    def begin_step(self, t: float, rng: np.random.Generator) -> None:
        for part in self.parts:
            part.begin_step(t, rng)

    def force(self, t: float) -> tuple[float, float, float, float]:
        total = [0.0, 0.0, 0.0, 0.0]
        for part in self.parts:
            for i, v in enumerate(part.force(t)):
                total[i] += v
        return tuple(total)  # type: ignore[return-value]


@dataclass
class ScaledDisturbance(Disturbance):
    """``scale * base``: the same random draws, the force multiplied."""

    base: Disturbance = field(default_factory=NoDisturbance)
    scale: float = 1.0

    def reset(self, rng: np.random.Generator) -> None:
        self.base.reset(rng)

    def begin_step(self, t: float, rng: np.random.Generator) -> None:
        self.base.begin_step(t, rng)

    def force(self, t: float) -> tuple[float, float, float, float]:
        s = self.scale
        f = self.base.force(t)
        return (s * f[0], s * f[1], s * f[2], s * f[3])


@dataclass
class TimeShiftedDisturbance(Disturbance):
    """``base`` as it would be ``offset`` seconds later: ``force(t) = base.force(t + offset)``.

    A training curriculum uses it to start episodes at another phase of a periodic current
    (the env's t still counts from reset).
    """

    base: Disturbance = field(default_factory=NoDisturbance)
    offset: float = 0.0

    def __post_init__(self) -> None:
        if not math.isfinite(self.offset):
            raise ValueError(f"offset must be a finite number of seconds, got {self.offset!r}")

    def reset(self, rng: np.random.Generator) -> None:
        self.base.reset(rng)

    def begin_step(self, t: float, rng: np.random.Generator) -> None:
        self.base.begin_step(t + self.offset, rng)

    def force(self, t: float) -> tuple[float, float, float, float]:
        return self.base.force(t + self.offset)


DISTURBANCES = {
    "paper": SinusoidalDisturbance,
    "none": NoDisturbance,
    "constant": ConstantCurrent,
}


def make_disturbance(spec: str | Disturbance | None, scale: float = 1.0) -> Disturbance:
    """A disturbance from a preset name (:data:`DISTURBANCES`) or an instance, times scale."""
    if spec is None:
        spec = "none"
    if isinstance(spec, Disturbance):
        dist = spec
    elif isinstance(spec, str) and spec in DISTURBANCES:
        dist = DISTURBANCES[spec]()
    else:
        raise ValueError(
            f"unknown disturbance {spec!r}; choose one of {sorted(DISTURBANCES)} "
            "or pass a Disturbance instance"
        )
    if not math.isfinite(scale):
        raise ValueError(f"disturbance scale must be finite, got {scale}")
    return dist if scale == 1.0 else ScaledDisturbance(dist, scale)
