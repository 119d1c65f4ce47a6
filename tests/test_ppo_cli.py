"""auv-safe train: one flag per setting, and the installed console script."""

from __future__ import annotations

import dataclasses
import json

import pytest
from ppo_common import TINY

from agents.cli import build_parser
from agents.ppo.cli import settings_from_args
from agents.ppo.settings import TrainSettings


def test_cli_train_options_map_to_settings():
    args = build_parser().parse_args(
        [
            "train",
            "--timesteps",
            "1000",
            "--seed",
            "4",
            "--n-envs",
            "3",
            "--no-filter",
            "--method",
            "cbf",
            "--out",
            "x",
            "--vec-env",
            "subproc",
        ]
    )
    s = settings_from_args(args)
    assert (
        s.total_timesteps,
        s.seed,
        s.n_envs,
        s.use_filter,
        s.filter_method,
        s.out,
        s.vec_env,
    ) == (1000, 4, 3, False, "cbf", "x", "subproc")
    assert args.func.__name__ == "_cmd_train"


def test_cli_defaults_are_the_dataclass_defaults():
    assert settings_from_args(build_parser().parse_args(["train"])) == TrainSettings()


NON_DEFAULT = {
    "seed": ("7", 7),
    "total_timesteps": ("123", 123),
    "n_envs": ("3", 3),
    "vec_env": ("subproc", "subproc"),
    "n_workers": ("2", 2),
    "use_filter": (None, False),
    "filter_method": ("dcbf:0.05", "dcbf:0.05"),
    "compile": (None, False),
    "solver": ("ipopt", "ipopt"),
    "scenario": ("{name: t, start: [0, 0, 0, 0], goal: [2, 0, 0], obstacles: []}", None),
    "disturbance": ("none", "none"),
    "disturbance_scale": ("0.5", 0.5),
    "max_episode_steps": ("none", None),
    "terminate_on_collision": ("yes", True),
    "intervention_penalty": ("0.25", 0.25),
    "intervention_end": ("0.2", 0.2),
    "safe_reset": (None, True),
    "filtered_share": ("0.25", 0.25),
    "cbf_cost": ("1.5", 1.5),
    "cbf_cost_margin": ("0.1", 0.1),
    "reward_weights": ("{progress: 5}", {"progress": 5}),
    "residual": (None, True),
    "residual_scale": ("0.3", 0.3),
    "action": ("thrust", "thrust"),
    "velocity_max": ("0.25", 0.25),
    "velocity_max_open": ("0.45", 0.45),
    "velocity_open_clearance": ("1.5", 1.5),
    "action_repeat": ("4", 4),
    "observe_current": (None, not TrainSettings().observe_current),
    "observe_obstacles": (None, not TrainSettings().observe_obstacles),
    "observe_goal_direction": (None, not TrainSettings().observe_goal_direction),
    "curriculum_steps": ("1000", 1000),
    "random_layout_fraction": ("0.25", 0.25),
    "filter_speed_max": ("0.4", 0.4),
    "pretrain_fraction": ("0.5", 0.5),
    "pretrain_ignore_obstacles": (None, not TrainSettings().pretrain_ignore_obstacles),
    "pretrain_ghost_fraction": ("0.25", 0.25),
    "pretrain_true_current": (None, False),
    "normalize": ("no", False),
    "hyperparams": ("h.yml", "h.yml"),
    "hyperparam_overrides": ("{n_steps: 64, gamma: 0.9}", {"n_steps": 64, "gamma": 0.9}),
    "out": ("o", "o"),
    "checkpoint_freq": ("0", 0),
    "torch_threads": ("2", 2),
    "device": ("cuda", "cuda"),
    "progress_bar": (None, False),
    "verbose": ("1", 1),
    "run_name_suffix": ("b", "b"),
    "goal_tolerance_start": ("1.5", 1.5),
    "goal_tolerance_fraction": ("0.3", 0.3),
    "goal_tolerance_adapt": ("0.6", 0.6),
    "random_start_fraction": ("0.4", 0.4),
    "goal_tolerance_min": ("0.1", 0.1),
    "terminate_on_goal": (None, not TrainSettings().terminate_on_goal),
    "algorithm": ("sac", "sac"),
    "cost_limit": ("5", 5.0),
    "lagrangian_lr": ("0.02", 0.02),
    "lagrangian_init": ("0.5", 0.5),
}


def test_every_setting_is_reachable_from_the_cli():

    from agents.ppo.cli import CLI_FLAGS

    fields = {f.name for f in dataclasses.fields(TrainSettings)}
    assert fields == set(NON_DEFAULT), "a TrainSettings field has no case in NON_DEFAULT"
    defaults = TrainSettings()
    argv = ["train"]
    for name, (text, _) in NON_DEFAULT.items():
        flag = "--" + CLI_FLAGS.get(name, name).replace("_", "-")
        if text is None:  # a boolean: the flag that flips the default
            argv.append(flag if not getattr(defaults, name) else "--no-" + flag[2:])
        else:
            argv += [flag, text]
    s = settings_from_args(build_parser().parse_args(argv))
    for name, (_, want) in NON_DEFAULT.items():
        if name == "scenario":
            assert s.scenario["goal"] == [2, 0, 0] and s.scenario["obstacles"] == []
        else:
            assert getattr(s, name) == want, name


def test_cli_rejects_a_malformed_mapping(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "--hyperparam-overrides", "[1, 2]"])
    assert "expected a mapping" in capsys.readouterr().err


def test_installed_console_script_trains_with_its_default_flags(tmp_path):
    """``auv-safe train`` as a user runs it: the installed script, the filter and the progress
    bar on (its defaults); only the budget, the scenario and the output folder are small."""
    import os
    import shutil
    import subprocess

    exe = shutil.which("auv-safe")
    assert exe is not None, "the auv-safe console script is not installed"
    tiny = tmp_path / "tiny.json"
    tiny.write_text(json.dumps(TINY))
    cmd = [
        exe,
        "train",
        "--timesteps",
        "128",
        "--n-envs",
        "1",
        "--scenario",
        str(tiny),
        "--hyperparam-overrides",
        "{n_steps: 32, batch_size: 32, n_epochs: 1}",
        "--out",
        str(tmp_path / "runs"),
    ]
    env = dict(os.environ, COLUMNS="100")
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    assert done.returncode == 0, done.stderr[-3000:]
    (model,) = (tmp_path / "runs").glob("*/model.zip")
    saved = json.loads((model.parent / "settings.json").read_text())
    assert saved["use_filter"] is True and saved["progress_bar"] is True
    assert saved["action"] == "velocity" and saved["observe_goal_direction"] is True
    assert saved["env_steps"] >= 128
    assert f"saved {model}" in done.stdout


def test_installed_console_script_trains_over_worker_processes(tmp_path):
    """``--vec-env subproc --n-workers 2`` from the installed script: the workers start by
    forkserver from the console script's entry point and the run saves its model."""
    import shutil
    import subprocess

    exe = shutil.which("auv-safe")
    assert exe is not None, "the auv-safe console script is not installed"
    tiny = tmp_path / "tiny.json"
    tiny.write_text(json.dumps(TINY))
    cmd = [exe, "train", "--vec-env", "subproc", "--n-workers", "2", "--n-envs", "3"]
    cmd += ["--no-filter", "--timesteps", "192", "--scenario", str(tiny), "--no-progress"]
    cmd += ["--hyperparam-overrides", "{n_steps: 16, batch_size: 16, n_epochs: 1}"]
    cmd += ["--out", str(tmp_path / "runs")]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    (model,) = (tmp_path / "runs").glob("*/model.zip")
    saved = json.loads((model.parent / "settings.json").read_text())
    assert (saved["vec_env"], saved["n_workers"], saved["resolved_n_envs"]) == ("subproc", 2, 3)
