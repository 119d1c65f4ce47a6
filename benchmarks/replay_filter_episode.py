"""Replay a recorded episode's proposals through safety filters, and ask the oracle about it.

An episode is what ``benchmarks/record_collisions.py`` writes: a training episode behind
the filter that entered a sphere, with the policy's proposals, the reset's scenario and
options, the training env's arguments and the env's random state before the reset (the
yaw noise is the episode's own). The default, ``tests/data/vrcbf_training_episode.npz``, is
the one of ``auv-safe train --seed 106 --filter-method vrcbf``: the paper's layout from a
random start, the current's phase shifted, behind ``vrcbf``. Each filter projects the
same proposals from the same reset (open loop: the policy does not react to another
filter), in the training env's form (for that run a 0.5 m/s speed bound, 90 s, ending at
B). Printed per filter:
the least clearance, the steps whose rows could not hold, the warnings, the corrected
steps, and the warm steps whose RTI solve took more than one Gauss-Newton iteration (the
repair of :attr:`safety.ocp.ProblemSpec.repair_iterations`).

``--oracle-from K,...``: replay the filter that collided (``--oracle-behind``, by default
``vrcbf`` without the repair, the default episode's) up to step K, then let the oracle
(:mod:`agents.oracle`) drive from the state it reached: whether the collision was still
avoidable from there.

    python benchmarks/replay_filter_episode.py [--episode NPZ] [--oracle-from 1700,1710,1730]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import auv_gym  # noqa: F401  (registers AUVObstacle-v0)
from auv_gym.params import InputBounds
from auv_gym.scenario import Scenario
from safety import SafetyFilter
from safety.mpc import MPCConfig
from safety.report import CBF_SLACK_TOL

EPISODE = Path(__file__).resolve().parents[1] / "tests" / "data" / "vrcbf_training_episode.npz"

FILTERS: dict[str, tuple[str, MPCConfig]] = {
    "vrcbf (default)": ("vrcbf", MPCConfig()),
    "vrcbf, no repair": ("vrcbf", MPCConfig(repair_iterations=0)),
    "vrcbf, 2 iterations, no repair": ("vrcbf", MPCConfig(rti_iterations=2, repair_iterations=0)),
    "vrcbf, ipopt": ("vrcbf", MPCConfig(solver="ipopt")),
    "rcbf": ("rcbf", MPCConfig()),
}


@dataclasses.dataclass(frozen=True)
class RecordedEpisode:
    """An episode as ``benchmarks/record_collisions.py`` writes it."""

    proposals: np.ndarray
    """(T, 4) normalised actions, as the policy proposed them."""
    scenario: Scenario
    options: dict[str, Any]
    """The reset's other options (the current's shift and scale, the success radius)."""
    env: dict[str, Any]
    """The training env's arguments (``record_collisions.env_record``)."""
    seed: int | None
    rng_state: dict[str, Any] | None
    """The env's ``np_random`` state before an unseeded reset."""
    method: str
    source: str


def load_episode(path: str | Path = EPISODE) -> RecordedEpisode:
    data = np.load(path)
    meta = json.loads(str(data["meta"]))
    return RecordedEpisode(
        data["proposals"], Scenario.from_dict(meta["scenario"]), meta["options"], meta["env"],
        meta["seed"], meta["rng_state"], meta["method"], meta["source"],
    )  # fmt: skip


def make_filtered(episode: RecordedEpisode, method: str, config: MPCConfig) -> SafetyFilter:
    """The training env behind ``method``, its random state the episode's."""
    args = dict(episode.env)
    speed_max = args.pop("speed_max", None)
    if speed_max is not None:
        args["bounds"] = InputBounds(speed_max=speed_max)
    if args.get("max_episode_steps") is None:
        args.pop("max_episode_steps", None)
    env = gym.make("AUVObstacle-v0", **args)
    filtered = SafetyFilter(env, method=method, mpc_config=config)
    if episode.rng_state is not None:
        rng = np.random.Generator(np.random.PCG64())
        rng.bit_generator.state = episode.rng_state
        env.unwrapped.np_random = rng
    return filtered


def replay(
    episode: RecordedEpisode,
    method: str = "vrcbf",
    config: MPCConfig = MPCConfig(),
    steps: int | None = None,
) -> tuple[dict[str, Any], SafetyFilter, dict[str, Any]]:
    """The proposals (the first ``steps``, default all) through the filter: the counts,
    the filtered env and the last step's info."""
    filtered = make_filtered(episode, method, config)
    options = {**episode.options, "scenario": episode.scenario}
    _, info = filtered.reset(seed=episode.seed, options=options)
    out: dict[str, Any] = {"least clearance (m)": np.inf, "rows failed": 0, "warnings": 0}
    out.update({"corrected": 0, "repaired steps": 0})
    for k, action in enumerate(episode.proposals[:steps]):
        *_, terminated, truncated, info = filtered.step(action)
        report = info["filter"]
        out["least clearance (m)"] = min(out["least clearance (m)"], info["min_clearance"])
        out["rows failed"] += int(report["cbf_slack"] > CBF_SLACK_TOL)
        out["warnings"] += int(bool(report["warning"]))
        out["corrected"] += int(bool(report["intervened"]))
        out["repaired steps"] += int(k > 0 and report["mpc_iterations"] > 1)  # the first: cold
        if terminated or truncated:
            break
    return out, filtered, info


COLLIDED = "vrcbf, no repair"
"""The filter the default episode collided behind (the ``vrcbf`` filter before its repair)."""


def oracle_from(
    episode: RecordedEpisode, k: int, behind: str = COLLIDED, horizon_steps: int = 300
) -> float:
    """Least clearance when the oracle drives from step ``k`` of the replay behind the
    filter ``behind`` (a key of :data:`FILTERS`), until B, the episode's end, or
    ``horizon_steps`` more steps."""
    from agents.oracle import OraclePolicy

    method, config = FILTERS[behind]
    _, filtered, info = replay(episode, method, config, steps=k)
    env = filtered.env  # the plant, no filter
    oracle = OraclePolicy(env)
    oracle.reset({**info, "scenario": episode.scenario})
    obs, least = None, np.inf
    for _ in range(horizon_steps):
        action, _ = oracle.predict(obs, info=info)
        obs, _, terminated, truncated, info = env.step(action)
        least = min(least, info["min_clearance"])
        if terminated or truncated:
            break
    return least


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episode", default=str(EPISODE))
    ap.add_argument("--oracle-from", default="", help="steps K,... to hand the oracle over at")
    ap.add_argument(
        "--oracle-behind",
        default=COLLIDED,
        choices=list(FILTERS),
        help="the filter whose replay the oracle takes over (default: %(default)s)",
    )
    args = ap.parse_args()
    episode = load_episode(args.episode)
    print(f"{episode.source}; {len(episode.proposals)} proposals")
    columns = None
    for name, (method, config) in FILTERS.items():
        out, *_ = replay(episode, method, config)
        if columns is None:
            columns = list(out)
            print("| filter | " + " | ".join(columns) + " |")
            print("|---" * (len(columns) + 1) + "|")
        if config.solver != "rti":  # ipopt iterates to convergence on every step
            out["repaired steps"] = "-"
        cells = [
            f"{v:+.3f}" if c.startswith("least") else str(v)
            for c, v in ((c, out[c]) for c in columns)
        ]
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)
    for k in [int(s) for s in args.oracle_from.split(",") if s]:
        least = oracle_from(episode, k, args.oracle_behind)
        print(f"oracle from step {k} (t = {k * 0.05:.2f} s) behind {args.oracle_behind!r}: "
              f"least clearance {least:+.3f} m", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
