"""PPO (stable-baselines3) on ``AUVObstacle-v0`` with the safety filter in the loop.

A training script in CleanRL's manner: one :class:`TrainSettings` dataclass, env thunks,
explicit seeding, a run name that says what ran, TensorBoard (and CSV) logs. Run it as::

    auv-safe train --timesteps 100000 --seed 0            # PPO behind the RCBF filter
    auv-safe train --no-filter --timesteps 100000         # plain PPO (collisions terminate)

The hyperparameters come from ``agents/hyperparams/ppo.yml`` (rl-zoo3's format).

The choices made for learning (benchmarks/bench_ppo.py measures what they give: behind the
filter, PPO from scratch did not reach B within 300k steps; the residual option did in 25k):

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
import dataclasses
import json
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
from agents.scripted import GoToGoalPolicy
from auv_gym.env import RewardWeights

ENV_ID = "AUVObstacle-v0"
DEFAULT_HYPERPARAMS = Path(__file__).parent / "hyperparams" / "ppo.yml"
MODEL_FILE = "model.zip"
SETTINGS_FILE = "settings.json"
VECNORMALIZE_FILE = "vecnormalize.pkl"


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
    compile: bool = False
    """Compile the filter's solvers to C (cached; about 25 s the first time, then ~1.5x
    faster per step)."""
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
    intervention_penalty: float = 0.0
    """Reward penalty per unit ||a_applied - a_proposed||^2 (SafetyFilter option)."""
    reward_weights: dict[str, float] = field(default_factory=dict)
    """Overrides of :class:`~auv_gym.env.RewardWeights` (progress, effort, collision, success)."""
    residual: bool = False
    """Add the policy's action to the GoToGoalPolicy's (residual RL) instead of acting alone."""
    residual_scale: float = 0.5
    """Scale of the policy's action in residual mode (normalised action units)."""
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

    def resolved_terminate_on_collision(self) -> bool:
        if self.terminate_on_collision is None:
            return not self.use_filter
        return bool(self.terminate_on_collision)

    def scenario_label(self) -> str:
        if isinstance(self.scenario, dict):
            return str(self.scenario.get("name", "custom"))
        return Path(str(self.scenario)).stem

    def run_name(self, total_timesteps: int) -> str:
        """E.g. ``ppo_rcbf-filter_paper_s0_100000``: algorithm, safety layer, scenario, seed,
        budget."""
        layer = f"{self.filter_method.replace(':', '')}-filter" if self.use_filter else "no-filter"
        parts = [
            "ppo",
            "residual" if self.residual else "",
            layer,
            f"ip{self.intervention_penalty:g}"
            if self.use_filter and self.intervention_penalty
            else "",
            self.scenario_label(),
            f"s{self.seed}",
            str(total_timesteps),
        ]
        name = "_".join(p for p in parts if p)
        return f"{name}_{self.run_name_suffix}" if self.run_name_suffix else name


def load_hyperparams(settings: TrainSettings) -> dict[str, Any]:
    """The PPO hyperparameters for ``AUVObstacle-v0``, overrides applied, policy_kwargs parsed."""
    path = Path(settings.hyperparams)
    if not path.is_file():
        raise FileNotFoundError(f"hyperparameter file {str(path)!r} does not exist")
    data = yaml.safe_load(path.read_text()) or {}
    if ENV_ID not in data:
        raise ValueError(f"{path} has no entry {ENV_ID!r} (keys: {sorted(data)})")
    hp = dict(data[ENV_ID])
    hp.update(settings.hyperparam_overrides)
    kwargs = hp.get("policy_kwargs")
    if isinstance(kwargs, str):
        # rl-zoo3 writes policy_kwargs as a Python expression
        hp["policy_kwargs"] = eval(kwargs, {"__builtins__": {}}, {"dict": dict, "nn": torch.nn})
    return hp


def make_env(
    settings: TrainSettings,
    rank: int = 0,
    evaluation: bool = False,
    scenario: Any = None,
    max_episode_steps: int | None = None,
) -> Callable[[], gym.Env]:
    """A thunk building one (filtered) env; called inside the worker that steps it.

    ``evaluation=True`` builds the evaluation form: the scenario's full duration (or
    ``max_episode_steps``), collisions not terminal, no Monitor.
    """

    def thunk() -> gym.Env:
        terminate = False if evaluation else settings.resolved_terminate_on_collision()
        kwargs: dict[str, Any] = dict(
            scenario=settings.scenario if scenario is None else scenario,
            disturbance=settings.disturbance,
            disturbance_scale=settings.disturbance_scale,
            terminate_on_collision=terminate,
            reward_weights=RewardWeights(**settings.reward_weights),
        )
        steps = max_episode_steps if evaluation else settings.max_episode_steps
        if steps is not None:
            kwargs["max_episode_steps"] = steps
        env = gym.make(ENV_ID, **kwargs)
        if settings.use_filter:
            from safety import SafetyFilter
            from safety.mpc import MPCConfig

            env = SafetyFilter(
                env,
                method=settings.filter_method,
                mpc_config=MPCConfig(compile=settings.compile),
                intervention_penalty=0.0 if evaluation else settings.intervention_penalty,
            )
        if settings.residual:
            env = GoToGoalResidual(env, scale=settings.residual_scale)
        if not evaluation:
            env = Monitor(env)
        env.action_space.seed(settings.seed + rank)
        return env

    return thunk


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

    * ``safety/cost_rate``: mean ``info["cost"]`` per step (steps inside an obstacle);
    * ``safety/intervention_rate``: share of steps where the filter changed the action;
    * ``safety/solver_failure_rate``: share of steps where the filter's solver failed;
    * ``safety/episode_success_rate``: share of finished episodes that reached B;
    * ``safety/episode_collision_rate``: share of finished episodes with a collision;
    * ``safety/episodes``: episodes finished in the rollout.
    """

    def __init__(self, verbose: int = 0) -> None:
        super().__init__(verbose)
        self._reset_counts()
        self.history: list[dict[str, float]] = []
        """Everything recorded, one dict per rollout (for tests and the benchmark)."""

    def _reset_counts(self) -> None:
        self._steps = 0
        self._cost = 0.0
        self._filter_steps = 0
        self._interventions = 0
        self._failures = 0
        self._episodes = 0
        self._successes = 0
        self._collided_episodes = 0

    def _on_step(self) -> bool:
        infos = self.locals.get("infos", [])
        dones = self.locals.get("dones", np.zeros(len(infos), dtype=bool))
        for info, done in zip(infos, dones, strict=False):
            self._steps += 1
            self._cost += float(info.get("cost", 0.0))
            report = info.get("filter")
            if report is not None:
                self._filter_steps += 1
                self._interventions += bool(report["intervened"])
                self._failures += not bool(report["success"])
            if done:
                self._episodes += 1
                self._successes += bool(info.get("is_success", False))
                self._collided_episodes += bool(info.get("collisions"))
        return True

    def _on_rollout_end(self) -> None:
        if self._steps == 0:
            return
        metrics = {
            "safety/cost_rate": self._cost / self._steps,
            "safety/intervention_rate": self._interventions / max(self._filter_steps, 1),
            "safety/solver_failure_rate": self._failures / max(self._filter_steps, 1),
            "safety/episodes": float(self._episodes),
        }
        if self._episodes:
            metrics["safety/episode_success_rate"] = self._successes / self._episodes
            metrics["safety/episode_collision_rate"] = self._collided_episodes / self._episodes
        for key, value in metrics.items():
            self.logger.record(key, value)
        self.history.append(metrics)
        self._reset_counts()


def _make_vec_env(settings: TrainSettings, n_envs: int) -> VecEnv:
    thunks = [make_env(settings, rank=i) for i in range(n_envs)]
    if settings.vec_env == "subproc":
        return SubprocVecEnv(thunks, start_method="forkserver")
    if settings.vec_env == "dummy":
        return DummyVecEnv(thunks)
    raise ValueError(f"vec_env must be 'dummy' or 'subproc', got {settings.vec_env!r}")


def train(settings: TrainSettings) -> Path:
    """Train PPO as ``settings`` say; return the path of the saved ``model.zip``.

    The run folder ``<out>/<run name>/`` holds ``model.zip``, ``settings.json``,
    ``vecnormalize.pkl`` (when normalising), ``checkpoints/``, and the TensorBoard and CSV logs.
    """
    hp = load_hyperparams(settings)
    n_envs = int(settings.n_envs if settings.n_envs is not None else hp.pop("n_envs", 1))
    hp.pop("n_envs", None)
    total = int(
        settings.total_timesteps if settings.total_timesteps is not None else hp.pop("n_timesteps")
    )
    hp.pop("n_timesteps", None)
    policy = hp.pop("policy", "MlpPolicy")
    normalize = settings.normalize if settings.normalize is not None else hp.pop("normalize", False)
    hp.pop("normalize", None)
    if isinstance(normalize, str):  # rl-zoo3 also allows a kwargs string here
        normalize = True

    torch.set_num_threads(settings.torch_threads)
    set_random_seed(settings.seed)
    run_dir = Path(settings.out) / settings.run_name(total)
    run_dir.mkdir(parents=True, exist_ok=True)

    env = _make_vec_env(settings, n_envs)
    env.seed(settings.seed)
    if normalize:
        env = VecNormalize(env, norm_obs=True, norm_reward=True, gamma=hp.get("gamma", 0.99))
    model = PPO(
        policy, env, seed=settings.seed, device=settings.device, verbose=settings.verbose, **hp
    )
    formats = ["csv", "tensorboard"] + (["stdout"] if settings.verbose else [])
    model.set_logger(configure(str(run_dir), formats))

    safety_cb = SafetyMetricsCallback()
    callbacks: list[BaseCallback] = [safety_cb]
    if settings.checkpoint_freq > 0:
        callbacks.append(
            CheckpointCallback(
                save_freq=max(settings.checkpoint_freq // n_envs, 1),
                save_path=str(run_dir / "checkpoints"),
                name_prefix="ppo",
                save_vecnormalize=bool(normalize),
            )
        )
    start = time.perf_counter()
    model.learn(
        total_timesteps=total, callback=CallbackList(callbacks), progress_bar=settings.progress_bar
    )
    wall = time.perf_counter() - start

    model_path = run_dir / MODEL_FILE
    model.save(model_path)
    if normalize:
        env.save(str(run_dir / VECNORMALIZE_FILE))
    record = dataclasses.asdict(settings)
    record.update(
        run_name=run_dir.name,
        resolved_total_timesteps=total,
        resolved_n_envs=n_envs,
        resolved_normalize=bool(normalize),
        hyperparams_used={k: repr(v) if k == "policy_kwargs" else v for k, v in hp.items()},
        train_wall_s=wall,
        env_steps=int(model.num_timesteps),
        env_steps_per_s=model.num_timesteps / wall if wall > 0 else None,
        safety_metrics_last=safety_cb.history[-1] if safety_cb.history else {},
    )
    (run_dir / SETTINGS_FILE).write_text(json.dumps(record, indent=2, default=str))
    env.close()
    return model_path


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


def load_settings(path: str | Path) -> TrainSettings:
    """The :class:`TrainSettings` saved next to a model (its ``.zip`` or its run folder)."""
    model = _model_path(path)
    data = json.loads((model.parent / SETTINGS_FILE).read_text())
    known = {f.name for f in dataclasses.fields(TrainSettings)}
    return TrainSettings(**{k: v for k, v in data.items() if k in known})


class TrainedPolicy:
    """A trained model as a :class:`~agents.evaluate.Policy`: applies the saved
    VecNormalize observation statistics before ``model.predict``."""

    def __init__(self, path: str | Path, device: str = "cpu") -> None:
        model_path = _model_path(path)
        self.model = load_policy(model_path, device=device)
        self.settings = load_settings(model_path)
        self.obs_rms = None
        self.clip_obs = 10.0
        vn = model_path.parent / VECNORMALIZE_FILE
        if vn.is_file():
            import pickle

            with vn.open("rb") as fh:
                stats: VecNormalize = pickle.load(fh)
            self.obs_rms, self.clip_obs, self.epsilon = stats.obs_rms, stats.clip_obs, stats.epsilon

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        if self.obs_rms is None:
            return obs
        z = (obs - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon)
        return np.clip(z, -self.clip_obs, self.clip_obs).astype(np.float32)

    def make_eval_env(
        self, scenario: Any = "paper", max_episode_steps: int | None = None
    ) -> gym.Env:
        """The env this policy acts in (filter and residual wrapper as in training)."""
        return make_env(
            self.settings, evaluation=True, scenario=scenario, max_episode_steps=max_episode_steps
        )()

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        return self.model.predict(
            self.normalize(np.asarray(observation, np.float32)),
            state=state,
            episode_start=episode_start,
            deterministic=deterministic,
        )


# ---------------------------------------------------------------------------------------------
# CLI: auv-safe train
# ---------------------------------------------------------------------------------------------
def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``auv-safe train``."""
    d = TrainSettings()
    p = subparsers.add_parser("train", help="PPO with the safety filter in the loop")
    p.add_argument(
        "--timesteps",
        type=int,
        default=None,
        help="env steps (default: n_timesteps of the hyperparams file)",
    )
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--n-envs", type=int, default=None, help="default: the hyperparams file's")
    p.add_argument("--vec-env", choices=["dummy", "subproc"], default=d.vec_env)
    p.add_argument("--no-filter", action="store_true", help="train without the safety filter")
    p.add_argument("--method", default=d.filter_method, help="rcbf, cbf or dcbf:GAMMA")
    p.add_argument("--compile", action="store_true", help="compile the filter's solvers")
    p.add_argument(
        "--intervention-penalty",
        type=float,
        default=0.0,
        help="reward penalty on ||a_applied - a_proposed||^2 while training",
    )
    p.add_argument("--scenario", default=d.scenario, help="paper, diagonal, random or a file")
    p.add_argument("--disturbance", default=d.disturbance, help="paper, none or constant")
    p.add_argument("--disturbance-scale", type=float, default=d.disturbance_scale)
    p.add_argument("--max-episode-steps", type=int, default=d.max_episode_steps)
    p.add_argument("--terminate-on-collision", choices=["auto", "yes", "no"], default="auto")
    p.add_argument(
        "--residual",
        action="store_true",
        help="learn a residual on top of the go-to-goal controller",
    )
    p.add_argument("--hyperparams", default=d.hyperparams)
    p.add_argument("--out", default=d.out, help="folder for run folders (default runs)")
    p.add_argument("--checkpoint-freq", type=int, default=d.checkpoint_freq)
    p.add_argument("--torch-threads", type=int, default=d.torch_threads)
    p.add_argument("--device", default=d.device)
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--verbose", type=int, default=d.verbose)
    p.set_defaults(func=_cmd_train)


def settings_from_args(args: argparse.Namespace) -> TrainSettings:
    toc = {"auto": None, "yes": True, "no": False}[args.terminate_on_collision]
    return TrainSettings(
        seed=args.seed,
        total_timesteps=args.timesteps,
        n_envs=args.n_envs,
        vec_env=args.vec_env,
        use_filter=not args.no_filter,
        filter_method=args.method,
        compile=args.compile,
        intervention_penalty=args.intervention_penalty,
        scenario=args.scenario,
        disturbance=args.disturbance,
        disturbance_scale=args.disturbance_scale,
        max_episode_steps=args.max_episode_steps,
        terminate_on_collision=toc,
        residual=args.residual,
        hyperparams=args.hyperparams,
        out=args.out,
        checkpoint_freq=args.checkpoint_freq,
        torch_threads=args.torch_threads,
        device=args.device,
        progress_bar=not args.no_progress,
        verbose=args.verbose,
    )


def _cmd_train(args: argparse.Namespace) -> int:
    path = train(settings_from_args(args))
    print(f"saved {path} (settings in {path.parent / SETTINGS_FILE})")
    return 0


__all__ = [
    "GoToGoalResidual",
    "SafetyMetricsCallback",
    "TrainSettings",
    "TrainedPolicy",
    "add_parser",
    "load_hyperparams",
    "load_policy",
    "load_settings",
    "make_env",
    "train",
]
