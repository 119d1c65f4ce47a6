"""PPO or SAC (stable-baselines3) training behind the safety filter: :func:`train`.

A training script in CleanRL's manner: one :class:`~agents.ppo.settings.TrainSettings`,
env thunks (:mod:`agents.ppo.envs`), explicit seeding, a run name that says what ran,
TensorBoard and CSV logs. A run has one to three phases (pre-training without the filter,
its first part on ghost obstacles where the settings ask, then behind it), each on a fresh
vector env, the policy, the VecNormalize statistics (and SAC's
replay buffer) carried over; the run folder gets the model, the statistics and
``settings.json`` (the settings, what they resolved to, and each phase's figures). With
``cost_limit`` PPO learns as PPO-Lagrangian (:mod:`agents.ppo.lagrangian`).
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from agents.ppo.algorithms import algorithm_class, rollout_steps
from agents.ppo.callbacks import GoalToleranceCallback, SafetyMetricsCallback
from agents.ppo.envs import EnvRole, cost_penalised, make_vec_env
from agents.ppo.hyperparams import hyperparams_file, load_hyperparams
from agents.ppo.lagrangian import LagrangeMultiplier, LagrangianCallback
from agents.ppo.policy import MODEL_FILE, SETTINGS_FILE, VECNORMALIZE_FILE, load_settings
from agents.ppo.progress import PhaseProgressBar, phase_decisions
from agents.ppo.settings import TrainSettings


@dataclass(frozen=True)
class Phase:
    """One training phase: its env steps (all envs), whether it runs behind the filter, its
    log folder, and whether its obstacles are ghosts (``pretrain_ghost_fraction``)."""

    env_steps: int
    use_filter: bool
    log_dir: Path
    ghosts: bool = False


OFF_POLICY_LOG_DECISIONS = 1024
"""Decisions (all envs) per row of an off-policy run's ``progress.csv``: PPO's rollout of
256 x 4, so that the curves of both algorithms have rows of the same length."""


@dataclass
class _Run:
    """What every phase of one training run shares: the settings as resolved against the
    hyperparameters file."""

    settings: TrainSettings
    hp: dict[str, Any]
    """The algorithm's keyword arguments (the file's entries less the ones read here)."""
    policy: str
    n_envs: int
    normalize: bool
    total: int
    """The budget in env steps, all phases together."""
    run_dir: Path
    goal_cb: GoalToleranceCallback | None
    """The success-driven curriculum, which goes on across phases."""
    lagrangian_cb: LagrangianCallback | None = None
    """PPO-Lagrangian's multiplier and its updates (``cost_limit``), across phases."""

    @classmethod
    def resolve(cls, settings: TrainSettings) -> _Run:
        hp = load_hyperparams(settings)

        def take(key: str, default: Any, setting: Any = None) -> Any:
            """An entry this script reads, not the algorithm (the setting wins where given)."""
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
        lagrangian_cb = None
        if settings.cost_limit is not None:
            multiplier = LagrangeMultiplier(
                settings.cost_limit, settings.lagrangian_lr, settings.lagrangian_init
            )
            lagrangian_cb = LagrangianCallback(multiplier)
        return cls(
            settings=settings,
            hp=hp,
            policy=policy,
            n_envs=int(n_envs),
            normalize=bool(normalize),  # rl-zoo3 also allows a kwargs string: normalise
            total=int(total),
            run_dir=Path(settings.out) / settings.run_name(int(total)),
            goal_cb=goal_cb,
            lagrangian_cb=lagrangian_cb,
        )

    def phases(self) -> list[Phase]:
        """The phases in order: on ghost obstacles (``pretrain_ghost_fraction``, logs under
        ``ghosts/``), pre-training without the filter (``pretrain_fraction`` in all, logs
        under ``pretrain/``) and the rest as the settings say."""
        s = self.settings
        pretrain = int(round(s.pretrain_fraction * self.total)) if s.use_filter else 0
        if not pretrain:
            return [Phase(self.total, s.use_filter, self.run_dir)]
        ghosts = int(round(s.pretrain_ghost_fraction * self.total))
        phases = [Phase(ghosts, False, self.run_dir / "ghosts", ghosts=True)] if ghosts else []
        return phases + [
            Phase(pretrain - ghosts, False, self.run_dir / "pretrain"),
            Phase(self.total - pretrain, True, self.run_dir),
        ]

    def penalised(self, phase: Phase) -> bool:
        """Whether PPO-Lagrangian's multiplier acts in ``phase`` (not on ghost obstacles)."""
        return cost_penalised(self.settings, phase.use_filter, phase.ghosts)

    def callbacks(self, phase: Phase) -> tuple[SafetyMetricsCallback, CallbackList]:
        """The safety metrics (a fresh count per phase; an off-policy run writes a row per
        :data:`OFF_POLICY_LOG_DECISIONS`), the curriculum, the Lagrangian where the phase's
        reward is penalised, the checkpoints."""
        s = self.settings
        off_policy = s.algorithm != "ppo"
        safety_cb = SafetyMetricsCallback(
            min_decisions=OFF_POLICY_LOG_DECISIONS if off_policy else 0, dump_logs=off_policy
        )
        callbacks: list[BaseCallback] = [safety_cb]
        if self.goal_cb is not None:
            callbacks.append(self.goal_cb)
        if self.lagrangian_cb is not None and self.penalised(phase):
            callbacks.append(self.lagrangian_cb)
        if s.checkpoint_freq > 0:
            decisions = s.checkpoint_freq // s.action_repeat
            callbacks.append(
                CheckpointCallback(
                    save_freq=max(decisions // self.n_envs, 1),
                    save_path=str(phase.log_dir / "checkpoints"),
                    name_prefix=s.algorithm,
                    save_vecnormalize=self.normalize,
                )
            )
        return safety_cb, CallbackList(callbacks)

    def vec_env(self, phase: Phase, start_step: int, previous: VecEnv | None) -> VecEnv:
        """A phase's vector env, normalised with the previous phase's statistics carried."""
        s = self.settings
        radius = self.goal_cb.tolerance if self.goal_cb is not None else None
        role = EnvRole(
            use_filter=phase.use_filter,
            ghosts=phase.ghosts,
            n_envs=self.n_envs,
            start_step=start_step,
            total_timesteps=self.total,
            goal_tolerance=radius,
        )
        env: VecEnv = make_vec_env(s, role)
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
    model: BaseAlgorithm | None,
    phase: Phase,
    start_step: int,
    previous: VecEnv | None,
) -> tuple[BaseAlgorithm, VecEnv, dict[str, Any]]:
    """One training phase on a fresh vector env; a given model goes on learning (SAC with its
    replay buffer). Returns the model, the phase's env and its record for ``settings.json``."""
    s = run.settings
    env_steps, use_filter = phase.env_steps, phase.use_filter
    env = run.vec_env(phase, start_step, previous)
    if model is None:
        model = algorithm_class(s.algorithm)(
            run.policy, env, seed=s.seed, device=s.device, verbose=s.verbose, **run.hp
        )
    else:
        model.set_env(env)
    formats = ["csv", "tensorboard"] + (["stdout"] if s.verbose else [])
    model.set_logger(configure(str(phase.log_dir), formats))
    safety_cb, callbacks = run.callbacks(phase)
    decisions = max(env_steps // s.action_repeat, 1)
    if s.progress_bar:  # counts the whole rollouts it runs (SB3's bar counts past its total)
        total = phase_decisions(decisions, rollout_steps(model), env.num_envs)
        bar = PhaseProgressBar(total, _phase_name(phase, s))
        callbacks = CallbackList([callbacks, bar])
    lagrangian = run.lagrangian_cb if run.penalised(phase) else None
    updates_before = len(lagrangian.multiplier.history) if lagrangian is not None else 0
    # an off-policy run's rows are written by its SafetyMetricsCallback (dump_logs)
    log_interval = None if isinstance(model, OffPolicyAlgorithm) else 1
    start = time.perf_counter()
    model.learn(
        total_timesteps=decisions,
        callback=callbacks,
        reset_num_timesteps=False,
        log_interval=log_interval,  # type: ignore[arg-type]  (None: no rows from learn)
    )
    record = {
        "use_filter": use_filter,
        "ghosts": phase.ghosts,
        "env_steps": safety_cb.env_steps,
        "wall_s": time.perf_counter() - start,
        "collision_episodes": safety_cb.collision_episodes_total,
        "filtered_collision_episodes": safety_cb.filtered_collision_episodes_total,
        "steps_inside_obstacles": safety_cb.cost_total,
        "cbf_slack_steps": safety_cb.cbf_slack_steps_total,
        "warning_steps": safety_cb.warning_steps_total,
        "safe_resets": safety_cb.safe_resets_total,
        "filter_time_s": safety_cb.filter_time_s,
        "safety_metrics_last": safety_cb.history[-1] if safety_cb.history else {},
        "goal_tolerance_at_end": run.goal_cb.tolerance if run.goal_cb is not None else None,
    }
    if isinstance(model, OffPolicyAlgorithm) and model.replay_buffer is not None:
        # transitions held at the phase's end, the earlier phases' included
        record["replay_buffer_transitions"] = model.replay_buffer.size() * model.n_envs
    if lagrangian is not None:
        record["lagrange_multiplier_final"] = lagrangian.multiplier.value
        record["lagrange_multiplier_history"] = [
            {"decisions": n, "mean_episode_cost": cost, "lagrange_multiplier": value}
            for n, cost, value in lagrangian.multiplier.history[updates_before:]
        ]
    return model, env, record


def filtered_collision_episodes(phase: dict[str, Any]) -> int:
    """Collided episodes of a phase record of ``settings.json`` that ran behind the filter:
    its ``filtered_collision_episodes``, or, in a record written before that count, every
    collided episode of a filtered phase (each of its envs ran behind the filter then)."""
    if "filtered_collision_episodes" in phase:
        return int(phase["filtered_collision_episodes"])
    return int(phase["collision_episodes"]) if phase["use_filter"] else 0


def _phase_name(phase: Phase, settings: TrainSettings) -> str:
    """A phase's progress bar label."""
    if phase.ghosts:
        return "pre-training on ghosts"
    if not phase.use_filter:
        return "pre-training" if settings.use_filter else "training"
    return "behind the filter"


def train(settings: TrainSettings) -> Path:
    """Train PPO (or SAC, ``settings.algorithm``) as ``settings`` say; return the path of the
    saved ``model.zip``.

    The budget ``total_timesteps`` counts control steps of 0.05 s (with ``action_repeat``
    k, the learner sees a k-th as many decisions). With ``pretrain_fraction`` the run has two
    phases: that share of the steps without the filter, then the rest with it, from the same policy
    and VecNormalize statistics (logs of the first phase under ``pretrain/``). With
    ``pretrain_ghost_fraction`` the pre-training's first part is a phase of its own, on ghost
    obstacles (logs under ``ghosts/``).

    The run folder ``<out>/<run name>/`` holds ``model.zip``, ``settings.json``,
    ``vecnormalize.pkl`` (when normalising), ``checkpoints/``, and the TensorBoard and CSV logs
    (``progress.csv``, one row per rollout, with the safety metrics of
    :class:`SafetyMetricsCallback`).
    """
    run = _Run.resolve(settings)
    _check_run_folder(run)
    torch.set_num_threads(settings.torch_threads)
    set_random_seed(settings.seed)
    run.run_dir.mkdir(parents=True, exist_ok=True)
    model: BaseAlgorithm | None = None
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


HOW_IT_RUNS = frozenset(
    {"out", "vec_env", "n_workers", "torch_threads", "checkpoint_freq", "progress_bar", "verbose"}
)
"""Settings that change how a run is carried out, not the model it gives (the vec-env kinds
give the same model, a test compares the weights)."""


def check_run_folder(settings: TrainSettings) -> None:
    """Refuse to train ``settings`` into their run folder when it holds a run trained with
    other settings.

    The run name encodes only the recipe's levers, so two runs that differ elsewhere (a
    hyperparameter, the disturbance scale, the episode length) share a folder; the second
    would overwrite the first's model and records. A folder with the same settings (a rerun,
    which gives the same model) or without a ``settings.json`` is trained into. The
    hyperparameters are compared by value (``hyperparams``, as resolved from the file and
    the overrides, against the record's ``hyperparams_used``), not by the file's path.
    """
    _check_run_folder(_Run.resolve(settings))


def _check_run_folder(run: _Run) -> None:
    """:func:`check_run_folder` of a resolved run."""
    run_dir = run.run_dir
    record_file = run_dir / SETTINGS_FILE
    if not record_file.is_file():
        return

    def plain(s: TrainSettings) -> dict[str, Any]:  # tuples as lists, as settings.json has them
        return json.loads(json.dumps(dataclasses.asdict(s), default=str))

    saved, new = plain(load_settings(run_dir)), plain(run.settings)
    skip = HOW_IT_RUNS
    diffs = []
    used = json.loads(record_file.read_text()).get("hyperparams_used")
    if used is not None:
        skip = skip | {"hyperparams", "hyperparam_overrides"}
        now = json.loads(json.dumps(_hyperparams_record(run.hp), default=str))
        diffs += [
            f"hyperparameter {k}: {used.get(k)!r} there, {now.get(k)!r} now"
            for k in sorted(set(used) | set(now))
            if used.get(k) != now.get(k)
        ]
    diffs += [
        f"{k}: {saved[k]!r} there, {new[k]!r} now"
        for k in new
        if k not in skip and saved[k] != new[k]
    ]
    if diffs:
        raise FileExistsError(
            f"{run_dir} holds a run trained with other settings ({'; '.join(diffs)}); train "
            f"into another --out or with --run-name-suffix, or remove the folder"
        )


def _hyperparams_record(hp: dict[str, Any]) -> dict[str, Any]:
    """The resolved hyperparameters as ``settings.json`` keeps them (``policy_kwargs`` as its
    repr: it holds classes)."""
    return {k: repr(v) if k == "policy_kwargs" else v for k, v in hp.items()}


def _write_settings(run: _Run, model: BaseAlgorithm, records: list[dict[str, Any]]) -> None:
    """``settings.json``: the settings, what they resolved to, and each phase's figures."""
    wall = sum(r["wall_s"] for r in records)
    env_steps = sum(r["env_steps"] for r in records)
    record = dataclasses.asdict(run.settings)
    record.update(
        run_name=run.run_dir.name,
        resolved_total_timesteps=run.total,
        resolved_n_envs=run.n_envs,
        resolved_normalize=run.normalize,
        resolved_hyperparams=str(hyperparams_file(run.settings)),
        hyperparams_used=_hyperparams_record(run.hp),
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


__all__ = ["Phase", "check_run_folder", "filtered_collision_episodes", "train"]
