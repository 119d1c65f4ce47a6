"""The paper's comparison (Section VI, Fig. 1-4): the MPC planner with each CBF variant.

``auv-safe paper`` calls :func:`run_paper`. Every (method, seed) pair is one episode of the
default 120 s scenario with the episode kept going at the goal (the paper runs each planner
for a fixed time; holding station at B is where the nominal CBFs fail in the ``paper``
layout). Seeds change the disturbance's yaw noise; ``--scenario random:K`` is the layout drawn
from seed K, ``random:A-B`` runs every (method, seed) pair on each of the layouts A to B.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents import tables
from agents.episode import CBF_VARIANTS, BatchOptions, Conditions, Episode
from agents.figures import OKABE_ITO, TOL_MUTED

DEFAULT_METHODS = ("cbf", "dcbf:0.01", "dcbf:0.05", "dcbf:0.1", "rcbf")
METHOD_COLORS = {
    "cbf": OKABE_ITO["orange"],
    "dcbf:0.01": OKABE_ITO["sky blue"],
    "dcbf:0.05": OKABE_ITO["bluish green"],
    "dcbf:0.1": OKABE_ITO["reddish purple"],
    "rcbf": OKABE_ITO["blue"],
    "vrcbf": TOL_MUTED["wine"],
    "dobcbf:0.1": TOL_MUTED["olive"],
    "oracle": OKABE_ITO["black"],
}
"""Each method's colour in the figures (colour-blind safe, :mod:`agents.figures`)."""


@dataclass(frozen=True)
class PaperRun:
    """One (method, seed) episode to run."""

    method: str
    seed: int
    conditions: Conditions = Conditions()
    batch: BatchOptions = BatchOptions()

    def episode(self) -> Episode:
        """This run as an :class:`~agents.episode.Episode` of the MPC planner, kept going at B."""
        return Episode(
            agent="mpc",
            method=self.method,
            seed=self.seed,
            conditions=self.conditions,
            hold_at_goal=True,
        )


def run_one(run: PaperRun) -> dict[str, Any]:
    """Run one episode; returns the results.json record plus the arrays the figures need."""
    from agents.episode import run_episode
    from agents.video.recorder import VideoSpec, run_name

    video = VideoSpec.of_batch(run.batch, run_name(run.method, f"seed{run.seed}") + ".mp4")
    rec = run_episode(run.episode(), video=video)
    scenario = rec.extra["scenario"]
    record = {
        "method": run.method,
        "seed": run.seed,
        "scenario": run.conditions.scenario if _is_random(run.conditions) else scenario.name,
        "disturbance_scale": run.conditions.disturbance_scale,
        "model_mismatch": dict(run.conditions.mismatch),
        **rec.summary(),
    }
    arrays = {
        "t": rec.t,
        "states": rec.states,
        "tau": rec.tau,
        "w_f": rec.w_f,
        "e_h": rec.e_h,
        "e_grad": rec.e_grad,
        "d_true": rec.disturbance_accel,
        "clearance": rec.clearance,
    }
    return {"record": record, "arrays": arrays, "scenario": scenario}


def _is_random(conditions: Conditions) -> bool:
    """A ``random:K`` layout, whose scenario name (``random``) does not say which."""
    return conditions.scenario.startswith("random:")


def run_paper(
    methods: Sequence[str] = DEFAULT_METHODS,
    seeds: Sequence[int] = (0,),
    conditions: Conditions = Conditions(),
    batch: BatchOptions = BatchOptions(),
    out: str | Path = "results/paper",
) -> list[dict[str, Any]]:
    """Run every method on every seed (on every layout of ``conditions.layouts()``); write
    results.json, table.md and Fig. 1-4 (of the first layout and seed) to ``out``.

    ``batch.video``: a folder for one MP4 per run (``METHOD_seedS.mp4``) and, with several
    methods, ``seedS_grid.mp4`` with them side by side.
    """
    from agents.evaluate import run_episodes
    from safety.cbf import CBFSpec

    for m in methods:
        CBFSpec.parse(m)  # fail early on a bad method name
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    layouts = conditions.layouts()
    if batch.video and len(layouts) > 1:
        raise ValueError(f"videos film one layout: {conditions.scenario!r} names several")
    runs = [PaperRun(m, int(s), c, batch) for c in layouts for s in seeds for m in methods]
    results = run_episodes(run_one, runs, batch.engine(), batch.progress)
    if batch.video and len(methods) > 1:
        from agents.video.montage import tile_videos
        from agents.video.recorder import run_name

        video = Path(batch.video)
        for s in seeds:
            names = [video / (run_name(m, f"seed{s}") + ".mp4") for m in methods]
            tile_videos(names, video / f"seed{s}_grid.mp4", columns=2)
    records = [r["record"] for r in results]
    (out / "results.json").write_text(json.dumps({"runs": records}, indent=2, default=_json))
    (out / "table.md").write_text(summary_table(records))
    scen = results[0]["scenario"]
    first_seed = {m: next(r for r in results if r["record"]["method"] == m) for m in methods}
    plot_fig1(out / "fig1_paths.png", scen, first_seed)
    robust = first_seed.get("rcbf") or next(iter(first_seed.values()))
    plot_fig2(out / "fig2_bounds.png", robust)
    plot_fig3(out / "fig3_perturbation.png", robust)
    plot_fig4(out / "fig4_inputs.png", robust)
    return records


def _json(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))


def summary_table(records: Sequence[dict[str, Any]]) -> str:
    """A Markdown table per method across seeds."""
    return tables.markdown_table(records, by=[tables.field("method")], columns=PAPER_COLUMNS)


def _clearances(rs: Sequence[dict[str, Any]]) -> str:
    clr = [r["min_clearance"] for r in rs]
    return f"{min(clr):+.3f} / {np.median(clr):+.3f}"


def _time_to_b(rs: Sequence[dict[str, Any]]) -> str:
    ttg = tables.known(rs, "time_to_goal")
    return f"{np.median(ttg):.1f}" if ttg else "-"


def _solve_ms(rs: Sequence[dict[str, Any]]) -> str:
    med, p95 = tables.known(rs, "solve_ms_median"), tables.known(rs, "solve_ms_p95")
    return f"{np.median(med):.1f} / {np.median(p95):.1f}" if med else "-"


PAPER_COLUMNS = (
    tables.label("method", "method"),
    tables.count("runs"),
    tables.fraction("collided", "collided"),
    tables.Column("min clearance (m), worst / median", _clearances),
    tables.fraction("reached B", "reached_goal"),
    tables.Column("time to B (s), median", _time_to_b),
    tables.solver_failures(),
    tables.rows_not_held(),
    tables.Column("solve ms, median / p95", _solve_ms),
)
"""The columns of ``table.md``."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``auv-safe paper`` (:mod:`agents.cli`)."""
    from agents import arguments
    from agents.video.recorder import add_video_arguments

    p = arguments.add_command(
        sub,
        "paper",
        help="the paper's comparison of CBF variants (Fig. 1-4)",
        description=__doc__.split("\n\n")[0],
    )
    variants = f"CBF variants: {CBF_VARIANTS}"
    arguments.add_names_argument(p, "--methods", DEFAULT_METHODS, variants)
    arguments.add_seeds_argument(p, help="seeds of the yaw noise (and of a random map error)")
    arguments.add_condition_arguments(p)
    arguments.add_run_arguments(p, out="results/paper")
    add_video_arguments(p)
    p.set_defaults(func=_cmd)


def _cmd(args: argparse.Namespace) -> int:
    records = run_paper(
        args.methods,
        args.seeds,
        Conditions.from_args(args),
        BatchOptions.from_args(args),
        out=args.out,
    )
    print(summary_table(records))
    print(f"wrote {args.out}/results.json, table.md and fig1-4 PNGs")
    return 0


# ---------------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------------


def _figure(*args, **kwargs):
    # a Figure outside pyplot's registry: nothing stays open after savefig
    from matplotlib.figure import Figure

    return Figure(*args, **kwargs)


def plot_fig1(path: Path, scenario, results: dict[str, dict[str, Any]]) -> None:
    """Fig. 1: the paths of all methods among the spheres; red crosses where a path first
    enters each obstacle and where it is deepest inside."""
    from agents.figures import finish_scene_figure, marks_of
    from auv_gym.render import plot_scene

    fig = _figure(figsize=(13, 6.2))
    ax3d = fig.add_subplot(1, 2, 1, projection="3d")
    ax_top = fig.add_subplot(1, 2, 2)
    paths, cols, hits = {}, [], {}
    for m, res in results.items():
        X = res["arrays"]["states"]
        paths[m] = X[:, :3]
        cols.append(METHOD_COLORS.get(m, None))
        inside = (res["arrays"]["clearance"] < 0).any(axis=1)
        hits[m] = X[inside, :3]
    marks = marks_of(scenario, hits)
    plot_scene(ax3d, ax_top, scenario, paths, colors=cols, collisions=marks)
    seed = next(iter(results.values()))["record"]["seed"]
    fig.suptitle(
        f"Fig. 1: paths of the MPC with each CBF variant (seed {seed}); red: obstacles entered, "
        "crosses at each path's first and deepest point inside"
    )
    finish_scene_figure(fig, ax3d, ax_top, marks)
    fig.savefig(path, dpi=110)


def plot_fig2(path: Path, res: dict[str, Any]) -> None:
    """Fig. 2: the MHE's bounds e_h and e_grad_h per obstacle over time."""
    a = res["arrays"]
    fig = _figure(figsize=(10, 5))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    for n in range(a["e_h"].shape[1]):
        ax1.plot(a["t"], a["e_h"][:, n], label=f"O{n + 1}")
        ax2.plot(a["t"], a["e_grad"][:, n], label=f"O{n + 1}")
    ax1.set_ylabel("e_h (m²)")
    ax2.set_ylabel("e_∇h (m)")
    ax2.set_xlabel("t (s)")
    ax1.legend(ncol=4, fontsize=8)
    ax1.set_title(
        f"Fig. 2: MHE-estimated bounds, {res['record']['method']}, seed {res['record']['seed']}"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def plot_fig3(path: Path, res: dict[str, Any]) -> None:
    """Fig. 3: the MHE's w_f (acceleration part) against the true perturbation M^-1 p (left),
    and the estimate's error, estimate minus truth (right), per degree of freedom."""
    a = res["arrays"]
    method, seed = res["record"]["method"], res["record"]["seed"]
    color = METHOD_COLORS.get(method, OKABE_ITO["blue"])
    labels = ["ẍ (m/s²)", "ÿ (m/s²)", "z̈ (m/s²)", "ψ̈ (rad/s²)"]
    fig = _figure(figsize=(12, 7))
    axes = fig.subplots(4, 2, sharex=True, gridspec_kw={"width_ratios": (3, 2)})
    for i, (ax, ax_err) in enumerate(axes):
        truth, estimate = a["d_true"][:, i], a["w_f"][:, 4 + i]
        error = estimate - truth
        ax.plot(a["t"], truth, color="0.6", lw=2.4, label="true M(η)⁻¹p")  # a rim under w_f
        ax.plot(a["t"], estimate, color=color, lw=1.0, label="MHE w_f")
        ax.set_ylabel(labels[i])
        ax_err.axhline(0.0, color="0.3", lw=0.6)
        ax_err.plot(a["t"], error, color=color, lw=0.8)
        rms = float(np.sqrt(np.nanmean(error**2)))
        ax_err.text(0.99, 0.95, f"rms {rms:.3g}", transform=ax_err.transAxes, ha="right",
                    va="top", fontsize=8, color="0.2", zorder=5,
                    bbox={"facecolor": "white", "edgecolor": "0.8", "pad": 2})  # fmt: skip
        for a_ in (ax, ax_err):
            a_.grid(alpha=0.3)
    axes[0, 0].legend(ncol=2, fontsize=8, loc="lower left")
    axes[0, 0].set_title("estimate and truth")
    axes[0, 1].set_title("error: estimate minus truth (same units)")
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    fig.suptitle(f"Fig. 3: estimated perturbation, {method}, seed {seed}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def plot_fig4(path: Path, res: dict[str, Any]) -> None:
    """Fig. 4: the inputs with their bounds (eq. 32)."""
    from auv_gym.params import InputBounds

    a = res["arrays"]
    bounds = InputBounds().tau_max
    labels = ["τ₁ (N)", "τ₂ (N)", "τ₃ (N)", "τ₄ (N m)"]
    color = METHOD_COLORS.get(res["record"]["method"], OKABE_ITO["blue"])
    fig = _figure(figsize=(10, 7))
    axes = fig.subplots(4, 1, sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(a["t"], a["tau"][:, i], color=color, lw=1.0)
        for sgn in (-1, 1):
            ax.axhline(sgn * bounds[i], color="r", ls="--", lw=0.8)
        ax.set_ylabel(labels[i])
    axes[-1].set_xlabel("t (s)")
    axes[0].set_title(
        f"Fig. 4: inputs and their bounds, {res['record']['method']}, seed {res['record']['seed']}"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
