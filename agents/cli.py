"""``auv-safe``: the project's command line.

auv-safe paper    the paper's comparison of CBF variants in the MPC planner (Fig. 1-4)
auv-safe compare  scripted, PPO and MPC agents, with and without the safety filter
auv-safe train    PPO with the safety filter in the loop
auv-safe sweep    robustness sweeps over a grid of conditions (Ray or a process pool)
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from agents.arguments import add_condition_arguments, add_names_argument, add_seeds_argument


def _add_paper(sub: argparse._SubParsersAction) -> None:
    from agents.paper import DEFAULT_METHODS
    from agents.video.recorder import add_video_arguments

    p = sub.add_parser("paper", help="the paper's comparison of CBF variants (Fig. 1-4)")
    add_names_argument(p, "--methods", DEFAULT_METHODS, "CBF variants: cbf, dcbf:GAMMA, rcbf")
    add_seeds_argument(p, help="seeds of the yaw noise")
    add_condition_arguments(p)
    p.add_argument("--out", default="results/paper", help="output folder")
    p.add_argument("--workers", type=int, default=None, help="processes (default: CPU count)")
    p.add_argument("--no-progress", action="store_true")
    add_video_arguments(p)
    p.set_defaults(func=_cmd_paper)


def _cmd_paper(args: argparse.Namespace) -> int:
    from agents.episode import BatchOptions, Conditions
    from agents.paper import run_paper, summary_table

    batch = BatchOptions.from_args(args)
    records = run_paper(args.methods, args.seeds, Conditions.from_args(args), batch, out=args.out)
    print(summary_table(records))
    print(f"wrote {args.out}/results.json, table.md and fig1-4 PNGs")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="auv-safe", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    _add_paper(sub)
    for extra in ("agents.compare", "agents.ppo.cli", "agents.sweep.cli"):
        try:
            module = __import__(extra, fromlist=["add_parser"])
        except ImportError:
            continue
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, TypeError) as exc:
        print(f"auv-safe {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
