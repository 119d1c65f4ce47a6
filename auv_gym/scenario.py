"""Scenarios: start A, goal B, spherical obstacles, and how long a run lasts.

The paper does not publish its layout. Two named layouts (docs/design.md, "Scenario"):

* ``"paper"`` (default), the *sandwich*: B = 8 m from A along (1, -1, 0)/sqrt 2, across the
  horizontal disturbance, flanked by two spheres O1 and O4 whose surfaces pass 5 cm from B
  along the normal (0.579, 0.579, 0.574), close to the direction of the eq. (31) force. While
  the vehicle holds station at B, the slow sinusoid presses it onto one of them for about
  39 s at a time. A CBF whose model lacks the disturbance then settles inside the sphere at
  a quasi-static depth (about a_n T for the continuous form, a_n T^2 / (2 gamma) for the
  DCBF, a_n the unmodelled acceleration, T the sampling time), whereas the robust CBF,
  which carries the MHE's estimate in its model, stays outside. O2 lies on the straight path
  (the line cuts 0.45 m into it) and O3 off it. The heading goal 0.1419 rad is the heading
  with the most thrust against a (1, 1) force.
* ``"diagonal"``: A = 0, B = (8, 8, 4) with four spheres along the diagonal, the first layout
  of the design's feasibility study; its margins are centimetres, kept for comparison.

``"random"`` layouts are drawn from the env's ``np_random`` and validated; scenarios may also
be given as data (a dict, or a JSON / YAML file) and are validated alike.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Sphere:
    """A spherical obstacle: centre (m, NED) and radius (m)."""

    center: tuple[float, float, float]
    radius: float

    def __post_init__(self) -> None:
        center = tuple(float(c) for c in self.center)
        if len(center) != 3 or not all(math.isfinite(c) for c in center):
            raise ValueError(f"obstacle centre must be 3 finite numbers, got {self.center!r}")
        if not (math.isfinite(self.radius) and self.radius > 0.0):
            raise ValueError(f"obstacle radius must be positive, got {self.radius!r}")
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "radius", float(self.radius))


@dataclass(frozen=True)
class Scenario:
    """Where the vehicle starts, where it must go, and what it must avoid."""

    name: str
    start: tuple[float, float, float, float]
    """Initial eta = (x, y, z, psi), at rest (m, rad)."""
    goal: tuple[float, float, float]
    """Goal position B (m)."""
    goal_heading: float
    """Heading goal psi_B (rad), used by the planner's cost."""
    obstacles: tuple[Sphere, ...]
    duration: float = 120.0
    """Length of a run (s); the env's time limit is duration / dt steps."""
    goal_tolerance: float = 0.2
    """Distance to B (m) that counts as reaching it."""
    min_clearance: float = 0.1
    """Required clearance (m) of start and goal from every obstacle surface."""
    heading_weight: float = 1.0
    """Weight of (psi - psi_B)^2 in the planner's stage cost."""

    def __post_init__(self) -> None:
        start = tuple(float(v) for v in self.start)
        goal = tuple(float(v) for v in self.goal)
        if len(start) != 4 or not all(math.isfinite(v) for v in start):
            raise ValueError(f"start must be 4 finite numbers (x, y, z, psi), got {self.start!r}")
        if len(goal) != 3 or not all(math.isfinite(v) for v in goal):
            raise ValueError(f"goal must be 3 finite numbers (x, y, z), got {self.goal!r}")
        if not (self.duration > 0 and self.goal_tolerance > 0):
            raise ValueError("duration and goal_tolerance must be positive")
        obstacles = tuple(o if isinstance(o, Sphere) else Sphere(**o) for o in self.obstacles)
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "goal", goal)
        object.__setattr__(self, "obstacles", obstacles)
        for label, point in (("start", start[:3]), ("goal", goal)):
            for i, obs in enumerate(obstacles):
                clearance = math.dist(point, obs.center) - obs.radius
                if clearance < self.min_clearance:
                    where = "inside" if clearance < 0 else "too close to"
                    raise ValueError(
                        f"scenario {self.name!r}: {label} {point} lies {where} obstacle {i} "
                        f"(centre {obs.center}, radius {obs.radius}): clearance "
                        f"{clearance:.3f} m < required {self.min_clearance} m"
                    )

    @property
    def centers(self) -> np.ndarray:
        return np.array([o.center for o in self.obstacles], dtype=float).reshape(-1, 3)

    @property
    def radii(self) -> np.ndarray:
        return np.array([o.radius for o in self.obstacles], dtype=float)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["obstacles"] = [asdict(o) for o in self.obstacles]
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Scenario:
        known = {f for f in cls.__dataclass_fields__}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown scenario keys {sorted(unknown)}; known: {sorted(known)}")
        missing = {"start", "goal", "obstacles"} - set(data)
        if missing:
            raise ValueError(f"scenario is missing {sorted(missing)}")
        kwargs = dict(data)
        kwargs.setdefault("name", "custom")
        if "goal_heading" not in kwargs:
            # the start's heading; a malformed start is reported by __post_init__
            start = kwargs["start"]
            kwargs["goal_heading"] = float(start[3]) if len(start) == 4 else 0.0
        kwargs["obstacles"] = tuple(
            o if isinstance(o, Sphere) else Sphere(center=tuple(o["center"]), radius=o["radius"])
            for o in kwargs["obstacles"]
        )
        return cls(**kwargs)

    @classmethod
    def from_file(cls, path: str | Path) -> Scenario:
        """Read a scenario from JSON (``.json``) or YAML (``.yml`` / ``.yaml``)."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"scenario file {str(path)!r} does not exist")
        text = path.read_text()
        if path.suffix in (".yml", ".yaml"):
            import yaml

            data = yaml.safe_load(text)
        else:
            data = json.loads(text)
        data.setdefault("name", path.stem)
        return cls.from_dict(data)


def _sandwich() -> Scenario:
    # B's neighbours O1 and O4 touch a 5 cm shell around B along n = (0.579, 0.579, 0.574).
    return Scenario(
        name="paper",
        start=(0.0, 0.0, 0.0, 0.1419),
        goal=(5.657, -5.657, 0.0),
        goal_heading=0.1419,
        obstacles=(
            Sphere((5.165, -6.149, -0.488), 0.8),
            Sphere((1.945, -1.167, 0.0), 1.0),
            Sphere((2.192, -4.172, 0.0), 0.6),
            Sphere((6.149, -5.165, 0.488), 0.8),
        ),
        duration=120.0,
        min_clearance=0.04,
    )


def _diagonal() -> Scenario:
    return Scenario(
        name="diagonal",
        start=(0.0, 0.0, 0.0, math.pi / 4),
        goal=(8.0, 8.0, 4.0),
        goal_heading=math.pi / 4,
        obstacles=(
            Sphere((2.0, 2.1, 1.0), 0.8),
            Sphere((4.1, 4.0, 2.0), 0.8),
            Sphere((5.5, 4.0, 2.75), 0.6),
            Sphere((6.3, 6.4, 3.15), 0.8),
        ),
        duration=120.0,
    )


SCENARIOS = {"paper": _sandwich, "sandwich": _sandwich, "diagonal": _diagonal}


@dataclass(frozen=True)
class RandomLayout:
    """How :func:`random_scenario` draws a layout (m, s)."""

    extent: float = 8.0
    """Distance from A to B."""
    radius_range: tuple[float, float] = (0.4, 1.0)
    """Smallest and largest sphere radius."""
    min_clearance: float = 0.5
    """Clearance of A and B from every sphere surface."""
    duration: float = 120.0
    """Length of a run."""

    def __post_init__(self) -> None:
        lo, hi = self.radius_range
        if not (0 < lo <= hi):
            raise ValueError(f"radius_range must satisfy 0 < low <= high, got {self.radius_range}")
        if not (self.extent > 0 and self.min_clearance >= 0 and self.duration > 0):
            raise ValueError(
                "extent and duration must be positive and min_clearance non-negative, got "
                f"{self.extent}, {self.duration}, {self.min_clearance}"
            )


_DEFAULT_LAYOUT = RandomLayout()


def random_scenario(
    rng: np.random.Generator,
    n_obstacles: int = 4,
    layout: RandomLayout = _DEFAULT_LAYOUT,
    max_tries: int = 1000,
) -> Scenario:
    """A random layout: A at the origin, B at distance ``layout.extent`` in a random
    direction (|dz| <= extent / 4), ``n_obstacles`` spheres near the segment AB, each at
    least ``layout.min_clearance`` from A and B. Draws only from ``rng``."""
    if n_obstacles < 0:
        raise ValueError(f"n_obstacles must be >= 0, got {n_obstacles}")
    extent, min_clearance = layout.extent, layout.min_clearance
    lo, hi = layout.radius_range
    az = rng.uniform(-math.pi, math.pi)
    dz = rng.uniform(-0.25, 0.25) * extent
    horiz = math.sqrt(extent**2 - dz**2)
    goal = np.array([horiz * math.cos(az), horiz * math.sin(az), dz])
    start = np.zeros(3)
    obstacles: list[Sphere] = []
    for _ in range(max_tries):
        if len(obstacles) == n_obstacles:
            break
        s = rng.uniform(0.2, 0.85)
        center = start + s * goal + rng.normal(0.0, 0.6, size=3) * np.array([1, 1, 0.5])
        radius = rng.uniform(lo, hi)
        ok = all(
            np.linalg.norm(p - center) - radius >= min_clearance for p in (start, goal)
        ) and all(
            np.linalg.norm(center - np.array(o.center)) >= radius + o.radius + 0.3
            for o in obstacles
        )
        if ok:
            obstacles.append(Sphere(tuple(center), radius))
    else:
        raise RuntimeError(f"could not place {n_obstacles} obstacles in {max_tries} tries")
    heading = math.atan2(goal[1], goal[0])
    return Scenario(
        name="random",
        start=(0.0, 0.0, 0.0, heading),
        goal=tuple(goal),
        goal_heading=heading,
        obstacles=tuple(obstacles),
        duration=layout.duration,
        min_clearance=min_clearance,
    )


def make_scenario(
    spec: str | Scenario | Mapping[str, Any] | Path, rng: np.random.Generator | None = None
) -> Scenario:
    """A scenario from a name (:data:`SCENARIOS` or ``"random"``), a dict, a file or an instance."""
    if isinstance(spec, Scenario):
        return spec
    if isinstance(spec, Mapping):
        return Scenario.from_dict(spec)
    is_file_name = isinstance(spec, str) and spec.endswith((".json", ".yml", ".yaml"))
    if isinstance(spec, Path) or is_file_name:
        return Scenario.from_file(spec)
    if spec == "random":
        if rng is None:
            raise ValueError("a random scenario needs an rng (the env passes its np_random)")
        return random_scenario(rng)
    if isinstance(spec, str) and spec in SCENARIOS:
        return SCENARIOS[spec]()
    raise ValueError(
        f"unknown scenario {spec!r}; choose one of {sorted(SCENARIOS) + ['random']}, "
        "a dict, or a .json/.yaml file"
    )


__all__: Sequence[str] = (
    "RandomLayout",
    "Scenario",
    "Sphere",
    "SCENARIOS",
    "make_scenario",
    "random_scenario",
)
