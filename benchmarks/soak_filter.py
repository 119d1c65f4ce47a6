"""Soak test of the safety filter: many episodes on random layouts, nothing may break.

``--episodes`` filtered episodes (default 200) of the rcbf ``SafetyFilter`` with its
defaults, a new random layout at every reset (``scenario="random"``, seeded), alternating
random proposals (uniform in the action box) and the scripted go-to-goal controller, each
episode up to ``--max-steps`` steps (default 1200, 60 s). Printed: exceptions (any is a
failure), solver failures and fallbacks (counted from ``info["filter"]``), slot overflows,
collisions, the step time, and the memory after the first 10 episodes and at the end (a
leak shows as growth): the resident set from ``/proc`` and, with ``--trace-allocations``,
the Python allocations still alive (``tracemalloc``, which slows every step: read the step
time from a run without it), with the source lines that grew most. The step times go into
an array allocated before the first measurement, so that the soak's own bookkeeping does not
count as growth (a list of 240,000 floats alone takes about 7 MiB).

    python benchmarks/soak_filter.py [--episodes 200] [--max-steps 1200] [--trace-allocations]
"""

from __future__ import annotations

import argparse
import traceback
import tracemalloc
from collections import Counter
from pathlib import Path

import gymnasium as gym
import numpy as np

import auv_gym  # noqa: F401
from agents.scripted import GoToGoalPolicy, RandomPolicy
from safety import SafetyFilter


def rss_mib() -> float:
    """Resident memory of this process (MiB), from /proc."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--max-steps", type=int, default=1200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--trace-allocations",
        action="store_true",
        help="also count the Python allocations alive (tracemalloc; slows the steps)",
    )
    args = ap.parse_args()
    env = SafetyFilter(gym.make("AUVObstacle-v0", scenario="random"), method="rcbf")
    proposers = [RandomPolicy(env.action_space, seed=args.seed), GoToGoalPolicy(env)]
    exceptions, fallbacks = [], Counter()
    failures = overflows = collided = steps = 0
    times = np.full(args.episodes * args.max_steps, np.nan)  # allocated before any measurement
    rss: dict[int, float] = {}
    snapshots: dict[int, tracemalloc.Snapshot] = {}
    if args.trace_allocations:
        tracemalloc.start()
    for episode in range(args.episodes):
        policy = proposers[episode % 2]
        try:
            obs, _ = env.reset(seed=args.seed + episode)
            if hasattr(policy, "reset"):
                policy.reset()
            hit = False
            for _ in range(args.max_steps):
                action, _ = policy.predict(obs)
                obs, _, term, trunc, info = env.step(action)
                f = info["filter"]
                times[steps] = f["solve_time"]
                steps += 1
                failures += not f["success"]
                if f["fallback"] is not None:
                    fallbacks[f["fallback"]] += 1
                overflows += f["slot_overflow"]
                hit |= info["collision"]
                if term or trunc:
                    break
            collided += hit
        except Exception:  # noqa: BLE001 - the soak counts every exception
            exceptions.append((episode, traceback.format_exc()))
        if episode + 1 in (10, args.episodes):
            rss[episode + 1] = rss_mib()
            if args.trace_allocations:
                snapshots[episode + 1] = tracemalloc.take_snapshot().filter_traces(
                    [tracemalloc.Filter(False, tracemalloc.__file__)]
                )
    t = 1e3 * times[:steps]
    print(f"{args.episodes} episodes, {steps} filtered steps (random and scripted proposals)")
    print(f"exceptions: {len(exceptions)}")
    for episode, text in exceptions[:3]:
        print(f"  episode {episode}:\n{text}")
    print(f"solver failures: {failures} (fallbacks {dict(fallbacks)}), slot overflows: {overflows}")
    print(f"episodes with a collision: {collided}")
    print(f"filter step: median {np.median(t):.3f} ms, p99 {np.percentile(t, 99):.3f} ms")
    first, last = rss.get(10, float("nan")), rss.get(args.episodes, float("nan"))
    print(
        f"RSS after 10 episodes {first:.1f} MiB, after {args.episodes}: {last:.1f} MiB "
        f"(growth {last - first:+.1f} MiB)"
    )
    if 10 in snapshots and args.episodes in snapshots and args.episodes > 10:
        early, late = snapshots[10], snapshots[args.episodes]
        live = lambda snap: sum(st.size for st in snap.statistics("filename"))  # noqa: E731
        print(
            f"Python allocations alive after 10 episodes {live(early) / 2**20:.2f} MiB, after "
            f"{args.episodes}: {live(late) / 2**20:.2f} MiB "
            f"(growth {(live(late) - live(early)) / 2**20:+.2f} MiB); largest growth:"
        )
        for stat in late.compare_to(early, "lineno")[:5]:
            print(f"  {stat}")


if __name__ == "__main__":
    main()
