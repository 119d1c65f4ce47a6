"""Scripted agents: a go-to-goal controller that ignores obstacles, and uniform random actions.

Both follow stable-baselines3's ``predict(obs, state, episode_start, deterministic)`` API, so
:func:`agents.evaluate.rollout`, SB3's ``evaluate_policy`` and vector envs serve them alike.

:class:`GoToGoalPolicy` is the "unsafe nominal controller" of a safety-filter study: it drives
straight at B and leaves obstacle avoidance to the :class:`~safety.filter.SafetyFilter`. It reads
only the observation vector (``obs[0:3]`` goal minus position in the body frame, ``obs[3:5]``
sin/cos of the heading error, ``obs[5:9]`` body velocities u, v, w, r) and keeps one integrator
per env of a batch, so it works on a single env and on a vector env.

The law, per body axis i in (surge, sway, heave) and for yaw::

    v_ref   = sat_{v_max}(k_p e)                      (a saturated P law on the position error)
    tau_i   = k_v (v_ref_i - v_i) + I_i               (a PI velocity loop)
    I_i    += k_i (v_ref_i - v_i) dt,  |I_i| <= tau_max_i   (anti-windup clamp)
    tau_4   = k_psi ssa(psi_B - psi) - k_r r + I_4

The velocity integrators are the disturbance rejection: at a standstill they converge to the
opposite of the slowly varying current force (eq. 31, 28 N peak, period 79 s), which a pure PD
law would need an offset of metres to balance. The reference speed is capped below the filter's
soft speed bound (0.2 m/s) so that, on free water, the filter has nothing to correct.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from agents.evaluate import BasePolicy
from auv_gym.env import DT


@dataclass(frozen=True)
class GoToGoalGains:
    """Gains of :class:`GoToGoalPolicy` (SI units; forces in N, moments in N m)."""

    k_p: float = 0.4
    """Position gain of the reference velocity, v_ref = k_p e (1/s)."""
    v_max: float = 0.18
    """Largest norm of the reference velocity (m/s); below the filter's 0.2 m/s soft bound."""
    k_v: float = 120.0
    """Velocity-loop proportional gain (N per m/s), surge, sway and heave."""
    k_i: float = 60.0
    """Velocity-loop integral gain (N per m/s per s): rejects the current force."""
    k_psi: float = 2.0
    """Heading proportional gain (N m per rad)."""
    k_r: float = 1.5
    """Yaw-rate damping gain (N m per rad/s)."""
    k_i_psi: float = 0.5
    """Heading integral gain (N m per rad per s)."""
    dt: float = DT
    """Integration step of the integrators (s): the env's control period."""


class VelocityLoop:
    """The PI velocity loop of the scripted law, batched over envs and axes.

    Per axis i::

        tau_i  = k_v_i (v_ref_i - v_i) + I_i
        I_i   += k_i_i (v_ref_i - v_i) dt,   |I_i| <= tau_max_i   (anti-windup clamp)

    The integrators converge to the opposite of a slowly varying disturbance force, which is
    what holds a vehicle still in the current. :class:`GoToGoalPolicy` runs it on the three
    translational axes; :class:`~agents.wrappers.VelocityCommand` on all four, with a
    yaw-rate reference.
    """

    def __init__(
        self,
        k_v: np.ndarray | Sequence[float],
        k_i: np.ndarray | Sequence[float],
        tau_max: np.ndarray | Sequence[float],
        dt: float = DT,
    ) -> None:
        self.k_v = np.asarray(k_v, dtype=np.float64)
        self.k_i = np.asarray(k_i, dtype=np.float64)
        self.tau_max = np.asarray(tau_max, dtype=np.float64)
        if not (self.k_v.shape == self.k_i.shape == self.tau_max.shape and self.k_v.ndim == 1):
            raise ValueError(
                f"k_v, k_i and tau_max must be vectors of one length, got shapes "
                f"{self.k_v.shape}, {self.k_i.shape}, {self.tau_max.shape}"
            )
        if not (dt > 0 and np.all(self.tau_max > 0)):
            raise ValueError(f"dt and tau_max must be positive, got {dt} and {self.tau_max}")
        self.dt = float(dt)
        self.integral: np.ndarray | None = None
        """The integrators I, shape (envs, axes); None before the first call."""

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Zero the integrators of the envs in ``mask`` (a bool per env), or forget them all."""
        if mask is None or self.integral is None:
            self.integral = None
        elif mask.size == self.integral.shape[0]:
            self.integral[mask] = 0.0

    def __call__(self, v_ref: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The force of each axis (N, N m; shape of ``v``, (envs, axes)), before saturation."""
        error = np.asarray(v_ref, dtype=np.float64) - np.asarray(v, dtype=np.float64)
        if self.integral is None or self.integral.shape != error.shape:
            self.integral = np.zeros_like(error)
        integral = self.integral + self.k_i * error * self.dt
        self.integral = np.minimum(np.maximum(integral, -self.tau_max), self.tau_max)  # np.clip
        return self.k_v * error + self.integral


class GoToGoalPolicy(BasePolicy):
    """Drive straight at B from the observation alone, ignoring obstacles.

    Example::

        env = gym.make("AUVObstacle-v0")
        policy = GoToGoalPolicy(env)
        obs, info = env.reset(seed=0)
        action, _ = policy.predict(obs)

    The integrators are reset on ``episode_start`` (a bool per env, as SB3 passes it), by
    :meth:`reset`, or when the batch size changes.
    """

    def __init__(self, env: gym.Env | None = None, gains: GoToGoalGains | None = None) -> None:
        self.gains = g = gains or GoToGoalGains()
        base = getattr(env, "unwrapped", None) if env is not None else None
        bounds = getattr(base, "bounds", None)
        tau_max = bounds.tau_max if bounds is not None else (20.0, 15.0, 20.0, 1.0)
        self.tau_max = np.asarray(tau_max, dtype=np.float64)
        self.velocity_loop = VelocityLoop(
            np.full(3, g.k_v), np.full(3, g.k_i), self.tau_max[:3], dt=g.dt
        )
        self.heading_loop = VelocityLoop([g.k_psi], [g.k_i_psi], self.tau_max[3:], dt=g.dt)
        """The heading law's PI part on the heading error (its reference is 0 error); the
        yaw-rate damping is added to it."""

    def reset(self) -> None:
        """Forget the integrators (a new episode)."""
        self.velocity_loop.reset()
        self.heading_loop.reset()

    def _predict(self, observation, state, episode_start, deterministic):
        """The normalised action in [-1, 1]^4 (a batch for a batch of observations)."""
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        obs = np.atleast_2d(obs)
        if episode_start is not None:
            starts = np.asarray(episode_start, dtype=bool).reshape(-1)
            self.velocity_loop.reset(starts)
            self.heading_loop.reset(starts)
        g = self.gains
        e = obs[:, 0:3]
        heading_error = np.arctan2(obs[:, 3], obs[:, 4])[:, None]
        norm = np.linalg.norm(e, axis=1, keepdims=True)
        v_ref = g.k_p * e
        speed = g.k_p * norm
        v_ref = np.where(speed > g.v_max, v_ref * (g.v_max / np.maximum(speed, 1e-12)), v_ref)
        tau = np.empty((obs.shape[0], 4))
        tau[:, 0:3] = self.velocity_loop(v_ref, obs[:, 5:8])
        tau[:, 3:] = self.heading_loop(heading_error, 0.0) - g.k_r * obs[:, 8:9]
        action = np.clip(tau / self.tau_max, -1.0, 1.0).astype(np.float32)
        return (action[0] if single else action), state


class RandomPolicy(BasePolicy):
    """Uniform random actions from ``action_space``, reproducible from ``seed``."""

    def __init__(self, action_space: gym.spaces.Box, seed: int | None = None) -> None:
        if not isinstance(action_space, gym.spaces.Box):
            raise TypeError(f"RandomPolicy needs a Box action space, got {action_space!r}")
        self.action_space = action_space
        self.seed = seed
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        """Nothing to forget: the stream of actions goes on across episodes."""

    def _predict(self, observation, state, episode_start, deterministic):
        """A uniform draw in the action bounds (one per observation of a batch)."""
        obs = np.asarray(observation)
        space = self.action_space
        batch = obs.shape[:-1] if obs.ndim >= 2 else ()
        low, high = space.low.astype(np.float64), space.high.astype(np.float64)
        action = self.rng.uniform(low, high, size=batch + space.shape).astype(space.dtype)
        return action, state


__all__ = ["GoToGoalGains", "GoToGoalPolicy", "RandomPolicy", "VelocityLoop"]
