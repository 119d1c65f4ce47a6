"""Filtered env steps per second for a vector env of 16 envs in one process, on one core.

Three ways to filter the same 16 ``AUVObstacle-v0`` envs (the default scenario, seeds 0-15,
``rcbf``), all in one ``SyncVectorEnv`` and one process pinned to one core, with BLAS held
to one thread:

* ``VectorSafetyFilter``: the 16 proposals filtered in one call into the compiled step (a C
  loop over the envs' states);
* ``VecSafetyFilter``: the same over a stable-baselines3 ``DummyVecEnv`` of the 16 envs;
* 16 ``SafetyFilter``s with the compiled step, one C call each;
* 16 ``SafetyFilter``s with the Python step (``MPCConfig(step="python")``), the reference.

Each is driven by random proposals (uniform in [-1, 1]^4, seeded) and by the scripted
go-to-goal law, for ``--steps`` vector steps after ``--warmup``; printed: env steps per
second (wall and process CPU time) and the ratio to the Python step. Target: >= 4,000
filtered env steps per second for ``VectorSafetyFilter``.

    python benchmarks/bench_vector_filter.py [--envs 16] [--steps 150] [--core 0]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core: no BLAS threads
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv  # noqa: E402

import auv_gym  # noqa: E402, F401
from agents.scripted import GoToGoalPolicy  # noqa: E402
from safety import MPCConfig, SafetyFilter, VecSafetyFilter, VectorSafetyFilter  # noqa: E402


def build(kind: str, n: int):
    if kind == "VectorSafetyFilter":
        return VectorSafetyFilter(
            gym.vector.SyncVectorEnv([lambda: gym.make("AUVObstacle-v0")] * n), "rcbf"
        )
    if kind == "VecSafetyFilter (SB3)":
        return VecSafetyFilter(DummyVecEnv([lambda: gym.make("AUVObstacle-v0")] * n), "rcbf")
    step = "compiled" if kind.endswith("compiled") else "python"
    return gym.vector.SyncVectorEnv(
        [lambda: SafetyFilter(gym.make("AUVObstacle-v0"), "rcbf", MPCConfig(step=step))] * n
    )


def run(envs, proposer: str, n: int, steps: int, warmup: int) -> tuple[float, float]:
    """Env steps per second (wall, CPU) over ``steps`` vector steps after ``warmup``."""
    sb3 = isinstance(envs, VecEnv)
    if sb3:
        envs.seed(0)  # env i gets seed i, as below
        obs = envs.reset()
    else:
        obs, _ = envs.reset(seed=list(range(n)))
    rng = np.random.default_rng(0)
    policy = GoToGoalPolicy(gym.make("AUVObstacle-v0"))
    t0 = c0 = 0.0
    for k in range(warmup + steps):
        if k == warmup:
            t0, c0 = time.perf_counter(), time.process_time()
        if proposer == "random":
            actions = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
        else:
            actions = policy.predict(obs)[0]
        obs = envs.step(actions)[0]
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return n * steps / wall, n * steps / cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--steps", type=int, default=150, help="vector steps measured")
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--core", type=int, default=0, help="pin to this core (-1: no pinning)")
    args = ap.parse_args()
    if args.core >= 0 and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {args.core})
    kinds = (
        "VectorSafetyFilter",
        "VecSafetyFilter (SB3)",
        "SafetyFilter x N, compiled",
        "SafetyFilter x N, python",
    )
    results = {}
    for kind in kinds:
        envs = build(kind, args.envs)
        for proposer in ("random", "scripted"):
            results[kind, proposer] = run(envs, proposer, args.envs, args.steps, args.warmup)
        envs.close()
    print(f"{args.envs} envs, rcbf, {args.steps} vector steps each, one core")
    print(f"{'filter':28s} {'proposals':9s} | env steps/s (wall) | (CPU) | vs python")
    for (kind, proposer), (wall, cpu) in results.items():
        ref = results["SafetyFilter x N, python", proposer][0]
        print(f"{kind:28s} {proposer:9s} | {wall:18,.0f} | {cpu:5,.0f} | {wall / ref:8.1f}x")


if __name__ == "__main__":
    main()
