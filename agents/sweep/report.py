"""What a sweep found: ``summary.md`` (per method) and, per pair of varied factors,
``heatmap_A_B.png`` (collision rate and worst clearance per method, and where the sweep ran
the oracle, the share of cells where a method collided though the oracle did not), per
varied factor ``curves_A.png`` (mean across seeds with the seeds' range)."""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents import tables
from agents.sweep.grid import FACTORS, Grid, SweepError
from agents.sweep.runner import grid_results

PLOT_FACTORS = [f for f in FACTORS if f not in ("method", "seed")]


def _label(factor: str, value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    text = str(value)
    return Path(text).stem if text.endswith((".json", ".yml", ".yaml")) else text


def _methods(frame) -> list[str]:
    return list(dict.fromkeys(frame["method"]))


ORACLE = "oracle"
"""The method whose collisions say that a cell was unavoidable (:mod:`agents.oracle`)."""


def with_verdicts(frame):
    """The frame with the oracle's verdict on every cell, where the sweep ran the oracle:
    ``unavoidable`` (the oracle collided in the same cell: the same factors and seed) and
    ``avoidable_collision`` (a method collided where the oracle did not; the method's
    fault). Cells the oracle did not run get NaN in both. Without the oracle: unchanged."""
    if ORACLE not in set(frame["method"]):
        return frame
    keys = [f for f in FACTORS if f != "method" and f in frame]
    oracle = frame[frame["method"] == ORACLE].set_index(keys)["collided"].astype(float)
    verdict = frame.join(oracle.rename("unavoidable"), on=keys)
    verdict["avoidable_collision"] = np.where(
        verdict["unavoidable"].isna(),
        np.nan,
        (verdict["collided"].astype(bool) & (verdict["unavoidable"] == 0)).astype(float),
    )
    return verdict


def _verdict_columns(frame) -> list[tables.Column]:
    if "avoidable_collision" not in frame:
        return []

    def share(name: str):
        def cell(rs: Sequence[dict[str, Any]]) -> str:
            judged = [r[name] for r in rs if not np.isnan(r[name])]
            return f"{np.mean(judged):.0%} of {len(judged)}" if judged else "-"

        return cell

    return [
        tables.Column("collided though avoidable", share("avoidable_collision")),
        tables.Column("oracle collided (unavoidable)", share("unavoidable")),
    ]


def summary_table(frame, varied: Sequence[str]) -> str:
    """Per method: cells, collision rate, worst and median clearance, reached B, solver
    failures, solve time, and where it first collides along each varied factor; with the
    oracle in the sweep, the share of cells where a method collided though the oracle did
    not, and where the oracle collided."""
    along = [f for f in varied if f in PLOT_FACTORS and f != "scenario"]
    frame = with_verdicts(frame)
    columns = [
        tables.label("method", "method"),
        tables.count("cells"),
        tables.rate("collision rate", "collided"),
        *_verdict_columns(frame),
        tables.Column("worst clearance (m)", lambda rs: f"{min(_clearances(rs)):+.3f}"),
        tables.Column("median clearance (m)", lambda rs: f"{np.median(_clearances(rs)):+.3f}"),
        tables.rate("reached B", "reached_goal"),
        tables.solver_failures(),
        tables.rows_not_held(),
        tables.warnings(),
        tables.Column("solve ms, median", _solve_ms),
    ] + [tables.Column(f"first collides at {f}", _first_collision(f)) for f in along]
    records = frame.to_dict("records")
    return tables.markdown_table(records, by=[tables.field("method")], columns=columns)


def _clearances(rs: Sequence[dict[str, Any]]) -> list[float]:
    return [float(r["min_clearance"]) for r in rs]


def _solve_ms(rs: Sequence[dict[str, Any]]) -> str:
    solve = [v for v in tables.known(rs, "solve_ms_median") if not np.isnan(v)]
    return f"{np.median(solve):.2f}" if solve else "-"


def _first_collision(factor: str):
    """The cell: the smallest value of ``factor`` at which the method collides in some
    cells, with the share of that value's cells that collide; ``none`` if it never does."""

    def cell(rs: Sequence[dict[str, Any]]) -> str:
        values = sorted({r[factor] for r in rs if r[factor] is not None})
        for value in values:
            hits = [bool(r["collided"]) for r in rs if r[factor] == value]
            if any(hits):
                return f"{_label(factor, value)} ({np.mean(hits):.0%})"
        return "none"

    return cell


def _figure(*args, **kwargs):
    from matplotlib.figure import Figure

    return Figure(*args, **kwargs)


CLEARANCE_BINS = (-0.1, -0.03, -0.01, 0.0, 0.01, 0.03, 0.1)
"""Edges (m) of the worst-clearance colours: every cell inside an obstacle is red and every
cell outside blue, however small the margin; the shade says centimetres or decimetres."""


def _clearance_scale():
    """A diverging map in bins (:data:`CLEARANCE_BINS`) with no white middle: the sign of a
    millimetre shows as plainly as that of half a metre."""
    import matplotlib
    from matplotlib.colors import BoundaryNorm, ListedColormap

    rdbu = matplotlib.colormaps["RdBu"]
    shades = [0.0, 0.12, 0.24, 0.34, 0.66, 0.76, 0.88, 1.0]  # reds, then blues
    cmap = ListedColormap([rdbu(v) for v in shades]).with_extremes(bad="0.85")
    return cmap, BoundaryNorm(CLEARANCE_BINS, cmap.N, extend="both")


def _ink(rgba) -> str:
    """Black or white text, whichever reads better on the colour ``rgba``."""
    r, g, b = rgba[:3]
    return "white" if 0.299 * r + 0.587 * g + 0.114 * b < 0.5 else "black"


def plot_heatmap(path: Path, frame, x: str, y: str) -> None:
    """Per method (columns): collision rate (top) and worst clearance (bottom) over x and y,
    pooled over every other factor and the seeds, the value written in each cell. The
    clearance's colours come in bins (:data:`CLEARANCE_BINS`), red inside, blue outside.
    Grey: no cell run there. A categorical factor (the scenario) goes on the vertical axis."""
    import matplotlib

    if not _numeric(list(frame[x].unique())) and _numeric(list(frame[y].unique())):
        x, y = y, x
    methods = _methods(frame)
    xs = sorted(frame[x].unique(), key=_sort_key)
    ys = sorted(frame[y].unique(), key=_sort_key)
    rate = frame.pivot_table(index=[y, x], columns="method", values="collided", aggfunc="mean")
    worst = frame.pivot_table(index=[y, x], columns="method", values="min_clearance", aggfunc="min")
    rate_cmap = matplotlib.colormaps["Reds"].with_extremes(bad="0.85")
    panels = (
        (rate, rate_cmap, matplotlib.colors.Normalize(0.0, 1.0), "{:.0%}", "collision rate"),
        (worst, *_clearance_scale(), "{:+.3f}", "worst clearance (m)"),
    )
    frame = with_verdicts(frame)
    if "avoidable_collision" in frame:
        avoidable = frame.pivot_table(
            index=[y, x], columns="method", values="avoidable_collision", aggfunc="mean"
        )
        panels += (
            (
                avoidable,
                matplotlib.colormaps["Purples"].with_extremes(bad="0.85"),
                matplotlib.colors.Normalize(0.0, 1.0),
                "{:.0%}",
                "collided though the\noracle did not",
            ),
        )
    rows = len(panels)
    fig = _figure(
        figsize=(3.4 * len(methods) + 1.6, rows * (0.42 * len(ys) + 1.5)), layout="constrained"
    )
    axes = fig.subplots(rows, len(methods), squeeze=False, sharex=True, sharey=True)
    missing = False
    for i, (table, cmap, norm, fmt, label) in enumerate(panels):
        for j, method in enumerate(methods):
            grid = np.full((len(ys), len(xs)), np.nan)
            for (yv, xv), value in table[method].items() if method in table else ():
                grid[ys.index(yv), xs.index(xv)] = value
            missing |= bool(np.isnan(grid).any())
            ax = axes[i, j]
            image = ax.imshow(
                np.ma.masked_invalid(grid), origin="lower", aspect="auto", cmap=cmap, norm=norm
            )
            for (r, c), value in np.ndenumerate(grid):
                if np.isfinite(value):
                    ax.text(c, r, fmt.format(value), ha="center", va="center", fontsize=7,
                            color=_ink(cmap(norm(value))))  # fmt: skip
            ax.set_xticks(range(len(xs)), [_label(x, v) for v in xs], fontsize=8)
            ax.set_yticks(range(len(ys)), [_label(y, v) for v in ys], fontsize=8)
            if i == 0:
                ax.set_title(method)
            if i == rows - 1:
                ax.set_xlabel(x)
            if j == 0:
                ax.set_ylabel(y)
        bar = fig.colorbar(image, ax=axes[i, :].tolist(), label=label)
        if i == 1:
            bar.set_ticks(CLEARANCE_BINS, labels=[f"{v:+g}" if v else "0" for v in CLEARANCE_BINS])
    grey = "; grey: not run" if missing else ""
    seeds = frame["seed"].nunique()
    what = (
        "Collision rate, worst clearance and collisions the oracle avoided"
        if rows == 3
        else "Collision rate and worst clearance"
    )
    fig.suptitle(
        f"{what} over {x} and {y}, pooled over the "
        f"other factors and {seeds} seed{'s' if seeds > 1 else ''}\n(clearance: red inside "
        f"an obstacle, blue outside, in bins of centimetres{grey})"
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
    if not numeric:  # many layouts: upright labels that do not run into each other
        many = len(xs) > 6
        ax_clear.set_xticks(
            range(len(xs)),
            [_label(x, v) for v in xs],
            rotation=90 if many else 0,
            fontsize=7 if many else None,
        )
    ax_rate.legend(fontsize=8, ncol=min(len(methods), 4))
    seeds = frame["seed"].nunique()
    fig.suptitle(
        f"Along {x}: mean across {seeds} seed{'s' if seeds > 1 else ''} (each pooled over "
        f"the other factors), {'shaded' if numeric else 'bars'}: the seeds' range"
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
