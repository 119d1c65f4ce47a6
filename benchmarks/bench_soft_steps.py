"""The filter's step where its rows cannot all hold: the soft QP's cost.

Beyond the thrust envelope (a random layout at 1.5x the paper's current) the hard QP of the
real-time step is infeasible on some steps and its slack form is solved as well (one slack
for every CBF row and every speed axis: 88 more variables for N = K = 8). The default
scenario has no such step, so ``bench_safety.py`` does not see them. This runs the rcbf
filter on the scripted go-to-goal proposals in closed loop, once per step path, and prints
the step's median and p99 over all steps and over the soft ones (``info["filter"]["soft"]``),
with the QP iterations.

    python benchmarks/bench_soft_steps.py [--scenario random:93] [--disturbance-scale 1.5]
        [--seed 7] [--steps 2400]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import auv_gym  # noqa: F401  (registers AUVObstacle-v0)
from agents.episode import load_scenario
from agents.scripted import GoToGoalPolicy
from safety import MPCConfig, SafetyFilter


def closed_loop(step: str, args: argparse.Namespace) -> dict[str, np.ndarray]:
    env = gym.make(
        "AUVObstacle-v0",
        scenario=load_scenario(args.scenario),
        disturbance_scale=args.disturbance_scale,
        terminate_on_goal=False,
    )
    env = SafetyFilter(env, "rcbf", MPCConfig(step=step))
    obs, _ = env.reset(seed=args.seed)
    policy = GoToGoalPolicy(env)
    times, soft, iterations = [], [], []
    for _ in range(args.steps):
        action = policy.predict(obs)[0]
        t0 = time.perf_counter()
        obs, _, terminated, truncated, info = env.step(action)
        times.append(time.perf_counter() - t0)
        soft.append(bool(info["filter"]["soft"]))
        iterations.append(int(info["filter"]["qp_iterations"]))
        if terminated or truncated:
            break
    env.close()
    return {"ms": 1e3 * np.array(times), "soft": np.array(soft), "it": np.array(iterations)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="random:93")
    ap.add_argument("--disturbance-scale", type=float, default=1.5)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--steps", type=int, default=2400)
    args = ap.parse_args()
    print(
        f"rcbf filter, {args.scenario} at {args.disturbance_scale}x, seed {args.seed}, "
        f"go-to-goal proposals, up to {args.steps} steps (env.step wall time, ms)"
    )
    print("| step path | steps / soft | all: median / p99 | soft: median / p99 | QP iterations, "
          "hard / soft steps (mean) |")  # fmt: skip
    print("|---|---|---|---|---|")
    for step in ("compiled", "python"):
        r = closed_loop(step, args)
        ms, soft, it = r["ms"], r["soft"], r["it"]
        soft_ms = ms[soft] if soft.any() else np.array([np.nan])
        print(
            f"| {step} | {ms.size} / {int(soft.sum())} | "
            f"{np.median(ms):.3f} / {np.percentile(ms, 99):.3f} | "
            f"{np.median(soft_ms):.3f} / {np.percentile(soft_ms, 99):.3f} | "
            f"{it[~soft].mean():.1f} / {it[soft].mean() if soft.any() else float('nan'):.1f} |"
        )


if __name__ == "__main__":
    main()
