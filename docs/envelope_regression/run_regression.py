"""rcbf at 1.5x the paper's disturbance: commit 3d3f4f6 (ipopt) against today's code (RTI,
ipopt) and against f237097, the last commit whose RTI soft form had one CBF slack per stage.

Run with the installed package. The ``old`` and ``rti_shared`` columns run in a subprocess
with ``PYTHONPATH=<worktree>`` (``--old-tree``: a worktree of 3d3f4f6, or of f237097 for
``rti_shared``), their compile caches pointed at /tmp folders.

    python run_regression.py probe --old-tree /tmp/old3d > probe.txt  # the conditions, both
    python run_regression.py run --column old --old-tree /tmp/old3d --episodes 93:0-9
    python run_regression.py run --column rti_shared --old-tree /tmp/f237097 --episodes 93:0-9
    python run_regression.py run --column rti --episodes 93:0-9
    python run_regression.py run --column ipopt --episodes 10-39:0
    python run_regression.py run --column rti2 --episodes 10-39:0
    python run_regression.py run --column rti3 --episodes 10-39:0
    python run_regression.py run --column rti_converged --episodes 10-39:0
    python run_regression.py report > table.md

(``summary.md`` beside this file: the commands run, the conditions, the findings.)

``--episodes LAYOUTS:SEEDS`` (e.g. ``93:0-9``, ``10-39:0``): the random layouts K (the layout
drawn from ``np.random.default_rng(K)``) times the episode seeds (``env.reset(seed=...)``, the
yaw noise). Every episode: the paper's planner (MHE + MPC with rcbf rows, cost "track", as
``auv-safe paper --methods rcbf`` runs it), the whole disturbance times 1.5 (the current and
the yaw noise, ``--disturbance-scale 1.5``: the one 1.5x condition both commits take), 120 s
(2400 steps), held at B. Each finished episode is appended to the column's JSONL (flushed);
an episode already there is skipped, so a killed run resumes.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SCALE = 1.5
COLUMNS = ("old", "rti_shared", "rti", "ipopt", "rti2", "rti3", "rti_converged")
RTI_ITERATIONS = {"rti": 1, "rti2": 2, "rti3": 3, "rti_converged": 30}
"""Today's real-time columns: Gauss-Newton iterations at most per step
(``MPCConfig.rti_iterations``; they stop early when the step is below ``MPCConfig.tolerance``).
``rti`` is the single real-time iteration, the planner's default before it took two
(``agents.mpc_policy.PLANNER_MPC``), ``rti2`` today's default."""
IN_WORKTREE = {"old": "3d3f4f6", "rti_shared": "f237097"}
"""The columns that run an older commit, from a worktree of it (``--old-tree``)."""
DT = 0.05


def _ints(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        lo, sep, hi = part.partition("-")
        out.extend(range(int(lo), int(hi) + 1) if sep else [int(lo)])
    return out


def parse_episodes(spec: str) -> list[tuple[int, int]]:
    """``"93:0-9"`` -> [(93, 0), ..., (93, 9)]; several specs joined by ``;``."""
    eps: list[tuple[int, int]] = []
    for part in spec.split(";"):
        layouts, _, seeds = part.partition(":")
        eps.extend((k, s) for k in _ints(layouts) for s in _ints(seeds or "0"))
    return eps


# --------------------------------------------------------------------------------------------
# The two implementations: each runs inside a process whose sys.path holds one commit.
# --------------------------------------------------------------------------------------------


def _old_env(layout: int):
    """3d3f4f6: agents.paper._make_env of ``auv-safe paper --scenario random --scenario-seed K
    --disturbance-scale 1.5`` (ipopt, not compiled: that commit's defaults)."""
    from agents.paper import PaperRun, _make_env

    run = PaperRun("rcbf", 0, "random", layout, "paper", SCALE, None, False)
    return run, _make_env(run)


def _head_episode(layout: int, seed: int, solver: str):
    from agents.episode import Conditions, Episode

    conditions = Conditions(
        scenario=f"random:{layout}", disturbance_scale=SCALE, solver=solver
    )  # compile=True: HEAD's default, as `auv-safe paper` runs it
    return Episode(agent="mpc", method="rcbf", seed=seed, conditions=conditions, hold_at_goal=True)


class _SlackRecorder:
    """The old MPCPolicy, recording each step's largest CBF slack (the old rollout does not)."""

    def __init__(self, inner):
        self.inner = inner
        self.slacks: list[float] = []

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        out = self.inner.predict(observation, state, episode_start, deterministic)
        self.slacks.append(float(self.inner.last_step.cbf_slack))
        return out

    def __getattr__(self, name):  # last_step for the rollout's safety info; no reset
        return getattr(self.inner, name)


def run_one(impl: str, layout: int, seed: int) -> dict:
    t0 = time.perf_counter()
    if impl == "old":
        from agents.evaluate import rollout
        from agents.mpc_policy import MPCPolicy
        from safety.controller import SLACK_TOLERANCE
        from safety.mpc import MPCConfig

        _, env = _old_env(layout)
        policy = _SlackRecorder(MPCPolicy(env, "rcbf", mpc_config=MPCConfig()))
        rec = rollout(env, policy, seed=seed)
        env.close()
        summary = rec.summary()
        summary["cbf_slack_steps"] = int(sum(s > SLACK_TOLERANCE for s in policy.slacks))
    elif impl in RTI_ITERATIONS:  # today's planner, its iterations set explicitly
        from agents.evaluate import rollout
        from agents.mpc_policy import MPCPolicy
        from safety.mpc import MPCConfig

        env = _head_episode(layout, seed, "rti").make_env()
        config = MPCConfig(rti_iterations=RTI_ITERATIONS[impl])
        rec = rollout(env, MPCPolicy(env, "rcbf", mpc_config=config), seed=seed)
        env.close()
        summary = rec.summary()
    else:  # ipopt, and rti_shared: f237097's RTI (its own single iteration)
        from agents.episode import run_episode

        solver = "rti" if impl == "rti_shared" else impl
        rec = run_episode(_head_episode(layout, seed, solver))
        summary = rec.summary()
    wall = time.perf_counter() - t0
    keep = (
        "collided",
        "collisions",
        "min_clearance",
        "reached_goal",
        "time_to_goal",
        "steps",
        "solver_failures",
        "cbf_slack_steps",
        "warning_steps",
        "solve_ms_median",
        "solve_ms_p95",
    )
    row = {"column": impl, "layout": layout, "seed": seed}
    row.update({k: summary.get(k) for k in keep})
    row["collided"] = bool(row["min_clearance"] < 0.0)
    row["env_collided"] = bool(summary["collided"])
    row["wall_s"] = wall
    row["wall_ms_per_step"] = 1e3 * wall / max(1, summary["steps"])
    return row


def worker(impl: str, episodes: list[tuple[int, int]], out: Path) -> None:
    done = set()
    if out.exists():
        for line in out.read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                done.add((r["layout"], r["seed"]))
    with out.open("a") as f:
        for layout, seed in episodes:
            if (layout, seed) in done:
                continue
            row = run_one(impl, layout, seed)
            f.write(json.dumps(row) + "\n")
            f.flush()
            os.fsync(f.fileno())
            print(json.dumps(row), flush=True)


# --------------------------------------------------------------------------------------------
# The conditions of both commits, side by side
# --------------------------------------------------------------------------------------------


def probe_conditions(impl: str, episodes: list[tuple[int, int]], n_steps: int) -> list[dict]:
    """Per episode: the scenario dict, the reset's observation and state, the step limit and
    whether it ends at B, and the uncontrolled loop (zero input) for ``n_steps``: the force at
    each step's mid-point and the true states."""
    rows = []
    for layout, seed in episodes:
        if impl == "old":
            _, env = _old_env(layout)
        else:
            env = _head_episode(layout, seed, "rti").make_env()
        base = env.unwrapped
        obs, info = env.reset(seed=seed)
        dist = getattr(base, "episode_disturbance", None) or base.disturbance
        forces, states = [], []
        for _ in range(n_steps):
            t = base.t
            _, _, term, trunc, inf = env.step(np.zeros(4, dtype=np.float32))
            forces.append(list(dist.force(t + 0.5 * DT)))
            states.append(np.asarray(inf["state"], float).tolist())
            if term or trunc:
                break
        # a fixed, non-zero input sequence (the plant with thrust, the clearances)
        env.reset(seed=seed)
        driven, clearance = [], []
        for k in range(n_steps):
            action = 0.8 * np.sin(0.013 * k + np.arange(4) * 1.7).astype(np.float32)
            _, _, term, trunc, inf = env.step(action)
            driven.append(np.asarray(inf["state"], float).tolist())
            clearance.append(np.asarray(inf["clearance"], float).tolist())
            if term or trunc:
                break
        spec = getattr(env, "spec", None)
        rows.append(
            {
                "layout": layout,
                "seed": seed,
                "scenario": base.scenario.to_dict(),
                "obs0": np.asarray(obs, float).tolist(),
                "state0": np.asarray(info["state"], float).tolist(),
                "max_episode_steps": getattr(spec, "max_episode_steps", None),
                "terminate_on_goal": bool(base.terminate_on_goal),
                "forces": forces,
                "states": states,
                "states_driven": driven,
                "clearance_driven": clearance,
            }
        )
        env.close()
    return rows


def _diff(a, b) -> float:
    if isinstance(a, dict):
        keys = set(a) | set(b)
        return max((_diff(a.get(k), b.get(k)) for k in keys), default=0.0)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            return math.inf
        return max((_diff(x, y) for x, y in zip(a, b, strict=True)), default=0.0)
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return abs(float(a) - float(b))
    return 0.0 if a == b else math.inf


# --------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------


def load(column: str, results: Path) -> dict[tuple[int, int], dict]:
    path = results / f"{column}.jsonl"
    rows = {}
    if path.exists():
        for line in path.read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                rows[(r["layout"], r["seed"])] = r
    return rows


def exact_mcnemar(b: int, c: int) -> float:
    """Two-sided exact McNemar (sign test on the discordant pairs): 2 P(X <= min(b, c)),
    X ~ Bin(b + c, 1/2), capped at 1."""
    n = b + c
    if n == 0:
        return 1.0
    k = min(b, c)
    p = sum(math.comb(n, i) for i in range(k + 1)) / 2**n
    return min(1.0, 2 * p)


def one_sided(b: int, c: int) -> float:
    """P(X >= c), X ~ Bin(b + c, 1/2): the chance of HEAD-only collisions this many or more
    if neither collides more often (c: HEAD collided, OLD not)."""
    n = b + c
    if n == 0:
        return 1.0
    return sum(math.comb(n, i) for i in range(c, n + 1)) / 2**n


REPORT_SETS = (
    ("(a) random:93, seeds 0-9", "93:0-9"),
    ("(a+) random:93, seeds 10-29", "93:10-29"),
    ("(b) random:10-39, seed 0", "10-39:0"),
    (
        "(c) random:18,35,37 (where RTI with a slack per stage alone collided in (b)), seeds 1-5",
        "18,35,37:1-5",
    ),
    ("random:93, every seed run: (a) and (a+) pooled", "93:0-29"),
    ("(a) and (b) pooled", "93:0-9;10-39:0"),
    ("(a), (a+) and (b) pooled", "93:0-29;10-39:0"),
    ("(d) random:40-69, seed 0: held out, run after the planner took two iterations", "40-69:0"),
    ("(e) random:70-129, seed 0: held out, run after every choice above", "70-129:0"),
    ("(d) and (e) pooled: the 90 held-out layouts", "40-129:0"),
    ("(a) to (e) pooled: every episode", "93:0-29;10-39:0;18,35,37:1-5;40-129:0"),
)
"""The sets of episodes the report tables. A set's columns are those that ran every one of
its episodes; a set no column ran whole is left out."""


def report(results: Path, sets: dict[str, list[tuple[int, int]]]) -> str:
    cols = {c: load(c, results) for c in COLUMNS}
    names = {
        "old": "OLD 3d3f4f6, ipopt",
        "rti_shared": "f237097, RTI, a slack per stage",
        "rti": "RTI, a slack per row, 1 iteration",
        "ipopt": "ipopt",
        "rti2": "**RTI, 2 iterations (the default)**",
        "rti3": "RTI, 3 iterations",
        "rti_converged": "RTI, converged",
    }
    lines = []
    for title, eps in sets.items():
        present = [c for c in COLUMNS if all(e in cols[c] for e in eps)]
        if not present:
            continue
        lines += [
            f"### {title}: {len(eps)} episodes, in {len(present)} of the columns",
            "",
            "| column | collided | min clearance (m), worst / median | reached B | "
            "steps rows not held, total / median | solver failures | wall ms/step, median | "
            "safety-layer ms/step, median |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for c in present:
            rs = [cols[c][e] for e in eps]
            clr = [r["min_clearance"] for r in rs]
            sl = [r["cbf_slack_steps"] for r in rs]
            lines.append(
                f"| {names[c]} | {sum(r['collided'] for r in rs)}/{len(rs)} | "
                f"{min(clr):+.3f} / {np.median(clr):+.3f} | "
                f"{sum(r['reached_goal'] for r in rs)}/{len(rs)} | "
                f"{sum(sl)} / {np.median(sl):.0f} | {sum(r['solver_failures'] for r in rs)} | "
                f"{np.median([r['wall_ms_per_step'] for r in rs]):.1f} | "
                f"{np.median([r['solve_ms_median'] for r in rs]):.1f} |"
            )
        lines += [
            "",
            "Paired (b: the reference collided, the other not; c: the other collided, the "
            "reference not):",
            "",
            "| column against reference | both | neither | b | c | exact McNemar p, two-sided | "
            "P(c or more, no difference) | clearance - reference's, median (m) |",
            "|---|---|---|---|---|---|---|---|",
        ]
        pairs = [("old", "rti"), ("old", "ipopt"), ("rti_shared", "rti"), ("ipopt", "rti")]
        pairs += [("old", "rti2"), ("rti", "rti2"), ("ipopt", "rti2"), ("rti", "rti3")]
        pairs += [("old", "rti_converged"), ("rti", "rti_converged")]
        for ref, c in (pair for pair in pairs if set(pair) <= set(present)):
            o = [cols[ref][e]["collided"] for e in eps]
            h = [cols[c][e]["collided"] for e in eps]
            both = sum(x and y for x, y in zip(o, h, strict=True))
            neither = sum((not x) and (not y) for x, y in zip(o, h, strict=True))
            b = sum(x and not y for x, y in zip(o, h, strict=True))
            cc = sum(y and not x for x, y in zip(o, h, strict=True))
            d = [cols[c][e]["min_clearance"] - cols[ref][e]["min_clearance"] for e in eps]
            lines.append(
                f"| {names[c]} against {names[ref]} | {both} | {neither} | {b} | {cc} | "
                f"{exact_mcnemar(b, cc):.3f} | {one_sided(b, cc):.3f} | {np.median(d):+.3f} |"
            )
        if "pooled" in title:
            lines.append("")
            continue  # its episodes are listed under their own sets
        lines += ["", "Per episode, min clearance (m) [steps rows not held], B reached (*):", ""]
        lines += ["| layout | seed | " + " | ".join(names[c] for c in present) + " |"]
        lines += ["|---|---|" + "---|" * len(present)]
        for e in eps:
            cells = []
            for c in present:
                r = cols[c][e]
                v = f"{r['min_clearance']:+.3f}"
                v = f"**{v}**" if r["collided"] else v
                cells.append(f"{v} [{r['cbf_slack_steps']}]" + ("*" if r["reached_goal"] else ""))
            lines.append(f"| {e[0]} | {e[1]} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------


def _subprocess(args: list[str], old_tree: str | None, impl: str, **kw):
    env = dict(os.environ)
    if impl in IN_WORKTREE:
        commit = IN_WORKTREE[impl]
        if not old_tree:
            raise SystemExit(f"the {impl} column needs --old-tree PATH (a worktree of {commit})")
        env["PYTHONPATH"] = str(Path(old_tree).resolve())
        env["AUV_SAFE_GYM_CACHE"] = f"/tmp/auv_safe_gym_cache_{commit}"
    return subprocess.run([sys.executable, str(Path(__file__).resolve()), *args], env=env, **kw)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--column", choices=COLUMNS, required=True)
    r.add_argument("--episodes", required=True)
    r.add_argument("--old-tree", default=None)
    r.add_argument("--results", default=str(HERE / "results"))
    w = sub.add_parser("_worker")
    w.add_argument("impl")
    w.add_argument("episodes")
    w.add_argument("out")
    pr = sub.add_parser("probe")
    pr.add_argument("--old-tree", required=True)
    pr.add_argument("--episodes", default="93:0-9;10-39:0")
    pr.add_argument("--steps", type=int, default=2400)
    pw = sub.add_parser("_probe")
    pw.add_argument("impl")
    pw.add_argument("episodes")
    pw.add_argument("steps", type=int)
    rp = sub.add_parser("report")
    rp.add_argument("--results", default=str(HERE / "results"))
    a = p.parse_args()

    if a.cmd == "_worker":
        worker(a.impl, parse_episodes(a.episodes), Path(a.out))
        return 0
    if a.cmd == "_probe":
        json.dump(probe_conditions(a.impl, parse_episodes(a.episodes), a.steps), sys.stdout)
        return 0
    if a.cmd == "run":
        out = Path(a.results)
        out.mkdir(parents=True, exist_ok=True)
        impl = a.column
        args = ["_worker", impl, a.episodes, str(out / f"{impl}.jsonl")]
        return _subprocess(args, a.old_tree, impl).returncode
    if a.cmd == "probe":
        got = {}
        for impl in ("old", "head"):
            res = _subprocess(
                ["_probe", impl, a.episodes, str(a.steps)],
                a.old_tree,
                impl,
                capture_output=True,
                text=True,
                check=True,
            )
            got[impl] = json.loads(res.stdout)
        worst = {}
        for o, h in zip(got["old"], got["head"], strict=True):
            assert (o["layout"], o["seed"]) == (h["layout"], h["seed"])
            for key in (
                "scenario",
                "obs0",
                "state0",
                "max_episode_steps",
                "terminate_on_goal",
                "forces",
                "states",
                "states_driven",
                "clearance_driven",
            ):
                worst[key] = max(worst.get(key, 0.0), _diff(o[key], h[key]))
        n = len(got["old"])
        print(
            f"{n} episodes, {a.steps} steps each (zero input; a fixed input sequence); "
            "largest difference OLD vs HEAD:"
        )
        for key, v in worst.items():
            print(f"  {key:18s} {v:.3g}")
        e = got["old"][0]
        print(
            "first episode:",
            json.dumps(
                {
                    k: e[k]
                    for k in (
                        "layout",
                        "seed",
                        "scenario",
                        "max_episode_steps",
                        "terminate_on_goal",
                    )
                }
            ),
        )
        print("  forces[0:3]", e["forces"][:3])
        return 0
    if a.cmd == "report":
        sets = {title: parse_episodes(spec) for title, spec in REPORT_SETS}
        print(report(Path(a.results), sets))
        return 0
    return 1


if __name__ == "__main__":
    sys.exit(main())
