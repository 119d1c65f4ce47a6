"""The command-line grammar shared by the ``auv-safe`` subcommands and the benchmarks.

One spelling per concept, on every command that has it:

* :func:`add_seeds_argument` / :func:`parse_seeds`: ``--seeds 0 1 2``, ``--seeds 0-9``,
  ``--seeds 0,3,5`` and mixtures (``--seeds 0-2 7``) all give a flat list of seeds.
* :func:`add_condition_arguments`: ``--scenario`` (:func:`parse_scenario`: ``paper``,
  ``diagonal``, ``random:K``, ``random:A-B``, a file), ``--disturbance``,
  ``--disturbance-scale``, ``--duration``, ``--mismatch`` (:func:`parse_mismatch`),
  ``--map-error`` (:func:`parse_map_error`), ``--solver``, ``--no-compile``; read back by
  :meth:`agents.episode.Conditions.from_args`.
* :func:`add_run_arguments`: ``--out``, ``--workers``, ``--backend``, ``--address``,
  ``--no-progress``: where the results go and how the episodes are run.
* :func:`parse_names`: a comma-separated list (``cbf,dcbf:0.1,rcbf``), blanks dropped.

An older spelling stays accepted through :func:`add_alias`: hidden from ``--help`` (which
names the canonical flag), listed in the command's epilog. :class:`HelpFormatter` shows each
option's default. Each parser raises :class:`argparse.ArgumentTypeError` with a message naming
what was wrong, so argparse reports it as a usage error of the option.
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Sequence
from typing import Any

from agents.episode import MISMATCH_KEYS, scenario_layouts

MAP_ERROR_KEYS = ("radius", "center")
"""The keys of ``--map-error``: the map's radius scale error and centre error std (m)."""

ALIASES_HEAD = "Older spellings, still accepted: "

Parser = argparse.ArgumentParser | argparse._ArgumentGroup
"""What options are added to: a parser or one of its argument groups."""

_STATES_DEFAULT = re.compile(r"\(default|default:")


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Each option's help ends with its default, unless the help already states it
    ("(default ..." or "default: ...") or there is nothing to show (None, an unset flag)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (
            _STATES_DEFAULT.search(text)
            or not action.option_strings
            or default is None
            or default is False
            or default == argparse.SUPPRESS
        ):
            return text
        return f"{text} (default: %(default)s)"


def add_command(
    sub: argparse._SubParsersAction, name: str, help: str, description: str | None = None
) -> argparse.ArgumentParser:
    """A subcommand's parser, with :class:`HelpFormatter` (defaults shown)."""
    return sub.add_parser(
        name, help=help, description=description or help, formatter_class=HelpFormatter
    )


def add_alias(
    parser: argparse.ArgumentParser, alias: str, canonical: argparse.Action, note: str = ""
) -> None:
    """Accept ``alias`` as another spelling of the option ``canonical`` (same destination,
    type and choices), hidden from the help; the parser's epilog lists it."""
    kwargs: dict[str, Any] = dict(dest=canonical.dest, default=argparse.SUPPRESS)
    if isinstance(canonical, argparse.BooleanOptionalAction):
        kwargs["action"] = argparse.BooleanOptionalAction
    elif canonical.nargs == 0:
        kwargs.update(action="store_const", const=canonical.const)
    else:
        kwargs.update(
            action=type(canonical),
            type=canonical.type,
            nargs=canonical.nargs,
            choices=canonical.choices,
            metavar=canonical.metavar,
        )
    parser.add_argument(alias, help=argparse.SUPPRESS, **kwargs)
    note_alias(parser, f"{alias} ({note or canonical.option_strings[0]})")


def note_alias(parser: argparse.ArgumentParser, text: str) -> None:
    """List an older spelling in the parser's epilog."""
    if parser.epilog and parser.epilog.startswith(ALIASES_HEAD):
        parser.epilog += f"; {text}"
    else:
        parser.epilog = ALIASES_HEAD + text


def positive_int(text: str) -> int:
    """An integer >= 1 (``--workers``)."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def non_negative_int(text: str) -> int:
    """An integer >= 0 (``--random-scenarios``)."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return value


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
    parser: Parser,
    default: Sequence[int] | None = (0,),
    help: str = "seeds",
    *,
    dest: str = "seeds",
    shown_default: str | None = None,
) -> argparse.Action:
    """Add ``--seeds`` taking one or more of ``N``, ``N-M``, ``N,M,...``; ``shown_default``:
    what the help says the default is (the seeds themselves when not given)."""
    shown = shown_default or " ".join(map(str, default or ()))
    return parser.add_argument(
        "--seeds",
        nargs="+",
        type=parse_seeds,
        action=_FlattenSeeds,
        dest=dest,
        default=None if default is None else list(default),
        metavar="SEEDS",
        help=f"{help}: e.g. 0 1 2, 0-9 or 0,3,5 (default: {shown})",
    )


def parse_scenario(text: str) -> str:
    """``paper``, ``diagonal``, ``random:K``, ``random:A-B`` or a file, as given; a bad
    ``random:`` form is refused here, a name or a file when it is loaded."""
    text = str(text).strip()
    if not text:
        raise argparse.ArgumentTypeError("no scenario given")
    try:
        scenario_layouts(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def parse_mismatch(text: str) -> dict[str, float]:
    """``"inertia=1.2,damping=0.8"`` -> {"inertia": 1.2, "damping": 0.8} (positive scales)."""
    out: dict[str, float] = {}
    for key, scale in _key_values(text, MISMATCH_KEYS, "mismatch").items():
        if not scale > 0:
            raise argparse.ArgumentTypeError(
                f"bad mismatch '{key}={scale:g}': use {'=, '.join(MISMATCH_KEYS)}= with a "
                "positive number"
            )
        out[key] = scale
    return out


def parse_map_error(text: str) -> dict[str, float]:
    """``"radius=0.1,center=0.05"`` -> {"radius": 0.1, "center": 0.05}: the safety layer's
    map has radii ``(1 + radius)`` times the true ones (radius > -1) and centres off by
    N(0, center^2) m per axis (center >= 0)."""
    out = _key_values(text, MAP_ERROR_KEYS, "map error")
    if out.get("radius", 0.0) <= -1:
        raise argparse.ArgumentTypeError(f"bad map error radius={out['radius']:g}: must be > -1")
    if out.get("center", 0.0) < 0:
        raise argparse.ArgumentTypeError(f"bad map error center={out['center']:g}: must be >= 0")
    return out


def _key_values(text: str, keys: Sequence[str], what: str) -> dict[str, float]:
    """``"k=v,k=v"`` with keys among ``keys`` and finite numbers, else a usage error."""
    out: dict[str, float] = {}
    for part in filter(None, (p.strip() for p in str(text).split(","))):
        key, sep, value = part.partition("=")
        try:
            number = float(value) if sep else math.nan
        except ValueError:
            number = math.nan
        if key.strip() not in keys or not math.isfinite(number):
            raise argparse.ArgumentTypeError(
                f"bad {what} {part!r}: use {'=, '.join(keys)}= with a number"
            )
        out[key.strip()] = number
    if not out:
        raise argparse.ArgumentTypeError(f"no {what} in {text!r}: use {'=, '.join(keys)}=")
    return out


def add_names_argument(
    parser: Parser, flag: str, default: Sequence[str], what: str
) -> argparse.Action:
    """Add ``flag`` taking a comma-separated list of names (:func:`parse_names`)."""
    return parser.add_argument(
        flag,
        type=parse_names,
        default=list(default),
        metavar="NAMES",
        help=f"comma-separated {what} (default: {','.join(default)})",
    )


def parse_names(text: str) -> list[str]:
    """``"cbf, dcbf:0.1,rcbf"`` -> ["cbf", "dcbf:0.1", "rcbf"]."""
    names = [n.strip() for n in str(text).split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"no names in {text!r}")
    return names


SCENARIO_HELP = (
    "paper, diagonal, random:K (the layout drawn from seed K), random:A-B (the layouts A to B, "
    "each run with every seed), or a .json/.yaml file"
)


def add_condition_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of :class:`agents.episode.Conditions` (read back by
    :meth:`~agents.episode.Conditions.from_args`): one declaration for every command that
    runs episodes."""
    from auv_gym.disturbances import DISTURBANCES

    parser.add_argument(
        "--scenario", type=parse_scenario, default="paper", metavar="SCENARIO", help=SCENARIO_HELP
    )
    parser.add_argument("--scenario-seed", type=int, default=None, help=argparse.SUPPRESS)
    note_alias(parser, "--scenario random (random:0)")
    note_alias(parser, "--scenario random --scenario-seed K (random:K)")
    parser.add_argument(
        "--disturbance",
        choices=tuple(DISTURBANCES),
        default="paper",
        help="the disturbance: paper (the current of eq. 31 with yaw noise), none or constant",
    )
    parser.add_argument(
        "--disturbance-scale",
        type=float,
        default=1.0,
        metavar="S",
        help="factor on the whole disturbance, yaw noise included",
    )
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="SECONDS",
        help="episode length (default: the scenario's, 120 s for paper)",
    )
    parser.add_argument(
        "--mismatch",
        type=parse_mismatch,
        default=None,
        metavar="K=V[,K=V]",
        help=f"plant against model, scale factors of {', '.join(MISMATCH_KEYS)}, e.g. "
        "inertia=1.2,damping=0.8 (default: none)",
    )
    parser.add_argument(
        "--map-error",
        type=parse_map_error,
        default=None,
        metavar="K=V[,K=V]",
        help="the safety layer's map against the true obstacles: radius=R (radii times 1 + R), "
        "center=C (centres off by N(0, C^2) m per axis, drawn at reset), e.g. "
        "radius=0.1,center=0.05 (default: exact)",
    )
    add_solver_arguments(parser)


def add_solver_arguments(parser: Parser, unset: str | None = None) -> None:
    """``--solver rti|ipopt`` and ``--no-compile``: how the safety layer's MPC is solved.

    ``unset``: the options default to None (not given: the caller's own setting, which
    ``unset`` names for the help), e.g. a sweep file's keys.
    """
    from safety.mpc import SOLVERS

    parser.add_argument(
        "--solver",
        choices=SOLVERS,
        default=None if unset else "rti",
        help="the safety layer's MPC solver: rti (real-time iteration) or ipopt (the exact "
        "reference, about 10x slower)" + (f" (default: {unset}, else rti)" if unset else ""),
    )
    parser.add_argument(
        "--no-compile",
        dest="compile",
        action="store_false",
        default=None if unset else True,
        help="run the solvers in CasADi's virtual machine instead of compiled C (compiled "
        "libraries are cached; the first build of a problem takes about 20 s)"
        + (f" (default: {unset}, else compiled)" if unset else " (default: compiled)"),
    )


def add_run_arguments(parser: Parser, out: str, workers: str = "worker processes") -> None:
    """``--out``, ``--workers``, ``--backend``, ``--address``, ``--no-progress``: where the
    results go and how the episodes run (:class:`agents.backend.BackendSpec`)."""
    from agents.backend import add_backend_arguments

    parser.add_argument("--out", default=out, metavar="DIR", help="output folder")
    parser.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        metavar="N",
        help=f"{workers} (default: one per CPU core, at most one per run)",
    )
    add_backend_arguments(parser)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


__all__ = [
    "MAP_ERROR_KEYS",
    "MISMATCH_KEYS",
    "HelpFormatter",
    "add_alias",
    "add_command",
    "add_condition_arguments",
    "add_names_argument",
    "add_run_arguments",
    "add_seeds_argument",
    "add_solver_arguments",
    "non_negative_int",
    "note_alias",
    "parse_map_error",
    "parse_mismatch",
    "parse_names",
    "parse_scenario",
    "parse_seeds",
    "positive_int",
]
