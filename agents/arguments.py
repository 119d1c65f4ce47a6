"""Command-line argument types shared by the ``auv-safe`` subcommands and the benchmarks.

* :func:`add_seeds_argument` / :func:`parse_seeds`: ``--seeds 0 1 2``, ``--seeds 0-9``,
  ``--seeds 0,3,5`` and mixtures (``--seeds 0-2 7``) all give a flat list of seeds.
* :func:`parse_mismatch`: ``inertia=1.2,damping=0.8`` -> the env's ``model_mismatch``.
* :func:`parse_names`: a comma-separated list (``cbf,dcbf:0.1,rcbf``), blanks dropped.

Each raises :class:`argparse.ArgumentTypeError` with a message naming what was wrong, so
argparse reports it as a usage error of the option.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from typing import Any

from agents.episode import MISMATCH_KEYS


def parse_seeds(text: str) -> list[int]:
    """``"0-9"``, ``"0,3,5"``, ``"4"`` or ``"0-1, 7"`` -> a list of seeds (ranges inclusive)."""
    seeds: list[int] = []
    for part in (p.strip() for p in str(text).split(",")):
        if not part:
            continue
        lo, sep, hi = part.partition("-")
        try:
            first, last = (int(lo), int(hi)) if sep else (int(part), int(part))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"bad seed {part!r} in {text!r}: use N, N-M or N,M,... (non-negative integers)"
            ) from None
        if last < first:
            raise argparse.ArgumentTypeError(f"empty seed range {part!r}: {lo} > {hi}")
        seeds.extend(range(first, last + 1))
    if not seeds:
        raise argparse.ArgumentTypeError(f"no seeds in {text!r}")
    return seeds


class _FlattenSeeds(argparse.Action):
    """``nargs="+"`` of :func:`parse_seeds` lists, flattened; replaces the default."""

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        setattr(namespace, self.dest, [seed for group in values for seed in group])


def add_seeds_argument(
    parser: argparse.ArgumentParser,
    default: Sequence[int] = (0,),
    help: str = "seeds",
) -> None:
    """Add ``--seeds`` taking one or more of ``N``, ``N-M``, ``N,M,...``."""
    parser.add_argument(
        "--seeds",
        nargs="+",
        type=parse_seeds,
        action=_FlattenSeeds,
        default=list(default),
        metavar="SEEDS",
        help=f"{help}: e.g. 0 1 2, 0-9 or 0,3,5 (default: {' '.join(map(str, default))})",
    )


def parse_mismatch(text: str) -> dict[str, float]:
    """``"inertia=1.2,damping=0.8"`` -> {"inertia": 1.2, "damping": 0.8} (positive scales)."""
    out: dict[str, float] = {}
    for part in filter(None, (p.strip() for p in str(text).split(","))):
        key, sep, value = part.partition("=")
        try:
            scale = float(value) if sep else math.nan
        except ValueError:
            scale = math.nan
        if key not in MISMATCH_KEYS or not (math.isfinite(scale) and scale > 0):
            raise argparse.ArgumentTypeError(
                f"bad mismatch {part!r}: use {'=, '.join(MISMATCH_KEYS)}= with a positive number"
            )
        out[key] = scale
    return out


def add_names_argument(
    parser: argparse.ArgumentParser, flag: str, default: Sequence[str], what: str
) -> None:
    """Add ``flag`` taking a comma-separated list of names (:func:`parse_names`)."""
    parser.add_argument(
        flag,
        type=parse_names,
        default=list(default),
        help=f"comma-separated {what} (default: {','.join(default)})",
    )


def parse_names(text: str) -> list[str]:
    """``"cbf, dcbf:0.1,rcbf"`` -> ["cbf", "dcbf:0.1", "rcbf"]."""
    names = [n.strip() for n in str(text).split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"no names in {text!r}")
    return names


def add_condition_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of :class:`agents.episode.Conditions` (read back by
    :meth:`~agents.episode.Conditions.from_args`): one declaration for every command that
    runs episodes."""
    parser.add_argument(
        "--scenario",
        default="paper",
        help="paper, diagonal, random (the layout of --scenario-seed), random:K, or a "
        ".json/.yaml file (default paper)",
    )
    parser.add_argument(
        "--scenario-seed", type=int, default=None, help="seed of a random layout (default 0)"
    )
    parser.add_argument(
        "--disturbance", default="paper", help="paper (eq. 31), none or constant (default paper)"
    )
    parser.add_argument(
        "--disturbance-scale",
        type=float,
        default=1.0,
        help="factor on the whole disturbance (default 1)",
    )
    parser.add_argument(
        "--duration", type=float, default=None, help="seconds (default: the scenario's)"
    )
    parser.add_argument(
        "--mismatch",
        type=parse_mismatch,
        default=None,
        help="plant vs model, e.g. inertia=1.2,damping=0.8 (scale factors)",
    )
    add_solver_arguments(parser)


def add_solver_arguments(parser: argparse.ArgumentParser) -> None:
    """``--solver rti|ipopt`` and ``--no-compile``: how the safety layer's MPC is solved."""
    from safety.mpc import SOLVERS

    parser.add_argument(
        "--solver",
        choices=SOLVERS,
        default="rti",
        help="the MPC's solver: rti (real-time iteration, the default) or ipopt (the exact "
        "reference, ~10x slower)",
    )
    parser.add_argument(
        "--no-compile",
        dest="compile",
        action="store_false",
        help="run the solvers in CasADi's virtual machine instead of compiled C (compiled "
        "libraries are cached; the first build of a problem takes ~20 s)",
    )


__all__ = [
    "MISMATCH_KEYS",
    "add_condition_arguments",
    "add_names_argument",
    "add_seeds_argument",
    "add_solver_arguments",
    "parse_mismatch",
    "parse_names",
    "parse_seeds",
]
