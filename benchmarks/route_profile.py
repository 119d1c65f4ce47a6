"""Where a trained policy spends its time to B: the route it drives on the default scenario.

Each policy (a shipped name or a run folder), deterministic, behind the filter of its
training, on the default scenario's episode seeds; per episode the time to B, the length of
the path driven until B, how deep it dives (the lowest z), the least clearance to each
sphere, and the share of the steps the filter corrected. Printed as a table (the medians
over the seeds), and with ``--out`` one JSON line per policy.

    python benchmarks/route_profile.py --policy ppo_rcbf --policy ppo_rcbf_ghosts --seeds 0-9
    python benchmarks/route_profile.py --policy ghosts=runs/ghosts/RUN --seeds 0-9 --out r.jsonl
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.arguments import parse_seeds
from agents.evaluate import EpisodeRecord, rollout
from agents.ppo.policy import SHIPPED_MODELS, TrainedPolicy


def route(record: EpisodeRecord) -> dict[str, Any]:
    """The route figures of one episode: up to B where it was reached, else the whole run."""
    steps = record.steps
    if record.time_to_goal is not None:
        steps = int(np.searchsorted(record.t, record.time_to_goal - 1e-9)) + 1
    path = record.states[: steps + 1, :3]
    corrected = np.asarray(record.intervened[:steps], bool)
    return {
        "time_to_goal": record.time_to_goal,
        "path_length": float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()),
        "lowest_z": float(path[:, 2].min()),
        "least_clearance": [float(c) for c in record.clearance[: steps + 1].min(axis=0)],
        "corrected": float(corrected.mean()) if corrected.size else 0.0,
        "collided": bool(record.collisions),
    }


def profile(policy: TrainedPolicy, seeds: Sequence[int]) -> list[dict[str, Any]]:
    """:func:`route` of ``policy`` on the default scenario's ``seeds``."""
    env = policy.make_eval_env()
    try:
        return [{"seed": seed, **route(rollout(env, policy, seed=seed))} for seed in seeds]
    finally:
        env.close()


def named_policy(text: str) -> tuple[str, Path]:
    """``ppo_rcbf`` (a shipped policy) or ``NAME=RUN_FOLDER``."""
    if text in SHIPPED_MODELS:
        return text, SHIPPED_MODELS[text]
    name, sep, path = text.partition("=")
    if not sep or not name or not path:
        raise argparse.ArgumentTypeError(
            f"--policy takes a shipped policy ({', '.join(SHIPPED_MODELS)}) or NAME=RUN_FOLDER, "
            f"got {text!r}"
        )
    return name, Path(path)


def summary(name: str, episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """The medians over one policy's episodes (time to B over those that reached it)."""
    reached = [e["time_to_goal"] for e in episodes if e["time_to_goal"] is not None]
    clear = np.array([e["least_clearance"] for e in episodes])
    return {
        "policy": name,
        "episodes": len(episodes),
        "reached": len(reached),
        "time_to_goal": float(np.median(reached)) if reached else None,
        "path_length": float(np.median([e["path_length"] for e in episodes])),
        "lowest_z": float(np.median([e["lowest_z"] for e in episodes])),
        "least_clearance": [float(c) for c in np.median(clear, axis=0)],
        "corrected": float(np.median([e["corrected"] for e in episodes])),
        "collided": sum(e["collided"] for e in episodes),
    }


def table(rows: list[dict[str, Any]]) -> str:
    """A Markdown table of :func:`summary` rows."""
    n = len(rows[0]["least_clearance"]) if rows else 0
    spheres = " | ".join(f"O{i + 1} (m)" for i in range(n))
    lines = [
        f"| policy | reached B | time to B (s) | path to B (m) | lowest z (m) | {spheres} "
        "| corrected | collided |",
        "|---" * (7 + n) + "|",
    ]
    for r in rows:
        time = "-" if r["time_to_goal"] is None else f"{r['time_to_goal']:.1f}"
        clear = " | ".join(f"{c:+.3f}" for c in r["least_clearance"])
        lines.append(
            f"| {r['policy']} | {r['reached']}/{r['episodes']} | {time} | {r['path_length']:.2f} "
            f"| {r['lowest_z']:+.2f} | {clear} | {100 * r['corrected']:.1f} % | {r['collided']} |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", type=named_policy, action="append", required=True)
    parser.add_argument("--seeds", type=parse_seeds, default=parse_seeds("0-9"))
    parser.add_argument("--out", type=Path, help="append one JSON line per policy")
    args = parser.parse_args(argv)
    rows = []
    for name, path in args.policy:
        episodes = profile(TrainedPolicy(path), args.seeds)
        rows.append(summary(name, episodes))
        if args.out is not None:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            with args.out.open("a") as fh:
                fh.write(json.dumps({**rows[-1], "run": str(path), "runs": episodes}) + "\n")
    print("Medians over the default scenario's seeds, behind the filter of each training:\n")
    print(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
