"""The stable-baselines3 algorithms a run can train, by the name ``TrainSettings.algorithm``
gives: PPO (on-policy, the recipe's) and SAC (off-policy, its replay buffer carried from the
pre-training into the filtered phase).

The trainer builds a model of :func:`algorithm_class`; a trained policy is loaded with the same
class (:func:`agents.ppo.policy.load_policy`, from the ``algorithm`` of its ``settings.json``).
"""

from __future__ import annotations

from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from agents.ppo.settings import ALGORITHMS

ALGORITHM_CLASSES: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC}
"""The model class of each name of :data:`~agents.ppo.settings.ALGORITHMS`."""


def algorithm_class(name: str) -> type[BaseAlgorithm]:
    """The stable-baselines3 class of ``name`` (``"ppo"`` or ``"sac"``)."""
    if name not in ALGORITHM_CLASSES:
        raise ValueError(f"algorithm must be one of {ALGORITHMS}, got {name!r}")
    return ALGORITHM_CLASSES[name]


def rollout_steps(model: BaseAlgorithm) -> int:
    """Vector steps between two of the model's updates: PPO's ``n_steps``, SAC's
    ``train_freq`` (in steps); what a phase's budget is rounded up to."""
    if isinstance(model, OffPolicyAlgorithm):
        return int(model.train_freq.frequency)  # type: ignore[union-attr]  (a TrainFreq)
    return int(model.n_steps)  # type: ignore[attr-defined]


__all__ = ["ALGORITHM_CLASSES", "algorithm_class", "rollout_steps"]
