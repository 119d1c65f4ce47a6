"""SAC as a second algorithm: its hyperparameter file, a tiny run through both phases (the
replay buffer carried into the filtered one), and loading whichever algorithm a run names."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from ppo_common import progress_rows, tiny_settings
from stable_baselines3 import PPO, SAC

from agents.cli import build_parser
from agents.ppo.cli import settings_from_args
from agents.ppo.hyperparams import hyperparams_file, load_hyperparams
from agents.ppo.policy import (
    DEFAULT_MODEL,
    SETTINGS_FILE,
    SHIPPED_MODELS,
    TrainedPolicy,
    load_policy,
    saved_algorithm,
)
from agents.ppo.settings import DEFAULT_HYPERPARAMS, SAC_HYPERPARAMS, TrainSettings
from agents.ppo.trainer import train

TINY_SAC = {
    "learning_starts": 16,
    "batch_size": 16,
    "train_freq": 4,
    "gradient_steps": 2,
    "buffer_size": 10_000,
}


@pytest.fixture(scope="module")
def sac_run(tmp_path_factory) -> Path:
    """256 steps of SAC on the tiny scenario: 128 without the filter, 128 behind it."""
    settings = tiny_settings(tmp_path_factory.mktemp("sac"), use_filter=True)
    settings.algorithm = "sac"
    settings.pretrain_fraction = 0.5
    settings.hyperparam_overrides = TINY_SAC
    return train(settings)


def test_sac_reads_its_own_hyperparameter_file():
    assert hyperparams_file(TrainSettings()) == DEFAULT_HYPERPARAMS
    assert hyperparams_file(TrainSettings(algorithm="sac")) == SAC_HYPERPARAMS
    own = TrainSettings(algorithm="sac", hyperparams="my.yml")
    assert hyperparams_file(own) == Path("my.yml")  # a file given is the file used
    hp = load_hyperparams(TrainSettings(algorithm="sac"))
    for key in ("n_envs", "n_timesteps", "policy", "normalize", "buffer_size", "train_freq"):
        assert key in hp
    assert hp["n_timesteps"] == 1_000_000 and hp["policy_kwargs"] == {"net_arch": [64, 64]}
    assert "n_steps" not in hp and "clip_range" not in hp  # none of PPO's


def test_settings_refuse_an_unknown_algorithm():
    with pytest.raises(ValueError, match="algorithm must be one of"):
        TrainSettings(algorithm="td3").validate()


def test_the_run_name_says_sac():
    assert TrainSettings(algorithm="sac").run_name(1000) == "sac_rcbf-filter_paper_s0_1000"


def test_auv_safe_train_takes_the_algorithm_flag():
    args = build_parser().parse_args(["train", "--algorithm", "sac", "--cost-limit", "none"])
    settings = settings_from_args(args)
    assert settings.algorithm == "sac" and settings.cost_limit is None
    args = build_parser().parse_args(["train", "--cost-limit", "5", "--lagrangian-lr", "0.02"])
    settings = settings_from_args(args)
    assert settings.cost_limit == 5.0 and settings.lagrangian_lr == 0.02
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "--algorithm", "td3"])


def test_tiny_sac_training_runs_both_phases_with_one_replay_buffer(sac_run):
    run_dir = sac_run.parent
    assert run_dir.name.startswith("sac_thrust_rcbf-filter_")
    saved = json.loads((run_dir / SETTINGS_FILE).read_text())
    assert saved["algorithm"] == "sac"
    assert saved["resolved_hyperparams"] == str(SAC_HYPERPARAMS)
    pre, filtered = saved["phases"]
    assert (pre["use_filter"], filtered["use_filter"]) == (False, True)
    assert pre["env_steps"] == filtered["env_steps"] == 128
    # the filtered phase's buffer holds the pre-training's transitions too
    assert pre["replay_buffer_transitions"] == 128
    assert filtered["replay_buffer_transitions"] == 256
    for folder in (run_dir / "pretrain", run_dir):
        rows = progress_rows(folder)
        assert rows and float(rows[-1]["safety/env_steps"]) == 128
        assert "train/actor_loss" in rows[-1] and "rollout/ep_rew_mean" in rows[-1]
    assert list((run_dir / "checkpoints").glob("sac_*_steps.zip"))


def test_a_saved_sac_run_loads_as_sac_and_acts(sac_run):
    assert saved_algorithm(sac_run) == "sac"
    assert isinstance(load_policy(sac_run), SAC)
    policy = TrainedPolicy(sac_run.parent)
    assert isinstance(policy.model, SAC) and policy.settings.algorithm == "sac"
    env = policy.make_eval_env(scenario=policy.settings.scenario, use_filter=False)
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs)
    direct, _ = SAC.load(sac_run).predict(policy.normalize(obs), deterministic=True)
    np.testing.assert_array_equal(action, direct)
    env.close()


def test_settings_without_the_algorithm_field_load_as_ppo(tmp_path):
    ghosts = SHIPPED_MODELS["ppo_rcbf_ghosts"]
    saved = json.loads((ghosts / SETTINGS_FILE).read_text())
    assert "algorithm" not in saved  # that shipped run predates the field
    assert saved_algorithm(ghosts) == "ppo"
    assert isinstance(load_policy(ghosts), PPO)
    bare = tmp_path / "model.zip"  # a model without its settings.json
    bare.write_bytes((DEFAULT_MODEL / "model.zip").read_bytes())
    assert saved_algorithm(bare) == "ppo" and isinstance(load_policy(bare), PPO)
