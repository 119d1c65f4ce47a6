"""A trained policy (PPO or SAC), as evaluation uses it: the model, its settings and its
statistics.

A run folder of :func:`agents.ppo.trainer.train` holds ``model.zip``, ``settings.json`` and
``vecnormalize.pkl``; :class:`TrainedPolicy` loads the three once and acts as any
:class:`~agents.evaluate.Policy`, in an env carrying the policy side of its training
(:func:`~agents.ppo.envs.wrap_policy_side`). :func:`load_default_policy` loads the policy
that ships with the package. Evaluation imports this module, never the trainer.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecNormalize

from agents.evaluate import BasePolicy
from agents.ppo.algorithms import algorithm_class
from agents.ppo.envs import EnvRole, make_env, wrap_policy_side
from agents.ppo.settings import TrainSettings
from auv_gym.params import InputBounds

MODEL_FILE = "model.zip"
SETTINGS_FILE = "settings.json"
VECNORMALIZE_FILE = "vecnormalize.pkl"


def _model_path(path: str | Path) -> Path:
    path = Path(path)
    if path.is_dir():
        path = path / MODEL_FILE
    if not path.is_file():
        raise FileNotFoundError(f"no trained model at {str(path)!r}")
    return path


def saved_algorithm(path: str | Path) -> str:
    """The algorithm (``ppo``, ``sac``) of a saved model: its ``settings.json``'s
    ``algorithm``; ``ppo`` for settings that predate the field, or a model without them."""
    settings = _model_path(path).parent / SETTINGS_FILE
    if not settings.is_file():
        return "ppo"
    return str(json.loads(settings.read_text()).get("algorithm", "ppo"))


def load_policy(path: str | Path, device: str = "cpu") -> BaseAlgorithm:
    """The model saved by :func:`~agents.ppo.trainer.train` (a ``model.zip`` or its run
    folder), of the class its ``settings.json`` names (:func:`saved_algorithm`)."""
    model = _model_path(path)
    return algorithm_class(saved_algorithm(model)).load(model, device=device)


SETTINGS_BEFORE_THEY_WERE_SAVED: dict[str, Any] = {
    "action": "thrust",
    "observe_goal_direction": False,
    "observe_current": False,
    "curriculum_steps": 0,
    "filtered_share": 1.0,
    "cbf_cost": 0.0,
}
"""What a run whose ``settings.json`` predates a field was trained with, for the fields whose
default is not that value. A missing field not named here takes its default: the behaviour
before the field existed."""


def load_settings(path: str | Path) -> TrainSettings:
    """The :class:`TrainSettings` saved next to a model (its ``.zip`` or its run folder)."""
    model = _model_path(path)
    data = json.loads((model.parent / SETTINGS_FILE).read_text())
    known = {f.name for f in dataclasses.fields(TrainSettings)}
    saved = {**SETTINGS_BEFORE_THEY_WERE_SAVED, **data}
    return TrainSettings(**{k: v for k, v in saved.items() if k in known})


class TrainedPolicy(BasePolicy):
    """A trained model as a :class:`~agents.evaluate.Policy`.

    It applies the saved VecNormalize observation statistics before ``model.predict`` and
    holds each decision for ``settings.action_repeat`` calls (the training's action repeat,
    done here so that a rollout sees every 0.05 s step). The env it acts in must carry the
    policy-side wrappers of its training (:meth:`wrap_env`: the velocity loop or the residual
    law, the goal direction, the current observation); :meth:`make_eval_env` builds such an
    env. ``settings`` are read once, at loading: pass them on (:func:`learner_bounds` gives
    the filter bounds of its training) rather than reading ``settings.json`` again.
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
        filter_method: str | None = None,
    ) -> gym.Env:
        """The env this policy acts in: the filter of its training (or ``use_filter``; with
        the CBF variant ``filter_method``, default its training's), the scenario's full
        duration, collisions not terminal."""
        role = EnvRole(
            evaluation=True,
            scenario=scenario,
            max_episode_steps=max_episode_steps,
            use_filter=use_filter,
            filter_method=filter_method,
        )
        return make_env(self.settings, role=role)()

    def _predict(self, observation, state, episode_start, deterministic):
        """The model's action, held for its ``action_repeat`` steps."""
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


def learner_bounds(settings: TrainSettings) -> dict[str, Any]:
    """``gym.make`` keyword arguments that give an evaluation env the filter bounds a model
    trained with ``settings`` learnt behind (``{"bounds": ...}`` when ``filter_speed_max`` was
    set, else ``{}``)."""
    if settings.filter_speed_max is None:
        return {}
    return {"bounds": InputBounds(speed_max=float(settings.filter_speed_max))}


MODELS_DIR = Path(__file__).parents[1] / "models"
SHIPPED_MODELS: dict[str, Path] = {
    "ppo_rcbf": MODELS_DIR / "ppo_rcbf",
    "ppo_rcbf_ghosts": MODELS_DIR / "ppo_rcbf_ghosts",
}
"""The policies that ship with the package (package data), by name: ``ppo_rcbf``, the
default, trained by the recipe (pre-training on solid obstacles, then behind the rcbf
filter); ``ppo_rcbf_ghosts``, the earlier recipe's, pre-trained on ghost obstacles, which
reaches B behind the filter but drives through the spheres without it (the filter steering,
not guarding). Each folder holds model.zip, vecnormalize.pkl and the settings.json of the
run that made it (the training guide gives the commands)."""
DEFAULT_MODEL_NAME = "ppo_rcbf"
DEFAULT_MODEL = SHIPPED_MODELS[DEFAULT_MODEL_NAME]
"""The shipped policy that :func:`load_default_policy` and ``auv-safe compare`` use."""


def shipped_model(name: str) -> Path:
    """The folder of the shipped policy ``name`` (a key of :data:`SHIPPED_MODELS`)."""
    if name not in SHIPPED_MODELS:
        raise ValueError(f"no shipped policy {name!r}; shipped: {', '.join(SHIPPED_MODELS)}")
    return SHIPPED_MODELS[name]


def load_default_policy(device: str = "cpu", name: str = DEFAULT_MODEL_NAME) -> TrainedPolicy:
    """A trained policy that ships with the package (by default the recipe's, ``name``: a
    key of :data:`SHIPPED_MODELS`), ready for :func:`agents.evaluate.rollout` in
    ``policy.make_eval_env()``."""
    return TrainedPolicy(shipped_model(name), device=device)


__all__ = [
    "DEFAULT_MODEL",
    "DEFAULT_MODEL_NAME",
    "SHIPPED_MODELS",
    "MODEL_FILE",
    "SETTINGS_BEFORE_THEY_WERE_SAVED",
    "SETTINGS_FILE",
    "VECNORMALIZE_FILE",
    "TrainedPolicy",
    "learner_bounds",
    "load_default_policy",
    "load_policy",
    "load_settings",
    "saved_algorithm",
]
