"""What the PPO tests (tests/test_ppo_*.py, tests/test_wrappers.py) share: a tiny scenario,
tiny PPO hyperparameters and the settings of a fast training run."""

from __future__ import annotations

import csv
from pathlib import Path

import gymnasium as gym

import auv_gym  # noqa: F401  (registers AUVObstacle-v0)
from agents.ppo.settings import TrainSettings

TINY = {
    "name": "tiny",
    "start": [0.0, 0.0, 0.0, 0.0],
    "goal": [2.0, 0.0, 0.0],
    "obstacles": [{"center": [1.0, 0.05, 0.0], "radius": 0.3}],
    "duration": 10.0,
}
TINY_PPO = {"n_steps": 64, "batch_size": 64, "n_epochs": 2}
PLAIN = dict(  # the recipe's levers off: plain PPO at 0.05 s decisions (fast tests)
    action="thrust",
    observe_goal_direction=False,
    curriculum_steps=0,
    action_repeat=1,
    observe_current=False,
    random_layout_fraction=0.0,
    pretrain_fraction=0.0,
    intervention_penalty=0.0,
    filter_speed_max=None,
    random_start_fraction=0.0,
    filtered_share=1.0,
    cbf_cost=0.0,
    goal_tolerance_start=None,
    goal_tolerance_adapt=None,
    reward_weights={},
)


def tiny_settings(tmp: Path, use_filter: bool) -> TrainSettings:
    """256 steps of plain PPO on :data:`TINY` in 2 envs, written under ``tmp``."""
    return TrainSettings(
        seed=0,
        total_timesteps=256,
        n_envs=2,
        use_filter=use_filter,
        scenario=TINY,
        max_episode_steps=40,
        out=str(tmp),
        checkpoint_freq=128,
        progress_bar=False,
        hyperparam_overrides=TINY_PPO,
        **PLAIN,
    )


def tiny_env(**kwargs) -> gym.Env:
    """``AUVObstacle-v0`` on :data:`TINY`."""
    return gym.make("AUVObstacle-v0", scenario=TINY, **kwargs)


def wrapper_stack(env: gym.Env) -> list[gym.Env]:
    """The wrapper stack of ``env``, outer to inner."""
    found = []
    while isinstance(env, gym.Wrapper):
        found.append(env)
        env = env.env
    return found


def curriculum_of(env: gym.Env):
    """The :class:`~agents.wrappers.Curriculum` in ``env``'s stack."""
    from agents.wrappers import Curriculum

    while not isinstance(env, Curriculum):
        env = env.env
    return env


def progress_rows(run_dir: Path) -> list[dict[str, str]]:
    """The rows of a run's ``progress.csv``."""
    with (run_dir / "progress.csv").open() as fh:
        return list(csv.DictReader(fh))
