"""Per-step cost of the safety filter for each CBF variant, in one run.

One closed loop per variant on the default scenario (``AUVObstacle-v0``, seed 0, the
paper's current): the scripted go-to-goal controller proposes, the Python reference of
the filter (``SafetyController``, RTI, compiled functions) projects. Printed per variant,
in ms: the whole filter step (MHE + slots + MPC; median, p95, p99), its MPC part, the QP's
size, the steps whose CBF rows needed slack and the early warnings. The ratio column is
each variant's median over rcbf's, measured in the same run (the machine is shared: read
the ratios, not the absolute numbers, across runs).

    python benchmarks/bench_methods.py [--steps 1200] [--methods rcbf,vrcbf,...]
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import numpy as np

import auv_gym  # noqa: F401  (registers AUVObstacle-v0)
from agents.scripted import GoToGoalPolicy
from safety.controller import SafetyController, Task

METHODS = ("cbf", "dcbf:0.1", "rcbf", "vrcbf", "dobcbf:0.1")


def closed_loop(method: str, steps: int) -> dict[str, float]:
    """The filter with ``method`` projecting go-to-goal on the default scenario."""
    env = gym.make("AUVObstacle-v0")
    base = env.unwrapped
    obs, info = env.reset(seed=0)
    t0 = time.perf_counter()
    ctrl = SafetyController.for_env(base, method, "filter")
    build = time.perf_counter() - t0
    ctrl.reset(info["measurement"], Task.from_info(info))
    proposer = GoToGoalPolicy(env)
    tau_max = base.bounds.tau_max_array
    step_s, mpc_s, slack, warnings = [], [], 0, 0
    for _ in range(steps):
        action, _ = proposer.predict(obs)
        st = ctrl.step(info["measurement"], u_prop=action * tau_max, u_applied=info["tau"])
        step_s.append(st.solve_time)
        mpc_s.append(st.solution.solve_time)
        slack += st.cbf_slack > 1e-6
        warnings += st.warning
        obs, _, term, trunc, info = env.step(st.tau / tau_max)
        if term or trunc:
            break
    env.close()
    ms = np.asarray(step_s) * 1e3
    return {
        "build_s": build,
        "steps": len(step_s),
        "median": float(np.median(ms)),
        "p95": float(np.percentile(ms, 95)),
        "p99": float(np.percentile(ms, 99)),
        "mpc_median": float(np.median(mpc_s) * 1e3),
        "variables": ctrl.mpc.size["variables"],
        "rows": ctrl.mpc.size["rows"],
        "lookahead": ctrl.spec.lookahead,
        "slack_steps": int(slack),
        "warnings": int(warnings),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1200)
    parser.add_argument("--methods", default=",".join(METHODS))
    args = parser.parse_args()
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    rows = {m: closed_loop(m, args.steps) for m in methods}
    ref = rows.get("rcbf", next(iter(rows.values())))["median"]
    print(
        "| method | look-ahead (s) | QP variables / rows | step ms median / p95 / p99 | "
        "MPC ms median | x rcbf | rows needed slack | warnings | steps |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for m, r in rows.items():
        print(
            f"| {m} | {r['lookahead']:.2f} | {r['variables']} / {r['rows']} | "
            f"{r['median']:.3f} / {r['p95']:.3f} / {r['p99']:.3f} | {r['mpc_median']:.3f} | "
            f"{r['median'] / ref:.2f} | {r['slack_steps']} | {r['warnings']} | {r['steps']} |"
        )
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"\n{os.cpu_count()} cores, load average {load:.2f} at the end of the run")


if __name__ == "__main__":
    main()
