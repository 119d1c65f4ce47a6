"""``auv-safe export-c``: the safety filter as a C library, with a replay that checks it.

Writes into ``--out`` the filter of the default scenario's problem (``--method``, default
``rcbf``) as C sources with a Makefile, the replay program and a recorded closed loop of the
Python filter projecting the go-to-goal law's proposals (:func:`safety.compiled.export.export_c`);
``make -C DIR check`` builds it with ``cc`` and replays the loop.
"""

from __future__ import annotations

import argparse

import gymnasium as gym


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export-c",
        help="the safety filter as a C library with a replay check",
        description=__doc__.splitlines()[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--out", required=True, help="directory to write the library into")
    p.add_argument("--method", default="rcbf", help="cbf, dcbf:GAMMA or rcbf")
    p.add_argument("--steps", type=int, default=2400, help="steps of the recorded loop, at most")
    p.add_argument("--seed", type=int, default=0, help="the recorded episode's seed")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import auv_gym  # noqa: F401  (registers AUVObstacle-v0)
    from agents.scripted import GoToGoalPolicy
    from safety.compiled.export import export_c

    env = gym.make("AUVObstacle-v0")
    policy = GoToGoalPolicy(env)
    done = export_c(
        args.out, env, args.method, lambda obs: policy.predict(obs)[0], steps=args.steps,
        seed=args.seed,
    )  # fmt: skip
    print(
        f"wrote the {args.method} filter ({done['key']}) and a {done['steps']}-step replay to "
        f"{done['out']}; build and check it with: make -C {done['out']} check"
    )
    return 0
