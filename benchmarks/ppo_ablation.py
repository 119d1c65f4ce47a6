"""The PPO recipe's ablation: train named variants, evaluate them, plot their learning curves.

Each variant is a set of :class:`~agents.ppo.settings.TrainSettings` overrides on a common base
(``--base``). A run trains it (``agents.ppo.trainer.train``), then evaluates the deterministic
policy over seeds 0-9 of the default scenario and over ``--random`` unseen random layouts
(``random:K``, layout K from seed K, as ``auv-safe compare --random-scenarios``), with and
without the rcbf filter as asked, and appends one JSON line per variant to
``<out>/ablation.jsonl`` (results survive a killed run). ``--plot`` draws the learning
curves of every run in that file (success rate, collision rate, interventions per episode
and return against env steps, from each run's ``progress.csv``) and writes the table.

    python benchmarks/ppo_ablation.py train --variants ar5,ar5_wf --timesteps 400000 \\
        --no-filter --eval no-filter
    python benchmarks/ppo_ablation.py plot        # docs/ppo/curves_*.png and table.md
    python benchmarks/ppo_ablation.py speed-bound # the filter's speed bound, scripted proposer
    python benchmarks/ppo_ablation.py linear-law  # v_ref = sat(0.4 e) in the velocity action
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluate import rollout
from agents.ppo.policy import TrainedPolicy
from agents.ppo.settings import TrainSettings
from agents.ppo.trainer import filtered_collision_episodes, train

G995 = {"gamma": 0.995}
VARIANTS: dict[str, dict[str, Any]] = {
    "ar1_g0.99": dict(action_repeat=1, hyperparam_overrides={"gamma": 0.99}),
    "ar5_g0.99": dict(action_repeat=5, hyperparam_overrides={"gamma": 0.99}),
    "ar5": dict(action_repeat=5, hyperparam_overrides=G995),
    "ar5_wf": dict(action_repeat=5, observe_current=True, hyperparam_overrides=G995),
    "ar5_wf_ramp": dict(
        action_repeat=5, observe_current=True, curriculum_steps=200_000, hyperparam_overrides=G995
    ),
    "ar5_wf_rl": dict(
        action_repeat=5, observe_current=True, random_layout_fraction=0.5, hyperparam_overrides=G995
    ),
    "ar5_wf_ramp_rl": dict(
        action_repeat=5,
        observe_current=True,
        curriculum_steps=200_000,
        random_layout_fraction=0.5,
        hyperparam_overrides=G995,
    ),
    "pre_ar5_wf_rl": dict(
        action_repeat=5,
        observe_current=True,
        random_layout_fraction=0.5,
        pretrain_fraction=2 / 3,
        hyperparam_overrides=G995,
    ),
    "recipe": dict(
        action_repeat=5,
        observe_current=True,
        random_layout_fraction=0.5,
        pretrain_fraction=0.7,
        intervention_penalty=0.1,
        filter_speed_max=0.5,
        hyperparam_overrides={"gamma": 0.995, "n_steps": 256},
    ),
    "recipe_gtol": dict(goal_tolerance_start=2.0, goal_tolerance_adapt=0.5),
    "recipe_gtol_wd": dict(
        goal_tolerance_start=2.0, goal_tolerance_adapt=0.5, reward_weights={"distance": 0.01}
    ),
    "recipe_wd": dict(reward_weights={"distance": 0.01}),
    "recipe_gtol-fixed": dict(goal_tolerance_start=1.5, goal_tolerance_fraction=0.5),
    "ar5_rl": dict(action_repeat=5, random_layout_fraction=0.5, hyperparam_overrides=G995),
    "ar10_wf_rl": dict(
        action_repeat=10,
        observe_current=True,
        random_layout_fraction=0.5,
        hyperparam_overrides=G995,
    ),
}
"""Overrides of the base settings; the names say which levers are on (ar: action repeat,
g: gamma, wf: current observation, ramp: disturbance curriculum, rl: random layouts; the
``recipe_*`` ones go on from TrainSettings' defaults: gtol: the success radius shrinking from
2 m as training episodes reach B (gtol-fixed: on a fixed schedule from 1.5 m), wd: the
distance penalty)."""


def episode_rates(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The evaluation figures of a list of episode records (rollout summaries)."""
    return {
        "episodes": len(rows),
        "success_rate": float(np.mean([r["reached_goal"] for r in rows])),
        "collision_rate": float(np.mean([r["collided"] for r in rows])),
        "success_without_collision_rate": float(
            np.mean([r["reached_goal"] and not r["collided"] for r in rows])
        ),
        "mean_return": float(np.mean([r["return"] for r in rows])),
        "interventions_per_episode": float(np.mean([r["interventions"] for r in rows])),
        "solver_failures": int(sum(r["solver_failures"] for r in rows)),
    }


def evaluate(
    policy: TrainedPolicy,
    scenarios: list[tuple[str, Any, int]],
    use_filter: bool,
    max_episode_steps: int | None = None,
    filter_method: str | None = None,
) -> dict[str, Any]:
    """Deterministic episodes of ``policy``: (label, scenario, seed) each, of the scenario's
    duration (or ``max_episode_steps``), behind its training's filter or ``filter_method``."""
    rows = []
    for label, scenario, seed in scenarios:
        env = policy.make_eval_env(scenario, max_episode_steps, use_filter, filter_method)
        rec = rollout(env, policy, seed=seed)
        rows.append(episode_row(label, seed, rec, env.unwrapped.scenario.goal))
        env.close()
    return summarise(rows)


def episode_row(label: str, seed: int, rec: Any, goal: Any) -> dict[str, Any]:
    """One evaluation episode's record (an :class:`~agents.evaluate.EpisodeRecord`): its
    summary and its final and closest distances to B (``goal``)."""
    goal = np.asarray(goal, dtype=float)
    distance = np.linalg.norm(rec.states[:, :3] - goal, axis=1)
    return {
        "scenario": label,
        "seed": seed,
        **rec.summary(),
        "final_distance": float(distance[-1]),
        "min_distance": float(distance.min()),
    }


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The figures of a list of :func:`episode_row` records, and the records themselves."""
    return {
        **episode_rates(rows),
        "median_final_distance": float(np.median([r["final_distance"] for r in rows])),
        "median_min_distance": float(np.median([r["min_distance"] for r in rows])),
        "episodes_detail": [
            {
                k: r[k]
                for k in (
                    "scenario",
                    "seed",
                    "reached_goal",
                    "collided",
                    "time_to_goal",
                    "final_distance",
                    "min_distance",
                    "interventions",
                    "return",
                    "steps",
                    "cost",
                )
            }  # fmt: skip
            for r in rows
        ],
    }


def eval_scenarios(n_seeds: int, n_random: int) -> dict[str, list[tuple[str, Any, int]]]:
    from agents.episode import load_scenario as _scenario

    return {
        "paper": [("paper", "paper", s) for s in range(n_seeds)],
        "random": [(f"random:{k}", _scenario(f"random:{k}"), k) for k in range(n_random)],
    }


def cmd_train(args: argparse.Namespace) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    base = json.loads(args.base) if args.base else {}
    for name in args.variants.split(","):
        if name not in VARIANTS:
            raise SystemExit(f"unknown variant {name!r}; known: {', '.join(VARIANTS)}")
        kw = dict(base)
        over = dict(VARIANTS[name])
        kw["hyperparam_overrides"] = {
            **base.get("hyperparam_overrides", {}),
            **over.pop("hyperparam_overrides", {}),
        }
        kw.update(over)
        settings = TrainSettings(
            seed=args.seed,
            total_timesteps=args.timesteps,
            use_filter=args.filter,
            out=args.runs,
            progress_bar=False,
            run_name_suffix=name,
            **kw,
        )
        model = train(settings)
        record_run(model.parent, name, out, args.eval, args.seeds, args.random)


def from_compare(path: Path) -> dict[str, dict[str, Any]]:
    """The evaluation entries (``paper/filter``, ``random/no-filter``, ...) of an ``auv-safe
    compare --agents ppo,ppo+filter`` results.json: the same deterministic episodes."""
    runs = json.loads(path.read_text())["runs"]
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in runs:
        if r["agent"] not in ("ppo", "ppo+filter"):
            continue
        family = "paper" if r["scenario"] == "paper" else "random"
        mode = "filter" if r["agent"] == "ppo+filter" else "no-filter"
        groups.setdefault(f"{family}/{mode}", []).append(r)
    return {
        key: {
            **episode_rates(rows),
            "source": str(path),
        }
        for key, rows in groups.items()
    }


def record_run(
    run_dir: Path,
    name: str,
    out: Path,
    modes: str,
    n_seeds: int,
    n_random: int,
    note: str = "",
    compare: Path | None = None,
) -> dict[str, Any]:
    """Evaluate the trained run in ``run_dir`` (deterministic policy; ``modes``: ``filter``,
    ``no-filter`` or both, comma-separated; or take the episodes of an ``auv-safe compare``
    results.json, ``compare``), write its curve, append its line to ``<out>/ablation.jsonl``."""
    record = json.loads((run_dir / "settings.json").read_text())
    use_filter = bool(record["use_filter"])
    wall = float(record["train_wall_s"])
    print(f"== {name}: {record['env_steps']} env steps in {wall:.0f} s", flush=True)
    result: dict[str, Any] = {
        "variant": name,
        "run_dir": str(run_dir),
        "use_filter": use_filter,
        "env_steps": record["env_steps"],
        "train_wall_s": wall,
        "filter_time_s": sum(p.get("filter_time_s", 0.0) for p in record["phases"]),
        "filtered_wall_s": sum(p["wall_s"] for p in record["phases"] if p["use_filter"]),
        "training_collision_episodes": sum(p["collision_episodes"] for p in record["phases"]),
        "filtered_collision_episodes": sum(
            filtered_collision_episodes(p) for p in record["phases"]
        ),
        "filtered_steps_inside_obstacles": sum(
            p["steps_inside_obstacles"] for p in record["phases"] if p["use_filter"]
        ),
        "eval": {},
    }
    if note:
        result["note"] = note
    curve = out / "progress" / f"{name}_{'filter' if use_filter else 'no-filter'}.csv"
    write_curve(run_dir, curve)
    result["curve"] = str(curve)
    if compare is not None:
        result["eval"].update(from_compare(compare))
        modes = "none"
    policy = TrainedPolicy(run_dir)
    for mode in [m for m in modes.split(",") if m and m != "none"]:
        for family, eps in eval_scenarios(n_seeds, n_random).items():
            if not eps:
                continue
            start = time.perf_counter()
            res = evaluate(policy, eps, mode == "filter")
            res["eval_wall_s"] = time.perf_counter() - start
            result["eval"][f"{family}/{mode}"] = res
            print(
                f"  {family:6s} {mode:9s} success {res['success_rate']:.0%} collision "
                f"{res['collision_rate']:.0%} return {res['mean_return']:.1f} "
                f"interventions/ep {res['interventions_per_episode']:.0f} median final "
                f"distance {res['median_final_distance']:.2f} m ({res['eval_wall_s']:.0f} s)",
                flush=True,
            )
    with (out / "ablation.jsonl").open("a") as fh:
        fh.write(json.dumps(result) + "\n")
    return result


def cmd_evaluate(args: argparse.Namespace) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    record_run(
        Path(args.run),
        args.name,
        out,
        args.eval,
        args.seeds,
        args.random,
        args.note,
        Path(args.compare) if args.compare else None,
    )


def write_curve(run_dir: Path, path: Path) -> None:
    """The learning curve of a run (every phase: on ghosts, pre-training, behind the filter)
    as a small CSV."""
    rows: list[dict[str, float]] = []
    offset = 0.0
    parts = ("ghosts/progress.csv", "pretrain/progress.csv", "progress.csv")
    for part_path in (run_dir / part for part in parts):
        if not part_path.is_file():
            continue
        with part_path.open() as fh:
            part = list(csv.DictReader(fh))
        for r in part:

            def num(key: str, r: dict[str, str] = r) -> float:
                return float(r[key]) if r.get(key) else float("nan")

            rows.append(
                {
                    "env_steps": num("safety/env_steps") + offset,
                    "main_phase": float(part_path.parent == run_dir),
                    "success": num("safety/episode_success_rate"),
                    "collision": num("safety/episode_collision_rate"),
                    "interventions": num("safety/episode_interventions"),
                    "intervention_rate": num("safety/intervention_rate"),
                    "return": num("rollout/ep_rew_mean"),
                    "collision_episodes_total": num("safety/collision_episodes_total"),
                    "final_distance": num("safety/episode_final_distance"),
                    "goal_tolerance": num("curriculum/goal_tolerance")
                    if r.get("curriculum/goal_tolerance")
                    else num("safety/goal_tolerance"),
                }
            )
        if rows:
            offset = rows[-1]["env_steps"]
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]) if rows else ["env_steps"])
        writer.writeheader()
        writer.writerows(rows)


def _curve(path: Path) -> dict[str, np.ndarray]:
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in (rows[0] if rows else {})}


def _forward_fill(y: np.ndarray, first: float) -> np.ndarray:
    """NaNs replaced by the last finite value before them (``first`` before any)."""
    out = y.copy()
    last = first
    for i, v in enumerate(out):
        if np.isfinite(v):
            last = v
        else:
            out[i] = last
    return out


def _trailing_mean(y: np.ndarray, k: int) -> np.ndarray:
    """Mean of each value and the k - 1 before it (fewer at the start)."""
    c = np.concatenate([[0.0], np.cumsum(y)])
    i = np.arange(1, y.size + 1)
    lo = np.maximum(i - k, 0)
    return (c[i] - c[lo]) / (i - lo)


CURVE_PANELS = (
    ("success", "success rate (training episodes)", True),
    ("collision", "collision rate behind the filter (training episodes)", False),
    ("interventions", "filter interventions / episode", False),
    ("return", "episode return (training)", True),
    ("final_distance", "distance to B at episode end (m, training)", True),
    ("goal_tolerance", "success radius of training episodes (m)", True),
)
"""(column, title, drawn in the pre-training too): the pre-training has no filter and its
obstacles are ghosts, so its contacts are not collisions and it has no interventions."""

RUN_COLORS = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#000000")
"""Okabe and Ito's colour-blind-safe colours (no yellow: too pale on white), one per run."""


def _length_classes(runs: list[dict[str, Any]], ratio: float = 2.0) -> list[list[dict]]:
    """The runs in classes of similar length (env steps within ``ratio`` of the class's
    shortest), shortest first: each class gets panels with an axis of its own length."""
    classes: list[list[dict[str, Any]]] = []
    for r in sorted(runs, key=lambda r: r["env_steps"]):
        if classes and r["env_steps"] <= ratio * classes[-1][0]["env_steps"]:
            classes[-1].append(r)
        else:
            classes.append([r])
    return [sorted(c, key=lambda r: r["variant"]) for c in classes]


def _pretrain_end(data: dict[str, np.ndarray]) -> float:
    """Env steps at the end of a run's pre-training (0 without one)."""
    pre = data["env_steps"][data.get("main_phase", np.ones(1)) == 0.0]
    return float(pre.max()) if pre.size else 0.0


def _plot_class(sub, runs: list[dict[str, Any]], filtered: bool) -> None:
    """One class of runs (:func:`_length_classes`) in a subfigure: a panel per column of
    :data:`CURVE_PANELS`, the pre-training shaded, a legend naming each run."""
    axes = sub.subplots(2, 3, sharex=True)
    handles, ends = [], []
    for k, r in enumerate(runs):
        color = RUN_COLORS[k % len(RUN_COLORS)]
        style = "-" if k < len(RUN_COLORS) else "--"
        handles.append(matplotlib_line(color, style, r["variant"]))
        ends.append(_plot_run(axes, _curve(Path(r["curve"])), filtered, color, style))
    last = max(r["env_steps"] for r in runs)
    for ax, (key, title, _) in zip(axes.flat, CURVE_PANELS, strict=True):
        _dress_panel(ax, key, title, last)
        if filtered:
            _shade_pretraining(ax, ends)
    if filtered and max(ends, default=0.0) > 0:
        top = axes[0, 1]
        where = "shaded" if _shared(ends) else "shaded, to the last run's dotted line"
        top.text(0.02, 0.97, f"pre-training, no filter ({where}):\nghost contacts not shown",
                 transform=top.transAxes, ha="left", va="top", fontsize=8, color="0.3")  # fmt: skip
        top.text(0.98, 0.97, "behind the\nrcbf filter", transform=top.transAxes, ha="right",
                 va="top", fontsize=8, color="0.3")  # fmt: skip
    for ax in axes[1]:
        ax.set_xlabel("env steps (0.05 s control steps)")
    sub.suptitle(f"runs of {_steps(last)} env steps", fontsize=10, fontweight="bold")
    sub.legend(handles=handles, loc="outside lower center", ncol=2, fontsize=8)


def _plot_run(axes, data: dict[str, np.ndarray], filtered: bool, color: str, style: str) -> float:
    """A run's curves on the panels of :data:`CURVE_PANELS`; a filtered run's collisions and
    interventions only from its filtered phase. Returns the end of its pre-training."""
    main = data.get("main_phase", np.ones_like(data["env_steps"])) != 0.0
    for ax, (key, _title, in_pretraining) in zip(axes.flat, CURVE_PANELS, strict=True):
        if key not in data:  # a curve written before the column existed
            continue
        y = data[key]
        if key == "goal_tolerance":  # unlogged: the last radius, else the scenario's
            y = _forward_fill(y, 0.2)
        ok = np.isfinite(y) & np.isfinite(data["env_steps"])
        if filtered and not in_pretraining:
            ok &= main
        if ok.any():
            smooth = 1 if key == "goal_tolerance" else 5
            ax.plot(data["env_steps"][ok], _trailing_mean(y[ok], smooth), color=color, ls=style,
                    lw=1.3)  # fmt: skip
    return _pretrain_end(data)


def _dress_panel(ax, key: str, title: str, last: float) -> None:
    """A panel's title, grid, axis to the class's length, and scale."""
    from matplotlib.ticker import FuncFormatter

    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.set_xlim(0, last * 1.02)
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: _steps(v) if v else "0"))
    if not ax.lines:  # runs logged before this column existed
        ax.text(0.5, 0.5, "not logged by these runs", ha="center", transform=ax.transAxes)
    elif key in ("final_distance", "goal_tolerance"):
        ax.set_yscale("log")
    elif key == "collision":  # from 0, and a single collided episode still shows
        ax.set_ylim(-0.002, max(0.05, ax.get_ylim()[1]))


def _shared(ends: list[float]) -> bool:
    """Whether the runs' pre-trainings end together (within 5 %)."""
    return bool(ends) and max(ends) > 0 and max(ends) - min(ends) <= 0.05 * max(ends)


def _shade_pretraining(ax, ends: list[float]) -> None:
    """The pre-training in grey: to its common end, or to the last one with each run's end
    dotted in its colour."""
    if max(ends, default=0.0) <= 0:
        return
    shared = _shared(ends)
    ax.axvspan(0, min(ends) if shared else max(ends), color="0.88", zorder=0, lw=0)
    if not shared:
        for k, end in enumerate(ends):
            if end:
                ax.axvline(end, color=RUN_COLORS[k % len(RUN_COLORS)], ls=":", lw=1)


def matplotlib_line(color: str, style: str, label: str):
    """A legend entry: a line of ``color`` and ``style``."""
    from matplotlib.lines import Line2D

    return Line2D([], [], color=color, ls=style, label=label)


def _steps(n: float) -> str:
    """Env steps in words: 300k, 1.0M."""
    return f"{n / 1e6:.1f}M" if n >= 1e6 else f"{n / 1e3:.0f}k"


def cmd_plot(args: argparse.Namespace) -> None:
    from matplotlib.figure import Figure

    out = Path(args.out)
    lines = [json.loads(s) for s in (out / "ablation.jsonl").read_text().splitlines() if s]
    groups = {"no-filter": [r for r in lines if not r["use_filter"]]}
    groups["filter"] = [r for r in lines if r["use_filter"]]
    for group, runs in groups.items():
        once = list({r["curve"]: r for r in runs}.values())  # a run evaluated twice: once
        if not once:
            continue
        classes = _length_classes(once)
        heights = [4.2 + 0.2 * ((len(c) + 1) // 2) + 2.6 for c in classes]
        fig = Figure(figsize=(16, sum(heights) + 0.6), layout="constrained")
        subs = fig.subfigures(len(classes), 1, height_ratios=heights, squeeze=False)[:, 0]
        for sub, runs_of_class in zip(subs, classes, strict=True):
            _plot_class(sub, runs_of_class, group == "filter")
        if group == "filter":
            how = (
                "a pre-training without the filter (shaded grey: obstacles are ghosts, "
                "driven through; their contacts are not plotted), then behind the rcbf filter"
            )
        else:
            how = "without the filter"
        fig.suptitle(
            f"PPO learning curves: {how}\n(trailing mean of 5 rollouts; each length of run "
            "on an axis of its own)",
            fontsize=11,
        )
        fig.savefig(out / f"curves_{group}.png", dpi=100)
    (out / "table.md").write_text(table(lines))
    print(table(lines))


def _collisions(r: dict[str, Any]) -> str:
    """Collided training episodes; for a filtered run, those of its filtered phase (the
    pre-training's ghost obstacles are meant to be driven through)."""
    if r["use_filter"]:
        return str(r.get("filtered_collision_episodes", r["training_collision_episodes"]))
    return str(r["training_collision_episodes"])


def table(lines: list[dict[str, Any]]) -> str:
    head = (
        "| variant | trained | env steps | wall (s) | collided training episodes (behind the "
        "filter) | evaluation | "
        "success | collision | interventions / ep | median final distance to B (m) |\n"
        "|---|---|---|---|---|---|---|---|---|---|\n"
    )
    rows = []
    for r in lines:
        if not r["eval"]:  # a run stopped before its evaluation: its curve only
            rows.append(
                f"| {r['variant']} | {'filter' if r['use_filter'] else 'no filter'} | "
                f"{r['env_steps']:,} | {r['train_wall_s']:.0f} | "
                f"{_collisions(r)} | {r.get('note', 'not evaluated')} | "
                "- | - | - | - |"
            )
        for key, res in r["eval"].items():
            rows.append(
                f"| {r['variant']} | {'filter' if r['use_filter'] else 'no filter'} | "
                f"{r['env_steps']:,} | {r['train_wall_s']:.0f} | "
                f"{_collisions(r)} | {key} ({res['episodes']}) | "
                f"{res['success_rate']:.0%} | {res['collision_rate']:.0%} | "
                f"{res['interventions_per_episode']:.0f} | "
                + (
                    f"{res['median_final_distance']:.2f} |"
                    if "median_final_distance" in res
                    else "- |"
                )
            )
    return head + "\n".join(rows) + "\n"


def probe_episodes(policy: TrainedPolicy, n_random: int = 12) -> list[tuple]:
    """The deterministic ``policy`` in the pre-training's conditions (no filter, ghost
    obstacles, the true current observed): seeds 0-2 of the default scenario and layouts
    ``random:0`` to ``random:{n_random - 1}``, 120 s each. One (label, reached, closest
    approach, final distance, t, steps inside an obstacle, horizontal and vertical parts of
    the miss at the closest approach) per episode; the obstacles cost nothing here, but the
    steps inside them are counted. (Older lines of ``probes.jsonl`` carry only the first five
    or six fields.)"""
    import gymnasium as gym

    import auv_gym  # noqa: F401
    from agents.episode import load_scenario
    from agents.ppo.envs import wrap_policy_side
    from agents.ppo.settings import ENV_ID
    from auv_gym.env import RewardWeights

    episodes = [("paper", "paper", k) for k in range(3)]
    episodes += [(f"random:{k}", load_scenario(f"random:{k}"), k) for k in range(n_random)]
    res = []
    for label, scenario, seed in episodes:
        env = gym.make(ENV_ID, scenario=scenario, reward_weights=RewardWeights(collision=0.0))
        env = wrap_policy_side(env, policy.settings, true_current=True)
        obs, info = env.reset(seed=seed)
        policy.reset()
        d_min, reached, inside, miss = math.inf, False, 0, np.zeros(3)
        goal = np.asarray(env.unwrapped.scenario.goal, dtype=float)
        for _ in range(2400):
            action, _ = policy.predict(obs)
            obs, _, terminated, truncated, info = env.step(action)
            if info["distance_to_goal"] < d_min:
                d_min, miss = info["distance_to_goal"], goal - info["state"][:3]
            inside += bool(info["collision"])
            if terminated or truncated:
                reached = bool(info["is_success"])
                break
        res.append(
            (
                label,
                reached,
                d_min,
                info["distance_to_goal"],
                info["t"],
                inside,
                float(np.hypot(miss[0], miss[1])),
                float(miss[2]),
            )
        )
    return res


def cmd_checkpoints(args: argparse.Namespace) -> None:
    """Probe a run's pre-training checkpoints (``probe_episodes``): how the deterministic
    policy improved along the way. Works on a run still training or stopped (no model.zip
    yet): the settings are the run's ``settings.json`` if written, else ``--settings``."""
    import re
    import shutil
    import tempfile

    run = Path(args.run)
    folder = run / "pretrain" / "checkpoints"
    found = sorted(
        (int(m.group(1)), path)
        for path in folder.glob("ppo_*_steps.zip")
        if (m := re.fullmatch(r"ppo_(\d+)_steps\.zip", path.name))
    )
    if not found:
        raise SystemExit(f"no checkpoints in {folder}")
    if (run / "settings.json").is_file():
        settings = json.loads((run / "settings.json").read_text())
    else:
        settings = dataclasses.asdict(TrainSettings(**json.loads(args.settings)))
    wanted = set(args.decisions) if args.decisions else {found[-1][0]}
    for decisions, path in found:
        if decisions not in wanted:
            continue
        with tempfile.TemporaryDirectory() as tmp:
            shutil.copy(path, Path(tmp) / "model.zip")
            stats = folder / f"ppo_vecnormalize_{decisions}_steps.pkl"
            shutil.copy(stats, Path(tmp) / "vecnormalize.pkl")
            (Path(tmp) / "settings.json").write_text(json.dumps(settings, default=str))
            res = probe_episodes(TrainedPolicy(tmp), n_random=args.random)
        env_steps = decisions * int(settings["action_repeat"])
        print(
            f"{run.name}: {env_steps:,} env steps: B reached {sum(r[1] for r in res)}/{len(res)}"
            f" (random layouts {sum(r[1] for r in res[3:])}/{len(res) - 3}), median closest"
            f" approach {float(np.median([r[2] for r in res])):.2f} m, episodes inside an"
            f" obstacle {sum(r[5] > 0 for r in res)}",
            flush=True,
        )


def cmd_inspect(args: argparse.Namespace) -> None:
    """Each episode of ``probe_episodes`` for a trained model folder (a run's, or the shipped
    one): reached, closest approach and its horizontal and vertical parts, steps inside."""
    res = probe_episodes(TrainedPolicy(args.model), n_random=args.random)
    for label, reached, d_min, final, t, inside, across, depth in res:
        print(
            f"{label:10s} {'reached' if reached else 'missed '} at {t:5.1f} s: closest"
            f" {d_min:.2f} m ({across:.2f} m across, {depth:+.2f} m in depth), final"
            f" {final:.2f} m, {inside} steps inside an obstacle"
        )
    print(
        f"B reached: default {sum(r[1] for r in res[:3])}/3, random layouts"
        f" {sum(r[1] for r in res[3:])}/{len(res) - 3}"
    )


def cmd_probe(args: argparse.Namespace) -> None:
    """A short lever probe: the pre-training phase alone (no filter, ghost obstacles, the true
    current; ``pretrain_fraction=0.995``, so the filtered phase is one rollout), then the
    deterministic policy in those same conditions on seeds 0-2 of the default scenario and
    layouts random:0-11 (full 120 s episodes). Appends a line to ``<out>/probes.jsonl``."""
    import csv as _csv

    import auv_gym  # noqa: F401

    over = json.loads(args.settings)
    hp = over.pop("hp", {})
    settings = TrainSettings(
        seed=int(over.pop("seed", 1)),
        total_timesteps=args.timesteps,
        pretrain_fraction=0.995,
        out=args.runs,
        progress_bar=False,
        checkpoint_freq=0,
        run_name_suffix=args.name,
        hyperparam_overrides=hp,
        **over,
    )
    start = time.perf_counter()
    model = train(settings)
    wall = time.perf_counter() - start
    with (model.parent / "pretrain" / "progress.csv").open() as fh:
        rows = list(_csv.DictReader(fh))

    def last(key: str, n: int = 8) -> float:
        v = [float(r[key]) for r in rows[-n:] if r.get(key)]
        return float(np.mean(v)) if v else float("nan")

    res = probe_episodes(TrainedPolicy(model), n_random=args.random)
    saved = json.loads((model.parent / "settings.json").read_text())
    line = {
        "name": args.name,
        "timesteps": args.timesteps,
        "settings": args.settings,
        "train_wall_s": wall,
        "goal_tolerance_changes": saved.get("goal_tolerance_changes"),
        "last_rollouts_success": last("safety/episode_success_rate"),
        "last_rollouts_final_distance": last("safety/episode_final_distance"),
        "reached": sum(r[1] for r in res),
        "episodes": len(res),
        "random_reached": sum(r[1] for r in res if r[0] != "paper"),
        "random_episodes": sum(r[0] != "paper" for r in res),
        "episodes_inside_obstacles": sum(r[5] > 0 for r in res),
        "median_min_distance": float(np.median([r[2] for r in res])),
        "median_final_distance": float(np.median([r[3] for r in res])),
        "eval": res,
    }
    print(json.dumps({k: v for k, v in line.items() if k != "eval"}), flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with (out / "probes.jsonl").open("a") as fh:
        fh.write(json.dumps(line) + "\n")


class LinearVelocityLaw:
    """``v_ref = sat_{speed}(k_p e)``, no yaw rate, as the normalised action of the velocity
    action (``TrainSettings(action="velocity")``): what a policy of one gain achieves
    there. It has the :class:`~agents.ppo.policy.TrainedPolicy` members ``probe_episodes``
    uses (``settings``, ``reset``, ``predict``)."""

    def __init__(self, k_p: float = 0.4, speed: float | None = None) -> None:
        self.settings = TrainSettings(action="velocity", observe_current=False)
        self.k_p = k_p
        self.speed = self.settings.velocity_max if speed is None else speed

    def reset(self) -> None:
        """Nothing to forget."""

    def predict(self, observation: np.ndarray, *args: Any, **kwargs: Any) -> tuple[Any, None]:
        v_ref = self.k_p * np.asarray(observation[:3], dtype=np.float64)
        norm = float(np.linalg.norm(v_ref))
        if norm > self.speed:
            v_ref *= self.speed / norm
        action = np.append(v_ref / self.settings.velocity_max, 0.0)
        return action.astype(np.float32), None


def cmd_linear_law(args: argparse.Namespace) -> None:
    """The probe's episodes (``probe_episodes``) for :class:`LinearVelocityLaw`."""
    res = probe_episodes(LinearVelocityLaw(args.k_p, args.speed), n_random=args.random)
    for label, reached, d_min, _final, t, inside, _across, _depth in res:
        print(
            f"{label:10s} {'reached' if reached else 'missed '} at {t:5.1f} s: closest"
            f" {d_min:.2f} m, {inside} steps inside an obstacle (ghosts here)"
        )
    random = sum(r[1] for r in res[3:])
    total = sum(r[1] for r in res)
    print(f"B reached: {total}/{len(res)} (random layouts {random}/{len(res) - 3})")


def cmd_speed_bound(args: argparse.Namespace) -> None:
    """What the filter's speed bound costs a proposer that wants to go faster: the go-to-goal
    controller with a 0.5 m/s reference behind the rcbf filter at several bounds."""
    import gymnasium as gym

    import auv_gym  # noqa: F401
    from agents.scripted import GoToGoalGains, GoToGoalPolicy
    from auv_gym.params import InputBounds
    from safety import SafetyFilter

    print("| filter speed bound (m/s) | seed | reached B | time to B (s) | collided | "
          "interventions | min clearance (m) |\n|---|---|---|---|---|---|---|")  # fmt: skip
    for bound in args.bounds:
        for seed in range(args.seeds):
            env = SafetyFilter(
                gym.make("AUVObstacle-v0", bounds=InputBounds(speed_max=bound)), method="rcbf"
            )
            policy = GoToGoalPolicy(env, GoToGoalGains(v_max=args.v_ref))
            s = rollout(env, policy, seed=seed).summary()
            env.close()
            ttg = f"{s['time_to_goal']:.1f}" if s["time_to_goal"] is not None else "-"
            print(
                f"| {bound:g} | {seed} | {s['reached_goal']} | {ttg} | {s['collided']} | "
                f"{s['interventions']} | {s['min_clearance']:.3f} |",
                flush=True,
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="train and evaluate variants")
    t.add_argument("--variants", default=",".join(VARIANTS))
    t.add_argument("--timesteps", type=int, default=400_000)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--filter", action=argparse.BooleanOptionalAction, default=True)
    t.add_argument("--base", default="", help="JSON of TrainSettings overrides for all")
    t.add_argument("--eval", default="filter,no-filter", help="filter, no-filter or both")
    t.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 of the default scenario")
    t.add_argument("--random", type=int, default=10, help="unseen random layouts")
    t.add_argument("--out", default="docs/ppo", help="results, curves and figures")
    t.add_argument("--runs", default="runs/ablation", help="run folders (models, logs)")
    t.set_defaults(func=cmd_train)
    e = sub.add_parser("evaluate", help="evaluate a trained run and append it to the table")
    e.add_argument("--run", required=True, help="the run folder (model.zip, settings.json)")
    e.add_argument("--name", required=True, help="its name in the table and the curves")
    e.add_argument("--note", default="", help="a remark kept with its line")
    e.add_argument("--eval", default="filter,no-filter", help="filter, no-filter or both")
    e.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 of the default scenario")
    e.add_argument("--random", type=int, default=50, help="unseen random layouts")
    e.add_argument("--out", default="docs/ppo", help="results, curves and figures")
    e.add_argument(
        "--compare", default="", help="take the episodes of this auv-safe compare results.json"
    )
    e.set_defaults(func=cmd_evaluate)
    p = sub.add_parser("plot", help="learning curves and the table of <out>/ablation.jsonl")
    p.add_argument("--out", default="docs/ppo")
    p.set_defaults(func=cmd_plot)
    _add_probe_parsers(sub)
    b = sub.add_parser("speed-bound", help="the go-to-goal law behind filters of several bounds")
    b.add_argument("--bounds", type=float, nargs="+", default=[0.2, 0.5])
    b.add_argument("--v-ref", type=float, default=0.5, help="the controller's reference speed")
    b.add_argument("--seeds", type=int, default=3)
    b.set_defaults(func=cmd_speed_bound)
    lin = sub.add_parser(
        "linear-law", help="a linear velocity law on the goal error, in the probe's episodes"
    )
    lin.add_argument("--k-p", type=float, default=0.4, help="gain (1/s)")
    lin.add_argument("--speed", type=float, default=None, help="its largest speed (m/s)")
    lin.add_argument("--random", type=int, default=20, help="random layouts 0..N-1")
    lin.set_defaults(func=cmd_linear_law)
    args = ap.parse_args()
    args.func(args)


def _add_probe_parsers(sub: argparse._SubParsersAction) -> None:
    """The commands that check a policy in the pre-training's conditions."""
    c = sub.add_parser("checkpoints", help="probe a run's pre-training checkpoints")
    c.add_argument("--run", required=True, help="the run folder")
    c.add_argument(
        "--decisions", type=int, nargs="*", help="checkpoints (PPO decisions; default: the last)"
    )
    c.add_argument("--random", type=int, default=10, help="random layouts 0..N-1")
    c.add_argument(
        "--settings", default="{}", help="JSON TrainSettings of a run without settings.json"
    )
    c.set_defaults(func=cmd_checkpoints)
    i = sub.add_parser("inspect", help="a trained model in the pre-training's conditions")
    i.add_argument("--model", required=True, help="a model folder (model.zip, settings.json)")
    i.add_argument("--random", type=int, default=20, help="random layouts 0..N-1")
    i.set_defaults(func=cmd_inspect)
    q = sub.add_parser("probe", help="a short pre-training-only probe of one setting")
    q.add_argument("--name", required=True)
    q.add_argument("--timesteps", type=int, default=300_000)
    q.add_argument(
        "--settings",
        default="{}",
        help='JSON of TrainSettings overrides ("seed" default 1; "hp": PPO hyperparameters)',
    )
    q.add_argument("--random", type=int, default=12, help="random layouts 0..N-1")
    q.add_argument("--out", default="docs/ppo")
    q.add_argument("--runs", default="runs/probes")
    q.set_defaults(func=cmd_probe)


if __name__ == "__main__":
    main()
