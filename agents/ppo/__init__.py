"""PPO (stable-baselines3; or SAC) on ``AUVObstacle-v0`` with the safety filter in the loop.

One module per job:

* :mod:`agents.ppo.settings`: :class:`TrainSettings`, everything a run depends on (its
  defaults are the recipe), the run name and the checks;
* :mod:`agents.ppo.hyperparams`: the rl-zoo3 style hyperparameter file
  (``agents/hyperparams/ppo.yml``) and its ``policy_kwargs``, read without ``eval``;
* :mod:`agents.ppo.envs`: the training and evaluation envs and a policy's wrappers;
* :mod:`agents.ppo.callbacks`: the safety metrics logged and the success-radius curriculum;
* :mod:`agents.ppo.lagrangian`: PPO-Lagrangian on ``info["cost"]`` (``cost_limit``);
* :mod:`agents.ppo.algorithms`: the stable-baselines3 class of each ``algorithm`` (PPO, SAC);
* :mod:`agents.ppo.trainer`: :func:`train`, one or two phases, and the run's ``settings.json``;
* :mod:`agents.ppo.policy`: the trained artefact (:class:`TrainedPolicy`,
  :func:`load_default_policy`), all that evaluation imports;
* :mod:`agents.ppo.cli`: ``auv-safe train``, one flag per setting.

The choices made for learning (README, "PPO behind the filter", gives the recipe and its
ablation; the levers that shape the action and the observation are in
:mod:`agents.wrappers`):

* **Action.** By default the policy commands a body velocity, which a fixed PI loop tracks
  (:class:`~agents.wrappers.VelocityCommand`); ``action="thrust"`` lets it command the
  normalised thrust itself.
* **Episode length.** Training episodes are cut at ``max_episode_steps`` (default 1800 =
  90 s, against 120 s for evaluation): the go-to-goal controller needs about 76 s on the
  default scenario because the 28 N current exceeds the 25 N the thrusters can oppose at
  its peaks, so a shorter cut would hide the goal.
* **Reward.** The env's :class:`~auv_gym.env.RewardWeights` (progress 10 per m, effort
  0.01, collision 1 per step, success 50) are kept; ``intervention_penalty`` adds a penalty
  on the filter's correction, and ``cbf_cost`` a cost on the vehicle's own breach of the
  robust CBF row in every env (:class:`~agents.cbf_cost.CBFCost`). ``VecNormalize`` scales
  observations and rewards; its statistics are saved with the model.
* **Collisions.** Without the filter, ``terminate_on_collision`` is switched on (an episode
  inside a sphere teaches nothing more); behind the filter it is left off, as in evaluation.
* **Residual option.** With ``residual=True`` the policy's action is added to the
  :class:`~agents.scripted.GoToGoalPolicy` action (residual RL): PPO starts from a
  controller that already reaches B and learns a correction. It is off by default; the run
  name says ``residual`` when it is on.

The names below are imported on first use, so that importing a module of the package (the
settings, the command line) does not load torch and stable-baselines3 until they are needed.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from agents.lazy import lazy_exports

_EXPORTS = {
    "ACTIONS": "agents.ppo.settings",
    "ENV_ID": "agents.ppo.settings",
    "TrainSettings": "agents.ppo.settings",
    "load_hyperparams": "agents.ppo.hyperparams",
    "parse_policy_kwargs": "agents.ppo.hyperparams",
    "EnvRole": "agents.ppo.envs",
    "GoToGoalResidual": "agents.ppo.envs",
    "make_env": "agents.ppo.envs",
    "wrap_policy_side": "agents.ppo.envs",
    "GoalToleranceCallback": "agents.ppo.callbacks",
    "SafetyMetricsCallback": "agents.ppo.callbacks",
    "CostPenalty": "agents.ppo.lagrangian",
    "LagrangeMultiplier": "agents.ppo.lagrangian",
    "LagrangianCallback": "agents.ppo.lagrangian",
    "train": "agents.ppo.trainer",
    "DEFAULT_MODEL": "agents.ppo.policy",
    "TrainedPolicy": "agents.ppo.policy",
    "learner_bounds": "agents.ppo.policy",
    "load_default_policy": "agents.ppo.policy",
    "load_policy": "agents.ppo.policy",
    "load_settings": "agents.ppo.policy",
}

__all__ = [
    "ACTIONS",
    "DEFAULT_MODEL",
    "ENV_ID",
    "CostPenalty",
    "EnvRole",
    "GoToGoalResidual",
    "GoalToleranceCallback",
    "LagrangeMultiplier",
    "LagrangianCallback",
    "SafetyMetricsCallback",
    "TrainSettings",
    "TrainedPolicy",
    "learner_bounds",
    "load_default_policy",
    "load_hyperparams",
    "load_policy",
    "load_settings",
    "make_env",
    "parse_policy_kwargs",
    "train",
    "wrap_policy_side",
]

if TYPE_CHECKING:
    from agents.ppo.callbacks import GoalToleranceCallback, SafetyMetricsCallback
    from agents.ppo.envs import EnvRole, GoToGoalResidual, make_env, wrap_policy_side
    from agents.ppo.hyperparams import load_hyperparams, parse_policy_kwargs
    from agents.ppo.lagrangian import CostPenalty, LagrangeMultiplier, LagrangianCallback
    from agents.ppo.policy import (
        DEFAULT_MODEL,
        TrainedPolicy,
        learner_bounds,
        load_default_policy,
        load_policy,
        load_settings,
    )
    from agents.ppo.settings import ACTIONS, ENV_ID, TrainSettings
    from agents.ppo.trainer import train

__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
