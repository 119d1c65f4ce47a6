"""The ``auv-safe sweep`` command: its flags, the sweep they ask for, and the run."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import agents.sweep
from agents.backend import BackendSpec
from agents.sweep.grid import DEFAULT_SWEEP, FACTORS, SweepError, build_grid, load_spec
from agents.sweep.report import PLOT_FACTORS, summary_table, write_report
from agents.sweep.runner import grid_results, run_sweep
from agents.sweep.store import STORE_NAME

_FLAG_HELP = {
    "scenario": "paper, diagonal, random:K, random:A-B, or .json/.yaml files",
    "method": "cbf, dcbf:GAMMA, rcbf, mpc, scripted+filter, ppo+filter (AGENT:CBF)",
}


def add_parser(sub: argparse._SubParsersAction) -> None:
    from agents.backend import add_backend_arguments
    from safety.ocp import SOLVERS

    p = sub.add_parser(
        "sweep",
        help="robustness sweep: where each safety layer breaks, over a grid of conditions",
        description=agents.sweep.__doc__.split("\n\n")[0],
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
