"""Training throughput of ``auv-safe train`` behind the rcbf filter, against no filter.

Two short runs of :func:`agents.train_ppo.train` with the recipe's defaults except: the
given budget of control steps (default 20,000), 2 ``SubprocVecEnv`` workers (one per core
of this machine), no pre-training phase (every step filtered), no checkpoints, no progress
bar. Printed per run: env steps (0.05 s control steps, each projected by the filter) per
second of ``model.learn`` and the collision episodes; then the ratio.
Target (issue 7): >= 600 filtered env steps/s on 2 cores.

    python benchmarks/bench_train_throughput.py [--steps 20000]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from agents.train_ppo import SETTINGS_FILE, TrainSettings, train


def run(steps: int, use_filter: bool, out: str) -> dict:
    settings = TrainSettings(
        total_timesteps=steps,
        n_envs=2,
        vec_env="subproc",
        use_filter=use_filter,
        pretrain_fraction=0.0,
        checkpoint_freq=0,
        progress_bar=False,
        out=out,
        run_name_suffix="filter" if use_filter else "nofilter",
    )
    model = train(settings)
    record = json.loads((Path(model).parent / SETTINGS_FILE).read_text())
    phase = record["phases"][-1]
    return {
        "steps": phase["env_steps"],
        "wall": phase["wall_s"],
        "rate": phase["env_steps"] / phase["wall_s"],
        "collision_episodes": phase["collision_episodes"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20_000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as out:
        results = {f: run(args.steps, f, out) for f in (True, False)}
    for use_filter, r in results.items():
        label = "with the rcbf filter" if use_filter else "without the filter"
        print(
            f"{label:22s}: {r['steps']} env steps in {r['wall']:.1f} s = {r['rate']:.0f} "
            f"env steps/s; collision episodes {r['collision_episodes']}"
        )
    print(f"ratio unfiltered / filtered: {results[False]['rate'] / results[True]['rate']:.2f}x")


if __name__ == "__main__":
    main()
