"""Agents for ``AUVObstacle-v0`` and the loop that evaluates them.

Every agent follows stable-baselines3's ``predict(obs, state, episode_start, deterministic)``:

* :class:`GoToGoalPolicy`, :class:`RandomPolicy` (:mod:`agents.scripted`);
* :class:`MPCPolicy`, the paper's planner: MHE + safe MPC (:mod:`agents.mpc_policy`);
* :class:`TrainedPolicy`, a PPO model trained by ``auv-safe train`` (:mod:`agents.ppo`).

:func:`rollout` runs one episode of any of them and returns an :class:`EpisodeRecord`
(:mod:`agents.evaluate`). The names are imported on first use, so ``import agents`` stays
cheap (the MPC needs CasADi, the trained policy torch).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from agents.lazy import lazy_exports

_EXPORTS = {
    "EpisodeRecord": "agents.evaluate",
    "Policy": "agents.evaluate",
    "rollout": "agents.evaluate",
    "run_episodes": "agents.evaluate",
    "GoToGoalGains": "agents.scripted",
    "GoToGoalPolicy": "agents.scripted",
    "RandomPolicy": "agents.scripted",
    "MPCPolicy": "agents.mpc_policy",
    "TrainSettings": "agents.ppo.settings",
    "TrainedPolicy": "agents.ppo.policy",
    "train": "agents.ppo.trainer",
}

__all__ = [
    "EpisodeRecord",
    "GoToGoalGains",
    "GoToGoalPolicy",
    "MPCPolicy",
    "Policy",
    "RandomPolicy",
    "TrainSettings",
    "TrainedPolicy",
    "rollout",
    "run_episodes",
    "train",
]

if TYPE_CHECKING:
    from agents.evaluate import EpisodeRecord, Policy, rollout, run_episodes
    from agents.mpc_policy import MPCPolicy
    from agents.ppo.policy import TrainedPolicy
    from agents.ppo.settings import TrainSettings
    from agents.ppo.trainer import train
    from agents.scripted import GoToGoalGains, GoToGoalPolicy, RandomPolicy

__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
