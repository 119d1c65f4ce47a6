"""What a PPO training run depends on: :class:`TrainSettings`, its run name and its checks.

One dataclass, each field with a one-line docstring (``auv-safe train`` derives a flag from
each, :mod:`agents.ppo.cli`); its defaults are the project's recipe. Saved next to the model
as ``settings.json`` (:mod:`agents.ppo.trainer`) and read back with the model
(:func:`agents.ppo.policy.load_settings`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from auv_gym.env import RewardWeights
from auv_gym.scenario import Scenario, make_scenario

ENV_ID = "AUVObstacle-v0"
DEFAULT_HYPERPARAMS = Path(__file__).parents[1] / "hyperparams" / "ppo.yml"
"""rl-zoo3 style PPO hyperparameters (package data, ``agents/hyperparams/ppo.yml``)."""


ACTIONS = ("thrust", "velocity")
"""What a policy's action can be (:attr:`TrainSettings.action`)."""

ALGORITHMS = ("ppo", "sac")
"""The stable-baselines3 algorithms a run can train (:attr:`TrainSettings.algorithm`)."""

SAC_HYPERPARAMS = Path(__file__).parents[1] / "hyperparams" / "sac.yml"
"""rl-zoo3 style SAC hyperparameters (package data, ``agents/hyperparams/sac.yml``)."""


@dataclass
class TrainSettings:
    """Everything a training run depends on; saved next to the model as ``settings.json``."""

    seed: int = 0
    """Seed of torch, numpy, Python's random, the envs (env i gets seed + i) and PPO."""
    total_timesteps: int | None = None
    """Env steps to train for (all envs together); None: ``n_timesteps`` of the hyperparams."""
    n_envs: int | None = None
    """Parallel envs; None: ``n_envs`` of the hyperparams file."""
    vec_env: str = "dummy"
    """``"dummy"`` (every env in this process) or ``"subproc"`` (the envs spread over
    ``n_workers`` processes, :class:`~agents.ppo.vec_env.WorkerVecEnv`); both give the same
    model."""
    n_workers: int | None = None
    """Worker processes of ``vec_env="subproc"``; None: one per core, at most one per env."""
    use_filter: bool = True
    """Put the :class:`~safety.filter.SafetyFilter` between the policy and the env."""
    filter_method: str = "rcbf"
    """CBF variant of the filter: ``rcbf`` (the paper's), ``vrcbf``, ``dobcbf:GAMMA``, ``cbf`` or
    ``dcbf:GAMMA``."""
    compile: bool = True
    """Compile the filter's solvers to C (the default; cached, about 20 s the first time per
    problem, then ~1.3-1.5x faster per step; a warned fallback where no compiler exists)."""
    solver: str = "rti"
    """The filter's MPC solver: ``rti`` (real-time iteration) or ``ipopt`` (the exact
    reference, about 10x slower)."""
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
    intervention_end: float | None = None
    """In the filtered phase, a correction ``max |a_applied - a_proposed|`` (normalised thrust)
    above this ends the training episode and costs the collision weight of
    ``reward_weights``, as entering a sphere does in the pre-training (SAILR's intervention,
    :class:`~agents.episode_ends.InterventionEnd`); 0: any correction. None: off (the recipe)."""
    safe_reset: bool = False
    """In the filtered phase, a step whose CBF rows could not hold ends the training episode
    with the collision weight of ``reward_weights`` as its cost, before a current stronger
    than the thrust carries the vehicle into the sphere (a safe reset,
    :class:`~agents.episode_ends.SafeReset`). Off in the recipe."""
    filtered_share: float = 0.5
    """Share of the filtered phase's envs that run behind the filter (at least one); the
    others run without it, as in the pre-training (a collision ends the episode and costs
    the collision weight), so that the policy goes on paying for its own collisions while it
    learns beside the filter. 1: every env."""
    reward_weights: dict[str, float] = field(
        default_factory=lambda: {"distance": 0.01, "collision": 20.0}
    )
    """Overrides of :class:`~auv_gym.env.RewardWeights` (progress, effort, collision, success,
    distance: a penalty per step and metre of distance to B, clearance: a penalty near the
    obstacles); the recipe adds the distance penalty 0.01 and a collision cost of 20, which
    with the pre-training's terminal collisions is paid once and ends the episode (``{}``:
    the env's own weights)."""
    cbf_cost: float = 3.0
    """Weight of a cost on the vehicle's own breach of the robust CBF row, in every training
    env (the pre-training's included): ``sum_n max(0, -(grad h_n^T x_dot + kappa(h_n -
    cbf_cost_margin)))`` on the true state after each step (:class:`~agents.cbf_cost.CBFCost`),
    so that the learner keeps the condition the filter enforces itself (the recipe: 3). 0:
    off."""
    cbf_cost_margin: float = 0.07
    """The margin (m^2, on h) of ``cbf_cost``'s row, in place of the filter's e_h."""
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
    velocity_max: float = 0.3
    """With ``action="velocity"``: the largest commanded speed (m/s)."""
    velocity_max_open: float | None = None
    """With ``action="velocity"``: the largest commanded speed (m/s) in open water; the bound
    grows linearly from ``velocity_max`` at contact with the nearest obstacle to this at
    ``velocity_open_clearance`` and beyond (:class:`~agents.wrappers.VelocityTracking`).
    None (the recipe): ``velocity_max`` everywhere."""
    velocity_open_clearance: float = 1.0
    """With ``velocity_max_open``: the clearance (m) from which it applies."""
    action_repeat: int = 5
    """Control steps (0.05 s) each decision is held for; the filter projects at every one."""
    observe_current: bool = False
    """Append the MHE's current estimate (w_f, body frame) to the observation (off in the
    recipe: with the velocity action the loop's integrators take the current over; the
    ablation is in the PPO guide of the docs)."""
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
    pretrain_fraction: float = 0.75
    """Share of ``total_timesteps`` trained without the filter first; the filtered phase goes
    on from that policy and its VecNormalize statistics (0: no pre-training). The recipe's
    1.6M steps: 1.2M without the filter, then 0.4M behind it."""
    pretrain_true_current: bool = True
    """In pre-training, ``observe_current`` reads the true perturbation (eq. 10c) instead of
    running an MHE (~3 ms per step, 10x the env's step); behind the filter the policy always
    sees the filter's MHE estimate."""
    pretrain_ignore_obstacles: bool = False
    """In pre-training, obstacles neither end an episode nor cost reward ("ghosts": the filter
    takes care of them later, and the policy learns only to reach B against the current). Off
    (the recipe): pre-training collisions end the episode and cost ``reward_weights``'
    collision weight, so that the policy learns to keep out of the spheres itself and the
    filter stays a net."""
    pretrain_ghost_fraction: float = 0.0
    """Share of ``total_timesteps``, at the start of the pre-training, on ghost obstacles (no
    termination, no collision cost, no ``cbf_cost``), before the rest of the pre-training on
    solid ones: the policy first learns the direct way to B, then to keep out of the spheres
    along it, rather than settling on the first detour that keeps it alive. Logs under
    ``ghosts/``. 0 (the recipe): none. Needs the filter (a pre-training) and solid
    pre-training obstacles, and less than ``pretrain_fraction``."""
    normalize: bool | None = None
    """VecNormalize observations and rewards; None: ``normalize`` of the hyperparams file."""
    hyperparams: str = str(DEFAULT_HYPERPARAMS)
    """rl-zoo3 style YAML of PPO hyperparameters, read under the key ``AUVObstacle-v0``."""
    hyperparam_overrides: dict[str, Any] = field(default_factory=dict)
    """Entries that replace those of the hyperparams file (e.g. ``{"n_steps": 64}``)."""
    algorithm: str = "ppo"
    """``ppo`` (PPO, the recipe's) or ``sac`` (SAC; its replay buffer goes on from the
    pre-training into the filtered phase). With the default ``hyperparams``, SAC reads
    ``agents/hyperparams/sac.yml`` instead of ppo.yml."""
    cost_limit: float | None = None
    """PPO-Lagrangian (:mod:`agents.ppo.lagrangian`): the episode cost allowed, in control
    steps inside an obstacle (``info["cost"]``); PPO learns from ``(r - lambda c) / (1 +
    lambda)``, lambda set by dual ascent after each rollout (not in a pre-training whose
    obstacles are ghosts). None: no Lagrangian."""
    lagrangian_lr: float = 0.035
    """With ``cost_limit``: Adam's step size in the dual ascent (about the change of lambda
    per rollout; OmniSafe's default)."""
    lagrangian_init: float = 0.001
    """With ``cost_limit``: lambda at the start of training (OmniSafe's default)."""
    out: str = "results/runs"
    """Folder under which the run's folder (named by :meth:`run_name`) is written."""
    checkpoint_freq: int = 50_000
    """Save a checkpoint every this many env steps (all envs together); 0: none."""
    torch_threads: int = 1
    """torch.set_num_threads: one thread is fastest for a small MLP on a 2-core machine."""
    device: str = "cpu"
    """Torch device of the policy."""
    progress_bar: bool = True
    """Show a progress bar per training phase, in PPO's decisions (whole rollouts)."""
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
        """E.g. ``ppo_rcbf-filter_paper_s0_1000000`` (the recipe): algorithm (``ppo``,
        ``sac``), safety layer, ``lag5`` (PPO-Lagrangian with a cost limit of 5; ``-lr``,
        ``-init``: its step and first lambda where they differ from the defaults), the levers
        that differ from the recipe's defaults (``ipopt``: the filter's solver,
        ``ar1``: action repeat 1, ``no-wf``: no current observation, ``rl0``: layout share,
        ``pre0``: pre-training share, ``ip0``: intervention penalty, ``ie0.1``: a correction
        above 0.1 ends the episode, ``cbf1``: a CBF cost of weight 1 (``cbf0``: none),
        ``vmax0.2``: the filter's speed bound, ``ramp...``: disturbance curriculum,
        ``ghosts``: obstacles that cost nothing in pre-training), scenario, seed, budget."""
        d = TrainSettings()
        layer = f"{self.filter_method.replace(':', '')}-filter" if self.use_filter else "no-filter"
        filtered = self.use_filter
        vmax = "planner" if self.filter_speed_max is None else f"{self.filter_speed_max:g}"
        parts = [
            self.algorithm,
            "residual" if self.residual else "",
            "" if self.action == d.action or self.residual else self.action,
            self._command_label(d),
            layer,
            self._lagrangian_label(d),
            self.solver if filtered and self.solver != d.solver else "",
            f"ip{self.intervention_penalty:g}"
            if filtered and self.intervention_penalty != d.intervention_penalty
            else "",
            f"ie{self.intervention_end:g}"
            if filtered and self.intervention_end is not None
            else "",
            "sr" if filtered and self.safe_reset else "",
            self._cbf_cost_label(d),
            f"fs{self.filtered_share:g}"
            if filtered and self.filtered_share != d.filtered_share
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
            ("ghosts" if self.pretrain_ignore_obstacles else "solid")
            if filtered and self.pretrain_ignore_obstacles != d.pretrain_ignore_obstacles
            else "",
            f"ghosts{self.pretrain_ghost_fraction:g}" if self.pretrain_ghost_fraction else "",
            self._goal_label(d),
            self._weights_label(d),
            self.scenario_label(),
            f"s{self.seed}",
            str(total_timesteps),
        ]
        name = "_".join(p for p in parts if p)
        return f"{name}_{self.run_name_suffix}" if self.run_name_suffix else name

    def _command_label(self, d: TrainSettings) -> str:
        """``cmd0.25`` (the command bound), ``cmd0.3-0.45`` (and in open water), ``-c1.5`` (from
        that clearance) where they differ from the recipe's; only with the velocity action."""
        if self.action != "velocity" or self.residual:
            return ""
        fields = ("velocity_max", "velocity_max_open", "velocity_open_clearance")
        if all(getattr(self, f) == getattr(d, f) for f in fields):
            return ""
        label = f"cmd{self.velocity_max:g}"
        if self.velocity_max_open is not None:
            label += f"-{self.velocity_max_open:g}"
            if self.velocity_open_clearance != d.velocity_open_clearance:
                label += f"-c{self.velocity_open_clearance:g}"
        return label

    def _cbf_cost_label(self, d: TrainSettings) -> str:
        """``cbf1`` (``cbf0``: none; ``cbf3-m0.1``: another margin) when the CBF cost differs
        from the recipe's."""
        margin = self.cbf_cost_margin != d.cbf_cost_margin and self.cbf_cost
        if self.cbf_cost == d.cbf_cost and not margin:
            return ""
        return f"cbf{self.cbf_cost:g}" + (f"-m{self.cbf_cost_margin:g}" if margin else "")

    def _lagrangian_label(self, d: TrainSettings) -> str:
        """``lag5`` (``lag5-lr0.05-init1``) for PPO-Lagrangian; empty without it."""
        if self.cost_limit is None:
            return ""
        label = f"lag{self.cost_limit:g}"
        if self.lagrangian_lr != d.lagrangian_lr:
            label += f"-lr{self.lagrangian_lr:g}"
        if self.lagrangian_init != d.lagrangian_init:
            label += f"-init{self.lagrangian_init:g}"
        return label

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
        workers = self.n_workers
        if workers is not None and not (isinstance(workers, int) and workers >= 1):
            raise ValueError(f"n_workers must be a positive integer or None, got {workers!r}")
        if not (isinstance(self.action_repeat, int) and self.action_repeat >= 1):
            raise ValueError(f"action_repeat must be a positive integer, got {self.action_repeat}")
        if self.action not in ACTIONS:
            raise ValueError(f"action must be one of {ACTIONS}, got {self.action!r}")
        if not (math.isfinite(self.velocity_max) and self.velocity_max > 0):
            raise ValueError(
                f"velocity_max must be a positive speed (m/s), got {self.velocity_max}"
            )
        fast = self.velocity_max_open
        if fast is not None and not (math.isfinite(fast) and fast >= self.velocity_max):
            raise ValueError(
                f"velocity_max_open must be a speed (m/s) at least velocity_max "
                f"({self.velocity_max:g}) or None, got {fast!r}"
            )
        clearance = self.velocity_open_clearance
        if not (math.isfinite(clearance) and clearance > 0):
            raise ValueError(
                f"velocity_open_clearance must be a positive clearance (m), got {clearance!r}"
            )
        end = self.intervention_end
        if end is not None and not (math.isfinite(end) and end >= 0.0):
            raise ValueError(f"intervention_end must be a correction >= 0 or None, got {end!r}")
        for name in ("cbf_cost", "cbf_cost_margin"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not 0.0 < self.filtered_share <= 1.0:
            raise ValueError(f"filtered_share must lie in (0, 1], got {self.filtered_share}")
        if not 0.0 <= self.pretrain_fraction < 1.0:
            raise ValueError(f"pretrain_fraction must lie in [0, 1), got {self.pretrain_fraction}")
        self._validate_ghosts()
        self._validate_goal_tolerance()
        self._validate_algorithm()
        if not 0.0 <= self.random_start_fraction <= 1.0:
            raise ValueError(
                f"random_start_fraction must lie in [0, 1], got {self.random_start_fraction}"
            )
        known = {f.name for f in dataclasses.fields(RewardWeights)}
        unknown = sorted(set(self.reward_weights) - known)
        if unknown:
            raise ValueError(f"reward_weights: unknown weights {unknown}; known: {sorted(known)}")
        RewardWeights(**self.reward_weights)  # its own checks name the weight

    def _validate_ghosts(self) -> None:
        """``pretrain_ghost_fraction`` (part of :meth:`validate`)."""
        ghosts = self.pretrain_ghost_fraction
        if isinstance(ghosts, bool) or not isinstance(ghosts, (int, float)):
            raise ValueError(f"pretrain_ghost_fraction must be a number, got {ghosts!r}")
        if ghosts == 0:
            return
        if not 0.0 < ghosts < self.pretrain_fraction:
            raise ValueError(
                f"pretrain_ghost_fraction must lie in [0, pretrain_fraction = "
                f"{self.pretrain_fraction:g}), got {ghosts!r}"
            )
        if not self.use_filter:
            raise ValueError(
                "pretrain_ghost_fraction needs the filter: without it a run has no pre-training"
            )
        if self.pretrain_ignore_obstacles:
            raise ValueError(
                "pretrain_ghost_fraction is for a pre-training on solid obstacles: with "
                "pretrain_ignore_obstacles the whole pre-training is on ghosts already"
            )

    def _validate_algorithm(self) -> None:
        """The algorithm and its Lagrangian's settings (part of :meth:`validate`)."""
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {ALGORITHMS}, got {self.algorithm!r}")
        limit = self.cost_limit
        if limit is not None and (
            isinstance(limit, bool)
            or not isinstance(limit, (int, float))
            or not (math.isfinite(limit) and limit >= 0)
        ):
            raise ValueError(f"cost_limit must be a number of steps >= 0 or None, got {limit!r}")
        if limit is not None and self.algorithm != "ppo":
            raise ValueError(
                f"cost_limit (PPO-Lagrangian) needs algorithm 'ppo', got {self.algorithm!r}"
            )
        if not (math.isfinite(self.lagrangian_lr) and self.lagrangian_lr > 0):
            raise ValueError(f"lagrangian_lr must be positive, got {self.lagrangian_lr}")
        if not (math.isfinite(self.lagrangian_init) and self.lagrangian_init >= 0):
            raise ValueError(f"lagrangian_init must be >= 0, got {self.lagrangian_init}")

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


__all__ = [
    "ACTIONS",
    "ALGORITHMS",
    "DEFAULT_HYPERPARAMS",
    "ENV_ID",
    "SAC_HYPERPARAMS",
    "TrainSettings",
]
