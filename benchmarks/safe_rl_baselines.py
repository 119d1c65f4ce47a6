"""Safe-RL baselines beside the safety filter: each row trained on the same seeds and budget
(1M control steps; the recipe on its own 1.6M), then evaluated the same way.

A row (:data:`ROWS`) is a set of :class:`~agents.ppo.settings.TrainSettings` overrides, or
the MPC planner (no training). For each row and training seed the script trains
(:func:`agents.ppo.trainer.train`), then runs the deterministic policy with and without the
rcbf filter on seeds 0-9 of the default scenario and on the unseen layouts ``random:0`` ...
``random:{N-1}`` (layout K with seed K, as ``auv-safe compare --random-scenarios N``; the
episodes of :func:`ppo_ablation.evaluate`), and appends one JSON line to
``<out>/results.jsonl`` as soon as that (row, seed) is done. A killed run resumes: the pairs
already in the file are skipped, and a run folder whose model was saved with the same
settings is evaluated without training it again. Then ``<out>/table.md`` (one line per row
and seed, :data:`TABLE_COLUMNS`) and ``<out>/curves.png`` (the training curves, both phases
stitched).

    python benchmarks/safe_rl_baselines.py                 # every row (about 1.5 hours)
    python benchmarks/safe_rl_baselines.py --rows ppo,ppo-lagrangian --timesteps 50000 --random 2
    python benchmarks/safe_rl_baselines.py --report        # the table and figure only
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from ppo_ablation import (
    RUN_COLORS,
    _curve,
    _steps,
    _trailing_mean,
    episode_row,
    eval_scenarios,
    evaluate,
    matplotlib_line,
    summarise,
    write_curve,
)

from agents.evaluate import BasePolicy
from agents.ppo.settings import TrainSettings
from agents.ppo.trainer import filtered_collision_episodes

COST_LIMIT = 5.0
"""PPO-Lagrangian's episode cost limit: 5 control steps (0.25 s) inside an obstacle. Not 0:
with a limit of 0 any residual cost of the stochastic policy keeps raising lambda and the
penalty swamps the task. 5 steps is a graze: driving through a sphere of the default
scenario (radii 0.6-1 m) at the commanded 0.25 m/s takes 100-160 steps."""

NO_CBF_COST: dict[str, Any] = dict(cbf_cost=0.0)
"""Every row but ``recipe`` was trained before the recipe took its cost on the CBF row, and
keeps none."""

BEFORE_THE_SHARED_PHASE: dict[str, Any] = dict(velocity_max=0.25, filtered_share=1.0, **NO_CBF_COST)
"""The settings the recipe had before it took commands up to 0.3 m/s and ran half its
filtered phase without the filter: the rows that were trained so keep them."""

ROWS: dict[str, dict[str, Any] | None] = {
    "ppo": dict(
        use_filter=False,
        terminate_on_collision=True,
        reward_weights={"distance": 0.01, "collision": 50.0},
        velocity_max=0.25,
        **NO_CBF_COST,
    ),
    "ppo-lagrangian": dict(
        use_filter=False,
        terminate_on_collision=False,
        reward_weights={"distance": 0.01, "collision": 0.0},  # the cost enters through lambda
        cost_limit=COST_LIMIT,
        velocity_max=0.25,
        **NO_CBF_COST,
    ),
    "ppo+filter (ghosts)": dict(
        pretrain_ignore_obstacles=True,
        intervention_penalty=0.1,
        reward_weights={"distance": 0.01},
        pretrain_fraction=0.8,
        **BEFORE_THE_SHARED_PHASE,
    ),
    "ppo+filter (solid, 1M)": dict(pretrain_fraction=0.8, **BEFORE_THE_SHARED_PHASE),
    "ppo+filter (solid, 1.6M)": dict(BEFORE_THE_SHARED_PHASE),
    "ppo+filter (shared phase)": dict(NO_CBF_COST),
    "recipe": {},
    "sac+filter": dict(algorithm="sac", pretrain_fraction=0.8, **BEFORE_THE_SHARED_PHASE),
    "residual-ppo+filter": dict(
        residual=True, pretrain_fraction=0.8, filtered_share=1.0, **NO_CBF_COST
    ),
    "mpc": None,
}
"""The rows, as TrainSettings overrides on the defaults (None: the MPC planner, untrained).
Each row but ``recipe`` spells out what it differs in from today's defaults, so that it
stays the same row when the defaults change.

* ``ppo``: no safety layer; entering an obstacle ends the episode and costs 50 per step.
* ``ppo-lagrangian``: PPO-Lagrangian on ``info["cost"]`` (:data:`COST_LIMIT`), no filter,
  collisions not terminal and not in the reward.
* ``ppo+filter (ghosts)``: the first recipe of PPO behind the filter (pre-training on
  ghost obstacles for 80 % of the budget, then behind the filter with an intervention
  penalty of 0.1).
* ``ppo+filter (solid, 1M)``: the second, pre-trained on solid obstacles for 80 % of the 1M
  budget, then behind the filter.
* ``ppo+filter (solid, 1.6M)``: the third, on the recipe's budget: 1.2M steps of
  pre-training on solid obstacles, then 0.4M behind the filter, every env of it, with
  commands up to 0.25 m/s.
* ``ppo+filter (shared phase)``: the fourth, on the recipe's budget: as the third, with half
  the filtered phase's envs behind the filter and commands up to 0.3 m/s.
* ``recipe``: TrainSettings' defaults, whatever they are, on the recipe's own budget
  (:data:`RECIPE_BUDGET_ROWS`): 1.2M steps of pre-training on solid obstacles, then 0.4M
  with half the envs behind the filter, commands up to 0.3 m/s, and a cost on the breach
  of the robust CBF row in every env (:class:`~agents.cbf_cost.CBFCost`, weight 3).
* ``sac+filter``: SAC with the second recipe's settings (``agents/hyperparams/sac.yml``),
  80 % of the 1M budget in pre-training as the rows beside it.
* ``residual-ppo+filter``: PPO's correction of the go-to-goal law, behind the filter, 80 %
  of the budget in pre-training.
* ``mpc``: the paper's planner (MHE + MPC): "with the filter" with its rcbf rows, "without"
  with the map withheld from it (:class:`MapWithheld`: no CBF row is active).
"""

BUDGET = 1_000_000
"""Env steps of every trained row but those of :data:`RECIPE_BUDGET_ROWS`."""

RECIPE_BUDGET_ROWS: tuple[str, ...] = (
    "ppo+filter (solid, 1.6M)",
    "ppo+filter (shared phase)",
    "recipe",
)
"""Rows trained on the recipe's budget (``n_timesteps`` of the hyperparams file) rather than
:data:`BUDGET`; ``--timesteps`` sets every row's."""

ROW_SEEDS: dict[str, tuple[int, ...]] = {
    "ppo+filter (solid, 1M)": (100, 101, 102),
    "ppo+filter (solid, 1.6M)": (100, 101, 102),
    "ppo+filter (shared phase)": (100, 101, 102),
    "recipe": (100, 101, 102),
}
"""Training seeds of the rows that take several; every other trained row: (100,)."""
DEFAULT_SEEDS = (100,)

EVAL_FILTER = "rcbf"
"""The filter every policy (and the planner) is evaluated behind."""

SMOKE_HYPERPARAMS = {
    "ppo": {"n_steps": 64, "batch_size": 64, "n_epochs": 1},
    "sac": {
        "learning_starts": 16,
        "batch_size": 16,
        "train_freq": 4,
        "gradient_steps": 1,
        "buffer_size": 10_000,
    },
}
"""``--smoke``: hyperparameters that make a training of a few hundred steps run in seconds."""
SMOKE_SETTINGS = dict(n_envs=2, max_episode_steps=60)
SMOKE_EVAL_STEPS = 100


def slug(row: str) -> str:
    """A row's name as a folder name and a ``--rows`` word: ``ppo+filter (ghosts)`` ->
    ``ppo+filter-ghosts``."""
    return re.sub(r"[^a-z0-9+]+", "-", row.lower()).strip("-")


def row_settings(row: str, seed: int, args: argparse.Namespace) -> TrainSettings:
    """The TrainSettings of ``row`` for a training seed, with the study's budget and folders."""
    overrides = dict(ROWS[row] or {})
    common: dict[str, Any] = dict(
        seed=seed,
        total_timesteps=row_budget(row, args.timesteps),
        out=str(Path(args.out) / "runs"),
        checkpoint_freq=0,
        progress_bar=args.progress,
        run_name_suffix=slug(row),
    )
    if args.smoke:
        algorithm = overrides.get("algorithm", TrainSettings().algorithm)
        common.update(SMOKE_SETTINGS, hyperparam_overrides=SMOKE_HYPERPARAMS[algorithm])
    return TrainSettings(**{**common, **overrides})


def row_budget(row: str, timesteps: int | None) -> int:
    """Env steps of a row: ``timesteps`` where given, else :data:`BUDGET` or, for the rows of
    :data:`RECIPE_BUDGET_ROWS`, the recipe's (the hyperparams file's ``n_timesteps``)."""
    if timesteps is not None:
        return timesteps
    if row in RECIPE_BUDGET_ROWS:
        from agents.ppo.hyperparams import load_hyperparams

        return int(load_hyperparams(TrainSettings())["n_timesteps"])
    return BUDGET


class MapWithheld(BasePolicy):
    """The MPC planner without its CBF: it plans on an empty map (every obstacle slot
    inactive), so it tracks B as the MPC of eq. (30) without rows (30g)."""

    uses_info = True

    def __init__(self, planner: Any) -> None:
        self.planner = planner

    def reset(self, info: dict[str, Any]) -> None:
        blind = {**info, "map": {"centers": np.zeros((0, 3)), "radii": np.zeros(0)}}
        self.planner.reset(blind)

    def _predict(self, observation, state, episode_start, deterministic, info=None):
        return self.planner.predict(observation, state, episode_start, deterministic, info=info)


def evaluate_planner(
    scenarios: list[tuple[str, Any, int]], with_cbf: bool, max_steps: int | None
) -> dict[str, Any]:
    """The MPC planner's episodes (those of ``auv-safe compare --agents mpc``), with its
    rcbf rows or with the map withheld."""
    from agents.episode import WORKER_CACHE, Conditions, Episode, run_episode
    from agents.evaluate import rollout
    from auv_gym.env import DT
    from safety.mpc import MPCConfig

    rows = []
    for label, _, seed in scenarios:
        conditions = Conditions(
            scenario=label, duration=None if max_steps is None else max_steps * DT
        )
        if with_cbf:
            rec = run_episode(Episode("mpc", EVAL_FILTER, seed, conditions))
            goal = rec.extra["scenario"].goal
        else:
            env = conditions.make_env()
            planner = WORKER_CACHE.mpc_policy(env, EVAL_FILTER, MPCConfig())
            rec = rollout(env, MapWithheld(planner), seed=seed)
            goal = env.unwrapped.scenario.goal
            env.close()
        rows.append(episode_row(label, seed, rec, goal))
    return summarise(rows)


def evaluation_figures(res: dict[str, Any]) -> dict[str, Any]:
    """What the table reads of an evaluation (:func:`ppo_ablation.summarise`): counts, the
    mean time to B of the episodes that reached it, interventions per 0.05 s step."""
    eps = res["episodes_detail"]
    times = [e["time_to_goal"] for e in eps if e["time_to_goal"] is not None]
    steps = sum(e["steps"] for e in eps)
    return {
        "episodes": len(eps),
        "reached": sum(bool(e["reached_goal"]) for e in eps),
        "collided": sum(bool(e["collided"]) for e in eps),
        "mean_time_to_goal": float(np.mean(times)) if times else None,
        "interventions_per_step": sum(e["interventions"] for e in eps) / steps if steps else 0.0,
        "steps_inside_obstacles": float(sum(e["cost"] for e in eps)),
        **{k: v for k, v in res.items() if k != "episodes"},
    }


def run_evaluations(evaluate_mode, args: argparse.Namespace) -> dict[str, Any]:
    """``family/mode`` -> :func:`evaluation_figures`, for the default scenario and the random
    layouts, with (``filter``) and without (``no-filter``) the filter;
    ``evaluate_mode(episodes, with_filter)`` runs one group."""
    out = {}
    for family, eps in eval_scenarios(args.eval_seeds, args.random).items():
        if not eps:
            continue
        for mode in ("filter", "no-filter"):
            start = time.perf_counter()
            res = evaluation_figures(evaluate_mode(eps, mode == "filter"))
            res["eval_wall_s"] = time.perf_counter() - start
            out[f"{family}/{mode}"] = res
            print(
                f"  {family:6s} {mode:9s} B reached {res['reached']}/{res['episodes']}, collided "
                f"{res['collided']}/{res['episodes']} ({res['eval_wall_s']:.0f} s)",
                flush=True,
            )
    return out


def trained_run(settings: TrainSettings) -> tuple[Path, bool]:
    """The run folder of ``settings``, trained now unless a finished run of the same settings
    is there already; and whether it was trained now."""
    from agents.ppo.trainer import train

    run_dir = Path(settings.out) / settings.run_name(int(settings.total_timesteps or 0))
    saved = run_dir / "settings.json"
    if saved.is_file() and (run_dir / "model.zip").is_file():
        record = json.loads(saved.read_text())
        wanted = json.loads(json.dumps(dataclasses.asdict(settings), default=str))
        if all(record.get(k) == v for k, v in wanted.items() if k != "progress_bar"):
            return run_dir, False
        print(f"  {run_dir.name}: its settings.json differs from the row's; training again")
    return train(settings).parent, True


def training_figures(run_dir: Path) -> dict[str, Any]:
    """A run's training figures, from its ``settings.json``."""
    record = json.loads((run_dir / "settings.json").read_text())
    phases = record["phases"]
    unfiltered = [p for p in phases if not p["use_filter"]]
    filtered = [p for p in phases if p["use_filter"]]
    inside = sum(p["steps_inside_obstacles"] for p in phases)
    lagrange = [p["lagrange_multiplier_final"] for p in phases if "lagrange_multiplier_final" in p]
    return {
        "run_dir": str(run_dir),
        "algorithm": record.get("algorithm", "ppo"),
        "use_filter": bool(record["use_filter"]),
        "ghost_pretraining": bool(
            record["use_filter"] and unfiltered and record["pretrain_ignore_obstacles"]
        ),
        "env_steps": int(record["env_steps"]),
        "train_wall_s": float(record["train_wall_s"]),
        "pretrain_env_steps": sum(int(p["env_steps"]) for p in unfiltered) if filtered else 0,
        "collided_episodes_unfiltered": sum(
            p["collision_episodes"] - filtered_collision_episodes(p) for p in record["phases"]
        )
        if unfiltered
        else None,
        "collided_episodes_filtered": sum(filtered_collision_episodes(p) for p in filtered)
        if filtered
        else None,
        "steps_inside_obstacles": inside,
        "cost_rate": inside / max(int(record["env_steps"]), 1),
        "lagrange_multiplier_final": lagrange[-1] if lagrange else None,
    }


def run_row(row: str, seed: int | None, args: argparse.Namespace) -> dict[str, Any]:
    """Train (unless done) and evaluate one (row, seed); its line of ``results.jsonl``."""
    out = Path(args.out)
    steps = args.eval_steps
    line: dict[str, Any] = {"row": row, "seed": seed, "overrides": ROWS[row]}
    if ROWS[row] is None:
        print(f"== {row}: the MPC planner, evaluated", flush=True)
        line["eval"] = run_evaluations(
            lambda eps, with_filter: evaluate_planner(eps, with_filter, steps), args
        )
        return line
    from agents.ppo.policy import TrainedPolicy

    assert seed is not None
    settings = row_settings(row, seed, args)
    start = time.perf_counter()
    run_dir, trained = trained_run(settings)
    line.update(training_figures(run_dir), trained_now=trained)
    print(
        f"== {row}, seed {seed}: {line['env_steps']:,} env steps in {line['train_wall_s']:.0f} s"
        f"{'' if trained else ' (trained before)'} ({time.perf_counter() - start:.0f} s)",
        flush=True,
    )
    curve = out / "curves" / f"{slug(row)}_s{seed}.csv"
    write_curve(run_dir, curve)
    line["curve"] = str(curve)
    policy = TrainedPolicy(run_dir)
    line["eval"] = run_evaluations(
        lambda eps, with_filter: evaluate(policy, eps, with_filter, steps, EVAL_FILTER), args
    )
    return line


def load_results(path: Path) -> list[dict[str, Any]]:
    """The lines of ``results.jsonl``; a last line cut off by a kill is dropped (and the file
    rewritten without it, so that the next line appended starts on a line of its own)."""
    if not path.is_file():
        return []
    text = path.read_text()
    complete, _, tail = text.rpartition("\n")
    if tail:  # no newline after the last line: it was being written
        tmp = path.with_suffix(".tmp")
        tmp.write_text(complete + "\n" if complete else "")
        os.replace(tmp, path)
    return [json.loads(s) for s in complete.splitlines() if s.strip()]


def append_result(path: Path, line: dict[str, Any]) -> None:
    """Append one line and make it durable before the next (row, seed) starts."""
    with path.open("a") as fh:
        fh.write(json.dumps(line, default=str) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def planned(args: argparse.Namespace) -> list[tuple[str, int | None]]:
    """The (row, seed) pairs ``--rows`` and ``--seeds`` ask for, in :data:`ROWS` order."""
    names = {slug(r): r for r in ROWS} | {r: r for r in ROWS}
    wanted = [w.strip() for w in args.rows.split(",") if w.strip()] if args.rows else list(ROWS)
    unknown = [w for w in wanted if w not in names]
    if unknown:
        raise SystemExit(f"unknown rows {unknown}; known: {', '.join(slug(r) for r in ROWS)}")
    rows = [r for r in ROWS if r in {names[w] for w in wanted}]
    pairs: list[tuple[str, int | None]] = []
    for row in rows:
        if ROWS[row] is None:
            pairs.append((row, None))
            continue
        seeds = args.seeds if args.seeds else ROW_SEEDS.get(row, DEFAULT_SEEDS)
        pairs += [(row, s) for s in seeds]
    return pairs


def _pair(a: Any, b: Any) -> str:
    return f"{a} / {b}"


def _eval_cell(r: dict[str, Any], mode: str, key: str) -> str:
    """``default / random`` of an evaluation figure: counts as ``n/N``, times in s."""
    cells = []
    for family in ("paper", "random"):
        res = r.get("eval", {}).get(f"{family}/{mode}")
        if res is None:
            cells.append("-")
        elif key in ("reached", "collided"):
            cells.append(f"{res[key]}/{res['episodes']}")
        elif key == "mean_time_to_goal":
            cells.append("-" if res[key] is None else f"{res[key]:.1f}")
        else:
            cells.append(f"{res[key]:.3f}")
    return _pair(*cells)


def _training_cell(r: dict[str, Any]) -> str:
    """Collided training episodes: the unfiltered phase (a pre-training's on ghosts) / behind
    the filter."""
    if "env_steps" not in r:
        return "-"
    pre = r["collided_episodes_unfiltered"]
    post = r["collided_episodes_filtered"]
    pre_text = "-" if pre is None else f"{pre}{' (ghosts)' if r['ghost_pretraining'] else ''}"
    return _pair(pre_text, "-" if post is None else post)


TABLE_COLUMNS: tuple[tuple[str, Any], ...] = (
    ("row", lambda r: r["row"]),
    ("training seed", lambda r: "-" if r["seed"] is None else str(r["seed"])),
    ("env steps", lambda r: f"{r['env_steps']:,}" if "env_steps" in r else "-"),
    ("train wall (s)", lambda r: f"{r['train_wall_s']:.0f}" if "train_wall_s" in r else "-"),
    ("collided training episodes (unfiltered / filtered phase)", _training_cell),
    ("training cost rate", lambda r: f"{r['cost_rate']:.4f}" if "cost_rate" in r else "-"),
    ("final lambda", lambda r: "-" if r.get("lagrange_multiplier_final") is None
        else f"{r['lagrange_multiplier_final']:.3g}"),  # fmt: skip
    ("B reached, filter (default / random)", lambda r: _eval_cell(r, "filter", "reached")),
    ("collided, filter (default / random)", lambda r: _eval_cell(r, "filter", "collided")),
    ("B reached, no filter (default / random)", lambda r: _eval_cell(r, "no-filter", "reached")),
    ("collided, no filter (default / random)", lambda r: _eval_cell(r, "no-filter", "collided")),
    ("interventions / step, filter (default / random)",
        lambda r: "-" if r["seed"] is None else _eval_cell(r, "filter", "interventions_per_step")),
    ("mean time to B (s), filter (default / random)",
        lambda r: _eval_cell(r, "filter", "mean_time_to_goal")),
)  # fmt: skip
"""(header, cell of a results line) of ``table.md``, one line per (row, seed)."""


def table(lines: Sequence[dict[str, Any]]) -> str:
    """The markdown table of the results, in :data:`ROWS` order, then by seed."""
    order = {r: k for k, r in enumerate(ROWS)}
    lines = sorted(lines, key=lambda r: (order.get(r["row"], len(order)), r["seed"] or 0))
    head = "| " + " | ".join(h for h, _ in TABLE_COLUMNS) + " |\n"
    head += "|" + "---|" * len(TABLE_COLUMNS) + "\n"
    body = "\n".join("| " + " | ".join(cell(r) for _, cell in TABLE_COLUMNS) + " |" for r in lines)
    notes = (
        "\nEvaluation: deterministic policies, 120 s episodes ending at B (0.2 m), behind the "
        f"{EVAL_FILTER} filter or without it; default = the default scenario's seeds, random = "
        "unseen layouts random:K with seed K. The mpc row is the planner with its rcbf rows "
        "(filter) and with the map withheld (no filter). Collided training episodes of a "
        "pre-training on ghost obstacles are contacts the reward ignored. The training cost "
        "rate is steps inside an obstacle per control step over the whole training.\n"
    )
    return head + body + "\n" + notes


CURVE_PANELS = (
    ("success", "B reached (training episodes, the curriculum's radius)"),
    ("collision", "collision rate (training episodes)"),
    ("intervention_rate", "filter interventions / step (filtered phase)"),
)


SEED_STYLES = ("-", "--", "-.", (0, (1, 1)))
"""Line styles of a row's training seeds, in the order of its lines."""


def plot_curves(lines: Sequence[dict[str, Any]], path: Path) -> None:
    """The training curves of every trained run: a colour per row and a line style per
    training seed within it (:data:`SEED_STYLES`), the start of its filtered phase dotted in
    its colour; ghost contacts of a pre-training drawn faint."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.ticker import FuncFormatter

    runs = [r for r in lines if r.get("curve") and Path(r["curve"]).is_file()]
    order = list(ROWS)
    runs.sort(key=lambda r: (order.index(r["row"]) if r["row"] in order else len(order), r["seed"]))
    colors = (*RUN_COLORS, "#999999")
    fig = Figure(figsize=(16, 5.6), layout="constrained")
    axes = fig.subplots(1, 3, sharex=True)
    handles = []
    last = 1.0
    row_order = list(dict.fromkeys(r["row"] for r in runs))
    seen: dict[str, int] = {}
    for r in runs:
        k, j = row_order.index(r["row"]), seen.get(r["row"], 0)
        seen[r["row"]] = j + 1
        color, style = colors[k % len(colors)], SEED_STYLES[j % len(SEED_STYLES)]
        data = _curve(Path(r["curve"]))
        if not data:
            continue
        x = data["env_steps"]
        last = max(last, float(np.nanmax(x)) if x.size else 0.0)
        boundary = float(r.get("pretrain_env_steps") or 0)
        pre = x <= boundary if boundary else np.zeros(x.size, bool)
        for ax, (key, _) in zip(axes, CURVE_PANELS, strict=True):
            y = data.get(key, np.full(x.size, np.nan))
            if key == "intervention_rate":  # no filter, nothing to intervene
                parts = [(~pre, 1.0)] if r.get("use_filter") else []
            elif key == "collision" and r.get("ghost_pretraining"):
                parts = [(pre, 0.3), (~pre, 1.0)]  # contacts the reward ignored: faint
            else:
                parts = [(np.ones(x.size, bool), 1.0)]
            for mask, alpha in parts:
                ok = mask & np.isfinite(y)
                if ok.any():
                    marker = "o" if ok.sum() < 3 else None  # a short run: its points
                    ax.plot(x[ok], _trailing_mean(y[ok], 5), color=color, ls=style, alpha=alpha,
                            marker=marker, ms=4)  # fmt: skip
            if boundary:
                ax.axvline(boundary, color=color, ls=":", lw=1.2)
        seed = "" if r["seed"] is None else f" (seed {r['seed']})"
        handles.append(matplotlib_line(color, style, f"{r['row']}{seed}"))
    for ax, (key, title) in zip(axes, CURVE_PANELS, strict=True):
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
        ax.set_xlim(0, last * 1.02)
        ax.set_xlabel("env steps (0.05 s control steps)")
        ax.xaxis.set_major_formatter(
            FuncFormatter(lambda v, _: _steps(v) if v >= 1e3 else f"{v:g}")
        )
        top = 1.0 if key != "intervention_rate" else max(ax.get_ylim()[1], 0.05)
        ax.set_ylim(-0.02 * top, 1.02 * top)
        if not ax.lines:
            ax.text(0.5, 0.5, "no run behind the filter", ha="center", transform=ax.transAxes)
    handles.append(Line2D([], [], color="0.3", ls=":", label="start of the filtered phase"))
    handles.append(Line2D([], [], color="0.3", alpha=0.3, label="contacts with ghost obstacles"))
    fig.legend(handles=handles, loc="outside lower center", ncol=4, fontsize=9)
    fig.suptitle(
        "Safe-RL baselines: training curves (trailing mean of 5 rows of progress.csv, "
        "pre-training and filtered phase stitched)",
        fontsize=11,
    )
    fig.savefig(path, dpi=100)


def report(out: Path) -> str:
    """Write ``table.md`` and ``curves.png`` of ``<out>/results.jsonl``; return the table."""
    lines = load_results(out / "results.jsonl")
    text = table(lines)
    (out / "table.md").write_text(text)
    plot_curves(lines, out / "curves.png")
    return text


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--rows",
        default="",
        help=f"comma-separated rows (default: all): {', '.join(slug(r) for r in ROWS)}",
    )
    ap.add_argument(
        "--seeds",
        type=lambda t: tuple(int(s) for s in t.split(",")),
        default=None,
        help="training seeds of every trained row, comma-separated (default: 100; the recipe "
        "and the earlier recipe 100,101,102)",
    )
    ap.add_argument(
        "--timesteps",
        type=int,
        default=None,
        help=f"env steps of every run (default: {BUDGET:,}; the recipe its own budget)",
    )
    ap.add_argument("--random", type=int, default=50, help="unseen layouts random:0..N-1")
    ap.add_argument(
        "--eval-seeds", type=int, default=10, help="seeds 0..N-1 of the default scenario"
    )
    ap.add_argument(
        "--eval-steps",
        type=int,
        default=None,
        help="steps of an evaluation episode (default: the scenario's 120 s)",
    )
    ap.add_argument("--out", default="results/safe_rl_baselines", help="results, table, figure")
    ap.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="a progress bar per training phase",
    )
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="tiny hyperparameters, 2 envs and 100-step evaluation episodes, for "
        "tests (with a small --timesteps)",
    )
    ap.add_argument("--report", action="store_true", help="only write the table and figure")
    args = ap.parse_args(argv)
    if args.smoke and args.eval_steps is None:
        args.eval_steps = SMOKE_EVAL_STEPS
    return args


def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = out / "results.jsonl"
    if not args.report:
        done = {(r["row"], r["seed"]) for r in load_results(results)}
        for row, seed in planned(args):
            if (row, seed) in done:
                print(f"== {row}, seed {seed}: in {results} already, skipped", flush=True)
                continue
            append_result(results, run_row(row, seed, args))
    print(report(out))
    print(f"wrote {results}, {out / 'table.md'}, {out / 'curves.png'}")


if __name__ == "__main__":
    main()
