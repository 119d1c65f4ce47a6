"""Training throughput of ``auv-safe train`` behind the rcbf filter, against no filter.

Two short runs of :func:`agents.ppo.trainer.train` with the recipe's defaults except: the
given budget of control steps (default 20,000), 2 ``SubprocVecEnv`` workers (one per core
of this machine), no pre-training phase (every step filtered), no checkpoints, no progress
bar. Printed per run: env steps (0.05 s control steps, each projected by the filter) per
second of ``model.learn`` and the collision episodes; then the ratio.

``model.learn``'s time includes its start: the workers' first reset, where each builds
(or loads from the compile cache) its solvers, 5-10 s here, paid once per training
however long it runs. So each configuration also runs a short budget (``--short``), and
the steady rate is the difference of the two runs' steps over the difference of their
times: what every step after the start costs.
Target: >= 600 filtered env steps/s on 2 cores.

    python benchmarks/bench_train_throughput.py [--steps 20480] [--short 5120]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from agents.ppo.policy import SETTINGS_FILE
from agents.ppo.settings import TrainSettings
from agents.ppo.trainer import train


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
    ap.add_argument("--steps", type=int, default=20_480)
    ap.add_argument("--short", type=int, default=5_120, help="the short run's budget")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as out:
        results = {f: run(args.steps, f, out) for f in (True, False)}
        short = {f: run(args.short, f, out) for f in (True, False)}
    steady = {}
    for use_filter, r in results.items():
        label = "with the rcbf filter" if use_filter else "without the filter"
        q = short[use_filter]
        steady[use_filter] = (r["steps"] - q["steps"]) / (r["wall"] - q["wall"])
        print(
            f"{label:22s}: {r['steps']} env steps in {r['wall']:.1f} s = {r['rate']:.0f} "
            f"env steps/s; collision episodes {r['collision_episodes']}; "
            f"{q['steps']} steps in {q['wall']:.1f} s; steady rate {steady[use_filter]:.0f} "
            "env steps/s"
        )
    print(f"ratio unfiltered / filtered: {results[False]['rate'] / results[True]['rate']:.2f}x")
    print(f"steady ratio unfiltered / filtered: {steady[False] / steady[True]:.2f}x")


if __name__ == "__main__":
    main()
