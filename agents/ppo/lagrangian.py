"""PPO-Lagrangian on the env's constraint signal ``info["cost"]``: the multiplier, the
penalised reward and the callback that updates one from the other.

The constrained problem is ``max_theta J_r(theta)`` subject to ``J_c(theta) <= d``, with
``J_c`` the expected cost of an episode (here: control steps of 0.05 s spent inside an
obstacle) and ``d`` the limit (``TrainSettings.cost_limit``). Its Lagrangian
``J_r - lambda (J_c - d)`` is maximised in theta by PPO on the penalised reward
(:func:`penalised_reward`) and minimised in lambda >= 0 by projected dual ascent after each
rollout (:meth:`LagrangeMultiplier.update`), as in Ray, Achiam & Amodei, "Benchmarking Safe
Exploration in Deep Reinforcement Learning" (2019), and OmniSafe's ``PPOLag``, whose
scaling by ``1 / (1 + lambda)`` keeps the penalised reward's size bounded as lambda grows.
As there, the ascent is Adam's (torch.optim.Adam on the loss ``-lambda (J_c - d)``): its
step is about ``lr`` whatever the size of the violation. A plain gradient step
``lr (J_c - d)`` would jump by the cost of the first episodes, which drive through spheres
for hundreds of steps, and then take hundreds of rollouts to come down.

OmniSafe itself pins gymnasium 0.28 and cannot be installed beside this project's
gymnasium 1.x, hence this small implementation on top of stable-baselines3.

The pieces talk through arguments and method calls only: :class:`CostPenalty` (one per env,
outside the :class:`~agents.wrappers.ActionRepeat`, so that it sees the summed cost of a
decision) applies the multiplier it was last given and reports each finished episode's cost;
:class:`LagrangianCallback` collects those, updates the multiplier and hands it to every env
with ``VecEnv.env_method("set_lagrange_multiplier", value)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback


def decision_cost(info: dict[str, Any]) -> float:
    """The cost of one decision: the sum over its repeated control steps
    (``info["repeat"]["cost"]`` of an :class:`~agents.wrappers.ActionRepeat`), else the
    step's own ``info["cost"]``."""
    repeat = info.get("repeat")
    if repeat is not None:
        return float(repeat["cost"])
    return float(info.get("cost", 0.0))


def penalised_reward(reward: float, cost: float, multiplier: float) -> float:
    """``(r - lambda c) / (1 + lambda)``: the reward PPO-Lagrangian learns from."""
    return (float(reward) - multiplier * float(cost)) / (1.0 + multiplier)


@dataclass
class LagrangeMultiplier:
    """lambda >= 0 and its projected dual ascent on the episode cost.

    ``update(J_c)`` takes one Adam step (torch.optim.Adam, its default betas) on the loss
    ``-lambda (J_c - limit)`` and projects onto lambda >= 0: lambda grows while the
    episodes cost more than the limit and shrinks, down to 0, while they cost less, by about
    ``lr`` per update.
    """

    limit: float
    """d: the episode cost allowed (control steps inside an obstacle per episode)."""
    lr: float
    """Adam's step size (about the change of lambda per update)."""
    value: float = 0.0
    """lambda, the current multiplier."""
    history: list[tuple[int, float, float]] = field(default_factory=list)
    """(policy decisions so far, mean episode cost, lambda after the update), per update."""

    def __post_init__(self) -> None:
        for name in ("limit", "value"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"LagrangeMultiplier.{name} must be a finite number >= 0, got {v}")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"LagrangeMultiplier.lr must be positive, got {self.lr}")
        self._lambda = torch.nn.Parameter(torch.tensor(float(self.value), dtype=torch.float64))
        self._optimizer = torch.optim.Adam([self._lambda], lr=self.lr)

    def update(self, mean_episode_cost: float, decisions: int = 0) -> float:
        """One projected dual-ascent step on the mean cost of the episodes just finished;
        returns the new lambda."""
        violation = float(mean_episode_cost) - self.limit
        self._optimizer.zero_grad()
        (-self._lambda * violation).backward()
        self._optimizer.step()
        with torch.no_grad():
            self._lambda.clamp_(min=0.0)
        self.value = float(self._lambda.detach())
        self.history.append((int(decisions), float(mean_episode_cost), self.value))
        return self.value


class CostPenalty(gym.Wrapper):
    """The reward a PPO-Lagrangian learner sees: ``(r - lambda c) / (1 + lambda)``.

    ``c`` is the decision's cost (:func:`decision_cost`: the summed ``info["cost"]`` of the
    repeated steps). lambda is what :meth:`set_lagrange_multiplier` last set. ``info`` gets
    ``reward_unpenalised`` (the env's reward) every step and ``episode_cost`` (the episode's
    summed cost) at its last step. Wrap it outside the Monitor, so that the logged episode
    returns stay the env's.

    Example::

        env = CostPenalty(Monitor(ActionRepeat(gym.make("AUVObstacle-v0"), 5)))
        env.set_lagrange_multiplier(0.5)
    """

    def __init__(self, env: gym.Env, multiplier: float = 0.0) -> None:
        super().__init__(env)
        self.multiplier = 0.0
        self.set_lagrange_multiplier(multiplier)
        self._episode_cost = 0.0

    def set_lagrange_multiplier(self, value: float) -> None:
        """Use lambda = ``value`` from the next step on."""
        value = float(value)
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"the Lagrange multiplier must be a finite number >= 0, got {value}")
        self.multiplier = value

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self._episode_cost = 0.0
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        cost = decision_cost(info)
        self._episode_cost += cost
        info["reward_unpenalised"] = float(reward)
        if terminated or truncated:
            info["episode_cost"] = self._episode_cost
        return obs, penalised_reward(reward, cost, self.multiplier), terminated, truncated, info


class LagrangianCallback(BaseCallback):
    """Update the multiplier after each rollout and hand it to the envs.

    At the end of a rollout with finished episodes, :meth:`LagrangeMultiplier.update` takes
    the mean of their ``info["episode_cost"]`` (a rollout without one keeps lambda). The new
    value goes to every env's :class:`CostPenalty` (``set_lagrange_multiplier``), and to the
    logger: ``safety/lagrange_multiplier`` and ``safety/episode_cost`` (the mean cost of the
    rollout's finished episodes). One instance serves every phase of a run, so that lambda
    goes on where the previous phase left it.
    """

    def __init__(self, multiplier: LagrangeMultiplier, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.multiplier = multiplier
        self._costs: list[float] = []

    def _on_training_start(self) -> None:
        self._costs.clear()
        self.training_env.env_method("set_lagrange_multiplier", self.multiplier.value)

    def _on_step(self) -> bool:
        infos = self.locals.get("infos", [])
        dones = self.locals.get("dones", np.zeros(len(infos), dtype=bool))
        for info, done in zip(infos, dones, strict=False):
            if done and "episode_cost" in info:
                self._costs.append(float(info["episode_cost"]))
        return True

    def _on_rollout_end(self) -> None:
        if self._costs:
            mean = float(np.mean(self._costs))
            self.multiplier.update(mean, self.num_timesteps)
            self.training_env.env_method("set_lagrange_multiplier", self.multiplier.value)
            self.logger.record("safety/episode_cost", mean)
            self._costs.clear()
        self.logger.record("safety/lagrange_multiplier", self.multiplier.value)


__all__ = [
    "CostPenalty",
    "LagrangeMultiplier",
    "LagrangianCallback",
    "decision_cost",
    "penalised_reward",
]
