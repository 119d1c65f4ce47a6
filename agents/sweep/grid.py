"""The grid of a sweep: its factors and settings, validated, expanded into cells.

A sweep is the product of each factor's values, optionally crossed with a list of ``cells``
(each a mapping of factor values), given by flags or a YAML file. The factors:

* ``scenario``: ``paper``, ``diagonal``, ``random:K`` (the layout drawn from seed K;
  ``random:A-B`` for several) or a .json/.yaml file; default ``paper``.
* ``method``: a CBF variant (``cbf``, ``dcbf:GAMMA``, ``rcbf``, ``vrcbf``, ``dobcbf:GAMMA``:
  the MPC planner with that CBF, as in ``paper``), or an agent of ``compare``: ``mpc``,
  ``scripted+filter``, ``ppo+filter``, ...
  with the CBF of ``filter_method`` or the one named after a colon
  (``scripted+filter:cbf``), or ``oracle`` (:mod:`agents.oracle`, no CBF: the privileged
  reference whose collisions were unavoidable); default ``rcbf``.
* ``amplitude_scale``: the current's force amplitudes (20, 20, 10) N times this; 1; >= 0.
* ``period`` (s) or ``omega`` (rad/s), one of the two: the current's; omega 0.08; > 0.
* ``yaw_noise_std``: std of the yaw moment (N m); 0.1; >= 0.
* ``inertia``, ``damping``, ``buoyancy``: plant parameter scales against the model; 1; > 0.
* ``map_radius_error``: the map's radii are (1 + this) times the true ones; 0; > -1.
* ``map_center_error``: std (m) of the error of the map's centres; 0; >= 0.
* ``seed``: the ``env.reset`` seed (yaw noise, map centre error); 0; >= 0.

The current's defaults are those of :class:`auv_gym.disturbances.SinusoidalDisturbance`
(the paper's eq. 31), the plant scales those of :data:`agents.episode.MISMATCH_KEYS`. The
settings, one value each: ``duration`` (s, default the scenario's), ``hold_at_goal``
(default true: the runs go on at B, as in ``paper``), ``filter_method`` (rcbf), ``model`` (a
trained PPO model for ``ppo+filter``), ``solver`` (one of :data:`safety.ocp.SOLVERS`),
``compile`` (true). The whole grid is validated before anything runs; an error names the
key.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import itertools
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.episode import AGENTS, CBF_VARIANTS, MISMATCH_KEYS, Conditions, Episode
from auv_gym.disturbances import SinusoidalDisturbance

_PAPER_CURRENT = SinusoidalDisturbance()
PAPER_OMEGA = _PAPER_CURRENT.omega
"""The paper's current frequency (rad/s), the ``omega`` of a cell that gives none."""
PAPER_YAW_NOISE = _PAPER_CURRENT.yaw_noise_std
"""The paper's yaw noise std (N m)."""


class SweepError(ValueError):
    """A sweep file or flag the grid cannot be built from; the message names the key."""


def _number(key: str, value: Any, kind: type = float) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise SweepError(f"{key}: {value!r} is not a number")
    try:
        number = kind(value) if not isinstance(value, str) else kind(value.strip())
    except ValueError:
        what = "an integer" if kind is int else "a number"
        raise SweepError(f"{key}: {value!r} is not {what}") from None
    if kind is float and not math.isfinite(number):
        raise SweepError(f"{key}: {value!r} is not finite")
    if kind is int and isinstance(value, float) and value != number:
        raise SweepError(f"{key}: {value!r} is not an integer")
    return number


def _in_range(low: float | None, high: float | None = None, *, open_low: bool = False):
    def check(key: str, value: Any, kind: type = float) -> float | int:
        number = _number(key, value, kind)
        below = low is not None and (number <= low if open_low else number < low)
        if below or (high is not None and number > high):
            bound = f"> {low:g}" if open_low else f">= {low:g}"
            if high is not None:
                bound += f" and <= {high:g}"
            raise SweepError(f"{key}: {value!r} is out of range (must be {bound})")
        return number

    return check


@dataclass(frozen=True)
class Factor:
    """One axis of a sweep."""

    name: str
    default: Any
    help: str
    check: Callable[[str, Any], Any]


def _check_method(key: str, value: Any) -> str:
    from safety.cbf import METHODS, CBFSpec

    if not isinstance(value, str) or not value.strip():
        raise SweepError(f"{key}: {value!r} is not a method name")
    agent, cbf = split_method(value.strip(), "rcbf")
    if agent not in AGENTS:
        raise SweepError(
            f"{key}: unknown method {value!r}; choose a CBF of {METHODS} or an agent of "
            f"{AGENTS} (optionally AGENT:CBF)"
        )
    if cbf is not None:
        try:
            CBFSpec.parse(cbf)
        except ValueError as exc:
            raise SweepError(f"{key}: {exc}") from None
    return value.strip()


def _check_scenario(key: str, value: Any) -> str:
    if not isinstance(value, str) or not value.strip():
        raise SweepError(f"{key}: {value!r} is not a scenario")
    value = value.strip()
    if value.startswith("random:"):
        _in_range(0)(f"{key} {value!r}: layout seed", value.split(":", 1)[1], int)
    return value


def _check_int_seed(key: str, value: Any) -> int:
    return int(_in_range(0)(key, value, int))


FACTORS: dict[str, Factor] = {
    f.name: f
    for f in (
        Factor(
            "scenario", "paper", "paper, diagonal, random:K, random:A-B or a file", _check_scenario
        ),
        Factor(
            "method",
            "rcbf",
            f"{CBF_VARIANTS}, mpc, scripted+filter, oracle, ...",
            _check_method,
        ),
        Factor("amplitude_scale", 1.0, "current amplitudes times this", _in_range(0)),
        Factor("period", None, "current period (s)", _in_range(0, open_low=True)),
        Factor(
            "omega", PAPER_OMEGA, "current angular frequency (rad/s)", _in_range(0, open_low=True)
        ),
        Factor("yaw_noise_std", PAPER_YAW_NOISE, "std of the yaw moment (N m)", _in_range(0)),
        *(
            Factor(key, 1.0, f"plant {key} scale", _in_range(0, open_low=True))
            for key in MISMATCH_KEYS
        ),
        Factor("map_radius_error", 0.0, "map radii times (1 + this)", _in_range(-1, open_low=True)),
        Factor("map_center_error", 0.0, "std of the map centre error (m)", _in_range(0)),
        Factor("seed", 0, "env.reset seed", _check_int_seed),
    )
}


@dataclass(frozen=True)
class Settings:
    """What every cell of a sweep shares."""

    duration: float | None = None
    """Seconds per episode; None: the scenario's (120 s for paper)."""
    hold_at_goal: bool = True
    """Episodes go on at B until the duration ends (the paper's runs)."""
    filter_method: str = "rcbf"
    """CBF variant of ``mpc`` and of the ``+filter`` agents when the method names none."""
    model: str | None = None
    """Trained PPO model for the ``ppo`` agents."""
    solver: str = "rti"
    """The safety layer's MPC solver: ``"rti"`` (real-time iteration) or ``"ipopt"``."""
    compile: bool = True
    """Compile the solvers to C (cached on disk)."""


def _check_settings(data: Mapping[str, Any], base: Path) -> Settings:
    from safety.cbf import CBFSpec
    from safety.ocp import SOLVERS

    kwargs: dict[str, Any] = {}
    if data.get("duration") is not None:
        kwargs["duration"] = float(_in_range(0, open_low=True)("duration", data["duration"]))
    for key in ("hold_at_goal", "compile"):
        if key in data:
            if not isinstance(data[key], bool):
                raise SweepError(f"{key}: {data[key]!r} is not true or false")
            kwargs[key] = data[key]
    if "solver" in data:
        if data["solver"] not in SOLVERS:
            raise SweepError(f"solver: {data['solver']!r}; choose from {SOLVERS}")
        kwargs["solver"] = data["solver"]
    if "filter_method" in data:
        try:
            kwargs["filter_method"] = CBFSpec.parse(str(data["filter_method"])).label
        except ValueError as exc:
            raise SweepError(f"filter_method: {exc}") from None
    if data.get("model") is not None:
        kwargs["model"] = _check_model(data["model"], base)
    return Settings(**kwargs)


def _check_model(value: Any, base: Path) -> str:
    model = Path(str(value))
    model = model if model.is_absolute() else base / model
    if not (model.exists() or model.with_name(model.name + ".zip").exists()):
        raise SweepError(f"model: {str(model)!r} does not exist")
    return str(model)


SETTINGS = tuple(f.name for f in dataclasses.fields(Settings))


def split_method(method: str, filter_method: str) -> tuple[str, str | None]:
    """``"rcbf"`` -> ("mpc", "rcbf"); ``"scripted+filter"`` -> ("scripted+filter",
    filter_method); ``"scripted+filter:cbf"`` -> ("scripted+filter", "cbf"); agents without
    a safety layer get None."""
    from safety.cbf import METHODS

    head, _, tail = method.partition(":")
    if head in METHODS:
        return "mpc", method
    cbf = tail or filter_method
    uses_cbf = head == "mpc" or head.endswith("+filter")
    return head, (cbf if uses_cbf else None)


@dataclass(frozen=True)
class Cell:
    """One cell of a sweep: its factor values, the settings, and the episode they make."""

    key: str
    """Hash of the episode: what ``--resume`` matches finished rows by."""
    factors: dict[str, Any]
    settings: Settings
    episode: Episode

    def config(self) -> dict[str, Any]:
        """The cell's full configuration, as its row records it."""
        agent, cbf = split_method(self.factors["method"], self.settings.filter_method)
        omega = self.episode.conditions.omega
        omega = omega if omega is not None else PAPER_OMEGA
        return {
            **self.factors,
            "period": 2 * math.pi / omega
            if self.factors["period"] is None
            else self.factors["period"],
            "omega": omega,
            **dataclasses.asdict(self.settings),
            "agent": agent,
            "cbf": cbf,
        }


@dataclass
class Grid:
    """The validated cells of a sweep, in grid order, and which factors vary."""

    cells: list[Cell]
    varied: list[str]
    """Factors with more than one value, in :data:`FACTORS` order."""
    settings: Settings
    spec: dict[str, Any] = field(default_factory=dict)
    """The sweep as given (file merged with flags), for ``sweep.yaml``."""


def _values(key: str, raw: Any) -> list[Any]:
    """A factor's values: a list, a scalar, or a comma-separated string; ranges ``A-B`` for
    ``seed`` and ``random:A-B`` for ``scenario``."""
    if isinstance(raw, str):
        items: list[Any] = [p.strip() for p in raw.split(",")] if "," in raw else [raw]
    elif isinstance(raw, (list, tuple)):
        items = list(raw)
    else:
        items = [raw]
    out: list[Any] = []
    for item in items:
        if key == "seed" and isinstance(item, str) and "-" in item.strip()[1:]:
            lo, hi = item.split("-", 1)
            out.extend(range(int(_check_int_seed(key, lo)), int(_check_int_seed(key, hi)) + 1))
        elif key == "scenario" and isinstance(item, str) and item.startswith("random:"):
            arg = item.split(":", 1)[1]
            if "-" in arg:
                lo, hi = arg.split("-", 1)
                lo_i = int(_in_range(0)(f"{key} {item!r}", lo, int))
                hi_i = int(_in_range(0)(f"{key} {item!r}", hi, int))
                if hi_i < lo_i:
                    raise SweepError(f"{key}: {item!r} is an empty range")
                out.extend(f"random:{k}" for k in range(lo_i, hi_i + 1))
            else:
                out.append(item)
        else:
            out.append(item)
    if not out or any(v == "" for v in out):
        raise SweepError(f"{key}: no values (an empty list makes an empty grid)")
    return out


def _unknown(key: str, where: str) -> SweepError:
    known = list(FACTORS) + list(SETTINGS) + ["cells"]
    close = difflib.get_close_matches(key, known, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return SweepError(
        f"{where}unknown key {key!r}{hint} (factors: {', '.join(FACTORS)}; "
        f"settings: {', '.join(SETTINGS)}; and cells)"
    )


def _resolve_scenario(value: str, base: Path) -> str:
    from auv_gym.scenario import SCENARIOS, make_scenario

    if value in SCENARIOS or value.startswith("random:"):
        return value
    if value == "random":
        raise SweepError("scenario: 'random' needs a layout seed: random:K or random:A-B")
    if not value.endswith((".json", ".yml", ".yaml")):
        raise SweepError(
            f"scenario: unknown scenario {value!r}; choose {sorted(SCENARIOS)}, random:K, "
            "or a .json/.yaml file"
        )
    path = Path(value)
    path = path if path.is_absolute() else base / path
    try:
        make_scenario(str(path))
    except (ValueError, FileNotFoundError, KeyError, TypeError) as exc:
        raise SweepError(f"scenario: {value!r}: {exc}") from None
    return str(path.resolve())


def build_grid(spec: Mapping[str, Any], base: str | Path = ".") -> Grid:
    """Validate a sweep (a mapping as in a sweep file) and expand it into cells.

    ``base``: the folder relative scenario and model paths are read from (the sweep file's).
    Raises :class:`SweepError` naming the key on anything wrong, before anything runs.
    """
    base = Path(base)
    if not isinstance(spec, Mapping):
        raise SweepError(f"a sweep is a mapping of factors to values, got {type(spec).__name__}")
    for key in spec:
        if key not in FACTORS and key not in SETTINGS and key != "cells":
            raise _unknown(str(key), "")
    settings = _check_settings({k: spec[k] for k in SETTINGS if k in spec}, base)
    axes = _axes(spec, base)
    overrides = _cell_overrides(spec.get("cells"), axes, base)
    cells = _expand(axes, overrides, settings)
    varied = [n for n in FACTORS if len({json.dumps(c.factors[n]) for c in cells}) > 1]
    return Grid(cells, varied, settings, dict(spec))


BOTH_RATES = "period, omega: give the current's period or its frequency, not both"


def _axes(spec: Mapping[str, Any], base: Path) -> dict[str, list[Any]]:
    """The grid's axes: each factor given at the top level, its values checked, scenarios
    resolved, none given twice."""
    if "period" in spec and "omega" in spec:
        raise SweepError(BOTH_RATES)
    axes: dict[str, list[Any]] = {}
    for name, factor in FACTORS.items():
        if name not in spec:
            continue
        values = [factor.check(name, v) for v in _values(name, spec[name])]
        if name == "scenario":
            values = [_resolve_scenario(v, base) for v in values]
        seen: set[Any] = set()
        for v in values:
            if v in seen:
                raise SweepError(f"{name}: {v!r} is given twice")
            seen.add(v)
        axes[name] = values
    return axes


def _cell_overrides(
    cells_spec: Any, axes: Mapping[str, list[Any]], base: Path
) -> list[dict[str, Any]]:
    """The ``cells:`` list (one value per factor each, none also an axis); ``[{}]`` when
    there is none, so that the grid is the product of the axes alone."""
    if cells_spec is None:
        return [{}]
    if not isinstance(cells_spec, list) or not cells_spec:
        raise SweepError("cells: a non-empty list of mappings of factor values")
    return [_cell_row(f"cells[{i}]: ", cell, axes, base) for i, cell in enumerate(cells_spec)]


def _cell_row(where: str, cell: Any, axes: Mapping[str, list[Any]], base: Path) -> dict[str, Any]:
    if not isinstance(cell, Mapping):
        raise SweepError(f"{where}a mapping of factor values, got {cell!r}")
    row: dict[str, Any] = {}
    for key, value in cell.items():
        if key not in FACTORS:
            raise _unknown(str(key), where)
        if key in axes:
            raise SweepError(f"{where}{key} is also given at the top level")
        if isinstance(value, (list, tuple)):
            raise SweepError(f"{where}{key}: one value per cell, got {value!r}")
        row[key] = FACTORS[key].check(f"{where}{key}", value)
    if "period" in row and "omega" in row:
        raise SweepError(f"{where}period, omega: give one of the two")
    if ("period" in row and "omega" in axes) or ("omega" in row and "period" in axes):
        raise SweepError(BOTH_RATES)
    if "scenario" in row:
        row["scenario"] = _resolve_scenario(row["scenario"], base)
    return row


def _expand(
    axes: Mapping[str, list[Any]], overrides: list[dict[str, Any]], settings: Settings
) -> list[Cell]:
    """Every combination of the axes with every cell override, in grid order; two that make
    the same episode are refused."""
    names = list(axes)
    cells: list[Cell] = []
    by_key: dict[str, Cell] = {}
    for combo in itertools.product(*(axes[n] for n in names)):
        for row in overrides:
            factors = {name: factor.default for name, factor in FACTORS.items()}
            factors.update(zip(names, combo, strict=True))
            factors.update(row)
            if factors["period"] is not None:
                factors["omega"] = None
            cell = _make_cell(factors, settings)
            if cell.key in by_key:
                other = by_key[cell.key].factors
                if other["method"] != cell.factors["method"]:
                    raise SweepError(
                        f"method: {other['method']!r} and {cell.factors['method']!r} make the "
                        f"same cell ({cell.episode.agent} with {cell.episode.method}): keep one"
                    )
                raise SweepError(f"cells: the cell {_short(cell.factors)} is given twice")
            by_key[cell.key] = cell
            cells.append(cell)
    if not cells:
        raise SweepError("the grid is empty")
    return cells


def _short(factors: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in factors.items() if v != FACTORS[k].default}


def _make_cell(factors: dict[str, Any], settings: Settings) -> Cell:
    agent, cbf = split_method(factors["method"], settings.filter_method)
    if agent.startswith("ppo") and settings.model is None:
        raise SweepError(f"method: {factors['method']!r} needs a trained model: set model: PATH")
    omega = 2 * math.pi / factors["period"] if factors["period"] is not None else factors["omega"]
    # sorted by name: the order is part of the episode, and so of the cell's key
    mismatch = tuple((k, float(factors[k])) for k in sorted(MISMATCH_KEYS) if factors[k] != 1.0)
    conditions = Conditions(
        scenario=factors["scenario"],
        amplitude_scale=float(factors["amplitude_scale"]),
        omega=float(omega),
        yaw_noise_std=float(factors["yaw_noise_std"]),
        mismatch=mismatch,
        map_radius_error=float(factors["map_radius_error"]),
        map_center_error=float(factors["map_center_error"]),
        duration=settings.duration,
        solver=settings.solver,
        compile=settings.compile,
    )
    episode = Episode(
        agent=agent,
        method=cbf or settings.filter_method,
        seed=int(factors["seed"]),
        conditions=conditions,
        hold_at_goal=settings.hold_at_goal,
        model=settings.model if agent.startswith("ppo") else None,
    )
    text = json.dumps(episode.flat(), sort_keys=True)  # the solver included
    key = hashlib.sha256(text.encode()).hexdigest()[:16]
    return Cell(key, dict(factors), settings, episode)


def load_spec(path: str | Path) -> dict[str, Any]:
    """A sweep file (YAML, or JSON) as a mapping."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"sweep file {str(path)!r} does not exist")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise SweepError(f"sweep file {str(path)!r} is not valid YAML: {exc}") from None
    if data is None:
        raise SweepError(f"sweep file {str(path)!r} is empty: the grid is empty")
    if not isinstance(data, dict):
        raise SweepError(
            f"sweep file {str(path)!r}: a mapping of factors to values, got {type(data).__name__}"
        )
    return data


DEFAULT_SWEEP: dict[str, Any] = {
    "scenario": ["paper", "random:0-2"],
    "method": ["cbf", "dcbf:0.1", "rcbf"],
    "amplitude_scale": [0.25, 0.5, 1.0, 1.5, 2.0],
    "omega": [0.08, 0.16],
    "seed": [0, 1],
}
"""The default sweep: the paper's layout and three random ones, the current's amplitude from
a quarter to twice the paper's, its period 78.5 s (the paper's) and 39.3 s, the three CBF
variants of the planner, two seeds: 240 cells of 120 s."""
