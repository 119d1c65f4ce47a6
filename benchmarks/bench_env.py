"""Env throughput: AUVObstacle-v0 against CartPole-v1, measured in the same run.

Prints steps per second (median of ``--repeats`` runs of ``--steps`` steps, actions drawn
once from a seeded action space and replayed) for the wrapped (``gym.make``) and unwrapped
envs, and the ratio unwrapped-AUV / unwrapped-CartPole, which depends less on the machine
than the raw figures. Episodes that end are reset inside the timed loop, as a trainer would.

    python benchmarks/bench_env.py [--steps 20000] [--repeats 5] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import time

import gymnasium as gym

import auv_gym  # noqa: F401  (registers AUVObstacle-v0)


def _actions(env: gym.Env, n: int, seed: int = 0) -> list:
    space = env.action_space
    space.seed(seed)
    return [space.sample() for _ in range(n)]


def steps_per_second(env: gym.Env, n_steps: int, repeats: int, seed: int = 0) -> float:
    """Median steps/s over ``repeats`` runs of ``n_steps`` precomputed actions."""
    actions = _actions(env, n_steps, seed)
    rates = []
    for _ in range(repeats):
        env.reset(seed=seed)
        step, reset = env.step, env.reset
        start = time.perf_counter()
        for a in actions:
            _, _, terminated, truncated, _ = step(a)
            if terminated or truncated:
                reset()
        rates.append(n_steps / (time.perf_counter() - start))
    return statistics.median(rates)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--profile", action="store_true", help="cProfile the unwrapped AUV step")
    args = parser.parse_args()

    if args.profile:
        env = gym.make("AUVObstacle-v0").unwrapped
        actions = _actions(env, args.steps)
        env.reset(seed=0)
        prof = cProfile.Profile()
        prof.enable()
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(15)
        return

    results = {}
    for env_id in ("AUVObstacle-v0", "CartPole-v1"):
        wrapped = gym.make(env_id)
        raw = gym.make(env_id).unwrapped
        results[(env_id, "gym.make")] = steps_per_second(wrapped, args.steps, args.repeats)
        results[(env_id, "unwrapped")] = steps_per_second(raw, args.steps, args.repeats)
        wrapped.close()
        raw.close()

    print(f"steps/s, median of {args.repeats} x {args.steps} steps")
    for (env_id, kind), rate in results.items():
        print(f"  {env_id:<16} {kind:<10} {rate:>10,.0f}")
    ratio = results[("AUVObstacle-v0", "unwrapped")] / results[("CartPole-v1", "unwrapped")]
    print(f"ratio unwrapped AUV / unwrapped CartPole: {ratio:.3f} (target >= 0.2)")


if __name__ == "__main__":
    main()
