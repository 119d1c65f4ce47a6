"""Filter step time against the number of obstacles in the map (4 to 100).

The MPC holds a fixed number of obstacle slots (:mod:`safety.slots`), so its problem does
not grow with the map; what grows is the MHE's bound for every obstacle and the slot
selection. The question is what the map's size costs, so every count filters the same base
layouts: layout s is the seeded random scenario s (4 spheres near the path A-B), and the
map of n obstacles is that layout grown by n - 4 spheres scattered around it (seeded too,
so each map holds the smaller ones: 16 spheres are the first 12 added of 32). An added
sphere may land near the path and make the problem near it harder; ``--far D`` keeps every
added sphere D metres from the straight path, so the problem near the path stays that of 4.
For each count and layout the rcbf ``SafetyFilter`` with its defaults projects the
go-to-goal controller's proposals; the runs step in interleaved blocks, so the machine's
load drifts over all of them alike. Printed per count: median and p99 of the filter's step
(``info["filter"]["solve_time"]``: MHE + slots + MPC) over all its layouts' steps and the
ratio of medians to the first count (target: 100 obstacles <= 1.3x of 4), for the Python
step and the compiled one (``MPCConfig(step=...)``, both in the same run); the medians of
its parts (MHE, MPC, the rest: slot selection and glue), the mean QP iterations (which
follow how many spheres are near the path, not the map's size), the slot overflows and the
solver failures.

    python benchmarks/bench_filter_scaling.py [--steps 1200] [--layouts 8] \\
        [--counts 4 16 32 64 100] [--far 2]
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import auv_gym  # noqa: F401
from agents.scripted import GoToGoalPolicy
from auv_gym.scenario import Scenario, random_scenario
from safety import MPCConfig, SafetyFilter


def segment_distance(c: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Distance from c to the segment a-b."""
    t = np.clip(np.dot(c - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    return float(np.linalg.norm(c - (a + t * (b - a))))


def layout(n: int, seed: int, far: float = 0.0) -> Scenario:
    """The seeded random layout of 4 spheres near the path A-B, plus n - 4 spheres
    (radii 0.2-0.5 m) scattered uniformly within 6 m of the path's bounding box, none
    overlapping another or within 0.5 m of A or B; with ``far`` > 0 only where their
    surface stays ``far`` metres from the straight path (the map grows, the problem near
    the path does not)."""
    rng = np.random.default_rng(seed)
    scenario = random_scenario(rng, min(n, 4))
    data = scenario.to_dict()
    start, goal = np.asarray(scenario.start[:3]), np.asarray(scenario.goal)
    lo, hi = np.minimum(start, goal) - 6.0, np.maximum(start, goal) + 6.0
    spheres = [(np.asarray(o["center"]), o["radius"]) for o in data["obstacles"]]
    while len(spheres) < n:
        c, r = rng.uniform(lo, hi), rng.uniform(0.2, 0.5)
        if far and segment_distance(c, start, goal) - r < far:
            continue
        if all(np.linalg.norm(c - p) - r >= 0.5 for p in (start, goal)) and all(
            np.linalg.norm(c - c2) >= r + r2 + 0.2 for c2, r2 in spheres
        ):
            spheres.append((c, r))
    data["obstacles"] = [{"center": c.tolist(), "radius": r} for c, r in spheres]
    return Scenario.from_dict(data)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1200, help="filtered steps per count and layout")
    ap.add_argument("--layouts", type=int, default=8, help="base layouts (seeds 0 to L-1)")
    ap.add_argument("--counts", type=int, nargs="+", default=[4, 16, 32, 64, 100])
    ap.add_argument("--block", type=int, default=100, help="steps per interleaved block")
    ap.add_argument(
        "--paths", nargs="+", default=["python", "compiled"], help="the filter steps to run"
    )
    ap.add_argument(
        "--far",
        type=float,
        default=0.0,
        help="keep the added spheres this far (m) from the straight path",
    )
    args = ap.parse_args()
    runs = {}
    for path in args.paths:
        for n in args.counts:
            for seed in range(args.layouts):
                scenario = layout(n, seed=seed, far=args.far)
                env = SafetyFilter(
                    gym.make("AUVObstacle-v0", scenario=scenario), "rcbf", MPCConfig(step=path)
                )
                runs[path, n, seed] = new_run(env)
    for _ in range(0, args.steps, args.block):
        for r in runs.values():
            env, policy = r["env"], r["policy"]
            for _ in range(args.block):
                action, _ = policy.predict(r["obs"])
                r["obs"], _, term, trunc, info = env.step(action)
                f = info["filter"]
                r["t"].append(f["solve_time"])
                r["mhe"].append(f["mhe_time"])
                r["mpc"].append(f["mpc_time"])
                r["qp_iterations"].append(f["qp_iterations"])
                r["fail"] += not f["success"]
                r["overflow"] += f["slot_overflow"]
                if term or trunc:
                    r["obs"], _ = env.reset(seed=len(r["t"]))
    print(
        f"rcbf filter, {args.steps} steps per obstacle count, layout and step, "
        f"{args.layouts} layouts"
        + (f", added spheres >= {args.far} m from the path" if args.far else "")
        + ", ms per step"
    )
    print(
        f"{'step':8s} {'obstacles':>9s} | {'median':>7s} {'p99':>7s} | ratio | MHE    MPC    "
        "rest | QP iter | overflows | failures"
    )
    pooled = {
        (path, n): {
            k: np.concatenate([runs[path, n, s][k] for s in range(args.layouts)])
            for k in ("t", "mhe", "mpc", "qp_iterations")
        }
        for path in args.paths
        for n in args.counts
    }
    for (path, n), r in pooled.items():
        base = np.median(pooled[path, args.counts[0]]["t"])
        t, mhe, mpc = (1e3 * r[k] for k in ("t", "mhe", "mpc"))
        rest = float(np.median(t - mhe - mpc))
        fail = sum(runs[path, n, s]["fail"] for s in range(args.layouts))
        overflow = sum(runs[path, n, s]["overflow"] for s in range(args.layouts))
        print(
            f"{path:8s} {n:9d} | {np.median(t):7.3f} {np.percentile(t, 99):7.3f} | "
            f"{np.median(t) / (1e3 * base):5.2f} | {np.median(mhe):.3f}  {np.median(mpc):.3f}  "
            f"{rest:.3f} | {np.mean(r['qp_iterations']):7.1f} | {overflow:9d} | {fail:8d}"
        )
    print("the layouts apart (what the path asks of the QP, at the first count):")
    for path in args.paths:
        per_layout = [runs[path, args.counts[0], s] for s in range(args.layouts)]
        medians = [1e3 * float(np.median(r["t"])) for r in per_layout]
        iterations = [float(np.mean(r["qp_iterations"])) for r in per_layout]
        print(
            f"{path:8s} median {min(medians):.3f}-{max(medians):.3f} ms, "
            f"mean QP iterations {min(iterations):.1f}-{max(iterations):.1f}"
        )


def new_run(env: SafetyFilter) -> dict:
    obs, _ = env.reset(seed=0)
    return {
        "env": env,
        "obs": obs,
        "policy": GoToGoalPolicy(env),
        "t": [],
        "mhe": [],
        "mpc": [],
        "qp_iterations": [],
        "fail": 0,
        "overflow": 0,
    }


if __name__ == "__main__":
    main()
