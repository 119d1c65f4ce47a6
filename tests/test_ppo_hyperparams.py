"""The rl-zoo3 style hyperparameter file and its policy_kwargs, read without eval."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from agents.ppo.hyperparams import load_hyperparams, parse_policy_kwargs
from agents.ppo.settings import TrainSettings


def test_hyperparams_file_is_rl_zoo_format():
    hp = load_hyperparams(TrainSettings())
    for key in (
        "n_envs",
        "n_timesteps",
        "policy",
        "n_steps",
        "batch_size",
        "gamma",
        "learning_rate",
        "ent_coef",
        "clip_range",
        "n_epochs",
        "gae_lambda",
    ):
        assert key in hp
    assert isinstance(hp["policy_kwargs"], dict) and "net_arch" in hp["policy_kwargs"]


def test_policy_kwargs_are_parsed_without_eval():
    import torch

    got = parse_policy_kwargs(
        "dict(log_std_init=-1.0, ortho_init=False, activation_fn=nn.Tanh, "
        "net_arch=dict(pi=[64, 64], vf=[64, 64]), extra={'a': (1, 2)})"
    )
    assert got == {
        "log_std_init": -1.0,
        "ortho_init": False,
        "activation_fn": torch.nn.Tanh,
        "net_arch": {"pi": [64, 64], "vf": [64, 64]},
        "extra": {"a": (1, 2)},
    }
    assert parse_policy_kwargs("{'activation_fn': torch.nn.ReLU}") == {
        "activation_fn": torch.nn.ReLU
    }


@pytest.mark.parametrize(
    "text, why",
    [
        ("__import__('os').system('touch /tmp/pwned')", "a call other than dict"),
        ("dict(a=open('/etc/passwd').read())", "a call other than dict"),
        ("dict(f=nn.Module.__subclasses__)", "not a torch.nn activation"),
        ("dict(f=nn.Linear)", "not a torch.nn activation"),
        ("dict(f=os)", "a Name expression"),
        ("dict(**x)", "a ** expansion"),
        ("dict(a=[i for i in range(9)])", "a ListComp expression"),
        ("[1, 2]", "must be a dict"),
        ("dict(a=", "not a Python expression"),
    ],
)
def test_policy_kwargs_reject_anything_else(text, why, tmp_path):
    with pytest.raises(ValueError, match=re.escape(why)):
        parse_policy_kwargs(text)
    assert not Path("/tmp/pwned").exists()
    # and through the hyperparameter file
    hp = tmp_path / "hp.yml"
    hp.write_text(f"AUVObstacle-v0:\n  policy_kwargs: {json.dumps(text)}\n")
    with pytest.raises(ValueError, match="policy_kwargs"):
        load_hyperparams(TrainSettings(hyperparams=str(hp)))
