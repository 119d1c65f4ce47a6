"""The progress bar of a training phase, counted in the decisions PPO will take.

SB3's own bar (``learn(progress_bar=True)``) is given the ``total_timesteps`` asked of
``learn``, but PPO stops only between rollouts of ``n_steps`` decisions in each of the
``n_envs`` envs: a phase asked for fewer decisions than a rollout holds runs the whole rollout,
and its bar counts past its total (``auv-safe train --timesteps 1024``: 819 control steps of
pre-training are 163 decisions at the action repeat of 5, and the rollout of 256 x 4 made it
``1,024/163``). :func:`phase_decisions` is the count PPO runs, and :class:`PhaseProgressBar`
counts to it.
"""

from __future__ import annotations

import math

from stable_baselines3.common.callbacks import BaseCallback
from tqdm import tqdm


def phase_decisions(decisions: int, n_steps: int, n_envs: int) -> int:
    """The decisions (all envs together) PPO takes when ``learn`` asks for ``decisions``: a
    whole number of rollouts of ``n_steps`` per env, at least one."""
    rollout = n_steps * n_envs
    return max(math.ceil(decisions / rollout), 1) * rollout


class PhaseProgressBar(BaseCallback):
    """A tqdm bar of one training phase: ``total`` decisions (:func:`phase_decisions`),
    advanced by one per env at every vector step."""

    def __init__(self, total: int, desc: str) -> None:
        super().__init__()
        self.total = total
        self.desc = desc
        self.bar: tqdm | None = None

    def _on_training_start(self) -> None:
        self.bar = tqdm(total=self.total, desc=self.desc, unit="decision")

    def _on_step(self) -> bool:
        assert self.bar is not None
        self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()


__all__ = ["PhaseProgressBar", "phase_decisions"]
