"""Training throughput of ``auv-safe train`` behind the rcbf filter, against no filter.

Short runs of :func:`agents.ppo.trainer.train` with the recipe's defaults (its 4 envs)
except: the given budget of control steps (default 40,960), no pre-training phase (every
step filtered), no checkpoints, no progress bar; each with the envs in one process
(``--vec-env dummy``, the default) and spread over 2 worker processes (``--vec-env subproc
--n-workers 2``, one per core of this machine). Printed per run: env steps (0.05 s control
steps, each projected by the filter) per second of ``model.learn`` and the collision
episodes; then the ratios.

``model.learn``'s time includes its start: the workers' first reset, where each builds
(or loads from the compile cache) its solvers, 5-10 s here, paid once per training
however long it runs. So each configuration also runs a short budget (``--short``), and
the steady rate is the difference of the two runs' steps over the difference of their
times: what every step after the start costs.
Target: >= 2,500 filtered env steps/s on 2 cores with 2 workers.

    python benchmarks/bench_train_throughput.py [--steps 40960] [--short 10240]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from agents.ppo.policy import SETTINGS_FILE
from agents.ppo.settings import TrainSettings
from agents.ppo.trainer import train

CONFIGS = {"dummy": ("dummy", None), "2 workers": ("subproc", 2)}
"""The vector envs compared: (``vec_env``, ``n_workers``)."""


def run(steps: int, use_filter: bool, config: str, out: str) -> dict:
    vec_env, n_workers = CONFIGS[config]
    settings = TrainSettings(
        total_timesteps=steps,
        vec_env=vec_env,
        n_workers=n_workers,
        use_filter=use_filter,
        pretrain_fraction=0.0,
        checkpoint_freq=0,
        progress_bar=False,
        out=out,
        run_name_suffix=f"{vec_env}{n_workers or ''}",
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
    ap.add_argument("--steps", type=int, default=40_960)
    ap.add_argument("--short", type=int, default=10_240, help="the short run's budget")
    args = ap.parse_args()
    cases = [(config, f) for config in CONFIGS for f in (True, False)]
    with tempfile.TemporaryDirectory() as out:
        long = {c: run(args.steps, c[1], c[0], out) for c in cases}
        short = {c: run(args.short, c[1], c[0], out) for c in cases}
    steady = {
        c: (long[c]["steps"] - short[c]["steps"]) / (long[c]["wall"] - short[c]["wall"])
        for c in cases
    }
    print("| envs | filter | env steps/s | steady (after the start) | collision episodes |")
    print("|---|---|---|---|---|")
    for config, use_filter in cases:
        r = long[(config, use_filter)]
        print(
            f"| {config} | {'rcbf' if use_filter else 'none'} | {r['rate']:.0f} "
            f"({r['steps']} in {r['wall']:.1f} s) | {steady[(config, use_filter)]:.0f} "
            f"| {r['collision_episodes']} |"
        )
    for config in CONFIGS:
        ratio = steady[(config, False)] / steady[(config, True)]
        print(f"{config}: steady unfiltered / filtered {ratio:.2f}x")
    gain = steady[("2 workers", True)] / steady[("dummy", True)]
    print(f"filtered, steady: 2 workers / dummy {gain:.2f}x")


if __name__ == "__main__":
    main()
