"""The envs of a PPO run: one thunk per env (:func:`make_env`, its wrapper stack), the vector
env of a training phase, and the wrappers that belong to a trained policy
(:func:`wrap_policy_side`), which its evaluation env carries too
(:class:`~agents.ppo.policy.TrainedPolicy`), so that it acts in the form it learnt in.

Every filter is built inside the process that steps its env (each worker of a
:class:`~agents.ppo.vec_env.WorkerVecEnv` builds its own solvers lazily at its first reset).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

import auv_gym  # noqa: F401  (registers AUVObstacle-v0)
from agents.episode_ends import InterventionEnd, SafeReset
from agents.ppo.hyperparams import load_hyperparams
from agents.ppo.lagrangian import CostPenalty
from agents.ppo.settings import ENV_ID, TrainSettings
from agents.ppo.vec_env import WorkerVecEnv
from agents.scripted import GoToGoalPolicy
from agents.wrappers import (
    ActionRepeat,
    CurrentObservation,
    Curriculum,
    CurriculumSchedule,
    GoalDirection,
    ObstacleBlind,
    VelocityCommand,
    VelocityTracking,
)
from auv_gym.env import RewardWeights
from auv_gym.params import InputBounds


@dataclass(frozen=True)
class EnvRole:
    """Which of a run's envs :func:`make_env` builds: a training phase's or the evaluation form."""

    evaluation: bool = False
    """The evaluation form: the scenario's full duration (or ``max_episode_steps``),
    collisions not terminal, no intervention penalty, no curriculum, no action repeat (a
    :class:`TrainedPolicy` holds its decisions itself, so a rollout records every step)."""
    use_filter: bool | None = None
    """Overrides ``settings.use_filter`` (pre-training runs without the filter)."""
    filter_method: str | None = None
    """Overrides ``settings.filter_method`` (an evaluation behind another CBF variant)."""
    scenario: Any = None
    """Overrides ``settings.scenario``."""
    max_episode_steps: int | None = None
    """Evaluation only: the time limit (None: the scenario's duration)."""
    n_envs: int = 1
    """Envs of the phase: the curriculum's schedules count steps per env."""
    start_step: int = 0
    """Env steps (all envs) taken by earlier phases: the curriculum goes on from there."""
    total_timesteps: int | None = None
    """The run's budget, for the fixed radius schedule (None: the settings', else the
    hyperparams')."""
    goal_tolerance: float | None = None
    """With ``settings.goal_tolerance_adapt``: the radius where the success-driven curriculum
    stands (None: ``goal_tolerance_start``)."""
    ghosts: bool = False
    """A pre-training phase on ghost obstacles (``settings.pretrain_ghost_fraction``'s):
    entering one neither ends the episode nor costs, and no ``cbf_cost`` is charged."""


def make_env(
    settings: TrainSettings, rank: int = 0, role: EnvRole | None = None
) -> Callable[[], gym.Env]:
    """A thunk building one (filtered) env; called inside the worker that steps it.

    The stack, inner to outer: ``AUVObstacle-v0`` -> :class:`~safety.filter.SafetyFilter`
    -> :class:`~agents.episode_ends.InterventionEnd` (filtered training with
    ``intervention_end``) -> :class:`~agents.episode_ends.SafeReset` (filtered training with
    ``safe_reset``) -> :class:`~agents.wrappers.Curriculum` (training only) -> the
    policy side of :func:`wrap_policy_side` (:class:`GoToGoalResidual` or
    :class:`~agents.wrappers.VelocityCommand`, :class:`~agents.wrappers.ObstacleBlind`,
    :class:`~agents.wrappers.GoalDirection`, :class:`~agents.wrappers.CurrentObservation`,
    as the settings ask) -> :class:`~agents.wrappers.ActionRepeat` (training only) -> Monitor
    (training only) -> :class:`~agents.ppo.lagrangian.CostPenalty` (PPO-Lagrangian's
    training envs). ``role`` (an :class:`EnvRole`) says which
    env: a training phase's (the default) or the evaluation form.
    """
    return _EnvBuilder(settings, rank, role or EnvRole())


@dataclass(frozen=True)
class _EnvBuilder:
    """The thunk of :func:`make_env`: one method per layer of the stack."""

    settings: TrainSettings
    rank: int
    role: EnvRole

    @property
    def filtered(self) -> bool:
        return behind_the_filter(self.settings, self.role)

    @property
    def pretraining(self) -> bool:
        """The pre-training phase of a filtered run (:func:`is_pretraining`)."""
        return not self.role.evaluation and is_pretraining(self.settings, self.filtered)

    @property
    def ghosts(self) -> bool:
        """A pre-training env whose obstacles are ghosts: the whole pre-training's
        (``pretrain_ignore_obstacles``) or its first part's (``pretrain_ghost_fraction``)."""
        return self.pretraining and (self.settings.pretrain_ignore_obstacles or self.role.ghosts)

    @property
    def penalised(self) -> bool:
        """A training env of PPO-Lagrangian (:func:`cost_penalised`)."""
        return not self.role.evaluation and cost_penalised(
            self.settings, self.filtered, self.role.ghosts
        )

    def __call__(self) -> gym.Env:
        s, evaluation = self.settings, self.role.evaluation
        # the env checker checks an env's first reset and step only; these envs (a run's and
        # its evaluation's) are the one registered env, which its tests check, so go without it
        env = self._filter(gym.make(ENV_ID, disable_env_checker=True, **self._env_kwargs()))
        if not evaluation and self.filtered:
            penalty = RewardWeights(**s.reward_weights).collision
            if s.intervention_end is not None:
                env = InterventionEnd(env, s.intervention_end, penalty)
            if s.safe_reset:
                env = SafeReset(env, penalty)
        if not evaluation and s.cbf_cost and not self.role.ghosts:
            from agents.cbf_cost import CBFCost  # loads CasADi (safety.cbf): only when on

            env = CBFCost(env, s.cbf_cost, s.cbf_cost_margin)
        if not evaluation:
            env = self._curriculum(env)
        env = wrap_policy_side(env, s, true_current=self.pretraining and s.pretrain_true_current)
        if not evaluation:
            if s.action_repeat > 1:
                env = ActionRepeat(env, s.action_repeat)
            env = Monitor(env)  # the env's own returns, before any cost penalty
        if self.penalised:
            env = CostPenalty(env, s.lagrangian_init)
        env.action_space.seed(s.seed + self.rank)
        return env

    def _env_kwargs(self) -> dict[str, Any]:
        s, role = self.settings, self.role
        terminate = False if role.evaluation else s.resolved_terminate_on_collision(self.filtered)
        weights = dict(s.reward_weights)
        if self.ghosts:
            terminate, weights["collision"] = False, 0.0
        kwargs: dict[str, Any] = dict(
            terminate_on_goal=True if role.evaluation else s.terminate_on_goal,
            scenario=s.scenario if role.scenario is None else role.scenario,
            disturbance=s.disturbance,
            disturbance_scale=s.disturbance_scale,
            terminate_on_collision=terminate,
            reward_weights=RewardWeights(**weights),
        )
        if s.filter_speed_max is not None:
            kwargs["bounds"] = InputBounds(speed_max=float(s.filter_speed_max))
        steps = role.max_episode_steps if role.evaluation else s.max_episode_steps
        if steps is not None:
            kwargs["max_episode_steps"] = steps
        return kwargs

    def _filter(self, env: gym.Env) -> gym.Env:
        if not self.filtered:
            return env
        from safety import SafetyFilter
        from safety.mpc import MPCConfig

        s = self.settings
        return SafetyFilter(
            env,
            method=self.role.filter_method or s.filter_method,
            mpc_config=MPCConfig(solver=s.solver, compile=s.compile),
            intervention_penalty=0.0 if self.role.evaluation else s.intervention_penalty,
        )

    def _radius_schedule_steps(self) -> int:
        """Env steps (all envs) of the fixed radius schedule; 0: none."""
        s = self.settings
        if s.goal_tolerance_start is None or s.goal_tolerance_adapt is not None:
            return 0
        total = self.role.total_timesteps
        if total is None:
            total = s.total_timesteps
        if total is None:
            total = int(load_hyperparams(s)["n_timesteps"])
        return int(round(s.goal_tolerance_fraction * total))

    def _curriculum(self, env: gym.Env) -> gym.Env:
        s, role = self.settings, self.role
        adaptive = s.goal_tolerance_adapt is not None
        goal_steps = self._radius_schedule_steps()
        wanted = (
            s.curriculum_steps,
            s.random_layout_fraction,
            s.random_start_fraction,
            goal_steps,
            adaptive,
        )
        if not any(wanted):
            return env
        per_env = max(role.n_envs, 1)
        schedule = CurriculumSchedule(  # ramps 0 -> 1 x the env's disturbance_scale
            ramp_steps=s.curriculum_steps // per_env,
            random_fraction=s.random_layout_fraction,
            random_start_fraction=s.random_start_fraction,
            goal_tolerance_start=s.goal_tolerance_start if goal_steps else None,
            goal_tolerance_end=s.goal_tolerance_end(),
            goal_tolerance_steps=goal_steps // per_env,
        )
        env = Curriculum(
            env,
            scenario=s.scenario,
            schedule=schedule,
            seed=s.seed + self.rank,
            start_step=role.start_step // per_env,
        )
        if adaptive:
            radius = role.goal_tolerance
            env.set_goal_tolerance(s.goal_tolerance_start if radius is None else radius)
        return env


def is_pretraining(settings: TrainSettings, use_filter: bool) -> bool:
    """Whether a training phase (with the filter or not) is the pre-training of a filtered
    run: the phase without the filter before the filtered one."""
    return settings.use_filter and not use_filter and settings.pretrain_fraction > 0


def cost_penalised(settings: TrainSettings, use_filter: bool, ghosts: bool = False) -> bool:
    """Whether a training phase (with the filter or not; on ``ghosts``, the first phase of
    ``pretrain_ghost_fraction``) learns from PPO-Lagrangian's penalised reward: with
    ``cost_limit``, except where the obstacles are ghosts (that phase, or a pre-training with
    ``pretrain_ignore_obstacles``: entering one costs nothing there)."""
    pretraining = is_pretraining(settings, use_filter)
    ghosts = pretraining and (ghosts or settings.pretrain_ignore_obstacles)
    return settings.cost_limit is not None and not ghosts


def wrap_policy_side(env: gym.Env, settings: TrainSettings, true_current: bool = False) -> gym.Env:
    """The wrappers that belong to a trained policy (its action and observation form), on an
    env that may already be filtered: the residual law or the velocity loop (``action``), the
    obstacle slots dropped (without ``observe_obstacles``), the goal direction
    (``observe_goal_direction``) and the current observation (from the true perturbation
    when ``true_current``, see :class:`~agents.wrappers.CurrentObservation`)."""
    if settings.residual:
        env = GoToGoalResidual(env, scale=settings.residual_scale)
    elif settings.action == "velocity":
        tracking = VelocityTracking(
            speed_max=settings.velocity_max,
            speed_max_open=settings.velocity_max_open,
            open_clearance=settings.velocity_open_clearance,
        )
        env = VelocityCommand(env, tracking)
    if not settings.observe_obstacles:
        env = ObstacleBlind(env)
    if settings.observe_goal_direction:
        env = GoalDirection(env)
    if settings.observe_current:
        env = CurrentObservation(env, source="truth" if true_current else "estimate")
    return env


class GoToGoalResidual(gym.Wrapper):
    """Apply ``clip(go_to_goal(obs) + scale * action)``: the policy learns a residual."""

    def __init__(self, env: gym.Env, scale: float = 0.5) -> None:
        super().__init__(env)
        self.scale = float(scale)
        self.base_policy = GoToGoalPolicy(env)
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.base_policy.reset()
        self._obs = obs
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self._obs is None:
            raise RuntimeError("GoToGoalResidual.step() called before reset()")
        base, _ = self.base_policy.predict(self._obs)
        a = np.clip(base + self.scale * np.asarray(action, dtype=np.float32), -1.0, 1.0)
        obs, reward, terminated, truncated, info = self.env.step(a.astype(np.float32))
        self._obs = obs
        return obs, reward, terminated, truncated, info


def behind_the_filter(settings: TrainSettings, role: EnvRole) -> bool:
    """Whether the envs of ``role`` run behind the filter: ``role.use_filter`` where it is
    set, else ``settings.use_filter``."""
    return settings.use_filter if role.use_filter is None else role.use_filter


def filtered_envs(settings: TrainSettings, role: EnvRole) -> int:
    """How many of a training phase's ``role.n_envs`` envs run behind the filter: none in a
    phase without it, else ``settings.filtered_share`` of them, rounded, at least one."""
    if role.evaluation or not behind_the_filter(settings, role):
        return 0
    return max(1, round(settings.filtered_share * role.n_envs))


def make_vec_env(settings: TrainSettings, role: EnvRole) -> VecEnv:
    """``role.n_envs`` envs of one training phase, ranks 0 to n - 1; in a filtered phase,
    ranks from :func:`filtered_envs` on run without the filter."""
    n_filtered = filtered_envs(settings, role)
    unfiltered = dataclasses.replace(role, use_filter=False)
    thunks = [
        make_env(settings, rank=i, role=role if i < n_filtered else unfiltered)
        for i in range(role.n_envs)
    ]
    if settings.vec_env == "subproc":
        workers = settings.n_workers or os.cpu_count() or 1
        return WorkerVecEnv(thunks, n_workers=min(workers, role.n_envs))
    if settings.vec_env == "dummy":
        return DummyVecEnv(thunks)
    raise ValueError(f"vec_env must be 'dummy' or 'subproc', got {settings.vec_env!r}")


__all__ = [
    "EnvRole",
    "GoToGoalResidual",
    "cost_penalised",
    "filtered_envs",
    "is_pretraining",
    "make_env",
    "make_vec_env",
    "wrap_policy_side",
]
