"""Replay a recorded episode's proposals through safety filters, and ask the oracle about it.

The episode (``tests/data/vrcbf_training_episode.npz``) is a PPO training episode behind the
``vrcbf`` filter that entered a sphere: the policy's proposals, the reset's options (the
paper's layout from a random start, the current's phase shifted) and the env's random state
before the reset, so that the yaw noise is the episode's own. Each filter projects the same
proposals from the same reset (open loop: the policy does not react to another filter), in
the training env's form (its 0.5 m/s speed bound, 90 s, ending at B). Printed per filter:
the least clearance, the steps whose rows could not hold, the warnings, the corrected
steps, and the warm steps whose RTI solve took more than one Gauss-Newton iteration (the
repair of :attr:`safety.ocp.ProblemSpec.repair_iterations`).

``--oracle-from K,...``: replay the default filter up to step K, then let the oracle
(:mod:`agents.oracle`) drive from the state it reached: whether the collision was still
avoidable from there.

    python benchmarks/replay_filter_episode.py [--episode NPZ] [--oracle-from 1600,1700,1710]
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
from auv_gym.scenario import make_scenario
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
    proposals: np.ndarray
    """(T, 4) normalised actions, as the policy proposed them."""
    options: dict[str, Any]
    """The reset's options."""
    rng_state: dict[str, Any]
    """The env's ``np_random`` state before the reset."""
    source: str


def load_episode(path: str | Path = EPISODE) -> RecordedEpisode:
    data = np.load(path)
    meta = json.loads(str(data["meta"]))
    scenario = dataclasses.replace(make_scenario("paper"), start=tuple(meta["start"]))
    options = {
        "scenario": scenario,
        "current_time_shift": meta["current_time_shift"],
        "disturbance_scale": meta["disturbance_scale"],
        "goal_tolerance": meta["goal_tolerance"],
    }
    return RecordedEpisode(data["proposals"], options, meta["rng_state"], meta["source"])


def make_filtered(episode: RecordedEpisode, method: str, config: MPCConfig) -> SafetyFilter:
    """The training env's form, behind ``method``, reset as the episode was."""
    env = gym.make(
        "AUVObstacle-v0",
        terminate_on_goal=True,
        bounds=InputBounds(speed_max=0.5),
        max_episode_steps=len(episode.proposals),
    )
    filtered = SafetyFilter(env, method=method, mpc_config=config)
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
    _, info = filtered.reset(options=dict(episode.options))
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


def oracle_from(episode: RecordedEpisode, k: int, horizon_steps: int = 300) -> float:
    """Least clearance when the oracle drives from step ``k`` of the default filter's replay
    (until B, the episode's end, or ``horizon_steps`` more steps)."""
    from agents.oracle import OraclePolicy

    _, filtered, info = replay(episode, steps=k)
    env = filtered.env  # the plant, no filter
    oracle = OraclePolicy(env)
    oracle.reset({**info, "scenario": episode.options["scenario"]})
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
        print(f"oracle from step {k} (t = {k * 0.05:.2f} s): least clearance "
              f"{oracle_from(episode, k):+.3f} m", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
