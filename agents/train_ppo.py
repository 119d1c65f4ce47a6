"""PPO (stable-baselines3) on ``AUVObstacle-v0`` with the safety filter in the loop.

A training script in CleanRL's manner: one :class:`TrainSettings` dataclass, env thunks,
explicit seeding, a run name that says what ran, TensorBoard (and CSV) logs. Run it as::

    auv-safe train --timesteps 100000 --seed 0            # PPO behind the RCBF filter
    auv-safe train --no-filter --timesteps 100000         # plain PPO (collisions terminate)

The hyperparameters come from ``agents/hyperparams/ppo.yml`` (rl-zoo3's format).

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
  on the filter's correction, which cut the interventions by two thirds in 300k steps.
  ``VecNormalize`` scales observations and rewards; its statistics are saved with the model.
* **Collisions.** Without the filter, ``terminate_on_collision`` is switched on (an episode
  inside a sphere teaches nothing more); behind the filter it is left off, as in evaluation.
* **Residual option.** With ``residual=True`` the policy's action is added to the
  :class:`~agents.scripted.GoToGoalPolicy` action (residual RL): PPO starts from a
  controller that already reaches B and learns a correction. It is off by default; the run
  name says ``residual`` when it is on.

Every filter is built inside the process that steps its env (each ``SubprocVecEnv`` worker
builds its own solvers lazily at its first reset).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecNormalize

import auv_gym  # noqa: F401  (registers AUVObstacle-v0)
from agents.evaluate import cbf_rows_infeasible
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
from auv_gym.scenario import Scenario, make_scenario

ENV_ID = "AUVObstacle-v0"
DEFAULT_HYPERPARAMS = Path(__file__).parent / "hyperparams" / "ppo.yml"
MODEL_FILE = "model.zip"
SETTINGS_FILE = "settings.json"
VECNORMALIZE_FILE = "vecnormalize.pkl"


ACTIONS = ("thrust", "velocity")
"""What a policy's action can be (:attr:`TrainSettings.action`)."""


@dataclass
class TrainSettings:
    """Everything a training run depends on; saved next to the model as ``settings.json``."""

    seed: int = 0
    """Seed of torch, numpy, Python's random, the envs (worker i gets seed + i) and PPO."""
    total_timesteps: int | None = None
    """Env steps to train for (all envs together); None: ``n_timesteps`` of the hyperparams."""
    n_envs: int | None = None
    """Parallel envs; None: ``n_envs`` of the hyperparams file."""
    vec_env: str = "dummy"
    """``"dummy"`` (one process) or ``"subproc"`` (one process per env)."""
    use_filter: bool = True
    """Put the :class:`~safety.filter.SafetyFilter` between the policy and the env."""
    filter_method: str = "rcbf"
    """CBF variant of the filter: ``rcbf`` (the paper's), ``cbf`` or ``dcbf:GAMMA``."""
    compile: bool = True
    """Compile the filter's solvers to C (the default; cached, about 20 s the first time per
    problem, then ~1.3-1.5x faster per step; a warned fallback where no compiler exists)."""
    scenario: str | dict[str, Any] = "paper"
    """Training scenario: a name (``paper``, ``diagonal``, ``random``), a file or a dict."""
    disturbance: str = "paper"
    """``paper`` (eq. 31), ``none`` or ``constant``."""
    disturbance_scale: float = 1.0
    """Factor on the disturbance."""
    max_episode_steps: int | None = 1800
    """Time limit of a training episode (steps of 0.05 s); None: the scenario's duration."""
    terminate_on_collision: bool | None = None
    """End an episode on entering an obstacle; None: on without the filter, off with it."""
    terminate_on_goal: bool = True
    """End a training episode on reaching B (the env's default). Off: it runs to its time
    limit, the success bonus paid once, so the policy also learns to stay at B; evaluation
    episodes always end at B."""
    intervention_penalty: float = 0.1
    """Reward penalty per unit ||a_applied - a_proposed||^2 (SafetyFilter option)."""
    reward_weights: dict[str, float] = field(default_factory=lambda: {"distance": 0.01})
    """Overrides of :class:`~auv_gym.env.RewardWeights` (progress, effort, collision, success,
    distance: a penalty per step and metre of distance to B); the recipe adds the distance
    penalty 0.01 (``{}``: the env's own weights)."""
    goal_tolerance_start: float | None = 3.0
    """Success radius (m) around B of the first training episodes; it shrinks to the
    scenario's own (0.2 m), as ``goal_tolerance_adapt`` or, without it, geometrically over
    ``goal_tolerance_fraction`` of the budget (a curriculum; evaluation always uses the
    scenario's); None: the scenario's from the start."""
    goal_tolerance_fraction: float = 0.5
    """Share of ``total_timesteps`` over which the success radius shrinks (with
    ``goal_tolerance_start``)."""
    goal_tolerance_adapt: float | None = 0.5
    """Success-driven curriculum instead of the fixed schedule: the radius starts at
    ``goal_tolerance_start`` and shrinks by a fifth (down to the scenario's) each time this share
    of the last 10 training episodes at the current radius reached B; it goes on across the
    pre-training and the filtered phase. None: the fixed schedule."""
    goal_tolerance_min: float | None = None
    """The smallest success radius (m) the curriculum shrinks to, tighter than the scenario's
    own if smaller (train tighter than the test, so that the deterministic policy passes
    within the evaluation's radius); None: the scenario's radius."""
    residual: bool = False
    """Add the policy's action to the GoToGoalPolicy's (residual RL) instead of acting alone;
    the action is then a thrust correction, whatever ``action`` says."""
    residual_scale: float = 0.5
    """Scale of the policy's action in residual mode (normalised action units)."""
    action: str = "velocity"
    """What the policy's action is: ``velocity`` (the recipe's: a body-velocity and yaw-rate
    command that a fixed PI loop tracks at every 0.05 s step,
    :class:`~agents.wrappers.VelocityCommand`; the loop knows nothing of B) or ``thrust``
    (the env's normalised tau)."""
    velocity_max: float = 0.25
    """With ``action="velocity"``: the largest commanded speed (m/s)."""
    action_repeat: int = 5
    """Control steps (0.05 s) each decision is held for; the filter projects at every one."""
    observe_current: bool = False
    """Append the MHE's current estimate (w_f, body frame) to the observation (off in the
    recipe: with the velocity action, the loop's integrators take the current over, and the
    estimate cost the policy arrivals, docs/ppo/README.md)."""
    observe_obstacles: bool = True
    """Keep the nearest obstacles in the observation; off: the policy sees the goal, its
    velocities and the current only (:class:`~agents.wrappers.ObstacleBlind`), and the filter
    alone keeps it out of the obstacles, as it does for the go-to-goal law."""
    observe_goal_direction: bool = True
    """Append the unit direction to B and the log of its distance
    (:class:`~agents.wrappers.GoalDirection`): inputs that keep their size near B."""
    curriculum_steps: int = 200_000
    """Env steps (all envs together) over which the disturbance scale ramps up from 0 to
    ``disturbance_scale`` (the recipe: the first 200k of its pre-training); 0: no ramp."""
    random_layout_fraction: float = 0.5
    """Share of training episodes on a random layout (the rest on ``scenario``)."""
    random_start_fraction: float = 0.5
    """Share of training episodes that start at rest on the way from A to B, at a random time
    of the current (:class:`~agents.wrappers.CurriculumSchedule`); evaluation always starts
    at A at t = 0."""
    filter_speed_max: float | None = 0.5
    """Body speed bound (m/s) the filter enforces on the learner; None: the planner's 0.2 m/s
    (README, "PPO behind the filter": the bound is the planner's preference, the obstacles
    are kept by the CBF rows)."""
    pretrain_fraction: float = 0.8
    """Share of ``total_timesteps`` trained without the filter first; the filtered phase goes
    on from that policy and its VecNormalize statistics (0: no pre-training)."""
    pretrain_true_current: bool = True
    """In pre-training, ``observe_current`` reads the true perturbation (eq. 10c) instead of
    running an MHE (~3 ms per step, 10x the env's step); behind the filter the policy always
    sees the filter's MHE estimate."""
    pretrain_ignore_obstacles: bool = True
    """In pre-training, obstacles neither end an episode nor cost reward (the filter takes
    care of them later): the policy learns to reach B against the current."""
    normalize: bool | None = None
    """VecNormalize observations and rewards; None: ``normalize`` of the hyperparams file."""
    hyperparams: str = str(DEFAULT_HYPERPARAMS)
    """rl-zoo3 style YAML of PPO hyperparameters, read under the key ``AUVObstacle-v0``."""
    hyperparam_overrides: dict[str, Any] = field(default_factory=dict)
    """Entries that replace those of the hyperparams file (e.g. ``{"n_steps": 64}``)."""
    out: str = "runs"
    """Folder under which the run's folder (named by :meth:`run_name`) is written."""
    checkpoint_freq: int = 50_000
    """Save a checkpoint every this many env steps (all envs together); 0: none."""
    torch_threads: int = 1
    """torch.set_num_threads: one thread is fastest for a small MLP on a 2-core machine."""
    device: str = "cpu"
    """Torch device of the policy."""
    progress_bar: bool = True
    """Show SB3's tqdm/rich progress bar."""
    verbose: int = 0
    """SB3 verbosity; 1 also prints the logger's table to stdout."""
    run_name_suffix: str = ""
    """Appended to the run name (e.g. to keep two runs of one configuration apart)."""

    def resolved_terminate_on_collision(self, use_filter: bool | None = None) -> bool:
        """The collision rule of a training env (``use_filter`` overrides the setting)."""
        filtered = self.use_filter if use_filter is None else use_filter
        if self.terminate_on_collision is None:
            return not filtered
        return bool(self.terminate_on_collision)

    def scenario_label(self) -> str:
        if isinstance(self.scenario, dict):
            return str(self.scenario.get("name", "custom"))
        return Path(str(self.scenario)).stem

    def run_name(self, total_timesteps: int) -> str:
        """E.g. ``ppo_rcbf-filter_paper_s0_1000000`` (the recipe): algorithm, safety layer,
        the levers that differ from the recipe's defaults (``ar1``: action repeat 1,
        ``no-wf``: no current observation, ``rl0``: layout share, ``pre0``: pre-training
        share, ``ip0``: intervention penalty, ``vmax0.2``: the filter's speed bound,
        ``ramp...``: disturbance curriculum), scenario, seed, budget."""
        d = TrainSettings()
        layer = f"{self.filter_method.replace(':', '')}-filter" if self.use_filter else "no-filter"
        filtered = self.use_filter
        vmax = "planner" if self.filter_speed_max is None else f"{self.filter_speed_max:g}"
        parts = [
            "ppo",
            "residual" if self.residual else "",
            "" if self.action == d.action or self.residual else self.action,
            f"cmd{self.velocity_max:g}"
            if self.action == "velocity"
            and not self.residual
            and self.velocity_max != d.velocity_max
            else "",
            layer,
            f"ip{self.intervention_penalty:g}"
            if filtered and self.intervention_penalty != d.intervention_penalty
            else "",
            f"ar{self.action_repeat}" if self.action_repeat != d.action_repeat else "",
            ("wf" if self.observe_current else "no-wf")
            if self.observe_current != d.observe_current
            else "",
            "" if self.curriculum_steps == d.curriculum_steps else f"ramp{self.curriculum_steps}",
            ""
            if self.observe_obstacles == d.observe_obstacles
            else ("obstacles" if self.observe_obstacles else "blind"),
            ""
            if self.observe_goal_direction == d.observe_goal_direction
            else ("dir" if self.observe_goal_direction else "no-dir"),
            ""
            if self.terminate_on_goal == d.terminate_on_goal
            else ("goalterm" if self.terminate_on_goal else "no-goalterm"),
            f"rl{self.random_layout_fraction:g}"
            if self.random_layout_fraction != d.random_layout_fraction
            else "",
            f"rs{self.random_start_fraction:g}"
            if self.random_start_fraction != d.random_start_fraction
            else "",
            f"vmax{vmax}" if filtered and self.filter_speed_max != d.filter_speed_max else "",
            f"pre{self.pretrain_fraction:g}"
            if filtered and self.pretrain_fraction != d.pretrain_fraction
            else "",
            self._goal_label(d),
            self._weights_label(d),
            self.scenario_label(),
            f"s{self.seed}",
            str(total_timesteps),
        ]
        name = "_".join(p for p in parts if p)
        return f"{name}_{self.run_name_suffix}" if self.run_name_suffix else name

    def _weights_label(self, d: TrainSettings) -> str:
        """``wdistance0.01`` (each weight of ``reward_weights``) when they differ from the
        recipe's; ``wenv`` for the env's own weights where the recipe overrides some."""
        if self.reward_weights == d.reward_weights:
            return ""
        label = "".join(f"w{k}{v:g}" for k, v in sorted(self.reward_weights.items()))
        return label or "wenv"

    def _goal_label(self, d: TrainSettings) -> str:
        """``gtol1.5`` (``gtol1.5-0.3``: shrinking over 30 percent of the budget) when the success
        radius differs from the recipe's."""
        fields = ("goal_tolerance_start", "goal_tolerance_fraction", "goal_tolerance_adapt")
        fields += ("goal_tolerance_min",)
        if all(getattr(self, f) == getattr(d, f) for f in fields):
            return ""
        low = "" if self.goal_tolerance_min is None else f"-min{self.goal_tolerance_min:g}"
        if self.goal_tolerance_start is None:
            return "gtol-scenario"
        if self.goal_tolerance_adapt is not None:
            return f"gtol{self.goal_tolerance_start:g}-s{self.goal_tolerance_adapt:g}{low}"
        fraction = (
            f"-{self.goal_tolerance_fraction:g}"
            if self.goal_tolerance_fraction != d.goal_tolerance_fraction
            else ""
        )
        return f"gtol{self.goal_tolerance_start:g}{fraction}{low}"

    def validate(self) -> None:
        """Raise a ValueError naming the first setting that cannot be trained with."""
        if not (isinstance(self.action_repeat, int) and self.action_repeat >= 1):
            raise ValueError(f"action_repeat must be a positive integer, got {self.action_repeat}")
        if self.action not in ACTIONS:
            raise ValueError(f"action must be one of {ACTIONS}, got {self.action!r}")
        if not (math.isfinite(self.velocity_max) and self.velocity_max > 0):
            raise ValueError(
                f"velocity_max must be a positive speed (m/s), got {self.velocity_max}"
            )
        if not 0.0 <= self.pretrain_fraction < 1.0:
            raise ValueError(f"pretrain_fraction must lie in [0, 1), got {self.pretrain_fraction}")
        self._validate_goal_tolerance()
        if not 0.0 <= self.random_start_fraction <= 1.0:
            raise ValueError(
                f"random_start_fraction must lie in [0, 1], got {self.random_start_fraction}"
            )
        known = {f.name for f in dataclasses.fields(RewardWeights)}
        unknown = sorted(set(self.reward_weights) - known)
        if unknown:
            raise ValueError(f"reward_weights: unknown weights {unknown}; known: {sorted(known)}")
        RewardWeights(**self.reward_weights)  # its own checks name the weight

    def _validate_goal_tolerance(self) -> None:
        """The success-radius curriculum's settings (part of :meth:`validate`)."""
        start = self.goal_tolerance_start
        if start is not None and (
            isinstance(start, bool)
            or not isinstance(start, (int, float))
            or not (math.isfinite(start) and start > 0)
        ):
            raise ValueError(
                f"goal_tolerance_start must be a positive number of metres or None, got {start!r}"
            )
        if not 0.0 < self.goal_tolerance_fraction <= 1.0:
            raise ValueError(
                f"goal_tolerance_fraction must lie in (0, 1], got {self.goal_tolerance_fraction}"
            )
        low = self.goal_tolerance_min
        if low is not None and not (math.isfinite(low) and low > 0):
            raise ValueError(f"goal_tolerance_min must be a positive number of metres, got {low!r}")
        if low is not None and start is None:
            raise ValueError("goal_tolerance_min needs goal_tolerance_start (the first radius)")
        adapt = self.goal_tolerance_adapt
        if adapt is not None:
            if not 0.0 < adapt <= 1.0:
                raise ValueError(f"goal_tolerance_adapt must lie in (0, 1] or be None, got {adapt}")
            if start is None:
                raise ValueError(
                    "goal_tolerance_adapt needs goal_tolerance_start (the first radius)"
                )

    def goal_tolerance_end(self) -> float:
        """Where the success-radius curriculum ends (m): ``goal_tolerance_min``, else the
        training scenario's own radius."""
        if self.goal_tolerance_min is not None:
            return float(self.goal_tolerance_min)
        if self.scenario == "random":
            return float(Scenario.__dataclass_fields__["goal_tolerance"].default)
        return float(make_scenario(self.scenario).goal_tolerance)


POLICY_KWARGS_ACTIVATIONS = frozenset(
    {
        "CELU", "ELU", "GELU", "Hardsigmoid", "Hardswish", "Hardtanh", "LeakyReLU", "LogSigmoid",
        "Mish", "PReLU", "ReLU", "ReLU6", "SELU", "SiLU", "Sigmoid", "Softplus", "Softsign",
        "Tanh", "Tanhshrink",
    }
)  # fmt: skip
"""``torch.nn`` activations that ``policy_kwargs`` may name (``nn.ReLU``, ``torch.nn.Tanh``)."""


def parse_policy_kwargs(text: str) -> dict[str, Any]:
    """rl-zoo3's ``policy_kwargs`` string (a Python expression) as a dict, without ``eval``.

    Allowed: ``dict(key=...)`` calls and ``{...}`` literals with string keys, lists and
    tuples, numbers (signed), strings, booleans, None, and the activations of
    :data:`POLICY_KWARGS_ACTIVATIONS` written ``nn.X`` or ``torch.nn.X``. Anything else (a
    call of another function, an attribute, a name) raises a ValueError naming it.
    """
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise ValueError(f"policy_kwargs {text!r} is not a Python expression: {exc.msg}") from None
    kwargs = _PolicyKwargsReader(text).value(tree.body)
    if not isinstance(kwargs, dict):
        raise ValueError(f"policy_kwargs {text!r} must be a dict, got {type(kwargs).__name__}")
    return kwargs


class _PolicyKwargsReader:
    """The value of an allowed ``policy_kwargs`` expression node, one method per node kind."""

    def __init__(self, text: str) -> None:
        self.text = text
        self._readers: dict[type, Callable[[Any], Any]] = {
            ast.Constant: self._constant,
            ast.UnaryOp: self._signed,
            ast.List: self._sequence,
            ast.Tuple: self._sequence,
            ast.Dict: self._dict,
            ast.Call: self._call,
            ast.Attribute: self._activation,
        }

    def reject(self, node: ast.AST, why: str) -> ValueError:
        return ValueError(
            f"policy_kwargs {self.text!r}: {why} ({ast.unparse(node)!r}); allowed are dict(...), "
            "{...}, lists, tuples, numbers, strings, booleans, None and nn.<activation>"
        )

    def value(self, node: ast.AST) -> Any:
        reader = self._readers.get(type(node))
        if reader is None:
            raise self.reject(node, f"a {type(node).__name__} expression")
        return reader(node)

    def _constant(self, node: ast.Constant) -> Any:
        if not isinstance(node.value, (int, float, str, bool, type(None))):
            raise self.reject(node, f"a {type(node.value).__name__} constant")
        return node.value

    def _signed(self, node: ast.UnaryOp) -> Any:
        if not isinstance(node.op, (ast.USub, ast.UAdd)):
            raise self.reject(node, "an operator other than a sign")
        inner = self.value(node.operand)
        if isinstance(inner, bool) or not isinstance(inner, (int, float)):
            raise self.reject(node, "a sign on something other than a number")
        return -inner if isinstance(node.op, ast.USub) else inner

    def _sequence(self, node: ast.List | ast.Tuple) -> list[Any] | tuple[Any, ...]:
        items = [self.value(e) for e in node.elts]
        return items if isinstance(node, ast.List) else tuple(items)

    def _dict(self, node: ast.Dict) -> dict[str, Any]:
        out = {}
        for k, v in zip(node.keys, node.values, strict=True):
            if not (isinstance(k, ast.Constant) and isinstance(k.value, str)):
                raise self.reject(node, "a dict key that is not a string")
            out[k.value] = self.value(v)
        return out

    def _call(self, node: ast.Call) -> dict[str, Any]:
        if not (isinstance(node.func, ast.Name) and node.func.id == "dict") or node.args:
            raise self.reject(node, "a call other than dict(key=value, ...)")
        if any(kw.arg is None for kw in node.keywords):
            raise self.reject(node, "a ** expansion")
        return {kw.arg: self.value(kw.value) for kw in node.keywords}  # type: ignore[misc]

    def _activation(self, node: ast.Attribute) -> type[torch.nn.Module]:
        chain = ast.unparse(node.value)
        if chain in ("nn", "torch.nn") and node.attr in POLICY_KWARGS_ACTIVATIONS:
            return getattr(torch.nn, node.attr)
        raise self.reject(node, "an attribute that is not a torch.nn activation")


def load_hyperparams(settings: TrainSettings) -> dict[str, Any]:
    """The PPO hyperparameters for ``AUVObstacle-v0``, overrides applied, policy_kwargs parsed
    (by :func:`parse_policy_kwargs`, never ``eval``)."""
    path = Path(settings.hyperparams)
    if not path.is_file():
        raise FileNotFoundError(f"hyperparameter file {str(path)!r} does not exist")
    data = yaml.safe_load(path.read_text()) or {}
    if ENV_ID not in data:
        raise ValueError(f"{path} has no entry {ENV_ID!r} (keys: {sorted(data)})")
    hp = dict(data[ENV_ID])
    hp.update(settings.hyperparam_overrides)
    kwargs = hp.get("policy_kwargs")
    if isinstance(kwargs, str):  # rl-zoo3 writes policy_kwargs as a Python expression
        hp["policy_kwargs"] = parse_policy_kwargs(kwargs)
    return hp


@dataclass(frozen=True)
class EnvRole:
    """Which of a run's envs :func:`make_env` builds: a training phase's or the evaluation form."""

    evaluation: bool = False
    """The evaluation form: the scenario's full duration (or ``max_episode_steps``),
    collisions not terminal, no intervention penalty, no curriculum, no action repeat (a
    :class:`TrainedPolicy` holds its decisions itself, so a rollout records every step)."""
    use_filter: bool | None = None
    """Overrides ``settings.use_filter`` (pre-training runs without the filter)."""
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


def make_env(
    settings: TrainSettings, rank: int = 0, role: EnvRole | None = None
) -> Callable[[], gym.Env]:
    """A thunk building one (filtered) env; called inside the worker that steps it.

    The stack, inner to outer: ``AUVObstacle-v0`` -> :class:`~safety.filter.SafetyFilter`
    -> :class:`~agents.wrappers.Curriculum` (training only) -> the policy side of
    :func:`wrap_policy_side` (:class:`GoToGoalResidual` or
    :class:`~agents.wrappers.VelocityCommand`, :class:`~agents.wrappers.ObstacleBlind`,
    :class:`~agents.wrappers.GoalDirection`, :class:`~agents.wrappers.CurrentObservation`,
    as the settings ask) -> :class:`~agents.wrappers.ActionRepeat` (training only) -> Monitor
    (training only). ``role`` (an :class:`EnvRole`) says which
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
        return self.settings.use_filter if self.role.use_filter is None else self.role.use_filter

    @property
    def pretraining(self) -> bool:
        """The pre-training phase of a filtered run."""
        s = self.settings
        return (
            not self.role.evaluation
            and not self.filtered
            and s.use_filter
            and s.pretrain_fraction > 0
        )

    def __call__(self) -> gym.Env:
        s, evaluation = self.settings, self.role.evaluation
        env = self._filter(gym.make(ENV_ID, **self._env_kwargs()))
        if not evaluation:
            env = self._curriculum(env)
        env = wrap_policy_side(env, s, true_current=self.pretraining and s.pretrain_true_current)
        if not evaluation:
            if s.action_repeat > 1:
                env = ActionRepeat(env, s.action_repeat)
            env = Monitor(env)
        env.action_space.seed(s.seed + self.rank)
        return env

    def _env_kwargs(self) -> dict[str, Any]:
        s, role = self.settings, self.role
        terminate = False if role.evaluation else s.resolved_terminate_on_collision(self.filtered)
        weights = dict(s.reward_weights)
        if self.pretraining and s.pretrain_ignore_obstacles:  # obstacles are ghosts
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
            method=s.filter_method,
            mpc_config=MPCConfig(compile=s.compile),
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
        schedule = CurriculumSchedule(
            disturbance=s.disturbance,
            scale=s.disturbance_scale,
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


def wrap_policy_side(env: gym.Env, settings: TrainSettings, true_current: bool = False) -> gym.Env:
    """The wrappers that belong to a trained policy (its action and observation form), on an
    env that may already be filtered: the residual law or the velocity loop (``action``), the
    obstacle slots dropped (without ``observe_obstacles``), the goal direction
    (``observe_goal_direction``) and the current observation (from the true perturbation
    when ``true_current``, see :class:`~agents.wrappers.CurrentObservation`)."""
    if settings.residual:
        env = GoToGoalResidual(env, scale=settings.residual_scale)
    elif settings.action == "velocity":
        env = VelocityCommand(env, VelocityTracking(speed_max=settings.velocity_max))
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


class SafetyMetricsCallback(BaseCallback):
    """Log safety metrics to SB3's logger at the end of each rollout.

    Counted over 0.05 s control steps (an :class:`~agents.wrappers.ActionRepeat` decision
    contributes its ``info["repeat"]`` counts):

    * ``safety/cost_rate``: mean ``info["cost"]`` per step (steps inside an obstacle);
    * ``safety/intervention_rate``: share of steps where the filter changed the action;
    * ``safety/solver_failure_rate``: share of steps where the filter's solver failed;
    * ``safety/episode_success_rate``: share of finished episodes that reached B;
    * ``safety/episode_collision_rate``: share of finished episodes with a collision;
    * ``safety/episode_interventions``: mean filter interventions per finished episode;
    * ``safety/episode_final_distance``: mean distance to B (m) at the end of the finished
      episodes (B reached: within the success radius);
    * ``safety/goal_tolerance``: mean success radius (m) of the finished episodes, where a
      :class:`~agents.wrappers.Curriculum` sets it;
    * ``safety/episodes``: episodes finished in the rollout;
    * ``safety/collision_episodes_total``, ``safety/cost_total``: collided episodes and
      steps inside an obstacle since training began (the "0 collisions in training" count);
    * ``safety/cbf_slack_steps_total``: steps since training began where the filter's CBF
      rows could not hold (no input within the bounds met them; its guarantee lapsed);
    * ``safety/env_steps``: control steps since training began;
    * ``safety/filter_time_s``: seconds spent in the filter (MHE + projection) since then.
    """

    def __init__(self, verbose: int = 0) -> None:
        super().__init__(verbose)
        self._reset_counts()
        self.collision_episodes_total = 0
        self.cost_total = 0.0
        self.cbf_slack_steps_total = 0
        self.env_steps = 0
        self.filter_time_s = 0.0
        """Seconds spent in the filter (MHE + projection) since training began."""
        self.history: list[dict[str, float]] = []
        """Everything recorded, one dict per rollout (for tests and the benchmark)."""

    def _reset_counts(self) -> None:
        self._steps = 0
        self._cost = 0.0
        self._filter_steps = 0
        self._interventions = 0
        self._failures = 0
        self._slack_steps = 0
        self._episodes = 0
        self._successes = 0
        self._collided_episodes = 0
        self._episode_interventions = 0
        self._final_distance = 0.0
        self._tolerances: list[float] = []

    def _on_step(self) -> bool:
        infos = self.locals.get("infos", [])
        dones = self.locals.get("dones", np.zeros(len(infos), dtype=bool))
        for info, done in zip(infos, dones, strict=False):
            repeat = info.get("repeat")
            report = info.get("filter")
            if repeat is not None:
                n, cost = int(repeat["steps"]), float(repeat["cost"])
                interventions, failures = repeat["interventions"], repeat["solver_failures"]
                slack_steps = int(repeat.get("cbf_slack_steps", 0))
                solve_time = float(repeat.get("solve_time", 0.0))
            else:
                n, cost = 1, float(info.get("cost", 0.0))
                interventions = bool(report["intervened"]) if report is not None else 0
                failures = (not bool(report["success"])) if report is not None else 0
                slack_steps = int(cbf_rows_infeasible(report)) if report is not None else 0
                solve_time = float(report.get("solve_time", 0.0)) if report is not None else 0.0
            self.filter_time_s += solve_time
            self._steps += n
            self._cost += cost
            if report is not None:
                self._filter_steps += n
                self._interventions += int(interventions)
                self._failures += int(failures)
                self._slack_steps += slack_steps
            if done:
                self._episodes += 1
                self._successes += bool(info.get("is_success", False))
                self._collided_episodes += bool(info.get("collisions"))
                self._final_distance += float(info.get("distance_to_goal", math.nan))
                if info.get("goal_tolerance") is not None:
                    self._tolerances.append(float(info["goal_tolerance"]))
                if report is not None:
                    self._episode_interventions += int(report.get("interventions", 0))
        return True

    def _on_rollout_end(self) -> None:
        if self._steps == 0:
            return
        self.collision_episodes_total += self._collided_episodes
        self.cost_total += self._cost
        self.cbf_slack_steps_total += self._slack_steps
        self.env_steps += self._steps
        metrics = {
            "safety/cost_rate": self._cost / self._steps,
            "safety/intervention_rate": self._interventions / max(self._filter_steps, 1),
            "safety/solver_failure_rate": self._failures / max(self._filter_steps, 1),
            "safety/episodes": float(self._episodes),
            "safety/collision_episodes_total": float(self.collision_episodes_total),
            "safety/cost_total": float(self.cost_total),
            "safety/cbf_slack_steps_total": float(self.cbf_slack_steps_total),
            "safety/env_steps": float(self.env_steps),
            "safety/filter_time_s": self.filter_time_s,
        }
        if self._episodes:
            metrics["safety/episode_success_rate"] = self._successes / self._episodes
            metrics["safety/episode_collision_rate"] = self._collided_episodes / self._episodes
            metrics["safety/episode_interventions"] = self._episode_interventions / self._episodes
            metrics["safety/episode_final_distance"] = self._final_distance / self._episodes
        if self._tolerances:
            metrics["safety/goal_tolerance"] = float(np.mean(self._tolerances))
        for key, value in metrics.items():
            self.logger.record(key, value)
        self.history.append(metrics)
        self._reset_counts()


GOAL_TOLERANCE_FACTOR = 0.8
"""The success-driven curriculum's step: each shrink multiplies the radius by this."""
GOAL_TOLERANCE_WINDOW = 10
"""Finished training episodes at the current radius that a shrink decision looks at."""


class GoalToleranceCallback(BaseCallback):
    """The success-driven curriculum of the success radius (``goal_tolerance_adapt``).

    It counts the training episodes that finish at the current radius (their
    ``info["goal_tolerance"]``); once :data:`GOAL_TOLERANCE_WINDOW` of them are in and at
    least ``threshold`` of them reached B, the radius is multiplied by
    :data:`GOAL_TOLERANCE_FACTOR` (not below ``end``) and handed to every env's
    :class:`~agents.wrappers.Curriculum` (``set_goal_tolerance``), and the count starts
    again. The same instance serves every phase of a run, so the radius goes on from where
    pre-training left it. ``changes`` lists (policy decisions so far, new radius).
    """

    def __init__(self, start: float, end: float, threshold: float, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.tolerance = float(start)
        self.end = float(end)
        self.threshold = float(threshold)
        self._results: list[bool] = []
        self.changes: list[tuple[int, float]] = []

    def _on_training_start(self) -> None:
        self.training_env.env_method("set_goal_tolerance", self.tolerance)

    def _on_step(self) -> bool:
        infos = self.locals.get("infos", [])
        dones = self.locals.get("dones", np.zeros(len(infos), dtype=bool))
        for info, done in zip(infos, dones, strict=False):
            radius = info.get("goal_tolerance")
            if done and radius is not None and math.isclose(radius, self.tolerance):
                self._results.append(bool(info.get("is_success", False)))
        window = self._results[-GOAL_TOLERANCE_WINDOW:]
        if (
            self.tolerance > self.end
            and len(window) == GOAL_TOLERANCE_WINDOW
            and np.mean(window) >= self.threshold
        ):
            self.tolerance = max(self.tolerance * GOAL_TOLERANCE_FACTOR, self.end)
            self._results.clear()
            self.changes.append((int(self.num_timesteps), self.tolerance))
            self.training_env.env_method("set_goal_tolerance", self.tolerance)
        return True

    def _on_rollout_end(self) -> None:
        self.logger.record("curriculum/goal_tolerance", self.tolerance)


def _make_vec_env(settings: TrainSettings, role: EnvRole) -> VecEnv:
    """``role.n_envs`` envs of one training phase, ranks 0 to n - 1."""
    thunks = [make_env(settings, rank=i, role=role) for i in range(role.n_envs)]
    if settings.vec_env == "subproc":
        return SubprocVecEnv(thunks, start_method="forkserver")
    if settings.vec_env == "dummy":
        return DummyVecEnv(thunks)
    raise ValueError(f"vec_env must be 'dummy' or 'subproc', got {settings.vec_env!r}")


@dataclass
class _Run:
    """What every phase of one training run shares: the settings as resolved against the
    hyperparameters file."""

    settings: TrainSettings
    hp: dict[str, Any]
    """PPO's keyword arguments (the file's entries less the ones read here)."""
    policy: str
    n_envs: int
    normalize: bool
    total: int
    """The budget in env steps, all phases together."""
    run_dir: Path
    goal_cb: GoalToleranceCallback | None
    """The success-driven curriculum, which goes on across phases."""

    @classmethod
    def resolve(cls, settings: TrainSettings) -> _Run:
        hp = load_hyperparams(settings)

        def take(key: str, default: Any, setting: Any = None) -> Any:
            """An entry this script reads, not PPO (the setting wins where it is given)."""
            value = hp.pop(key, default)
            return value if setting is None else setting

        n_envs = take("n_envs", 1, settings.n_envs)
        total = take("n_timesteps", None, settings.total_timesteps)
        normalize = take("normalize", False, settings.normalize)
        policy = take("policy", "MlpPolicy")
        settings.validate()
        goal_cb = None
        if settings.goal_tolerance_adapt is not None:
            goal_cb = GoalToleranceCallback(
                settings.goal_tolerance_start,  # type: ignore[arg-type]  (validated)
                settings.goal_tolerance_end(),
                settings.goal_tolerance_adapt,
            )
        return cls(
            settings=settings,
            hp=hp,
            policy=policy,
            n_envs=int(n_envs),
            normalize=bool(normalize),  # rl-zoo3 also allows a kwargs string: normalise
            total=int(total),
            run_dir=Path(settings.out) / settings.run_name(int(total)),
            goal_cb=goal_cb,
        )

    def phases(self) -> list[tuple[int, bool, Path]]:
        """(env steps, filtered, log folder) of each phase: pre-training without the filter
        (``pretrain_fraction``, logs under ``pretrain/``) and the rest as the settings say."""
        s = self.settings
        pretrain = int(round(s.pretrain_fraction * self.total)) if s.use_filter else 0
        if not pretrain:
            return [(self.total, s.use_filter, self.run_dir)]
        return [
            (pretrain, False, self.run_dir / "pretrain"),
            (self.total - pretrain, True, self.run_dir),
        ]

    def callbacks(self, log_dir: Path) -> tuple[SafetyMetricsCallback, CallbackList]:
        """The safety metrics (a fresh count per phase), the curriculum, the checkpoints."""
        s = self.settings
        safety_cb = SafetyMetricsCallback()
        callbacks: list[BaseCallback] = [safety_cb]
        if self.goal_cb is not None:
            callbacks.append(self.goal_cb)
        if s.checkpoint_freq > 0:
            decisions = s.checkpoint_freq // s.action_repeat
            callbacks.append(
                CheckpointCallback(
                    save_freq=max(decisions // self.n_envs, 1),
                    save_path=str(log_dir / "checkpoints"),
                    name_prefix="ppo",
                    save_vecnormalize=self.normalize,
                )
            )
        return safety_cb, CallbackList(callbacks)

    def vec_env(self, use_filter: bool, start_step: int, previous: VecEnv | None) -> VecEnv:
        """A phase's vector env, normalised with the previous phase's statistics carried."""
        s = self.settings
        radius = self.goal_cb.tolerance if self.goal_cb is not None else None
        role = EnvRole(
            use_filter=use_filter,
            n_envs=self.n_envs,
            start_step=start_step,
            total_timesteps=self.total,
            goal_tolerance=radius,
        )
        env: VecEnv = _make_vec_env(s, role)
        env.seed(s.seed)
        if not self.normalize:
            return env
        env = VecNormalize(env, norm_obs=True, norm_reward=True, gamma=self.hp.get("gamma", 0.99))
        if isinstance(previous, VecNormalize):
            env.obs_rms = previous.obs_rms.copy()
            env.ret_rms = previous.ret_rms.copy()
        return env


def _learn_phase(
    run: _Run,
    model: PPO | None,
    phase: tuple[int, bool, Path],
    start_step: int,
    previous: VecEnv | None,
) -> tuple[PPO, VecEnv, dict[str, Any]]:
    """One training phase on a fresh vector env; a given model goes on learning. Returns the
    model, the phase's env and its record for ``settings.json``."""
    s = run.settings
    env_steps, use_filter, log_dir = phase
    env = run.vec_env(use_filter, start_step, previous)
    if model is None:
        model = PPO(run.policy, env, seed=s.seed, device=s.device, verbose=s.verbose, **run.hp)
    else:
        model.set_env(env)
    formats = ["csv", "tensorboard"] + (["stdout"] if s.verbose else [])
    model.set_logger(configure(str(log_dir), formats))
    safety_cb, callbacks = run.callbacks(log_dir)
    start = time.perf_counter()
    model.learn(
        total_timesteps=max(env_steps // s.action_repeat, 1),
        callback=callbacks,
        progress_bar=s.progress_bar,
        reset_num_timesteps=False,
    )
    record = {
        "use_filter": use_filter,
        "env_steps": safety_cb.env_steps,
        "wall_s": time.perf_counter() - start,
        "collision_episodes": safety_cb.collision_episodes_total,
        "steps_inside_obstacles": safety_cb.cost_total,
        "cbf_slack_steps": safety_cb.cbf_slack_steps_total,
        "filter_time_s": safety_cb.filter_time_s,
        "safety_metrics_last": safety_cb.history[-1] if safety_cb.history else {},
        "goal_tolerance_at_end": run.goal_cb.tolerance if run.goal_cb is not None else None,
    }
    return model, env, record


def train(settings: TrainSettings) -> Path:
    """Train PPO as ``settings`` say; return the path of the saved ``model.zip``.

    The budget ``total_timesteps`` counts control steps of 0.05 s (with ``action_repeat``
    k, PPO sees a k-th as many decisions). With ``pretrain_fraction`` the run has two
    phases: that share of the steps without the filter, then the rest with it, from the same policy
    and VecNormalize statistics (logs of the first phase under ``pretrain/``).

    The run folder ``<out>/<run name>/`` holds ``model.zip``, ``settings.json``,
    ``vecnormalize.pkl`` (when normalising), ``checkpoints/``, and the TensorBoard and CSV logs
    (``progress.csv``, one row per rollout, with the safety metrics of
    :class:`SafetyMetricsCallback`).
    """
    run = _Run.resolve(settings)
    torch.set_num_threads(settings.torch_threads)
    set_random_seed(settings.seed)
    run.run_dir.mkdir(parents=True, exist_ok=True)
    model: PPO | None = None
    env: VecEnv | None = None
    records: list[dict[str, Any]] = []
    for phase in run.phases():
        done = sum(r["env_steps"] for r in records)
        model, new_env, record = _learn_phase(run, model, phase, done, env)
        if env is not None:
            env.close()
        env = new_env
        records.append(record)
    assert model is not None and env is not None
    model_path = run.run_dir / MODEL_FILE
    model.save(model_path)
    if run.normalize:
        env.save(str(run.run_dir / VECNORMALIZE_FILE))
    _write_settings(run, model, records)
    env.close()
    return model_path


def _write_settings(run: _Run, model: PPO, records: list[dict[str, Any]]) -> None:
    """``settings.json``: the settings, what they resolved to, and each phase's figures."""
    wall = sum(r["wall_s"] for r in records)
    env_steps = sum(r["env_steps"] for r in records)
    record = dataclasses.asdict(run.settings)
    record.update(
        run_name=run.run_dir.name,
        resolved_total_timesteps=run.total,
        resolved_n_envs=run.n_envs,
        resolved_normalize=run.normalize,
        hyperparams_used={k: repr(v) if k == "policy_kwargs" else v for k, v in run.hp.items()},
        train_wall_s=wall,
        env_steps=env_steps,
        policy_decisions=int(model.num_timesteps),
        env_steps_per_s=env_steps / wall if wall > 0 else None,
        phases=records,
        safety_metrics_last=records[-1]["safety_metrics_last"],
    )
    if run.goal_cb is not None:
        record["goal_tolerance_changes"] = run.goal_cb.changes
    (run.run_dir / SETTINGS_FILE).write_text(json.dumps(record, indent=2, default=str))


def _model_path(path: str | Path) -> Path:
    path = Path(path)
    if path.is_dir():
        path = path / MODEL_FILE
    if not path.is_file():
        raise FileNotFoundError(f"no PPO model at {str(path)!r}")
    return path


def load_policy(path: str | Path, device: str = "cpu") -> PPO:
    """The PPO model saved by :func:`train` (a ``model.zip`` or its run folder)."""
    return PPO.load(_model_path(path), device=device)


SETTINGS_BEFORE_THEY_WERE_SAVED: dict[str, Any] = {
    "action": "thrust",
    "observe_goal_direction": False,
    "observe_current": False,
    "curriculum_steps": 0,
}
"""What a run whose ``settings.json`` predates a field was trained with, for the fields whose
default is not that (the 2026-12-15 recipe turned these on or off). A missing field not named
here takes its default: the behaviour before the field existed."""


def load_settings(path: str | Path) -> TrainSettings:
    """The :class:`TrainSettings` saved next to a model (its ``.zip`` or its run folder)."""
    model = _model_path(path)
    data = json.loads((model.parent / SETTINGS_FILE).read_text())
    known = {f.name for f in dataclasses.fields(TrainSettings)}
    saved = {**SETTINGS_BEFORE_THEY_WERE_SAVED, **data}
    return TrainSettings(**{k: v for k, v in saved.items() if k in known})


class TrainedPolicy:
    """A trained model as a :class:`~agents.evaluate.Policy`.

    It applies the saved VecNormalize observation statistics before ``model.predict`` and
    holds each decision for ``settings.action_repeat`` calls (the training's action repeat,
    done here so that a rollout sees every 0.05 s step). The env it acts in must carry the
    policy-side wrappers of its training (:meth:`wrap_env`: the velocity loop or the residual
    law, the goal direction, the current observation); :meth:`make_eval_env` builds such an
    env.
    """

    def __init__(self, path: str | Path, device: str = "cpu") -> None:
        model_path = _model_path(path)
        self.path = model_path
        self.model = load_policy(model_path, device=device)
        self.settings = load_settings(model_path)
        self.obs_rms = None
        self.clip_obs = 10.0
        self.epsilon = 1e-8
        vn = model_path.parent / VECNORMALIZE_FILE
        if vn.is_file():
            import pickle

            with vn.open("rb") as fh:
                stats: VecNormalize = pickle.load(fh)
            self.obs_rms, self.clip_obs, self.epsilon = stats.obs_rms, stats.clip_obs, stats.epsilon
        self._held: np.ndarray | None = None
        self._age = 0

    def reset(self) -> None:
        """A new episode: the next call decides afresh."""
        self._held, self._age = None, 0

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        if self.obs_rms is None:
            return obs
        z = (obs - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon)
        return np.clip(z, -self.clip_obs, self.clip_obs).astype(np.float32)

    def wrap_env(self, env: gym.Env) -> gym.Env:
        """``env`` (filtered or not) with this policy's observation and action wrappers."""
        return wrap_policy_side(env, self.settings)

    def make_eval_env(
        self,
        scenario: Any = "paper",
        max_episode_steps: int | None = None,
        use_filter: bool | None = None,
    ) -> gym.Env:
        """The env this policy acts in: the filter of its training (or ``use_filter``), the
        scenario's full duration, collisions not terminal."""
        role = EnvRole(
            evaluation=True,
            scenario=scenario,
            max_episode_steps=max_episode_steps,
            use_filter=use_filter,
        )
        return make_env(self.settings, role=role)()

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        if episode_start is not None and np.any(episode_start):
            self.reset()
        repeat = max(int(self.settings.action_repeat), 1)
        if self._held is not None and self._age < repeat:
            self._age += 1
            return self._held.copy(), state
        action, state = self.model.predict(
            self.normalize(np.asarray(observation, np.float32)),
            state=state,
            episode_start=episode_start,
            deterministic=deterministic,
        )
        self._held, self._age = np.asarray(action), 1
        return action, state


def learner_bounds(path: str | Path) -> dict[str, Any]:
    """``gym.make`` keyword arguments that give an evaluation env the filter bounds a saved
    model was trained behind (``{"bounds": ...}`` when ``filter_speed_max`` was set, else
    ``{}``)."""
    settings = load_settings(path)
    if settings.filter_speed_max is None:
        return {}
    return {"bounds": InputBounds(speed_max=float(settings.filter_speed_max))}


DEFAULT_MODEL = Path(__file__).parent / "models" / "ppo_rcbf"
"""The shipped policy (package data): model.zip, vecnormalize.pkl and the settings.json of
the run that made it (README, "PPO behind the filter", gives the command)."""


def load_default_policy(device: str = "cpu") -> TrainedPolicy:
    """The trained policy that ships with the package, ready for :func:`agents.evaluate.rollout`
    in ``policy.make_eval_env()``."""
    return TrainedPolicy(DEFAULT_MODEL, device=device)


# ---------------------------------------------------------------------------------------------
# CLI: auv-safe train
# ---------------------------------------------------------------------------------------------
CLI_FLAGS = {
    "total_timesteps": "timesteps",
    "use_filter": "filter",
    "filter_method": "method",
    "progress_bar": "progress",
}
"""Flags of ``auv-safe train`` whose name differs from the field's (the rest are the field
names with dashes: ``--max-episode-steps``); booleans come as ``--X`` / ``--no-X``."""


def _field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass (the string after each field), first sentence."""
    import ast
    import inspect

    docs: dict[str, str] = {}
    body = ast.parse(inspect.getsource(cls)).body[0].body  # type: ignore[attr-defined]
    for node, after in zip(body, body[1:], strict=False):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(after, ast.Expr)
            and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)
        ):
            docs[node.target.id] = " ".join(after.value.value.split()).replace("%", "%%")
    return docs


def _optional(convert: Callable[[str], Any]) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        return None if text.lower() in ("none", "auto") else convert(text)

    parse.__name__ = getattr(convert, "__name__", "value")
    return parse


def _tri_state(text: str) -> bool | None:
    """``auto``/``none``: None; ``yes``/``true``/``1``: True; ``no``/``false``/``0``: False."""
    low = text.lower()
    if low in ("auto", "none"):
        return None
    if low in ("yes", "true", "1", "on"):
        return True
    if low in ("no", "false", "0", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected auto, yes or no, got {text!r}")


def _mapping(text: str) -> dict[str, Any]:
    """A YAML flow mapping, e.g. ``"{n_steps: 64, gamma: 0.995}"``."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise argparse.ArgumentTypeError(f"not a YAML mapping: {text!r} ({exc})") from None
    if not isinstance(data, dict):
        raise argparse.ArgumentTypeError(f"expected a mapping like {{key: value}}, got {text!r}")
    return data


def _scenario_arg(text: str) -> str | dict[str, Any]:
    """A scenario name or file; a ``{...}`` YAML/JSON mapping is a scenario given inline."""
    return _mapping(text) if text.lstrip().startswith("{") else text


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``auv-safe train``: one flag per :class:`TrainSettings` field, derived from
    the dataclass (type, default and help), so that every setting is reachable."""
    import typing

    defaults = TrainSettings()
    hints = typing.get_type_hints(TrainSettings)
    docs = _field_docs(TrainSettings)
    p = subparsers.add_parser(
        "train",
        help="PPO with the safety filter in the loop",
        description=__doc__.split("\n\n", 1)[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    for f in dataclasses.fields(TrainSettings):
        flag = "--" + CLI_FLAGS.get(f.name, f.name).replace("_", "-")
        hint = hints[f.name]
        default = getattr(defaults, f.name)
        kwargs: dict[str, Any] = dict(dest=f.name, default=default, help=docs.get(f.name, ""))
        args = typing.get_args(hint)
        if hint is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif hint == (bool | None):
            kwargs.update(type=_tri_state, metavar="{auto,yes,no}")
        elif typing.get_origin(hint) is dict:
            kwargs.update(type=_mapping, metavar="'{KEY: VALUE, ...}'")
        elif hint == (str | dict[str, Any]):
            kwargs.update(type=_scenario_arg)
        elif type(None) in args:
            (inner,) = (a for a in args if a is not type(None))
            kwargs.update(type=_optional(inner), metavar=inner.__name__.upper())
        elif hint in (int, float, str):
            kwargs["type"] = hint
        else:  # a new field of a type this parser does not know must not go unreachable
            raise TypeError(f"TrainSettings.{f.name}: no CLI conversion for {hint!r}")
        p.add_argument(flag, **kwargs)
    p.set_defaults(func=_cmd_train)


def settings_from_args(args: argparse.Namespace) -> TrainSettings:
    """The :class:`TrainSettings` that ``auv-safe train``'s parsed flags describe."""
    return TrainSettings(
        **{f.name: getattr(args, f.name) for f in dataclasses.fields(TrainSettings)}
    )


def _cmd_train(args: argparse.Namespace) -> int:
    path = train(settings_from_args(args))
    print(f"saved {path} (settings in {path.parent / SETTINGS_FILE})")
    return 0


__all__ = [
    "GoToGoalResidual",
    "GoalToleranceCallback",
    "SafetyMetricsCallback",
    "TrainSettings",
    "TrainedPolicy",
    "add_parser",
    "DEFAULT_MODEL",
    "EnvRole",
    "learner_bounds",
    "load_default_policy",
    "load_hyperparams",
    "parse_policy_kwargs",
    "wrap_policy_side",
    "load_policy",
    "load_settings",
    "make_env",
    "train",
]
