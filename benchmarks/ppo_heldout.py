"""Trained policies on layouts run after a choice was made: each run folder, deterministic,
with and without the rcbf filter, on the layouts ``random:A`` ... ``random:B`` (layout K with
seed K, the episodes of :func:`ppo_ablation.evaluate`), one JSON line per run appended to
``--out`` as soon as it is done (a killed run keeps the lines written).

    python benchmarks/ppo_heldout.py --layouts 100-149 --out docs/safe_rl/probes/heldout.jsonl \\
        --run recipe_s101=runs/levers/ppo_rcbf-filter_paper_s101_1600000
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Sequence
from pathlib import Path

from ppo_ablation import evaluate
from safe_rl_baselines import evaluation_figures

EVAL_FILTER = "rcbf"


def layout_range(text: str) -> range:
    """``"100-149"`` -> layouts 100 to 149."""
    first, _, last = text.partition("-")
    try:
        a, b = int(first), int(last or first)
    except ValueError:
        raise argparse.ArgumentTypeError(f"layouts must read A-B, got {text!r}") from None
    if b < a:
        raise argparse.ArgumentTypeError(f"layouts A-B need A <= B, got {text!r}")
    return range(a, b + 1)


def named_run(text: str) -> tuple[str, Path]:
    """``"NAME=PATH"`` -> (NAME, the run folder)."""
    name, sep, path = text.partition("=")
    if not sep or not name or not path:
        raise argparse.ArgumentTypeError(f"--run takes NAME=PATH, got {text!r}")
    return name, Path(path)


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=named_run, action="append", required=True, help="NAME=PATH")
    ap.add_argument("--layouts", type=layout_range, default=layout_range("100-149"))
    ap.add_argument("--out", type=Path, required=True, help="the JSON-lines file to append to")
    args = ap.parse_args(argv)
    from agents.episode import load_scenario
    from agents.ppo.policy import TrainedPolicy

    scenarios = [(f"random:{k}", load_scenario(f"random:{k}"), k) for k in args.layouts]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    for name, run in args.run:
        policy = TrainedPolicy(run)
        span = f"{args.layouts[0]}-{args.layouts[-1]}"
        line = {"name": name, "run_dir": str(run), "layouts": span}
        for mode in ("filter", "no-filter"):
            res = evaluate(policy, scenarios, mode == "filter", None, EVAL_FILTER)
            line[mode] = evaluation_figures(res)
        with args.out.open("a") as fh:
            fh.write(json.dumps(line, default=str) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        f, n = line["filter"], line["no-filter"]
        print(
            f"{name}: behind {EVAL_FILTER} B {f['reached']}/{f['episodes']}, collided "
            f"{f['collided']}; alone B {n['reached']}/{n['episodes']}, collided {n['collided']}",
            flush=True,
        )


if __name__ == "__main__":
    main()
