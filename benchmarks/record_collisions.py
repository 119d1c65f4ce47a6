"""Retrain a PPO run and record every training episode behind the filter that collided.

Training is deterministic from the seed, so the run's ``settings.json`` trains the same run
again (into ``--train-out``, in one process: the single-process vector env gives the same
model). Around every :class:`~safety.filter.SafetyFilter` of the run, the recorder keeps
what a replay needs: the env's random state before each reset, the reset's options and the
proposals of the episode. Each episode behind the filter that entered an obstacle is
written as ``OUT/episode_K.npz``, the form ``benchmarks/replay_filter_episode.py`` replays
(``proposals``, and ``meta``: the scenario, the reset's options, the env's arguments, the
filter and the random state, as JSON). Training stops after ``--max`` episodes.

    python benchmarks/record_collisions.py runs/RUN --out results/collisions [--max 1]
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import dataclasses
import json
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from agents.ppo.policy import load_settings
from agents.ppo.trainer import train
from safety.filter import SafetyFilter


class Enough(Exception):
    """Raised from inside the training loop once ``--max`` episodes are written."""


def env_record(settings) -> dict[str, Any]:
    """The arguments of a run's training env behind the filter, as a replay needs them."""
    return {
        "terminate_on_goal": bool(settings.terminate_on_goal),
        "terminate_on_collision": bool(settings.resolved_terminate_on_collision(True)),
        "disturbance": settings.disturbance,
        "disturbance_scale": float(settings.disturbance_scale),
        "max_episode_steps": settings.max_episode_steps,
        "speed_max": settings.filter_speed_max,
    }


@contextlib.contextmanager
def recording(out: Path, limit: int, env_args: dict[str, Any], source: str):
    """While open, every :class:`SafetyFilter` episode that enters an obstacle is written to
    ``out``; the list of paths is yielded, and :class:`Enough` raised from the step that
    writes the ``limit``-th."""
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    reset, step = SafetyFilter.reset, SafetyFilter.step

    def recording_reset(self, *, seed=None, options=None):
        # a seeded reset says it all; otherwise the env's generator goes on from its state
        state = None if seed is not None else self.env.unwrapped.np_random.bit_generator.state
        self._recorded = {
            "rng_state": copy.deepcopy(state),
            "seed": seed,
            "options": copy.deepcopy(options or {}),
            "proposals": [],
            "collided": False,
        }
        return reset(self, seed=seed, options=options)

    def recording_step(self, action):
        episode = self._recorded
        episode["proposals"].append(np.asarray(action, dtype=np.float32).copy())
        result = step(self, action)
        episode["collided"] |= bool(result[-1].get("collision"))
        if (result[2] or result[3]) and episode["collided"]:
            written.append(_write(out, len(written) + 1, episode, self, env_args, source))
            if len(written) >= limit:
                raise Enough
        return result

    SafetyFilter.reset, SafetyFilter.step = recording_reset, recording_step
    try:
        yield written
    finally:
        SafetyFilter.reset, SafetyFilter.step = reset, step


def record(run: str | Path, out: str | Path, limit: int, train_out: str | Path) -> list[Path]:
    """Retrain ``run`` into ``train_out``; write its collided filtered episodes to ``out``."""
    settings = load_settings(run)
    settings = dataclasses.replace(
        settings, out=str(train_out), vec_env="dummy", progress_bar=False, checkpoint_freq=0
    )
    source = f"a collided training episode behind the filter of {Path(run).name}"
    with recording(Path(out), limit, env_record(settings), source) as written:
        try:
            train(settings)
        except Enough:
            pass
    return written


def _write(
    out: Path, k: int, episode: dict, env: SafetyFilter, env_args: dict, source: str
) -> Path:
    options = dict(episode["options"])
    scenario = options.pop("scenario", None)
    if scenario is None or isinstance(scenario, str):
        scenario = env.unwrapped.scenario  # the layout the reset drew
    meta = {
        "source": source,
        "method": env.method.label,
        "scenario": scenario.to_dict(),
        "options": options,
        "seed": episode["seed"],
        "env": env_args,
        "rng_state": episode["rng_state"],
    }
    path = out / f"episode_{k}.npz"
    np.savez_compressed(path, proposals=np.array(episode["proposals"]), meta=json.dumps(meta))
    print(f"wrote {path}: {len(episode['proposals'])} proposals", flush=True)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", help="the run folder (or its model.zip) whose settings to retrain")
    ap.add_argument("--out", required=True, help="folder for the episode_K.npz files")
    ap.add_argument("--max", type=int, default=1, help="stop after this many episodes")
    ap.add_argument("--train-out", default=None, help="where to retrain (default: a temp dir)")
    args = ap.parse_args()
    if args.max < 1:
        ap.error(f"--max must be >= 1, got {args.max}")
    with tempfile.TemporaryDirectory() as scratch:
        written = record(args.run, args.out, args.max, args.train_out or scratch)
    print(f"{len(written)} collided episode(s) behind the filter")


if __name__ == "__main__":
    main()
