"""A training cost on the vehicle's own breach of the robust CBF condition.

The filter changes a proposal where the robust row of eq. (25), ``grad h^T xi + kappa(h -
e_h) - ||xi|| e_grad >= 0``, would not hold on its prediction. :class:`CBFCost` charges the
learner for the same row evaluated on the true state after each step, with the vehicle's
true rate for ``xi``, a fixed margin ``m`` for e_h and no gradient term:

    cost = weight * sum_n max(0, -(grad h_n(x)^T x_dot + kappa(h_n(x) - m))),

with ``x_dot`` the state's earth-frame rates (only the position part meets ``grad h``) and
the row of :func:`safety.cbf.rcbf_row`. Holding still next to a sphere costs nothing (its
rate is zero) as long as ``h > m``; driving at a sphere faster than ``kappa`` allows costs in
proportion. It needs no filter, so it runs in every training env, the pre-training's
included: the learner is taught the condition the filter enforces before it meets the
filter, and the filter is left to act where the learner still breaks it.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from safety.cbf import RobustObstacle, rcbf_row

DEFAULT_MARGIN = 0.07
"""The margin m (m^2, on h = ||p - c||^2 - r^2): about the MHE's bound e_h where the filter
acts (its floor is 0.05, :attr:`safety.mhe.MHEConfig.e_h_floor`)."""


def cbf_breach(state: np.ndarray, obstacles: list[RobustObstacle]) -> float:
    """``sum_n max(0, -row_n)``: by how much the state's own rate breaks each sphere's robust
    row, with the row's own kappa (0 where every row holds)."""
    x = np.asarray(state, dtype=float)
    xi = np.concatenate([x[4:8], np.zeros(4)])  # x_dot's position part is x[4:7]
    return float(sum(max(0.0, -rcbf_row(x, xi, o)) for o in obstacles))


class CBFCost(gym.Wrapper):
    """Subtracts ``weight * cbf_breach`` of the true state after every step from the reward.

    Wraps ``AUVObstacle-v0`` (or its :class:`~safety.filter.SafetyFilter`): the spheres come
    from the reset's ``info["scenario"]`` (the true obstacles of the episode, whatever the
    map says), the state from each step's ``info["state"]``. ``info["cbf_breach"]`` holds the
    step's breach (before the weight).
    """

    def __init__(self, env: gym.Env, weight: float, margin: float = DEFAULT_MARGIN) -> None:
        super().__init__(env)
        if not (math.isfinite(weight) and weight >= 0.0):
            raise ValueError(f"weight must be >= 0, got {weight}")
        if not (math.isfinite(margin) and margin >= 0.0):
            raise ValueError(f"margin must be an h >= 0 (m^2), got {margin}")
        self.weight, self.margin = float(weight), float(margin)
        self._obstacles: list[RobustObstacle] | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._obstacles = [
            RobustObstacle(np.asarray(o.center, dtype=float), float(o.radius), self.margin, 0.0)
            for o in info["scenario"].obstacles
        ]
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self._obstacles is None:
            raise RuntimeError("CBFCost.step() called before reset()")
        obs, reward, terminated, truncated, info = self.env.step(action)
        breach = cbf_breach(info["state"], self._obstacles)
        info["cbf_breach"] = breach
        return obs, float(reward) - self.weight * breach, terminated, truncated, info


__all__ = ["DEFAULT_MARGIN", "CBFCost", "cbf_breach"]
