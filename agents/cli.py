"""auv-safe: the project's command line.

auv-safe paper    the paper's comparison of CBF variants in the MPC planner (Fig. 1-4)
auv-safe compare  scripted, PPO and MPC agents, with and without the safety filter
auv-safe train    PPO or SAC with the safety filter in the loop
auv-safe sweep    robustness sweeps over a grid of conditions (Ray or a process pool)

paper, compare and sweep take the same flags for the same thing (--seeds, --scenario,
--disturbance-scale, --mismatch, --map-error, --duration, --solver, --no-compile, --workers,
--backend, --address, --out, --no-progress), and train those of them that a training run has
(--seed, one; --scenario, --disturbance-scale, --solver, --no-compile, --out, --no-progress);
auv-safe COMMAND --help lists each command's flags with their defaults.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import import_module


@dataclass(frozen=True)
class Command:
    """A subcommand: its name, its one-line help, the module that registers it."""

    name: str
    help: str
    module: str
    """Imported to register the command (its ``add_parser(subparsers)``)."""


COMMANDS = (
    Command("paper", "the paper's comparison of CBF variants (Fig. 1-4)", "agents.paper"),
    Command("compare", "all agents, with and without the safety filter", "agents.compare"),
    Command("train", "PPO or SAC with the safety filter in the loop", "agents.ppo.cli"),
    Command(
        "sweep",
        "robustness sweep: where each safety layer breaks, over a grid of conditions",
        "agents.sweep.cli",
    ),
    Command("export-c", "the safety filter as a C library with a replay check", "agents.export_c"),
)

PIP_NAMES = {
    "yaml": "pyyaml",
    "PIL": "pillow",
    "stable_baselines3": "stable-baselines3",
    "imageio_ffmpeg": "imageio-ffmpeg",
    "ray": "'auv-safe-gym[ray]'",
    "sklearn": "scikit-learn",
}
"""Import names whose pip package is named otherwise."""


def missing_dependency(command: str, exc: ImportError) -> str:
    """What ``auv-safe COMMAND`` says when its import failed: the missing module and the
    pip command that installs it."""
    missing = exc.name if isinstance(exc, ModuleNotFoundError) and exc.name else None
    if missing is None:
        return f"auv-safe {command} cannot be imported: {exc}"
    top = missing.split(".")[0]
    if top in ("agents", "auv_gym", "safety"):  # a module of this project
        return f"auv-safe {command} cannot be imported: {exc} (reinstall: pip install -e .)"
    return f"auv-safe {command} needs {top}: pip install {PIP_NAMES.get(top, top)}"


def _register(sub: argparse._SubParsersAction, command: Command) -> None:
    """Register ``command``; one whose import fails stays listed, as a command that says
    which dependency is missing."""
    try:
        import_module(command.module).add_parser(sub)
    except ImportError as exc:
        message = missing_dependency(command.name, exc)
        p = sub.add_parser(
            command.name, help=f"{command.help} [unavailable: {message}]", add_help=False
        )
        p.set_defaults(func=_unavailable(message), unavailable=message)


def _unavailable(message: str) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        print(message, file=sys.stderr)
        return 1

    return run


def package_version() -> str:
    """The installed distribution's version, else the source tree's."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("auv-safe-gym")
    except PackageNotFoundError:
        import auv_gym

        return auv_gym.__version__


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="auv-safe", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        _register(sub, command)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if getattr(args, "unavailable", None):  # its own flags are unknown here: say what is missing
        return args.func(args)
    if extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, TypeError) as exc:
        print(f"auv-safe {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
