"""The ``auv-safe sweep`` command: its flags, the sweep they ask for, and the run."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import agents.sweep
from agents import arguments
from agents.backend import BackendSpec
from agents.episode import CBF_VARIANTS, MISMATCH_KEYS
from agents.sweep.grid import DEFAULT_SWEEP, FACTORS, SweepError, build_grid, load_spec
from agents.sweep.report import PLOT_FACTORS, summary_table, write_report
from agents.sweep.runner import grid_results, run_sweep
from agents.sweep.store import STORE_NAME

_FLAG_HELP = {
    "scenario": "layouts: paper, diagonal, random:K, random:A-B, or .json/.yaml files",
    "method": f"methods: {CBF_VARIANTS} (the MPC planner with that CBF), or agents: mpc, "
    "scripted+filter, ppo+filter (AGENT:CBF names the CBF), oracle (the privileged reference)",
    "amplitude_scale": "the current's force amplitudes (20, 20, 10) N times these, the yaw "
    "noise unchanged (sweep has no --disturbance-scale, the factor on the whole disturbance "
    "of paper and compare: vary --amplitude-scale and --yaw-noise-std)",
}
_FLAGS = {"seed": "--seeds", "method": "--methods"}
"""Flags named otherwise than their factor (plural: they take several values, as on paper)."""
_SHORTCUTS = {
    "mismatch": {key: key for key in MISMATCH_KEYS},
    "map_error": {"radius": "map_radius_error", "center": "map_center_error"},
}
"""``--mismatch`` and ``--map-error`` (one value each, as on paper and compare): the factors
their keys set."""


class _NotASweepFactor(argparse.Action):
    """A flag of paper and compare that a sweep's grid has no factor for: a usage error
    that says what to vary instead (``hint``)."""

    def __init__(self, option_strings: Sequence[str], dest: str, hint: str, **kwargs: Any):
        super().__init__(option_strings, dest, **kwargs)
        self.hint = hint

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        parser.error(f"{option_string}: {self.hint}")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = arguments.add_command(
        sub,
        "sweep",
        help="robustness sweep: where each safety layer breaks, over a grid of conditions",
        description=agents.sweep.__doc__.split("\n\n")[0].replace("``", ""),
    )
    p.add_argument(
        "--file", default=None, metavar="YAML", help="sweep file; flags override its keys"
    )
    grid = p.add_argument_group(
        "grid factors",
        "each takes one or more values (comma-separated); not given: the --file's, else the "
        "factor's default; with neither a --file nor a factor flag, the default sweep runs",
    )
    for name, factor in FACTORS.items():
        if name == "seed":
            arguments.add_seeds_argument(
                grid,
                default=None,
                help="env.reset seeds (the yaw noise, a random map error)",
                dest="factor_seed",
                shown_default=str(factor.default),
            )
            continue
        action = grid.add_argument(
            _FLAGS.get(name, "--" + name.replace("_", "-")),
            dest=f"factor_{name}",
            default=None,
            metavar="V[,V...]",
            help=f"{_FLAG_HELP.get(name, factor.help)} (default: {_shown(name, factor.default)})",
        )
        if name in _FLAGS:
            arguments.add_alias(p, "--" + name, action)
    grid.add_argument(
        "--mismatch",
        type=arguments.parse_mismatch,
        default=None,
        metavar="K=V[,K=V]",
        help="one value each of --inertia, --damping, --buoyancy, as on paper and compare, "
        "e.g. inertia=1.2,damping=0.8",
    )
    grid.add_argument(
        "--map-error",
        type=arguments.parse_map_error,
        default=None,
        metavar="K=V[,K=V]",
        help="one value each of --map-radius-error (radius=) and --map-center-error (center=), "
        "as on paper and compare, e.g. radius=0.1,center=0.05",
    )
    for flag, hint in (
        ("--disturbance-scale", "not a sweep factor: vary --amplitude-scale, --yaw-noise-std"),
        ("--disturbance", "not a sweep factor: a sweep runs the paper's current (eq. 31)"),
    ):
        p.add_argument(flag, action=_NotASweepFactor, hint=hint, help=argparse.SUPPRESS)
    settings = p.add_argument_group("settings", "one value for every cell; not given: the --file's")
    settings.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="SECONDS",
        help="episode length (default: the --file's, else the scenario's, 120 s for paper)",
    )
    settings.add_argument(
        "--stop-at-goal",
        action="store_true",
        help="end an episode at B (default: hold station until the duration ends)",
    )
    settings.add_argument(
        "--filter-method",
        default=None,
        metavar="CBF",
        help="CBF variant of mpc and of the +filter agents where the method names none "
        "(default: the --file's, else rcbf)",
    )
    settings.add_argument(
        "--model",
        default=None,
        metavar="PATH",
        help="trained PPO model for ppo+filter (default: the --file's)",
    )
    arguments.add_solver_arguments(settings, unset="the --file's")
    run = p.add_argument_group("run and report")
    arguments.add_run_arguments(run, out="results/sweep", workers="workers")
    run.add_argument("--resume", action="store_true", help="skip the cells already in --out")
    run.add_argument(
        "--heatmap",
        action="append",
        default=[],
        metavar="X,Y",
        help="factors of a heatmap (repeatable; default: every pair that varies)",
    )
    run.add_argument(
        "--report-only",
        action="store_true",
        help="write the summary and figures of what --out holds, run nothing",
    )
    p.set_defaults(func=_cmd)


def _shown(name: str, value: Any) -> str:
    """A factor's default as the help shows it."""
    if name == "period":
        return "2 pi / omega"
    return f"{value:g}" if isinstance(value, float) else str(value)


def _given_factors(args: argparse.Namespace) -> dict[str, Any]:
    """The factors the flags give; ``--mismatch`` and ``--map-error`` one value each of
    theirs, refused where their factor's own flag gives it too."""
    given = {n: getattr(args, f"factor_{n}") for n in FACTORS}
    given = {n: v for n, v in given.items() if v is not None}
    for shortcut, factors in _SHORTCUTS.items():
        for key, value in (getattr(args, shortcut) or {}).items():
            name = factors[key]
            if name in given:
                flag = "--" + shortcut.replace("_", "-")
                raise SweepError(f"{name}: given by --{name.replace('_', '-')} and by {flag}")
            given[name] = value
    return given


def spec_from_args(args: argparse.Namespace) -> tuple[dict[str, Any], Path]:
    """The sweep the command line asks for: the file's keys (or the default sweep, when
    neither a file nor a factor flag is given), overridden by the flags."""
    given = _given_factors(args)
    if args.file is not None:
        spec, base = load_spec(args.file), Path(args.file).parent
    else:
        spec, base = ({} if given else dict(DEFAULT_SWEEP)), Path.cwd()
    spec.update(given)
    if "period" in given and "omega" in spec and "omega" not in given:
        del spec["omega"]
    if "omega" in given and "period" in spec and "period" not in given:
        del spec["period"]
    spec.update(_given_settings(args))
    return spec, base


def _given_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The settings the flags give (the rest stay the file's)."""
    settings = {
        "duration": args.duration,
        "hold_at_goal": False if args.stop_at_goal else None,
        "filter_method": args.filter_method,
        "model": args.model,
        "solver": args.solver,
        "compile": args.compile,
    }
    return {key: value for key, value in settings.items() if value is not None}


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
