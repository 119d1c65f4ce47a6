"""``auv-safe sweep``: where each safety layer breaks, over a grid of conditions.

A sweep is a grid (the product of each factor's values), optionally crossed with a list of
``cells`` (each a mapping of factor values), given by flags or a YAML file. The factors:

* ``scenario``: ``paper``, ``diagonal``, ``random:K`` (the layout drawn from seed K;
  ``random:A-B`` for several) or a .json/.yaml file; default ``paper``.
* ``method``: ``cbf``, ``dcbf:GAMMA``, ``rcbf`` (the MPC planner with that CBF, as in
  ``paper``), or an agent of ``compare``: ``mpc``, ``scripted+filter``, ``ppo+filter``, ...
  with the CBF of ``filter_method`` or the one named after a colon
  (``scripted+filter:cbf``); default ``rcbf``.
* ``amplitude_scale``: the current's force amplitudes (20, 20, 10) N times this; 1; >= 0.
* ``period`` (s) or ``omega`` (rad/s), one of the two: the current's; omega 0.08; > 0.
* ``yaw_noise_std``: std of the yaw moment (N m); 0.1; >= 0.
* ``inertia``, ``damping``, ``buoyancy``: plant parameter scales against the model; 1; > 0.
* ``map_radius_error``: the map's radii are (1 + this) times the true ones; 0; > -1.
* ``map_center_error``: std (m) of the error of the map's centres; 0; >= 0.
* ``seed``: the ``env.reset`` seed (yaw noise, map centre error); 0; >= 0.

and the settings, one value each: ``duration`` (s, default the scenario's), ``hold_at_goal``
(default true: the runs go on at B, as in ``paper``), ``filter_method`` (rcbf), ``model`` (a
trained PPO model for ``ppo+filter``), ``solver`` (rti or ipopt), ``compile`` (true). The
whole grid is validated before anything runs; an error names the key.

Each cell is one episode (:class:`agents.episode.Episode`), run on the backend of
:mod:`agents.backend` (Ray when installed, else a process pool). Every finished cell is one
row of ``results.jsonl`` in the output folder, appended and fsync'ed as it comes in, with
the cell's full configuration, the package version and the records of ``paper`` /
``compare``. ``--resume`` skips the cells already there; :func:`load_results` gives a pandas
DataFrame. After the run: ``summary.md`` (per method) and, per pair of varied factors,
``heatmap_A_B.png`` (collision rate and worst clearance per method), per varied factor
``curves_A.png`` (mean across seeds with the seeds' range).

Why JSON lines and not SQLite: a row is written by one process (the driver; workers return
results), once, never updated, so the store needs append and fsync, not transactions; a
line is one ``write`` of a complete row, a killed run can at worst leave one torn last
line, which :class:`ResultStore` detects and cuts on resume (its cell runs again); the file
is readable with ``head``, ``grep`` and ``pandas.read_json(lines=True)``, diffs and merges
as text, and a sweep's folder can be copied off a cluster node as it is.
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import fcntl
import hashlib
import itertools
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.backend import BackendSpec
from agents.episode import AGENTS, Episode

STORE_NAME = "results.jsonl"
ROW_FORMAT = 1
"""Version of the row layout (``row_format`` in every row)."""
TIMING_KEYS = ("solve_ms_median", "solve_ms_p95", "wall_s", "cpu_s")
"""Measured times: they vary from run to run, unlike everything else in a row."""
PAPER_OMEGA = 0.08
SOLVERS = ("rti", "ipopt")
PAPER_YAW_NOISE = 0.1


class SweepError(ValueError):
    """A sweep file or flag the grid cannot be built from; the message names the key."""


class StoreError(ValueError):
    """A results store that cannot be written now: it holds rows (and no ``--resume``), or
    another sweep is writing it."""


# ---------------------------------------------------------------------------------------------
# Factors and settings
# ---------------------------------------------------------------------------------------------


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
    from safety.cbf import CBFSpec

    if not isinstance(value, str) or not value.strip():
        raise SweepError(f"{key}: {value!r} is not a method name")
    agent, cbf = split_method(value.strip(), "rcbf")
    if agent not in AGENTS:
        raise SweepError(
            f"{key}: unknown method {value!r}; choose cbf, dcbf:GAMMA, rcbf or an agent of "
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
        Factor("method", "rcbf", "cbf, dcbf:GAMMA, rcbf, mpc, scripted+filter, ...", _check_method),
        Factor("amplitude_scale", 1.0, "current amplitudes times this", _in_range(0)),
        Factor("period", None, "current period (s)", _in_range(0, open_low=True)),
        Factor(
            "omega", PAPER_OMEGA, "current angular frequency (rad/s)", _in_range(0, open_low=True)
        ),
        Factor("yaw_noise_std", PAPER_YAW_NOISE, "std of the yaw moment (N m)", _in_range(0)),
        Factor("inertia", 1.0, "plant inertia scale", _in_range(0, open_low=True)),
        Factor("damping", 1.0, "plant damping scale", _in_range(0, open_low=True)),
        Factor("buoyancy", 1.0, "plant buoyancy scale", _in_range(0, open_low=True)),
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
    head, _, tail = method.partition(":")
    if head in ("cbf", "dcbf", "rcbf"):
        return "mpc", method
    cbf = tail or filter_method
    uses_cbf = head == "mpc" or head.endswith("+filter")
    return head, (cbf if uses_cbf else None)


# ---------------------------------------------------------------------------------------------
# The grid
# ---------------------------------------------------------------------------------------------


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
        omega = self.episode.omega if self.episode.omega is not None else PAPER_OMEGA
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
    mismatch = tuple(
        (k, float(factors[k])) for k in ("buoyancy", "damping", "inertia") if factors[k] != 1.0
    )
    episode = Episode(
        agent=agent,
        method=cbf or settings.filter_method,
        seed=int(factors["seed"]),
        scenario=factors["scenario"],
        amplitude_scale=float(factors["amplitude_scale"]),
        omega=float(omega),
        yaw_noise_std=float(factors["yaw_noise_std"]),
        mismatch=mismatch,
        map_radius_error=float(factors["map_radius_error"]),
        map_center_error=float(factors["map_center_error"]),
        duration=settings.duration,
        hold_at_goal=settings.hold_at_goal,
        model=settings.model if agent.startswith("ppo") else None,
        solver=settings.solver,
        compile=settings.compile,
    )
    text = json.dumps(dataclasses.asdict(episode), sort_keys=True)  # the solver included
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


# ---------------------------------------------------------------------------------------------
# The results store
# ---------------------------------------------------------------------------------------------


class ResultStore:
    """An append-only JSON lines file: one complete row per finished cell.

    Each row is written with a single ``write`` on a file opened with ``O_APPEND`` and
    fsync'ed before the next, so a killed run keeps every row it reported. A torn last line
    (a write cut short by a crash of the machine) is cut off on :meth:`open` and its cell
    runs again; a malformed line anywhere else is an error, never skipped. One sweep at a
    time writes a store (an exclusive ``flock``).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._fd: int | None = None
        self.repaired_bytes = 0

    def rows(self) -> list[dict[str, Any]]:
        """The complete rows on disk (a torn last line left out)."""
        return _read_rows(self.path)[0]

    def open(self, resume: bool) -> list[dict[str, Any]]:
        """Open for appending; the rows already there (``resume``), else refuse a non-empty
        store."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise StoreError(f"another sweep is writing to {self.path}") from None
        rows, good = _read_rows(self.path)
        size = os.fstat(fd).st_size
        if size and not resume:
            os.close(fd)
            raise StoreError(
                f"{self.path} holds {len(rows)} finished cells: pass --resume to run the rest, "
                "or choose another --out"
            )
        if good < size:
            os.ftruncate(fd, good)
            os.fsync(fd)
            self.repaired_bytes = size - good
        self._fd = fd
        _fsync_dir(self.path.parent)
        return rows

    def append(self, row: Mapping[str, Any]) -> None:
        if self._fd is None:
            raise RuntimeError("ResultStore.append() before open()")
        data = (json.dumps(row, sort_keys=True, allow_nan=True) + "\n").encode()
        view = memoryview(data)
        while view:
            view = view[os.write(self._fd, view) :]
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # releases the lock
            self._fd = None


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _read_rows(path: Path) -> tuple[list[dict[str, Any]], int]:
    """The rows of a store and the byte length of its complete lines."""
    if not path.is_file():
        return [], 0
    data = path.read_bytes()
    good = data.rfind(b"\n") + 1  # a last line without its newline is torn
    rows = []
    for number, line in enumerate(data[:good].splitlines(), start=1):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: line {number} is not a JSON row ({exc})") from None
    return rows, good


def load_results(path: str | Path):
    """A sweep's rows as a pandas DataFrame: one row per finished cell, with the columns of
    its configuration (the factors, the settings, ``agent`` and ``cbf``), its record
    (``collided``, ``min_clearance``, ...) and its timings, plus ``key``,
    ``package_version``, ``worker`` and ``finished_at``. ``path``: the store or its folder."""
    import pandas as pd

    path = Path(path)
    if path.is_dir():
        path = path / STORE_NAME
    if not path.is_file():
        raise FileNotFoundError(f"no sweep results at {str(path)!r}")
    return pd.DataFrame([flatten(r) for r in _read_rows(path)[0]])


def flatten(row: Mapping[str, Any]) -> dict[str, Any]:
    meta = {k: row[k] for k in ("key", "package_version", "worker", "finished_at") if k in row}
    return {**meta, **row["config"], **row["result"], **row["timing"]}


# ---------------------------------------------------------------------------------------------
# Running
# ---------------------------------------------------------------------------------------------


def run_cell(cell: Cell) -> dict[str, Any]:
    """Run one cell where the backend put it; the row to store."""
    from agents.episode import run_episode

    t0, cpu0 = time.perf_counter(), time.process_time()
    summary = run_episode(cell.episode).summary()
    timing = {k: summary.pop(k) for k in TIMING_KEYS if k in summary}
    timing["wall_s"] = time.perf_counter() - t0
    timing["cpu_s"] = time.process_time() - cpu0  # what the cell costs on an idle core
    return {
        "key": cell.key,
        "row_format": ROW_FORMAT,
        "package_version": package_version(),
        "config": cell.config(),
        "episode": dataclasses.asdict(cell.episode),
        "result": summary,
        "timing": timing,
    }


def package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("auv-safe-gym")
    except PackageNotFoundError:
        from auv_gym import __version__

        return __version__


@dataclass
class SweepReport:
    """What a sweep run did."""

    total: int
    skipped: int
    """Cells already in the store (``--resume``)."""
    finished: int
    failed: dict[str, str]
    """Cell key -> error, for cells that raised or whose worker died."""
    wall_s: float
    backend: str
    workers: int
    repaired_bytes: int = 0


def run_sweep(
    grid: Grid,
    out: str | Path,
    *,
    resume: bool = False,
    engine: BackendSpec = BackendSpec(),
    progress: bool = True,
) -> SweepReport:
    """Run the cells of ``grid`` not yet in ``out/results.jsonl``, appending a row per cell
    as it finishes. A cell that fails is reported and left out (``--resume`` runs it again).
    """
    from tqdm import tqdm

    from agents.backend import make_backend

    out = Path(out)
    store = ResultStore(out / STORE_NAME)
    done = {r["key"] for r in store.open(resume)}
    try:
        _write_spec(out / "sweep.yaml", grid)
        todo = [c for c in grid.cells if c.key not in done]
        failed: dict[str, str] = {}
        t0 = time.perf_counter()
        # on a cluster (address) Ray counts its CPUs; here, one worker per core at most
        n = engine.workers or (None if engine.address else min(len(todo), os.cpu_count() or 1))
        backend = make_backend(engine.kind, n, engine.address) if todo else None
        name, n_workers = (backend.name, backend.workers) if backend else ("none", 0)
        try:
            with tqdm(total=len(todo), desc="cells", unit="cell", disable=not progress) as bar:
                for outcome in backend.imap(run_cell, todo) if backend else ():
                    cell = todo[outcome.index]
                    if outcome.error is not None:
                        failed[cell.key] = outcome.error
                        print(
                            f"cell {cell.key} {cell.factors} failed:\n{outcome.error}",
                            file=sys.stderr,
                        )
                    else:
                        row = outcome.result
                        row["worker"] = outcome.worker
                        row["finished_at"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
                        store.append(row)
                    bar.update(1)
        finally:
            if backend is not None:
                backend.close()
        return SweepReport(
            total=len(grid.cells),
            skipped=len(grid.cells) - len(todo),
            finished=len(todo) - len(failed),
            failed=failed,
            wall_s=time.perf_counter() - t0,
            backend=name,
            workers=n_workers,
            repaired_bytes=store.repaired_bytes,
        )
    finally:
        store.close()


def _write_spec(path: Path, grid: Grid) -> None:
    import yaml

    tmp = path.with_suffix(".tmp")
    tmp.write_text(yaml.safe_dump(grid.spec, sort_keys=False))
    os.replace(tmp, path)


def grid_results(grid: Grid, out: str | Path):
    """The stored rows of this grid's cells (a DataFrame in grid order), and how many rows of
    the store belong to other grids."""
    import pandas as pd

    rows = {r["key"]: r for r in ResultStore(Path(out) / STORE_NAME).rows()}
    keys = [c.key for c in grid.cells if c.key in rows]
    frame = pd.DataFrame([flatten(rows[k]) for k in keys])
    return frame, len(set(rows) - {c.key for c in grid.cells})


# ---------------------------------------------------------------------------------------------
# Summary and figures
# ---------------------------------------------------------------------------------------------

PLOT_FACTORS = [f for f in FACTORS if f not in ("method", "seed")]


def _label(factor: str, value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    text = str(value)
    return Path(text).stem if text.endswith((".json", ".yml", ".yaml")) else text


def _methods(frame) -> list[str]:
    return list(dict.fromkeys(frame["method"]))


def summary_table(frame, varied: Sequence[str]) -> str:
    """Per method: cells, collision rate, worst and median clearance, reached B, solver
    failures, solve time, and where it first collides along each varied factor."""
    along = [f for f in varied if f in PLOT_FACTORS and f != "scenario"]
    head = [
        "method",
        "cells",
        "collision rate",
        "worst clearance (m)",
        "median clearance (m)",
        "reached B",
        "solver failures",
        "solve ms, median",
    ] + [f"first collides at {f}" for f in along]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for method in _methods(frame):
        rs = frame[frame["method"] == method]
        clear = rs["min_clearance"].astype(float)
        solve = rs["solve_ms_median"].dropna().astype(float) if "solve_ms_median" in rs else []
        cells = [
            method,
            str(len(rs)),
            f"{rs['collided'].mean():.0%}",
            f"{clear.min():+.3f}",
            f"{clear.median():+.3f}",
            f"{rs['reached_goal'].mean():.0%}",
            str(int(rs["solver_failures"].sum())),
            f"{np.median(solve):.2f}" if len(solve) else "-",
        ]
        for f in along:
            rate = rs.groupby(f)["collided"].mean().sort_index()
            hit = rate[rate > 0]
            cells.append(f"{_label(f, hit.index[0])} ({hit.iloc[0]:.0%})" if len(hit) else "none")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _figure(*args, **kwargs):
    from matplotlib.figure import Figure

    return Figure(*args, **kwargs)


def plot_heatmap(path: Path, frame, x: str, y: str) -> None:
    """Per method (columns): collision rate (top) and worst clearance (bottom) over x and y,
    pooled over every other factor and the seeds. Grey: no cell run there. A categorical
    factor (the scenario) goes on the vertical axis."""
    import matplotlib
    from matplotlib.colors import TwoSlopeNorm

    if not _numeric(list(frame[x].unique())) and _numeric(list(frame[y].unique())):
        x, y = y, x
    methods = _methods(frame)
    xs = sorted(frame[x].unique(), key=_sort_key)
    ys = sorted(frame[y].unique(), key=_sort_key)
    rate = frame.pivot_table(index=[y, x], columns="method", values="collided", aggfunc="mean")
    worst = frame.pivot_table(index=[y, x], columns="method", values="min_clearance", aggfunc="min")
    bound = max(float(np.nanmax(np.abs(worst.to_numpy(dtype=float)))), 1e-3)
    panels = (
        (rate, "Reds", matplotlib.colors.Normalize(0.0, 1.0), "{:.0%}", "collision rate"),
        (worst, "RdBu", TwoSlopeNorm(0.0, -bound, bound), "{:+.3f}", "worst clearance (m)"),
    )
    fig = _figure(
        figsize=(3.4 * len(methods) + 1.6, 2 * (0.42 * len(ys) + 1.5)), layout="constrained"
    )
    axes = fig.subplots(2, len(methods), squeeze=False, sharex=True, sharey=True)
    for i, (table, cmap_name, norm, fmt, label) in enumerate(panels):
        cmap = matplotlib.colormaps[cmap_name].with_extremes(bad="0.85")
        for j, method in enumerate(methods):
            grid = np.full((len(ys), len(xs)), np.nan)
            for (yv, xv), value in table[method].items() if method in table else ():
                grid[ys.index(yv), xs.index(xv)] = value
            ax = axes[i, j]
            image = ax.imshow(
                np.ma.masked_invalid(grid), origin="lower", aspect="auto", cmap=cmap, norm=norm
            )
            for (r, c), value in np.ndenumerate(grid):
                if np.isfinite(value):
                    dark = abs(norm(value) - (0.0 if i == 0 else 0.5)) > (0.6 if i == 0 else 0.3)
                    ax.text(c, r, fmt.format(value), ha="center", va="center", fontsize=7,
                            color="white" if dark else "black")  # fmt: skip
            ax.set_xticks(range(len(xs)), [_label(x, v) for v in xs], fontsize=8)
            ax.set_yticks(range(len(ys)), [_label(y, v) for v in ys], fontsize=8)
            if i == 0:
                ax.set_title(method)
            else:
                ax.set_xlabel(x)
            if j == 0:
                ax.set_ylabel(y)
        fig.colorbar(image, ax=axes[i, :].tolist(), label=label)
    fig.suptitle(
        f"Collision rate and worst clearance over {x} and {y} (pooled over the other factors "
        f"and {frame['seed'].nunique()} seeds; grey: not run)"
    )
    fig.savefig(path, dpi=110)


def plot_curves(path: Path, frame, x: str) -> None:
    """Per method: collision rate and worst clearance along x, the mean across seeds (each
    seed pooled over the other factors) with the seeds' range: a band along a numeric
    factor, bars at each value of a categorical one (the scenario)."""
    from agents.paper import METHOD_COLORS

    xs = sorted(frame[x].unique(), key=_sort_key)
    numeric = _numeric(xs)
    methods = _methods(frame)
    fig = _figure(figsize=(9, 6), layout="constrained")
    ax_rate, ax_clear = fig.subplots(2, 1, sharex=True)
    for k, method in enumerate(methods):
        rs = frame[frame["method"] == method]
        color = METHOD_COLORS.get(method, f"C{k}")
        pos = (
            np.asarray(xs, float)
            if numeric
            else np.arange(len(xs)) + 0.12 * (k - (len(methods) - 1) / 2)
        )
        for ax, column, agg in ((ax_rate, "collided", "mean"), (ax_clear, "min_clearance", "min")):
            per_seed = rs.pivot_table(index=x, columns="seed", values=column, aggfunc=agg)
            per_seed = per_seed.reindex(xs).astype(float)
            mean = per_seed.mean(axis=1).to_numpy()
            lo, hi = per_seed.min(axis=1).to_numpy(), per_seed.max(axis=1).to_numpy()
            if numeric:
                ax.plot(pos, mean, "o-", color=color, label=method, lw=1.5, ms=4)
                ax.fill_between(pos, lo, hi, color=color, alpha=0.2)
            else:
                ax.errorbar(pos, mean, yerr=[mean - lo, hi - mean], fmt="o", color=color,
                            label=method, capsize=3, ms=5)  # fmt: skip
    ax_clear.axhline(0.0, color="r", ls="--", lw=0.8)
    ax_rate.set_ylabel("collision rate")
    ax_rate.set_ylim(-0.05, 1.05)
    ax_clear.set_ylabel("worst clearance (m)")
    ax_clear.set_xlabel(x)
    if not numeric:
        ax_clear.set_xticks(range(len(xs)), [_label(x, v) for v in xs])
    ax_rate.legend(fontsize=8, ncol=min(len(methods), 4))
    fig.suptitle(
        f"Along {x}: mean across {frame['seed'].nunique()} seeds (each pooled over the "
        f"other factors), {'shaded' if numeric else 'bars'}: the seeds' range"
    )
    fig.savefig(path, dpi=110)


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, (int, float, np.integer, np.floating)) for v in values)


def _sort_key(value: Any) -> tuple:
    if isinstance(value, (int, float, np.integer, np.floating)):
        return (0, float(value), "")
    text = str(value)
    if text.startswith("random:"):
        return (1, float(text.split(":", 1)[1]), "")
    return (0 if text == "paper" else 2, 0.0, text)


def write_report(
    grid: Grid, out: str | Path, heatmaps: Iterable[tuple[str, str]] = ()
) -> list[Path]:
    """summary.md, the heatmaps and the curves of the grid's stored rows; the paths written."""
    out = Path(out)
    frame, _ = grid_results(grid, out)
    if frame.empty:
        return []
    varied = [f for f in grid.varied if f in PLOT_FACTORS]
    written = [out / "summary.md"]
    written[0].write_text(summary_table(frame, grid.varied))
    pairs = list(heatmaps) or list(itertools.combinations(varied, 2))[:6]
    for x, y in pairs:
        if x not in frame or y not in frame:
            raise SweepError(f"heatmap: {x!r} or {y!r} is not a factor of this sweep")
        path = out / f"heatmap_{x}_{y}.png"
        plot_heatmap(path, frame, x, y)
        written.append(path)
    for x in varied:
        path = out / f"curves_{x}.png"
        plot_curves(path, frame, x)
        written.append(path)
    return written


# ---------------------------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------------------------

_FLAG_HELP = {
    "scenario": "paper, diagonal, random:K, random:A-B, or .json/.yaml files",
    "method": "cbf, dcbf:GAMMA, rcbf, mpc, scripted+filter, ppo+filter (AGENT:CBF)",
}


def add_parser(sub: argparse._SubParsersAction) -> None:
    from agents.backend import add_backend_arguments

    p = sub.add_parser(
        "sweep",
        help="robustness sweep: where each safety layer breaks, over a grid of conditions",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("--file", default=None, help="sweep file (YAML); flags override its keys")
    for name, factor in FACTORS.items():
        flag = "--seeds" if name == "seed" else "--" + name.replace("_", "-")
        p.add_argument(
            flag,
            dest=f"factor_{name}",
            default=None,
            metavar="V[,V...]",
            help=f"{_FLAG_HELP.get(name, factor.help)} (comma-separated)",
        )
    p.add_argument("--duration", type=float, default=None, help="seconds per episode")
    p.add_argument(
        "--stop-at-goal",
        action="store_true",
        help="end an episode at B (default: hold station until the duration ends)",
    )
    p.add_argument("--filter-method", default=None, help="CBF of mpc and +filter agents (rcbf)")
    p.add_argument("--model", default=None, help="trained PPO model for ppo+filter")
    p.add_argument("--solver", choices=SOLVERS, default=None, help="the MPC's solver (rti)")
    p.add_argument(
        "--no-compile", action="store_true", help="do not compile the solvers to C (slower)"
    )
    p.add_argument("--out", default="results/sweep", help="output folder (default %(default)s)")
    p.add_argument("--resume", action="store_true", help="skip the cells already in --out")
    p.add_argument("--workers", type=int, default=None, help="workers (default: CPU count)")
    add_backend_arguments(p)
    p.add_argument(
        "--heatmap",
        action="append",
        default=[],
        metavar="X,Y",
        help="factors of a heatmap (repeatable; default: every pair that varies)",
    )
    p.add_argument(
        "--report-only",
        action="store_true",
        help="write the summary and figures of what --out holds, run nothing",
    )
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_cmd)


def spec_from_args(args: argparse.Namespace) -> tuple[dict[str, Any], Path]:
    """The sweep the command line asks for: the file's keys (or the default sweep, when
    neither a file nor a factor flag is given), overridden by the flags."""
    given = {
        n: getattr(args, f"factor_{n}") for n in FACTORS if getattr(args, f"factor_{n}") is not None
    }
    if args.file is not None:
        spec, base = load_spec(args.file), Path(args.file).parent
    else:
        spec, base = ({} if given else dict(DEFAULT_SWEEP)), Path.cwd()
    spec.update(given)
    if "period" in given and "omega" in spec and "omega" not in given:
        del spec["omega"]
    if "omega" in given and "period" in spec and "period" not in given:
        del spec["period"]
    if args.duration is not None:
        spec["duration"] = args.duration
    if args.stop_at_goal:
        spec["hold_at_goal"] = False
    if args.filter_method is not None:
        spec["filter_method"] = args.filter_method
    if args.model is not None:
        spec["model"] = args.model
    if args.solver is not None:
        spec["solver"] = args.solver
    if args.no_compile:
        spec["compile"] = False
    return spec, base


def _heatmap_pairs(texts: Sequence[str]) -> list[tuple[str, str]]:
    pairs = []
    for text in texts:
        parts = [p.strip() for p in text.split(",")]
        if len(parts) != 2 or any(p not in PLOT_FACTORS for p in parts):
            raise SweepError(
                f"heatmap: {text!r}: two factors of {PLOT_FACTORS}, e.g. amplitude_scale,omega"
            )
        pairs.append((parts[0], parts[1]))
    return pairs


def _cmd(args: argparse.Namespace) -> int:
    spec, base = spec_from_args(args)
    grid = build_grid(spec, base)  # refuses a bad sweep before anything runs
    pairs = _heatmap_pairs(args.heatmap)
    print(f"sweep: {len(grid.cells)} cells; varied: {', '.join(grid.varied) or 'nothing'}")
    if not args.report_only:
        report = run_sweep(
            grid,
            args.out,
            resume=args.resume,
            engine=BackendSpec(args.backend, args.workers, args.address),
            progress=not args.no_progress,
        )
        if report.repaired_bytes:
            print(
                f"cut a torn last row ({report.repaired_bytes} bytes) off the store; "
                "its cell ran again"
            )
        print(
            f"{report.finished} cells run, {report.skipped} already done, "
            f"{len(report.failed)} failed; {report.wall_s:.1f} s on {report.backend} "
            f"({report.workers} workers)"
        )
    frame, others = grid_results(grid, args.out)
    if others:
        print(f"({others} rows of {args.out}/{STORE_NAME} belong to other grids: not shown)")
    written = write_report(grid, args.out, pairs)
    if written:
        print(summary_table(frame, grid.varied))
        print(f"wrote {args.out}/{STORE_NAME}, " + ", ".join(p.name for p in written))
    if not args.report_only and report.failed:
        print(
            f"auv-safe sweep: {len(report.failed)} cells failed; --resume runs them again",
            file=sys.stderr,
        )
        return 1
    return 0
