"""Sweep backends: speed-up from 1 to 2 workers, and the per-cell overhead of Ray against the
process pool, measured in the same run.

1. Overhead: ``--items`` trivial items (a function that returns a row-sized dict at once)
   through each backend, with 1 and 2 workers; the wall time per item is what the backend
   adds to a cell (dispatch, pickling, the result's way back). Median of ``--repeats``.
2. Speed-up: ``--cells`` real cells of ``--duration`` s (the paper layout, rcbf and cbf,
   amplitude scales), all through the process pool and Ray with 1 and then 2 workers; wall
   time of the whole batch (each worker builds its solvers once, inside the timing, as in a
   sweep), and the ratio. Backends are started before the clock starts (a local Ray takes
   seconds to boot; that is paid once per sweep, not per cell).

    nice -n 10 python benchmarks/bench_sweep.py [--cells 12] [--duration 20] [--items 300]

Prints a Markdown table; the machine's load average is printed with it, and the share of
their cores the workers got (their CPU seconds over workers x wall time; near 100% on an
idle machine), since other work on the cores shows in the speed-up.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from agents.backend import make_backend, ray_available
from agents.sweep import build_grid, run_cell

ROW = {"config": {f"k{i}": float(i) for i in range(25)}, "result": {"x": list(range(8))}}


def trivial(i: int) -> dict:
    return {**ROW, "i": i}


def batch(backend, fn, items) -> tuple[float, list]:
    """Wall time of ``fn`` over ``items`` on ``backend``, and the results."""
    t0 = time.perf_counter()
    outcomes = list(backend.imap(fn, items))
    wall = time.perf_counter() - t0
    failed = [o.error for o in outcomes if o.error]
    if failed:
        raise RuntimeError(failed[0])
    return wall, [o.result for o in outcomes]


def batch_wall(backend, fn, items) -> float:
    return batch(backend, fn, items)[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cells", type=int, default=12)
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--items", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    kinds = ["process"] + (["ray"] if ray_available() else [])
    amps = [0.25 + 1.75 * k / max(args.cells // 2 - 1, 1) for k in range(args.cells // 2)]
    grid = build_grid(
        {"method": ["cbf", "rcbf"], "amplitude_scale": amps, "duration": args.duration}
    )
    cells = grid.cells

    overhead: dict[tuple[str, int], float] = {}
    speed: dict[tuple[str, int], float] = {}
    share: dict[tuple[str, int], float] = {}
    for kind in kinds:
        for workers in (1, 2):
            backend = make_backend(kind, workers)
            try:
                batch_wall(backend, trivial, list(range(4 * workers)))  # warm the workers
                overhead[kind, workers] = statistics.median(
                    batch_wall(backend, trivial, list(range(args.items))) / args.items
                    for _ in range(args.repeats)
                )
                wall, rows = batch(backend, run_cell, cells)
                speed[kind, workers] = wall
                share[kind, workers] = sum(r["timing"]["cpu_s"] for r in rows) / (workers * wall)
            finally:
                backend.close()

    print(f"load average: {', '.join(f'{v:.2f}' for v in os.getloadavg())}; "
          f"{os.cpu_count()} CPUs; {len(cells)} cells of {args.duration:g} s")  # fmt: skip
    print()
    print(
        "| backend | workers | overhead per item (ms) | batch of cells (s) | per cell (s) | "
        "CPU the workers got (share of their cores) |"
    )
    print("|---|---|---|---|---|---|")
    for (kind, workers), wall in speed.items():
        print(
            f"| {kind} | {workers} | {overhead[kind, workers] * 1e3:.2f} | {wall:.1f} | "
            f"{wall / len(cells):.2f} | {share[kind, workers]:.0%} |"
        )
    print()
    for kind in kinds:
        print(f"speed-up 1 -> 2 workers, {kind}: {speed[kind, 1] / speed[kind, 2]:.2f}x")
    if "ray" in kinds:
        for workers in (1, 2):
            extra = overhead["ray", workers] - overhead["process", workers]
            print(
                f"Ray's per-cell overhead against the process pool, {workers} worker(s): "
                f"{extra * 1e3:+.2f} ms per item; on the real cells "
                f"{(speed['ray', workers] - speed['process', workers]) / len(cells):+.3f} s "
                "per cell"
            )


if __name__ == "__main__":
    main()
