"""Benchmark: PPO trained behind the RCBF safety filter, against the MPC planner.

Trains PPO with the filter in the loop (settings of ``agents/hyperparams/ppo.yml``, budget
overridable with ``--timesteps``), then evaluates the deterministic policy on the default
scenario with the filter over ``--seeds`` and prints the budget (env steps, wall time),
success rate, collision rate, mean return and interventions per episode; then the same for
``MPCPolicy(env, "rcbf")`` on the same seeds. Target: B reached in >= 80% of the episodes
with no collision.

    python benchmarks/bench_ppo.py --timesteps 20000 --n-envs 2 --vec-env subproc --residual
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import auv_gym  # noqa: F401
from agents.evaluate import rollout
from agents.train_ppo import TrainedPolicy, TrainSettings, train


def evaluate(make_env: Any, policy_for: Any, seeds: list[int]) -> dict[str, Any]:
    rows = []
    for seed in seeds:
        env = make_env()
        start = time.perf_counter()
        rec = rollout(env, policy_for(env), seed)
        s = rec.summary()
        s["wall_s"] = time.perf_counter() - start
        rows.append(s)
        print(
            f"  seed {seed}: reached={s['reached_goal']} t={s['time_to_goal']} "
            f"collided={s['collided']} return={s['return']:.1f} "
            f"interventions={s['interventions']} failures={s['solver_failures']} "
            f"({s['wall_s']:.0f} s)",
            flush=True,
        )
        env.close()
    ok = [r["reached_goal"] and not r["collided"] for r in rows]
    return {
        "episodes": len(rows),
        "success_rate": float(np.mean([r["reached_goal"] for r in rows])),
        "success_without_collision_rate": float(np.mean(ok)),
        "collision_rate": float(np.mean([r["collided"] for r in rows])),
        "mean_return": float(np.mean([r["return"] for r in rows])),
        "interventions_per_episode": float(np.mean([r["interventions"] for r in rows])),
        "solver_failures_per_episode": float(np.mean([r["solver_failures"] for r in rows])),
        "mean_time_to_goal_s": float(
            np.mean([r["time_to_goal"] for r in rows if r["time_to_goal"] is not None] or [np.nan])
        ),
        "eval_wall_s": float(sum(r["wall_s"] for r in rows)),
    }


def print_block(title: str, res: dict[str, Any]) -> None:
    print(f"\n== {title}")
    for key, value in res.items():
        print(f"  {key:32s} {value:.3f}" if isinstance(value, float) else f"  {key:32s} {value}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timesteps", type=int, default=None, help="default: ppo.yml's n_timesteps")
    ap.add_argument("--n-envs", type=int, default=None)
    ap.add_argument("--vec-env", choices=["dummy", "subproc"], default="dummy")
    ap.add_argument("--residual", action="store_true", help="residual PPO on GoToGoalPolicy")
    ap.add_argument("--method", default="rcbf")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seeds", default="0-9", help="evaluation seeds, e.g. 0-9")
    ap.add_argument("--out", default="runs/bench_ppo")
    ap.add_argument("--skip-mpc", action="store_true")
    ap.add_argument("--compile", action="store_true", help="compile the filter's solvers")
    ap.add_argument("--intervention-penalty", type=float, default=0.0)
    args = ap.parse_args()
    lo, _, hi = args.seeds.partition("-")
    seeds = list(range(int(lo), int(hi or lo) + 1))

    settings = TrainSettings(
        seed=args.seed,
        total_timesteps=args.timesteps,
        n_envs=args.n_envs,
        vec_env=args.vec_env,
        use_filter=True,
        filter_method=args.method,
        residual=args.residual,
        compile=args.compile,
        intervention_penalty=args.intervention_penalty,
        out=args.out,
        progress_bar=False,
    )
    start = time.perf_counter()
    model_path = train(settings)
    wall = time.perf_counter() - start
    record = json.loads((model_path.parent / "settings.json").read_text())
    steps = record["env_steps"]
    print(f"== training: {record['run_name']}")
    print(
        f"  env steps {steps}, wall {wall:.0f} s, {steps / wall:.1f} env steps/s "
        f"(n_envs {record['resolved_n_envs']}, {settings.vec_env})"
    )
    print(f"  last rollout safety metrics: {record['safety_metrics_last']}")

    policy = TrainedPolicy(model_path)
    ppo = evaluate(lambda: policy.make_eval_env("paper"), lambda env: policy, seeds)
    print_block(
        f"PPO ({record['run_name']}) + {args.method} filter, paper scenario, seeds {args.seeds}",
        ppo,
    )
    results = {"training": {"env_steps": steps, "wall_s": wall}, "ppo": ppo}
    if not args.skip_mpc:
        from agents.mpc_policy import MPCPolicy

        mpc = evaluate(
            lambda: gym.make("AUVObstacle-v0"), lambda env: MPCPolicy(env, args.method), seeds
        )
        print_block(f"MPC planner ({args.method}), paper scenario, seeds {args.seeds}", mpc)
        results["mpc"] = mpc
    target = ppo["success_without_collision_rate"]
    print(
        f"\ntarget: >= 0.80 of episodes reach B without collision; PPO: {target:.2f} "
        f"({'met' if target >= 0.8 else f'short by {0.8 - target:.2f}'})"
    )
    out = Path(model_path.parent / "bench_results.json")
    out.write_text(json.dumps(results, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
