"""Benchmark: PPO trained behind the RCBF safety filter, against the MPC planner.

Trains PPO with the project's recipe (``TrainSettings`` defaults and
``agents/hyperparams/ppo.yml``; ``--timesteps``, ``--residual`` and ``--seed`` override it),
or loads a trained model (``--model``; ``--model shipped`` for the policy in
``agents/models/``), then evaluates the deterministic policy on seeds 0-9 of the default
scenario and on ``--random`` unseen random layouts, with the filter and without it, and
prints the budget (env steps, wall time, the filter's share), the collisions during
training, success and collision rates, mean return and interventions per episode; then the
MPC planner on the same seeds. Target: B reached in >= 80% of the default scenario's
episodes and >= 70% of the random layouts, with no collision.

    python benchmarks/bench_ppo.py --seed 100                 # train the recipe (~45 min)
    python benchmarks/bench_ppo.py --model shipped --random 50
    python benchmarks/bench_ppo.py --residual --timesteps 25000 --skip-mpc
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
from agents.ppo.policy import DEFAULT_MODEL, TrainedPolicy
from agents.ppo.settings import TrainSettings
from agents.ppo.trainer import train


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
    ap.add_argument("--model", default=None, help="evaluate this model (or 'shipped'), no training")
    ap.add_argument("--timesteps", type=int, default=None, help="default: ppo.yml's n_timesteps")
    ap.add_argument("--residual", action="store_true", help="residual PPO on GoToGoalPolicy")
    ap.add_argument("--seed", type=int, default=100, help="training seed (layouts 0-49 unseen)")
    ap.add_argument("--seeds", default="0-9", help="evaluation seeds, e.g. 0-9")
    ap.add_argument("--random", type=int, default=10, help="unseen random layouts (random:K)")
    ap.add_argument("--out", default="runs/bench_ppo")
    ap.add_argument("--skip-mpc", action="store_true")
    args = ap.parse_args()
    lo, _, hi = args.seeds.partition("-")
    seeds = list(range(int(lo), int(hi or lo) + 1))

    if args.model is None:
        settings = TrainSettings(
            seed=args.seed,
            total_timesteps=args.timesteps,
            residual=args.residual,
            out=args.out,
            progress_bar=False,
        )
        model_path = train(settings)
    else:
        model_path = DEFAULT_MODEL if args.model == "shipped" else Path(args.model)
    policy = TrainedPolicy(model_path)
    record = json.loads((policy.path.parent / "settings.json").read_text())
    steps, wall = record["env_steps"], record["train_wall_s"]
    print(f"== training: {record['run_name']}")
    print(f"  env steps {steps}, wall {wall:.0f} s, {steps / wall:.1f} env steps/s")
    for phase in record.get("phases", []):
        share = phase.get("filter_time_s", 0.0) / max(phase["wall_s"], 1e-9)
        print(
            f"  phase {'with' if phase['use_filter'] else 'without'} the filter: "
            f"{phase['env_steps']} steps in {phase['wall_s']:.0f} s, filter {share:.0%} of it, "
            f"{phase['collision_episodes']} collided episodes, "
            f"{phase['steps_inside_obstacles']:.0f} steps inside obstacles"
        )

    from agents.episode import load_scenario as _scenario

    families = {"paper": [("paper", s) for s in seeds]}
    families["random"] = [(_scenario(f"random:{k}"), k) for k in range(args.random)]
    results: dict[str, Any] = {"training": {"env_steps": steps, "wall_s": wall}}
    for use_filter in (True, False):
        for family, episodes in families.items():
            if not episodes:
                continue
            it = iter(episodes)
            res = evaluate(
                lambda it=it, f=use_filter: _next_env(policy, it, f),
                lambda env: policy,
                [seed for _, seed in episodes],
            )
            label = f"{family}, {'with' if use_filter else 'without'} the filter"
            print_block(f"PPO ({record['run_name']}), {label}", res)
            results[f"ppo/{family}/{'filter' if use_filter else 'no-filter'}"] = res
    if not args.skip_mpc:
        from agents.mpc_policy import MPCPolicy

        mpc = evaluate(lambda: gym.make("AUVObstacle-v0"), lambda env: MPCPolicy(env), seeds)
        print_block(f"MPC planner (rcbf), paper scenario, seeds {args.seeds}", mpc)
        results["mpc"] = mpc
    for family, target in (("paper", 0.8), ("random", 0.7)):
        res = results.get(f"ppo/{family}/filter")
        if res:
            got = res["success_without_collision_rate"]
            verdict = "met" if got >= target else f"short by {target - got:.2f}"
            print(
                f"target {family}: >= {target:.2f} reach B without collision; {got:.2f} ({verdict})"
            )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_results.json").write_text(json.dumps(results, indent=2))
    print(f"wrote {out / 'bench_results.json'}")


def _next_env(policy: TrainedPolicy, episodes: Any, use_filter: bool) -> gym.Env:
    scenario, _ = next(episodes)
    return policy.make_eval_env(scenario, use_filter=use_filter)


if __name__ == "__main__":
    main()
