"""Filter step time against the number of obstacles in the map (4 to 100).

The MPC holds a fixed number of obstacle slots (:mod:`safety.slots`), so its problem does
not grow with the map; what grows is the MHE's bound for every obstacle and the slot
selection, both vectorised NumPy. For each obstacle count, a random layout (seeded: the
4 spheres of a random scenario near the path, and the rest scattered around it) is
filtered: the rcbf ``SafetyFilter`` with its defaults, projecting the go-to-goal
controller's proposals. The counts are run in interleaved blocks, so that the machine's
load drifts over all of them alike. Printed: median and p99 of the filter's step
(``info["filter"]["solve_time"]``: MHE + slots + MPC) and the ratio of medians to 4
obstacles (target: 100 obstacles <= 1.3x), for the Python step and the compiled one
(``MPCConfig(step=...)``, both in the same run); the medians of its parts (MHE, MPC, the rest:
slot selection and glue) and the mean QP iterations, which grow with how many spheres are
near the path, not with the map's size; the slot overflows and solver failures.

    python benchmarks/bench_filter_scaling.py [--steps 600] [--counts 4 16 32 64 100] [--far 2]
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
    ap.add_argument("--steps", type=int, default=600, help="filtered steps per count")
    ap.add_argument("--counts", type=int, nargs="+", default=[4, 16, 32, 64, 100])
    ap.add_argument("--block", type=int, default=100, help="steps per interleaved block")
    ap.add_argument(
        "--paths", nargs="+", default=["python", "compiled"], help="the filter steps to run"
    )
    ap.add_argument(
        "--far",
        type=float,
        default=0.0,
        help="one layout for every count, its added spheres this far (m) from the path",
    )
    args = ap.parse_args()
    runs = {}
    for path in args.paths:
        for n in args.counts:
            scenario = layout(n, seed=0, far=args.far) if args.far else layout(n, seed=n)
            env = SafetyFilter(
                gym.make("AUVObstacle-v0", scenario=scenario), "rcbf", MPCConfig(step=path)
            )
            runs[path, n] = new_run(env)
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
    print(f"rcbf filter, {args.steps} steps per obstacle count and step, ms per step")
    print(
        f"{'step':8s} {'obstacles':>9s} | {'median':>7s} {'p99':>7s} | ratio | MHE    MPC    "
        "rest | QP iter | overflows | failures"
    )
    for (path, n), r in runs.items():
        base = np.median(runs[path, args.counts[0]]["t"])
        t = 1e3 * np.asarray(r["t"])
        mhe, mpc = (1e3 * float(np.median(r[k])) for k in ("mhe", "mpc"))
        rest = float(np.median(t - 1e3 * np.asarray(r["mhe"]) - 1e3 * np.asarray(r["mpc"])))
        print(
            f"{path:8s} {n:9d} | {np.median(t):7.3f} {np.percentile(t, 99):7.3f} | "
            f"{np.median(t) / (1e3 * base):5.2f} | {mhe:.3f}  {mpc:.3f}  {rest:.3f} | "
            f"{np.mean(r['qp_iterations']):7.1f} | {r['overflow']:9d} | {r['fail']:8d}"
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
