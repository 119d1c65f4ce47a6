"""``auv-safe compare``: every agent on the same seeds and scenarios.

Agents: ``random``, ``scripted`` (go-to-goal, ignores obstacles), ``scripted+filter``,
``ppo`` and ``ppo+filter`` (a trained model given with ``--model``, by default the one
shipped in ``agents/models/``), ``mpc`` (the paper's planner, MHE + RCBF-MPC), and
``oracle`` (:mod:`agents.oracle`: a long-horizon MPC with the true plant, current and map,
the reference that says whether a collision was avoidable; run only when named).
``+filter`` wraps the env in :class:`~safety.filter.SafetyFilter` with the chosen CBF
method. Episodes end at the goal (the env's default) or after the scenario's duration.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents import tables
from agents.episode import (  # noqa: F401  (one make_agent)
    AGENTS,
    CBF_VARIANTS,
    DEFAULT_AGENTS,
    BatchOptions,
    Conditions,
    Episode,
    make_agent,
)
from agents.figures import OKABE_ITO

AGENT_COLORS = {
    "random": "0.6",
    "scripted": OKABE_ITO["orange"],
    "scripted+filter": OKABE_ITO["bluish green"],
    "ppo": OKABE_ITO["reddish purple"],
    "ppo+filter": OKABE_ITO["sky blue"],
    "mpc": OKABE_ITO["blue"],
    "oracle": OKABE_ITO["black"],
}
"""Each agent's colour in ``paths.png`` (colour-blind safe, :mod:`agents.figures`)."""

VIEW_MARGIN = 1.0
"""Metres of room that ``paths.png`` keeps around the scene and the goal-seeking paths; the
random agent's drift is cut at its edge."""


@dataclass(frozen=True)
class CompareSetup:
    """What every run of ``auv-safe compare`` shares: its conditions, the random layouts
    beside them, and what the agents' safety layers and PPO model are."""

    conditions: Conditions = Conditions()
    """The seeded runs' conditions (``conditions.scenario`` their layout); the random layouts
    run under the same conditions otherwise."""
    n_random: int = 0
    """Also run on this many random layouts (layout K drawn from seed K, run with seed K)."""
    method: str = "rcbf"
    """CBF variant of the filter and of the MPC planner."""
    model: str | None = None
    """A trained PPO model for the ``ppo`` agents (None: the shipped one)."""


@dataclass(frozen=True)
class CompareRun:
    agent: str
    seed: int
    conditions: Conditions = Conditions()
    """The run's conditions; ``conditions.scenario`` is its layout: ``"paper"``,
    ``"diagonal"``, a file, or ``"random:K"`` (the layout drawn from seed K)."""
    method: str = "rcbf"
    """CBF variant of the filter and of the MPC planner."""
    model: str | None = None
    """A trained PPO model for the ``ppo`` agents."""
    batch: BatchOptions = BatchOptions()

    @property
    def scenario(self) -> str:
        return self.conditions.scenario

    @property
    def video_name(self) -> str:
        from agents.video.recorder import run_name

        return run_name(self.agent, self.scenario, f"seed{self.seed}") + ".mp4"

    def episode(self) -> Episode:
        """This run as an :class:`~agents.episode.Episode` (ends at B or the duration)."""
        return Episode(self.agent, self.method, self.seed, self.conditions, model=self.model)


def run_one(run: CompareRun) -> dict[str, Any]:
    from agents.episode import run_episode
    from agents.video.recorder import VideoSpec

    rec = run_episode(run.episode(), video=VideoSpec.of_batch(run.batch, run.video_name))
    record = {"agent": run.agent, "seed": run.seed, "scenario": run.scenario, **rec.summary()}
    return {
        "record": record,
        "path": rec.states[:, :3],
        "hits": rec.collision_points,
        "scenario": rec.extra["scenario"],
    }


def run_compare(
    agents: Sequence[str] = DEFAULT_AGENTS,
    seeds: Sequence[int] = (0,),
    setup: CompareSetup = CompareSetup(),
    batch: BatchOptions = BatchOptions(),
    out: str | Path = "results/compare",
) -> list[dict[str, Any]]:
    """Run each agent under ``setup.conditions`` for every seed (on every layout of
    ``setup.conditions.layouts()``), and on the ``setup.n_random`` random layouts.

    ``batch.video``: a folder for one MP4 per run (``AGENT_SCENARIO_seedS.mp4``) and, with
    several agents, one grid per layout and seed (``SCENARIO_seedS_grid.mp4``)."""
    from agents.evaluate import run_episodes

    for a in agents:
        if a not in AGENTS:
            raise ValueError(f"unknown agent {a!r}; choose from {AGENTS}")
    agents, model = _with_model(list(agents), setup.model)
    conditions = setup.conditions
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    named = conditions.layouts()
    layouts = [(s, c) for c in named for s in seeds]
    layouts += [
        (k, dataclasses.replace(conditions, scenario=f"random:{k}")) for k in range(setup.n_random)
    ]
    runs = [CompareRun(a, s, c, setup.method, model, batch) for s, c in layouts for a in agents]
    results = run_episodes(run_one, runs, batch.engine(), batch.progress)
    if batch.video and len(agents) > 1:
        _tile_videos(runs, Path(batch.video))
    records = [r["record"] for r in results]
    (out / "results.json").write_text(json.dumps({"runs": records}, indent=2))
    (out / "table.md").write_text(compare_table(records))
    first = [
        r
        for r in results
        if r["record"]["scenario"] == named[0].scenario and r["record"]["seed"] == seeds[0]
    ]
    if first:
        plot_paths(out / "paths.png", first)
    return records


def _with_model(agents: list[str], model: str | None) -> tuple[list[str], str | None]:
    """The PPO model to use (the shipped one when none is given), and the agents that can
    run: without any model the ``ppo`` agents are dropped, with a message."""
    if model is None:
        from agents.ppo.policy import DEFAULT_MODEL, MODEL_FILE

        if (DEFAULT_MODEL / MODEL_FILE).is_file():  # the policy shipped with the package
            return agents, str(DEFAULT_MODEL / MODEL_FILE)
        dropped = [a for a in agents if a.startswith("ppo")]
        if dropped:
            print(f"no --model given and no shipped model: skipping {', '.join(dropped)}")
        return [a for a in agents if not a.startswith("ppo")], None
    from agents.ppo.policy import MODEL_FILE, SHIPPED_MODELS

    if model in SHIPPED_MODELS:  # a shipped policy by name
        return agents, str(SHIPPED_MODELS[model] / MODEL_FILE)
    if not Path(model).exists() and not Path(f"{model}.zip").exists():
        raise FileNotFoundError(f"model file {model!r} does not exist")
    return agents, model


def _tile_videos(runs: Sequence[CompareRun], video: Path) -> None:
    """One grid video per layout and seed, of every agent's run."""
    from agents.video.montage import tile_videos
    from agents.video.recorder import run_name

    groups: dict[tuple[str, int], list[Path]] = {}
    for r in runs:
        groups.setdefault((r.scenario, r.seed), []).append(video / r.video_name)
    for (scen, seed), names in groups.items():
        grid = video / (run_name(scen, f"seed{seed}", "grid") + ".mp4")
        tile_videos(names, grid, columns=2)


def compare_table(records: Sequence[dict[str, Any]]) -> str:
    """Per agent and scenario family (the named one, and random layouts pooled)."""
    return tables.markdown_table(
        records, by=[_family, tables.field("agent")], columns=COMPARE_COLUMNS
    )


def _family(record: dict[str, Any]) -> str:
    """``random`` for a random layout (``random:K``), else the scenario's name."""
    return "random" if record["scenario"].startswith("random:") else record["scenario"]


COMPARE_COLUMNS = (
    tables.label("agent", "agent"),
    tables.Column("scenarios", lambda rs: _family(rs[0])),
    tables.count("episodes"),
    tables.rate("collision rate", "collided"),
    tables.rate("success rate", "reached_goal"),
    tables.mean("mean return", "return"),
    tables.mean("mean cost (steps inside)", "cost"),
    tables.mean("interventions / episode", "interventions", ".0f"),
    tables.solver_failures(),
    tables.rows_not_held(),
    tables.warnings(),
)
"""The columns of ``table.md``."""


def plot_paths(path: Path, results: Sequence[dict[str, Any]]) -> None:
    """The agents' paths on one layout and seed, in 3-D and from above; red crosses where a
    path first enters each obstacle and where it is deepest inside. The views cover the
    scene and the paths of the agents that seek B, with :data:`VIEW_MARGIN`; the random
    agent's path is cut where it leaves them."""
    from agents.figures import finish_scene_figure, marks_of
    from auv_gym.render import plot_scene

    scenario = results[0]["scenario"]
    paths = {r["record"]["agent"]: np.asarray(r["path"], float) for r in results}
    hits = {r["record"]["agent"]: np.asarray(r["hits"], float) for r in results}
    box = _view_box(scenario, [p for a, p in paths.items() if a != "random"])
    cut = [a for a in paths if a == "random" and _outside(paths[a], box).any()]
    for a in cut:
        paths[a] = np.where(_outside(paths[a], box)[:, None], np.nan, paths[a])
        hits[a] = hits[a].reshape(-1, 3)[~_outside(hits[a].reshape(-1, 3), box)]
    fig = _figure(figsize=(13, 6.2))
    ax3d = fig.add_subplot(1, 2, 1, projection="3d")
    ax_top = fig.add_subplot(1, 2, 2)
    colors = [AGENT_COLORS.get(a) for a in paths]
    marks = marks_of(scenario, hits)
    plot_scene(ax3d, ax_top, scenario, paths, colors=colors, collisions=marks)
    for ax in (ax3d, ax_top):  # the legend says which path is cut
        for line in ax.get_lines():
            if line.get_label() in cut:
                line.set_label(f"{line.get_label()} (cut at the view's edge)")
    fig.suptitle(
        f"Agents on scenario {results[0]['record']['scenario']!r}, seed "
        f"{results[0]['record']['seed']}; red: obstacles entered, crosses at each path's "
        "first and deepest point inside"
    )
    finish_scene_figure(fig, ax3d, ax_top, marks)
    fig.savefig(path, dpi=110)


def _figure(*args, **kwargs):
    # a Figure outside pyplot's registry: nothing stays open after savefig
    from matplotlib.figure import Figure

    return Figure(*args, **kwargs)


def _view_box(scenario, paths: Sequence[np.ndarray]) -> np.ndarray:
    """(3, 2) [min, max] per axis: the scene (A, B, the obstacles) and ``paths``, widened by
    :data:`VIEW_MARGIN`."""
    from auv_gym.render.layout import scene_bounds

    bounds = scene_bounds(scenario, paths)
    return bounds + np.array([-VIEW_MARGIN, VIEW_MARGIN])


def _outside(points: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Which of the (N, 3) ``points`` lie outside ``box``."""
    points = np.asarray(points, float).reshape(-1, 3)
    return ((points < box[:, 0]) | (points > box[:, 1])).any(axis=1)


def add_parser(sub: argparse._SubParsersAction) -> None:
    from agents import arguments
    from agents.video.recorder import add_video_arguments

    p = arguments.add_command(
        sub,
        "compare",
        help="all agents, with and without the safety filter",
        description=__doc__.split("\n\n")[0].replace("``", ""),
    )
    arguments.add_names_argument(
        p, "--agents", DEFAULT_AGENTS, f"agents of {', '.join(AGENTS)} (the oracle by name only)"
    )
    arguments.add_seeds_argument(p, help="seeds of every layout (the yaw noise, a random agent)")
    arguments.add_condition_arguments(p)
    p.add_argument(
        "--random-scenarios",
        type=arguments.non_negative_int,
        default=0,
        metavar="N",
        help="also run the layouts random:0 to random:N-1 beside --scenario, layout K with "
        "seed K alone (--scenario random:A-B runs each layout with every seed)",
    )
    method = p.add_argument(
        "--filter-method",
        default="rcbf",
        metavar="CBF",
        help=f"CBF variant of the filter and of the MPC planner: {CBF_VARIANTS}",
    )
    arguments.add_alias(p, "--method", method)
    p.add_argument(
        "--model",
        default=None,
        metavar="PATH",
        help="trained PPO model (.zip) for the ppo agents, or the name of a shipped one "
        "(ppo_rcbf, ppo_rcbf_ghosts; default: ppo_rcbf)",
    )
    arguments.add_run_arguments(p, out="results/compare")
    add_video_arguments(p)
    p.set_defaults(func=_cmd)


def _cmd(args: argparse.Namespace) -> int:
    setup = CompareSetup(
        conditions=Conditions.from_args(args),
        n_random=args.random_scenarios,
        method=args.filter_method,
        model=args.model,
    )
    records = run_compare(
        args.agents, args.seeds, setup, BatchOptions.from_args(args), out=args.out
    )
    print(compare_table(records))
    print(f"wrote {args.out}/results.json, table.md, paths.png")
    return 0
