"""PPO training: tiny runs with and without the filter, save/load, safety metrics, CLI."""

from __future__ import annotations

import csv
import dataclasses
import json
import re
import types
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.logger import configure

from agents.cli import build_parser
from agents.train_ppo import (
    SafetyMetricsCallback,
    TrainedPolicy,
    TrainSettings,
    load_hyperparams,
    load_policy,
    parse_policy_kwargs,
    settings_from_args,
    train,
    wrap_policy_side,
)
from auv_gym.env import N_NEAREST, N_OWN
from auv_gym.scenario import make_scenario

TINY = {
    "name": "tiny",
    "start": [0.0, 0.0, 0.0, 0.0],
    "goal": [2.0, 0.0, 0.0],
    "obstacles": [{"center": [1.0, 0.05, 0.0], "radius": 0.3}],
    "duration": 10.0,
}
TINY_PPO = {"n_steps": 64, "batch_size": 64, "n_epochs": 2}
PLAIN = dict(  # the recipe's levers off: plain PPO at 0.05 s decisions (fast tests)
    action="thrust",
    observe_goal_direction=False,
    curriculum_steps=0,
    action_repeat=1,
    observe_current=False,
    random_layout_fraction=0.0,
    pretrain_fraction=0.0,
    intervention_penalty=0.0,
    filter_speed_max=None,
    random_start_fraction=0.0,
    goal_tolerance_start=None,
    goal_tolerance_adapt=None,
    reward_weights={},
)


def _settings(tmp: Path, use_filter: bool) -> TrainSettings:
    return TrainSettings(
        seed=0,
        total_timesteps=256,
        n_envs=2,
        use_filter=use_filter,
        scenario=TINY,
        max_episode_steps=40,
        out=str(tmp),
        checkpoint_freq=128,
        progress_bar=False,
        hyperparam_overrides=TINY_PPO,
        **PLAIN,
    )


def _wrappers(env: gym.Env) -> list[gym.Env]:
    """The wrapper stack of ``env``, outer to inner."""
    found = []
    while isinstance(env, gym.Wrapper):
        found.append(env)
        env = env.env
    return found


def _progress(run_dir: Path) -> list[dict[str, str]]:
    with (run_dir / "progress.csv").open() as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def no_filter_run(tmp_path_factory) -> Path:
    return train(_settings(tmp_path_factory.mktemp("ppo"), use_filter=False))


def test_training_without_filter_writes_model_settings_and_logs(no_filter_run):
    run_dir = no_filter_run.parent
    assert no_filter_run.name == "model.zip" and no_filter_run.is_file()
    assert (
        run_dir.name
        == "ppo_thrust_no-filter_ar1_ramp0_no-dir_rl0_rs0_gtol-scenario_wenv_tiny_s0_256"
    )
    saved = json.loads((run_dir / "settings.json").read_text())
    assert saved["use_filter"] is False and saved["seed"] == 0 and saved["env_steps"] == 256
    assert saved["scenario"] == TINY
    assert (run_dir / "vecnormalize.pkl").is_file()
    assert list((run_dir / "checkpoints").glob("ppo_*_steps.zip"))
    assert list(run_dir.glob("events.out.tfevents.*"))
    rows = _progress(run_dir)
    assert rows and "safety/cost_rate" in rows[-1] and "safety/episode_success_rate" in rows[-1]
    # 40-step episodes: both rollouts of 2 x 64 steps end episodes
    assert all(float(r["safety/episodes"]) >= 2 for r in rows)
    assert all(float(r["safety/intervention_rate"]) == 0.0 for r in rows)  # no filter


def test_load_policy_round_trips(no_filter_run):
    model = load_policy(no_filter_run)
    again = load_policy(no_filter_run.parent)  # the run folder works too
    obs = np.random.default_rng(0).normal(size=(5, 21)).astype(np.float32)
    a1, _ = model.predict(obs, deterministic=True)
    a2, _ = again.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a1, a2)
    assert a1.shape == (5, 4)
    agent = TrainedPolicy(no_filter_run)
    assert agent.settings.scenario == TINY and agent.obs_rms is not None
    b1, _ = agent.predict(obs[0])
    b2, _ = agent.predict(obs[0])
    np.testing.assert_array_equal(b1, b2)


def test_a_model_saved_before_the_velocity_recipe_loads_as_it_was_trained(no_filter_run, tmp_path):
    """A settings.json without the fields the 2026-12-15 recipe turned on (the thrust action,
    no goal direction, no ramp, no current) loads with the values its run had, not today's
    defaults, and its policy acts in an env of its own observation size."""
    import shutil

    from agents.train_ppo import SETTINGS_BEFORE_THEY_WERE_SAVED, load_settings

    old = tmp_path / "old"
    shutil.copytree(no_filter_run.parent, old)
    data = json.loads((old / "settings.json").read_text())
    for key in SETTINGS_BEFORE_THEY_WERE_SAVED:
        assert data.pop(key) == SETTINGS_BEFORE_THEY_WERE_SAVED[key]  # PLAIN trained them so
    (old / "settings.json").write_text(json.dumps(data))
    settings = load_settings(old)
    assert (settings.action, settings.observe_goal_direction) == ("thrust", False)
    assert (settings.observe_current, settings.curriculum_steps) == (False, 0)
    assert TrainSettings().action == "velocity" and TrainSettings().observe_goal_direction
    policy = TrainedPolicy(old)
    env = policy.make_eval_env(TINY)
    assert env.observation_space.shape == policy.model.observation_space.shape
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs)
    assert env.action_space.contains(action)


def test_load_policy_names_a_missing_path(tmp_path):
    missing = tmp_path / "nowhere" / "model.zip"
    with pytest.raises(FileNotFoundError, match="nowhere"):
        load_policy(missing)


def test_training_with_the_filter_records_interventions(tmp_path):
    # wide exploration (std e^1 of the normalised action) drives past the speed bound
    settings = _settings(tmp_path, use_filter=True)
    settings.hyperparam_overrides = {**TINY_PPO, "policy_kwargs": "dict(log_std_init=1.0)"}
    path = train(settings)
    assert (
        path.is_file()
        and path.parent.name
        == "ppo_thrust_rcbf-filter_ip0_ar1_ramp0_no-dir_rl0_rs0_vmaxplanner_pre0_gtol-scenario_wenv"
        "_tiny_s0_256"
    )
    saved = json.loads((path.parent / "settings.json").read_text())
    assert saved["use_filter"] is True and saved["filter_method"] == "rcbf"
    rows = _progress(path.parent)
    assert "safety/solver_failure_rate" in rows[-1]
    rates = [float(r["safety/intervention_rate"]) for r in rows]
    assert all(0.0 <= r <= 1.0 for r in rates) and max(rates) > 0.0


def test_safety_callback_computes_the_rates():
    cb = SafetyMetricsCallback()
    logger = configure(None, [])
    cb.model = types.SimpleNamespace(logger=logger)
    step = {"cost": 0.0, "filter": {"intervened": True, "success": True}, "collisions": []}
    hit = {
        "cost": 1.0,
        "filter": {"intervened": False, "success": False, "interventions": 3, "cbf_slack": 0.2},
        "collisions": [0],
    }
    goal = {
        "cost": 0.0,
        "filter": {"intervened": False, "success": True, "interventions": 1},
        "collisions": [],
        "is_success": True,
    }
    for infos, dones in (([step, hit], [False, True]), ([goal, step], [True, False])):
        cb.locals = {"infos": infos, "dones": np.array(dones)}
        cb._on_step()
    cb._on_rollout_end()
    got = logger.name_to_value
    assert got["safety/cost_rate"] == pytest.approx(0.25)
    assert got["safety/intervention_rate"] == pytest.approx(0.5)
    assert got["safety/solver_failure_rate"] == pytest.approx(0.25)
    assert got["safety/episode_success_rate"] == pytest.approx(0.5)
    assert got["safety/episode_collision_rate"] == pytest.approx(0.5)
    assert got["safety/episode_interventions"] == pytest.approx(2.0)
    assert cb.history[-1]["safety/episodes"] == 2.0
    assert got["safety/collision_episodes_total"] == 1.0 and got["safety/env_steps"] == 4.0
    assert got["safety/cbf_slack_steps_total"] == 1.0  # the step whose rows took slack
    # a decision held for 5 steps (ActionRepeat) counts its 5 steps
    held = dict(
        step,
        repeat={
            "steps": 5,
            "cost": 2.0,
            "interventions": 4,
            "solver_failures": 1,
            "cbf_slack_steps": 2,
            "solve_time": 0.5,
        },
    )
    cb.locals = {"infos": [held], "dones": np.array([False])}
    cb._on_step()
    cb._on_rollout_end()
    assert got["safety/intervention_rate"] == pytest.approx(0.8)
    assert got["safety/cost_rate"] == pytest.approx(0.4)
    assert got["safety/solver_failure_rate"] == pytest.approx(0.2)
    assert got["safety/cost_total"] == 3.0 and got["safety/env_steps"] == 9.0
    assert got["safety/filter_time_s"] == pytest.approx(0.5)
    assert got["safety/cbf_slack_steps_total"] == 3.0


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


def test_run_name_says_what_ran():
    assert TrainSettings().run_name(1000) == "ppo_rcbf-filter_paper_s0_1000"  # the recipe
    plain = TrainSettings(**PLAIN)
    assert plain.run_name(9) == (
        "ppo_thrust_rcbf-filter_ip0_ar1_ramp0_no-dir_rl0_rs0_vmaxplanner_pre0_gtol-scenario_wenv"
        "_paper_s0_9"
    )
    s = TrainSettings(use_filter=False, seed=3, residual=True, **PLAIN)
    assert s.run_name(5) == (
        "ppo_residual_no-filter_ar1_ramp0_no-dir_rl0_rs0_gtol-scenario_wenv_paper_s3_5"
    )
    assert s.resolved_terminate_on_collision() is True
    assert TrainSettings().resolved_terminate_on_collision() is False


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


# one non-default command-line value per field, and the value it must give
NON_DEFAULT = {
    "seed": ("7", 7),
    "total_timesteps": ("123", 123),
    "n_envs": ("3", 3),
    "vec_env": ("subproc", "subproc"),
    "use_filter": (None, False),
    "filter_method": ("dcbf:0.05", "dcbf:0.05"),
    "compile": (None, False),
    "scenario": ("{name: t, start: [0, 0, 0, 0], goal: [2, 0, 0], obstacles: []}", None),
    "disturbance": ("none", "none"),
    "disturbance_scale": ("0.5", 0.5),
    "max_episode_steps": ("none", None),
    "terminate_on_collision": ("yes", True),
    "intervention_penalty": ("0.25", 0.25),
    "reward_weights": ("{progress: 5}", {"progress": 5}),
    "residual": (None, True),
    "residual_scale": ("0.3", 0.3),
    "action": ("thrust", "thrust"),
    "velocity_max": ("0.3", 0.3),
    "action_repeat": ("4", 4),
    "observe_current": (None, not TrainSettings().observe_current),
    "observe_obstacles": (None, not TrainSettings().observe_obstacles),
    "observe_goal_direction": (None, not TrainSettings().observe_goal_direction),
    "curriculum_steps": ("1000", 1000),
    "random_layout_fraction": ("0.25", 0.25),
    "filter_speed_max": ("0.4", 0.4),
    "pretrain_fraction": ("0.5", 0.5),
    "pretrain_ignore_obstacles": (None, False),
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
}


def test_every_setting_is_reachable_from_the_cli():
    import dataclasses

    from agents.train_ppo import CLI_FLAGS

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


# ---------------------------------------------------------------------------------------------
# wrappers of the recipe (agents/wrappers.py) and the policy side of a trained model
# ---------------------------------------------------------------------------------------------
def _tiny_env(**kwargs):
    import gymnasium as gym

    import auv_gym  # noqa: F401

    return gym.make("AUVObstacle-v0", scenario=TINY, **kwargs)


def test_action_repeat_holds_the_action_and_sums_the_rewards():
    from agents.wrappers import ActionRepeat

    action = np.array([0.5, -0.2, 0.1, 0.0], dtype=np.float32)
    plain, held = _tiny_env(max_episode_steps=7), ActionRepeat(_tiny_env(max_episode_steps=7), 3)
    plain.reset(seed=3)
    held.reset(seed=3)
    rewards = [plain.step(action)[1] for _ in range(3)]
    obs, reward, terminated, truncated, info = held.step(action)
    assert reward == pytest.approx(sum(rewards))
    assert info["repeat"]["steps"] == 3 and held.unwrapped.step_count == 3
    np.testing.assert_allclose(info["state"], plain.unwrapped.state)
    held.step(action)
    *_, truncated, info = held.step(action)  # the time limit ends it after one more step
    assert truncated and info["repeat"]["steps"] == 1 and held.unwrapped.step_count == 7
    with pytest.raises(ValueError, match="positive integer"):
        ActionRepeat(_tiny_env(), 0)


def test_current_observation_estimates_a_constant_current():
    """Own MHE (no filter): the appended entries converge to M^-1 p in the body frame."""
    from agents.wrappers import CurrentObservation

    env = CurrentObservation(_tiny_env(disturbance="constant"))
    assert env.observation_space.shape == (25,)
    obs, info = env.reset(seed=0)
    assert obs.shape == (25,) and np.all(obs[21:] == 0.0)
    for _ in range(60):
        obs, *_, info = env.step(np.zeros(4, dtype=np.float32))
    base = env.unwrapped
    psi = info["state"][3]
    c, s = np.cos(psi), np.sin(psi)
    p = np.array([5.0, 5.0, 0.0])  # ConstantCurrent's default force (N)
    body = np.array([c * p[0] + s * p[1], -s * p[0] + c * p[1], p[2]])
    want = body / base.vehicle.inertia_diag[:3]
    np.testing.assert_allclose(obs[21:24], want, rtol=0.1, atol=0.01)
    assert env.observation_space.contains(obs)
    # the true perturbation (pre-training's cheap source) is that value from the first step
    truth = CurrentObservation(_tiny_env(disturbance="constant"), source="truth")
    truth.reset(seed=0)
    obs, *_, info = truth.step(np.zeros(4, dtype=np.float32))
    psi = info["state"][3]
    c, s = np.cos(psi), np.sin(psi)
    body = np.array([c * p[0] + s * p[1], -s * p[0] + c * p[1], p[2]])
    np.testing.assert_allclose(obs[21:24], body / base.vehicle.inertia_diag[:3], rtol=1e-5)
    with pytest.raises(ValueError, match="source"):
        CurrentObservation(_tiny_env(), source="oracle")


def test_current_observation_reads_the_filter_estimate():
    from agents.wrappers import CurrentObservation
    from safety import SafetyFilter

    env = CurrentObservation(SafetyFilter(_tiny_env(), method="rcbf"))
    env.reset(seed=0)
    for _ in range(3):
        obs, *_, info = env.step(np.zeros(4, dtype=np.float32))
    np.testing.assert_array_equal(info["current_estimate"], info["filter"]["w_f"][4:8])
    psi = info["measurement"][3]
    ax, ay = info["filter"]["w_f"][4:6]
    assert obs[21] == pytest.approx(np.cos(psi) * ax + np.sin(psi) * ay, abs=1e-6)


def test_an_obstacle_blind_policy_sees_the_same_observation_on_every_layout():
    """observe_obstacles=False: the 9 own entries and the current, no obstacle slot; two
    layouts with the same start, goal and current give the same observation."""
    from agents.wrappers import ObstacleBlind

    settings = TrainSettings(
        observe_obstacles=False, observe_current=True, observe_goal_direction=False
    )
    near = {
        "start": [0, 0, 0, 0],
        "goal": [3.0, 0, 0],
        "obstacles": [{"center": [1.5, 0.0, 0.0], "radius": 0.5}],
    }
    far = {**near, "obstacles": [{"center": [1.5, 2.0, 1.0], "radius": 0.3}]}
    seen = []
    for scenario in (near, far):
        env = wrap_policy_side(
            gym.make("AUVObstacle-v0", scenario=scenario, disturbance="constant"),
            settings,
            true_current=True,
        )
        assert env.observation_space.shape == (13,)
        full, _ = env.unwrapped.reset(seed=0)
        obs, _ = env.reset(seed=0)
        np.testing.assert_array_equal(obs[:9], full[:9])
        for _ in range(5):
            obs, *_ = env.step(np.full(4, 0.3, dtype=np.float32))
        assert env.observation_space.contains(obs) and np.any(obs[9:] != 0.0)
        seen.append(obs)
    np.testing.assert_array_equal(seen[0], seen[1])
    assert settings.run_name(10) == "ppo_rcbf-filter_wf_blind_no-dir_paper_s0_10"
    with pytest.raises(TypeError, match="ObstacleBlind needs"):
        ObstacleBlind(ObstacleBlind(gym.make("AUVObstacle-v0")))


def test_a_velocity_command_is_tracked_and_held_against_a_constant_current():
    """action="velocity": the loop brings the body velocities to the command (the speed
    capped at velocity_max), holds the vehicle still under a constant current on a zero
    command, and the filter inside sees the loop's thrust as the proposal."""
    from agents.scripted import VelocityLoop
    from agents.wrappers import ObstacleBlind, VelocityCommand, VelocityTracking
    from auv_gym.disturbances import ConstantCurrent

    settings = TrainSettings(action="velocity", velocity_max=0.2, observe_current=False)
    env = wrap_policy_side(gym.make("AUVObstacle-v0", disturbance="none"), settings)
    assert env.action_space.shape == (4,)
    assert env.observation_space.shape == (N_OWN + 4 * N_NEAREST + 4,)  # + the direction
    obs, _ = env.reset(seed=0)
    for _ in range(400):  # 20 s at full command on every axis
        obs, _, _, _, info = env.step(np.ones(4, dtype=np.float32))
    yaw_rate = VelocityTracking().yaw_rate_max
    expected = np.array([settings.velocity_max / np.sqrt(3)] * 3 + [yaw_rate])  # onto the ball
    np.testing.assert_allclose(info["velocity_command"], expected)
    np.testing.assert_allclose(obs[5:9], expected, atol=2e-3)

    still = VelocityCommand(gym.make("AUVObstacle-v0", disturbance="constant"))
    obs, _ = still.reset(seed=0)
    for _ in range(1200):  # a constant 7 N current: the integrators take it over
        obs, *_ = still.step(np.zeros(4, dtype=np.float32))
    assert np.abs(obs[5:8]).max() < 1e-3
    held = still.loop.integral[0, :2]  # the horizontal force the loop opposes the current with
    current = ConstantCurrent().value  # the env's "constant" disturbance
    np.testing.assert_allclose(np.hypot(*held), np.hypot(*current[:2]), rtol=0.01)

    from safety import SafetyFilter

    t = VelocityTracking()
    filtered = VelocityCommand(SafetyFilter(gym.make("AUVObstacle-v0")), t)
    obs, _ = filtered.reset(seed=0)
    velocity = obs[5:9].astype(np.float64)
    loop = VelocityLoop([t.k_v] * 3 + [t.k_r], [t.k_i] * 3 + [t.k_i_r], filtered.tau_max)
    for action in (np.array([0.5, -0.2, 0.1, 1.0]), np.array([1.0, 0.0, 0.0, 0.0])):
        tau = loop(filtered.command(action)[None], velocity[None])[0]
        thrust = np.clip(tau / loop.tau_max, -1.0, 1.0)
        obs, _, _, _, info = filtered.step(action.astype(np.float32))
        np.testing.assert_allclose(info["filter"]["proposed"], thrust, rtol=1e-6, atol=1e-7)
        velocity = obs[5:9].astype(np.float64)

    assert settings.run_name(10) == "ppo_cmd0.2_rcbf-filter_paper_s0_10"
    residual = wrap_policy_side(gym.make("AUVObstacle-v0"), TrainSettings(residual=True))
    assert not any(isinstance(w, VelocityCommand) for w in _wrappers(residual))  # thrust
    assert TrainSettings(residual=True, velocity_max=0.2).run_name(1) == (
        "ppo_residual_rcbf-filter_paper_s0_1"
    )
    for bad, match in (
        (dict(action="torque"), r"action must be one of \('thrust', 'velocity'\)"),
        (dict(velocity_max=0.0), "velocity_max must be a positive speed"),
    ):
        with pytest.raises(ValueError, match=match):
            TrainSettings(**bad).validate()
    with pytest.raises(ValueError, match="VelocityTracking.speed_max must be positive"):
        VelocityTracking(speed_max=-1.0)
    with pytest.raises(TypeError, match="VelocityCommand needs AUVObstacle-v0's observation"):
        VelocityCommand(ObstacleBlind(gym.make("AUVObstacle-v0")))


def test_the_goal_direction_keeps_its_size_near_b():
    """observe_goal_direction: e / |e| and log10 |e| appended (before the current); the unit
    vector stays unit length however close B is, and is zero at B."""
    from agents.wrappers import GoalDirection

    settings = TrainSettings(observe_current=True)  # the direction is the recipe's
    env = wrap_policy_side(gym.make("AUVObstacle-v0"), settings, true_current=True)
    assert env.observation_space.shape == (N_OWN + 4 * N_NEAREST + 4 + 4,)
    obs, _ = env.reset(seed=0)
    e = obs[:3].astype(np.float64)
    np.testing.assert_allclose(obs[-8:-5], e / np.linalg.norm(e), rtol=1e-6)
    np.testing.assert_allclose(obs[-5], np.log10(np.linalg.norm(e)), rtol=1e-6)
    assert env.observation_space.contains(obs)
    wrapper = GoalDirection(gym.make("AUVObstacle-v0"))
    for e, direction, log_d in (
        ([0.003, -0.004, 0.0], [0.6, -0.8, 0.0], -2.0),  # 5 mm: held at the 1 cm floor
        ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], -2.0),
        ([30.0, 0.0, 40.0], [0.6, 0.0, 0.8], np.log10(50.0)),
    ):
        out = wrapper.observation(np.concatenate([e, np.zeros(N_OWN - 3 + 4 * N_NEAREST)]))
        np.testing.assert_allclose(out[-4:], [*direction, log_d], rtol=1e-6, atol=1e-7)
    assert settings.run_name(10) == "ppo_rcbf-filter_wf_paper_s0_10"
    assert TrainSettings(observe_goal_direction=False).run_name(10) == (
        "ppo_rcbf-filter_no-dir_paper_s0_10"
    )
    with pytest.raises(TypeError, match="GoalDirection needs"):
        GoalDirection(gym.make("CartPole-v1"))


def test_curriculum_ramps_the_disturbance_and_mixes_layouts():
    from agents.wrappers import Curriculum, CurriculumSchedule

    ramp = CurriculumSchedule(ramp_steps=10, start_scale=0.0)
    env = Curriculum(_tiny_env(), scenario=TINY, schedule=ramp, seed=0)
    _, info = env.reset(seed=0)
    assert info["curriculum"]["disturbance_scale"] == 0.0
    assert env.unwrapped.disturbance.force(20.0)[0] == 0.0
    for _ in range(5):
        env.step(np.zeros(4, dtype=np.float32))
    _, info = env.reset()
    assert info["curriculum"]["disturbance_scale"] == pytest.approx(0.5)
    for _ in range(5):
        env.step(np.zeros(4, dtype=np.float32))
    _, info = env.reset()
    assert info["curriculum"]["disturbance_scale"] == 1.0
    assert env.unwrapped.disturbance.force(20.0)[0] == pytest.approx(20 * np.sin(0.08 * 20))
    mixed = Curriculum(
        _tiny_env(), scenario=TINY, schedule=CurriculumSchedule(random_fraction=1.0), seed=0
    )
    _, info = mixed.reset(seed=0)
    assert info["curriculum"]["random_layout"] and info["scenario"].name == "random"
    with pytest.raises(ValueError, match="random_fraction"):
        CurriculumSchedule(random_fraction=1.5)


def test_curriculum_shrinks_the_success_radius_geometrically():
    from agents.wrappers import Curriculum, CurriculumSchedule

    shrink = CurriculumSchedule(
        goal_tolerance_start=1.6, goal_tolerance_end=0.2, goal_tolerance_steps=30
    )
    env = Curriculum(_tiny_env(max_episode_steps=400), scenario=TINY, schedule=shrink, seed=0)
    _, info = env.reset(seed=0)
    assert info["curriculum"]["goal_tolerance"] == pytest.approx(1.6)
    assert info["scenario"].goal_tolerance == pytest.approx(1.6)
    radii = []
    for _ in range(3):  # 10 steps per episode: 1.6, 0.8, 0.4 (halving every 10 steps)
        for _ in range(10):
            *_, info = env.step(np.zeros(4, dtype=np.float32))
        assert info["goal_tolerance"] == pytest.approx(env.unwrapped.scenario.goal_tolerance)
        radii.append(info["goal_tolerance"])
        _, info = env.reset()
    assert radii == pytest.approx([1.6, 0.8, 0.4])
    assert info["curriculum"]["goal_tolerance"] is None  # the schedule is over: 0.2 m, TINY's
    assert info["scenario"].goal_tolerance == pytest.approx(0.2)
    # a later phase goes on where the earlier one stopped
    later = Curriculum(_tiny_env(), scenario=TINY, schedule=shrink, start_step=20)
    assert later.reset(seed=0)[1]["curriculum"]["goal_tolerance"] == pytest.approx(0.4)
    with pytest.raises(ValueError, match="goal tolerance must be a positive number"):
        later.set_goal_tolerance(0.0)
    for bad, match in (
        (dict(goal_tolerance_start=0.0), "goal_tolerance_start"),
        (dict(goal_tolerance_start=float("nan")), "goal_tolerance_start"),
        (dict(goal_tolerance_end=-1.0), "goal_tolerance_end"),
        (dict(goal_tolerance_steps=-1), "goal_tolerance_steps"),
        (dict(start_step=-5), "start_step"),
    ):
        with pytest.raises(ValueError, match=match):
            if "start_step" in bad:
                Curriculum(_tiny_env(), **bad)
            else:
                CurriculumSchedule(**bad)


def test_random_starts_lie_on_the_way_clear_of_obstacles_at_a_shifted_current_time():
    """random_start_fraction=1: every episode starts at rest between A and B (clear of every
    sphere by the scenario's margin, not at B) and the current runs from a random time."""
    from agents.wrappers import Curriculum, CurriculumSchedule
    from auv_gym.disturbances import SinusoidalDisturbance, TimeShiftedDisturbance

    env = Curriculum(
        gym.make("AUVObstacle-v0"),
        schedule=CurriculumSchedule(scale=1.0, random_start_fraction=1.0, random_fraction=0.5),
        seed=3,
    )
    starts, shifts = [], []
    for k in range(20):
        _, info = env.reset(seed=k)
        scenario = info["scenario"]
        start = np.array(scenario.start[:3])
        assert info["curriculum"]["start"] == scenario.start
        assert np.array_equal(info["state"][:3], start) and not info["state"][4:].any()
        assert min(info["clearance"]) >= scenario.min_clearance
        assert np.linalg.norm(start - np.array(scenario.goal)) >= 2 * scenario.goal_tolerance
        shift = info["curriculum"]["current_time_shift"]
        assert 0.0 <= shift <= scenario.duration
        dist = env.unwrapped.disturbance
        assert isinstance(dist, TimeShiftedDisturbance)
        expected = SinusoidalDisturbance().force(shift + 1.0)[:3]
        assert dist.force(1.0)[:3] == pytest.approx(expected)
        starts.append(start)
        shifts.append(shift)
    assert np.ptp(np.array(starts), axis=0)[:2].min() > 1.0  # spread along the way
    assert np.ptp(shifts) > 30.0
    # the default: every episode from A at t = 0 of the current
    plain = Curriculum(gym.make("AUVObstacle-v0"), schedule=CurriculumSchedule(), seed=3)
    _, info = plain.reset(seed=0)
    assert info["curriculum"]["start"] is None and info["curriculum"]["current_time_shift"] == 0
    assert info["scenario"].start == make_scenario("paper").start
    with pytest.raises(ValueError, match="random_start_fraction"):
        CurriculumSchedule(random_start_fraction=-0.1)


def test_a_larger_success_radius_ends_the_episode_sooner():
    """The env's goal_tolerance reset option (the curriculum's lever): B counts as reached
    within that radius in this episode only; the success bonus is paid there."""
    from agents.scripted import GoToGoalPolicy

    env = _tiny_env(disturbance="none")
    policy = GoToGoalPolicy(env)

    def arrival(**options):
        obs, info = env.reset(seed=0, options=options or None)
        policy.reset()
        for k in range(400):
            obs, reward, terminated, _, info = env.step(policy.predict(obs)[0])
            if terminated:
                return k, info, reward
        raise AssertionError("B was not reached")

    k_wide, info_wide, bonus = arrival(goal_tolerance=1.0)
    assert info_wide["is_success"] and 0.9 < info_wide["distance_to_goal"] < 1.0
    assert bonus > 40.0  # the success bonus (50), paid at the wider radius
    k_scenario, info, _ = arrival()  # the option lasts one episode: TINY's 0.2 m again
    assert info["distance_to_goal"] < 0.2 and k_scenario > k_wide
    for bad in (0.0, -1.0, float("nan"), float("inf"), "1", True):
        with pytest.raises(ValueError, match="goal_tolerance"):
            env.reset(options={"goal_tolerance": bad})


def test_the_distance_reward_term_charges_the_distance_to_b():
    from auv_gym.env import AUVObstacleEnv, RewardWeights

    zero = dict(progress=0.0, effort=0.0, collision=0.0, success=0.0)
    env = AUVObstacleEnv(scenario=TINY, reward_weights=RewardWeights(**zero, distance=0.3))
    env.reset(seed=0)
    for _ in range(5):
        _, reward, _, _, info = env.step(np.array([0.5, 0.0, 0.0, 0.0], dtype=np.float32))
        assert reward == pytest.approx(-0.3 * info["distance_to_goal"], rel=1e-12)
    assert RewardWeights().distance == 0.0  # off by default: the env's reward is unchanged
    for bad, match in (
        (dict(distance=-0.1), "'distance' must be >= 0"),
        (dict(distance=float("nan")), "'distance' must be finite"),
        (dict(progress="10"), "'progress' must be a number"),
    ):
        with pytest.raises(ValueError, match=match):
            RewardWeights(**bad)


def test_the_proximity_term_is_a_bell_shaped_progress_that_telescopes():
    """w_x (phi(d_k) - phi(d_{k-1})), phi(d) = exp(-(d / rho)^2): per step against the
    distances the env reports, and over a run to B it sums to w_x (phi(d_end) - phi(d_0))."""
    from auv_gym.env import AUVObstacleEnv, RewardWeights

    zero = dict(progress=0.0, effort=0.0, collision=0.0, success=0.0)
    weights = RewardWeights(**zero, proximity=20.0, proximity_radius=0.4)
    env = AUVObstacleEnv(scenario=TINY, disturbance="none", reward_weights=weights)
    env.reset(seed=0)
    phi = lambda d: np.exp(-((d / 0.4) ** 2))  # noqa: E731
    d_prev = d0 = float(np.linalg.norm(TINY["goal"]))  # B from A, at rest
    total, terminated = 0.0, False
    for _ in range(400):
        _, reward, terminated, truncated, info = env.step(
            np.array([0.6, 0.0, 0.0, 0.0], dtype=np.float32)
        )
        d = info["distance_to_goal"]
        assert reward == pytest.approx(20.0 * (phi(d) - phi(d_prev)), abs=1e-12)
        total, d_prev = total + reward, d
        if terminated or truncated:
            break
    assert terminated and info["is_success"]
    assert total == pytest.approx(20.0 * (phi(d) - phi(d0)), abs=1e-9)
    assert RewardWeights().proximity == 0.0  # off by default
    with pytest.raises(ValueError, match="'proximity_radius' must be > 0 \\(m"):
        RewardWeights(proximity=1.0, proximity_radius=0.0)


def test_settings_name_the_bad_value():
    for bad, match in (
        (dict(goal_tolerance_start=0.0), "goal_tolerance_start"),
        (dict(goal_tolerance_start=float("inf")), "goal_tolerance_start"),
        (dict(goal_tolerance_fraction=0.0), "goal_tolerance_fraction"),
        (dict(goal_tolerance_fraction=1.5), "goal_tolerance_fraction"),
        (dict(reward_weights={"closeness": 1.0}), r"unknown weights \['closeness'\]"),
        (dict(reward_weights={"distance": -1.0}), "'distance' must be >= 0"),
        (dict(action_repeat=0), "action_repeat"),
        (dict(pretrain_fraction=1.0), "pretrain_fraction"),
    ):
        with pytest.raises(ValueError, match=match):
            TrainSettings(**bad).validate()
    TrainSettings().validate()
    s = TrainSettings(goal_tolerance_start=1.5, reward_weights={})
    assert s.run_name(10) == "ppo_rcbf-filter_gtol1.5-s0.5_wenv_paper_s0_10"
    s = TrainSettings(goal_tolerance_adapt=None, goal_tolerance_start=1.5)
    s.goal_tolerance_fraction = 0.3
    assert s.run_name(10) == "ppo_rcbf-filter_gtol1.5-0.3_paper_s0_10"
    assert TrainSettings().goal_tolerance_end() == 0.2
    tighter = TrainSettings(goal_tolerance_min=0.1)
    assert tighter.goal_tolerance_end() == 0.1 and "_gtol3-s0.5-min0.1_" in tighter.run_name(10)
    for bad, match in (
        (dict(goal_tolerance_min=0.0), "goal_tolerance_min"),
        (dict(goal_tolerance_min=0.1, goal_tolerance_start=None), "needs goal_tolerance_start"),
        (dict(goal_tolerance_start=None), "goal_tolerance_adapt needs goal_tolerance_start"),
    ):
        with pytest.raises(ValueError, match=match):
            TrainSettings(**bad).validate()
    assert TrainSettings(scenario="random").goal_tolerance_end() == 0.2


def test_training_episodes_may_go_on_past_b_but_evaluation_ends_there(tmp_path):
    from agents.train_ppo import EnvRole, make_env

    settings = _settings(tmp_path, use_filter=False)
    assert make_env(settings)().unwrapped.terminate_on_goal  # the env's default
    settings.terminate_on_goal = False
    assert not make_env(settings)().unwrapped.terminate_on_goal
    assert make_env(settings, role=EnvRole(evaluation=True))().unwrapped.terminate_on_goal
    assert "_no-goalterm_" in settings.run_name(10)


def _curriculum_of(env):
    from agents.wrappers import Curriculum

    while not isinstance(env, Curriculum):
        env = env.env
    return env


def test_the_success_radius_schedule_spans_both_training_phases(tmp_path):
    """Budget 1000, radius shrinking over 40 %: each of 2 envs shrinks over 200 of its steps;
    the filtered phase's envs start where pre-training stopped; evaluation uses 0.2 m."""
    from agents.train_ppo import EnvRole, make_env

    settings = _settings(tmp_path, use_filter=True)
    settings.goal_tolerance_start, settings.goal_tolerance_fraction = 1.0, 0.4
    settings.pretrain_fraction = 0.5
    pre = _curriculum_of(
        make_env(settings, role=EnvRole(use_filter=False, n_envs=2, total_timesteps=1000))()
    )
    assert (pre.schedule.goal_tolerance_steps, pre.steps, pre.schedule.goal_tolerance_end) == (
        200,
        0,
        0.2,
    )
    fine = _curriculum_of(
        make_env(
            settings,
            role=EnvRole(use_filter=True, n_envs=2, start_step=500, total_timesteps=1000),
        )()
    )
    assert fine.steps == 250 and fine.current_goal_tolerance() is None
    evaluation = make_env(settings, role=EnvRole(evaluation=True))()
    _, info = evaluation.reset(seed=0)
    assert info["scenario"].goal_tolerance == 0.2


def test_training_logs_the_shrinking_success_radius(tmp_path):
    settings = _settings(tmp_path, use_filter=False)
    settings.goal_tolerance_start, settings.goal_tolerance_fraction = 1.5, 1.0
    settings.reward_weights = {"distance": 0.01}
    model = train(settings)
    rows = _progress(model.parent)
    radii = [float(r["safety/goal_tolerance"]) for r in rows if r.get("safety/goal_tolerance")]
    assert radii and all(0.2 < r <= 1.5 for r in radii)
    assert radii == sorted(radii, reverse=True)
    distances = [
        float(r["safety/episode_final_distance"])
        for r in rows
        if r.get("safety/episodes") not in (None, "", "0.0")
    ]
    assert distances and all(0.0 <= d < 5.0 for d in distances)
    saved = json.loads((model.parent / "settings.json").read_text())
    assert saved["goal_tolerance_start"] == 1.5 and saved["reward_weights"] == {"distance": 0.01}
    assert "_gtol1.5-1_tiny_" in model.parent.name  # the distance penalty is the recipe's


def test_the_success_driven_curriculum_shrinks_after_enough_successes():
    from agents.train_ppo import GOAL_TOLERANCE_WINDOW, GoalToleranceCallback

    calls = []
    cb = GoalToleranceCallback(start=1.0, end=0.5, threshold=0.6)
    env = types.SimpleNamespace(env_method=lambda *a: calls.append(a))
    cb.model = types.SimpleNamespace(get_env=lambda: env)

    def finish(successes: int, failures: int, radius: float = None) -> None:
        radius = cb.tolerance if radius is None else radius
        infos = [{"goal_tolerance": radius, "is_success": True}] * successes
        infos += [{"goal_tolerance": radius, "is_success": False}] * failures
        cb.locals = {"infos": infos, "dones": np.ones(len(infos), dtype=bool)}
        cb._on_step()

    cb._on_training_start()
    assert calls == [("set_goal_tolerance", 1.0)]
    finish(5, 4)  # 9 episodes: too few to decide
    assert cb.tolerance == 1.0
    finish(1, 0, radius=2.0)  # an episode begun at another radius does not count
    assert cb.tolerance == 1.0
    finish(1, 0)  # 6 of 10 reached B: shrink by the factor
    assert cb.tolerance == pytest.approx(0.8) and calls[-1] == ("set_goal_tolerance", 0.8)
    finish(5, 5)  # 5 of 10: below the threshold
    assert cb.tolerance == pytest.approx(0.8)
    finish(GOAL_TOLERANCE_WINDOW, 0)
    assert cb.tolerance == pytest.approx(0.64)
    for _ in range(3):
        finish(GOAL_TOLERANCE_WINDOW, 0)
    assert [r for _, r in cb.changes] == pytest.approx([0.8, 0.64, 0.512, 0.5])  # not below end


def test_training_with_the_success_driven_curriculum_goes_on_across_phases(tmp_path):
    settings = _settings(tmp_path, use_filter=True)
    settings.total_timesteps, settings.pretrain_fraction = 512, 0.5
    # TINY's B lies 2 m from A: a 3 m radius is reached at the first step
    settings.goal_tolerance_start, settings.goal_tolerance_adapt = 3.0, 0.5
    model = train(settings)
    saved = json.loads((model.parent / "settings.json").read_text())
    changes = saved["goal_tolerance_changes"]
    assert changes and changes[0][1] == pytest.approx(2.4)
    radii = [c[1] for c in changes]
    assert radii == sorted(radii, reverse=True) and min(radii) >= 0.2
    pre, fine = saved["phases"]
    assert pre["goal_tolerance_at_end"] <= 2.4 and fine["goal_tolerance_at_end"] == radii[-1]
    logged = [float(r["curriculum/goal_tolerance"]) for r in _progress(model.parent)]
    assert logged[0] <= pre["goal_tolerance_at_end"]  # the filtered phase went on from there
    assert "_gtol" not in model.parent.name  # 3 m, success-driven: the recipe's
    with pytest.raises(ValueError, match="needs goal_tolerance_start"):
        TrainSettings(goal_tolerance_start=None).validate()
    with pytest.raises(ValueError, match="goal_tolerance_adapt must lie"):
        TrainSettings(goal_tolerance_start=1.0, goal_tolerance_adapt=1.5).validate()


def test_trained_policy_holds_its_decisions_for_the_action_repeat(tmp_path, monkeypatch):
    settings = _settings(tmp_path, use_filter=False)
    settings.action_repeat = 3
    settings.observe_current = True
    model = train(settings)
    saved = json.loads((model.parent / "settings.json").read_text())
    assert saved["env_steps"] >= 256 and saved["policy_decisions"] < saved["env_steps"] / 2
    policy = TrainedPolicy(model)
    env = policy.make_eval_env(TINY)
    assert env.observation_space.shape == (25,)  # the current observation, as in training
    calls = []
    original = policy.model.predict
    monkeypatch.setattr(
        policy.model, "predict", lambda *a, **k: calls.append(1) or original(*a, **k)
    )
    obs, _ = env.reset(seed=0)
    actions = [policy.predict(obs, episode_start=np.array([i == 0]))[0] for i in range(7)]
    assert len(calls) == 3  # decisions at calls 0, 3 and 6
    np.testing.assert_array_equal(actions[0], actions[2])
    policy.reset()
    policy.predict(obs)
    assert len(calls) == 4


def test_pretraining_without_the_filter_then_fine_tuning_with_it(tmp_path):
    settings = _settings(tmp_path, use_filter=True)
    settings.hyperparam_overrides = {**TINY_PPO, "policy_kwargs": "dict(log_std_init=1.0)"}
    settings.pretrain_fraction = 0.5
    model = train(settings)
    saved = json.loads((model.parent / "settings.json").read_text())
    assert [p["use_filter"] for p in saved["phases"]] == [False, True]
    assert [p["env_steps"] for p in saved["phases"]] == [128, 128]
    assert (model.parent / "pretrain" / "progress.csv").is_file()
    assert model.parent.name.endswith("_pre0.5_gtol-scenario_wenv_tiny_s0_256")
    rows = _progress(model.parent)  # the fine-tuning phase's log, with the filter's counts
    assert max(float(r["safety/intervention_rate"]) for r in rows) > 0.0
    # pre-training envs: obstacles are ghosts (no termination, no collision cost)
    from agents.train_ppo import EnvRole, make_env

    pre = make_env(settings, role=EnvRole(use_filter=False))().unwrapped
    assert not pre.terminate_on_collision and pre.reward_weights.collision == 0.0
    strict = make_env(
        dataclasses.replace(settings, pretrain_ignore_obstacles=False),
        role=EnvRole(use_filter=False),
    )
    assert strict().unwrapped.terminate_on_collision
    with pytest.raises(ValueError, match="pretrain_fraction"):
        train(dataclasses.replace(settings, pretrain_fraction=1.0))


def test_a_model_trained_with_another_speed_bound_is_evaluated_behind_it(tmp_path):
    from agents.episode import Episode
    from agents.train_ppo import learner_bounds

    settings = _settings(tmp_path, use_filter=False)
    settings.filter_speed_max = 0.5
    model = train(settings)
    assert learner_bounds(model)["bounds"].speed_max == 0.5
    env = Episode(agent="ppo+filter", scenario="paper", model=str(model)).make_env()
    assert env.unwrapped.bounds.speed_max == 0.5
    assert TrainedPolicy(model).make_eval_env(TINY).unwrapped.bounds.speed_max == 0.5
    assert Episode(agent="mpc").make_env().unwrapped.bounds.speed_max == 0.2
    assert learner_bounds(model.parent) == learner_bounds(model)  # the run folder works too


# ---------------------------------------------------------------------------------------------
# the policy that ships with the package
# ---------------------------------------------------------------------------------------------
def test_the_shipped_policy_loads_with_one_call_and_was_trained_by_the_recipe():
    from agents.train_ppo import DEFAULT_MODEL, load_default_policy

    policy = load_default_policy()
    assert policy.path == DEFAULT_MODEL / "model.zip" and policy.obs_rms is not None
    saved = json.loads((DEFAULT_MODEL / "settings.json").read_text())
    recipe = dataclasses.asdict(TrainSettings())
    bookkeeping = {"seed", "total_timesteps", "out", "hyperparams", "checkpoint_freq",
                   "progress_bar", "verbose", "run_name_suffix", "device", "torch_threads",
                   "vec_env", "compile"}  # fmt: skip
    for key, value in recipe.items():  # every setting that shapes what is learnt
        if key not in bookkeeping:
            assert saved[key] == value, key
    assert saved["env_steps"] <= 1.01 * load_hyperparams(TrainSettings())["n_timesteps"]
    assert saved["seed"] == 100 and saved["total_timesteps"] is None
    assert sum(p["collision_episodes"] for p in saved["phases"] if p["use_filter"]) == 0
    env = policy.make_eval_env("paper")
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs)
    assert action.shape == (4,) and env.action_space.contains(action)
    assert env.unwrapped.bounds.speed_max == saved["filter_speed_max"]
    size = sum(p.stat().st_size for p in DEFAULT_MODEL.iterdir())
    assert size < 1_000_000, f"the shipped model takes {size} bytes"


def test_the_shipped_policy_reaches_b_behind_the_filter_and_collides_without_it():
    """The shipped policy's documented result (docs/ppo/fifth/compare_shipped), re-run on the
    default scenario's seed 0: behind the rcbf filter it reaches B in 39.15 s without
    touching a sphere; without the filter it reaches B through one."""
    from agents.evaluate import rollout
    from agents.train_ppo import load_default_policy

    policy = load_default_policy()
    documented = {
        (r["agent"], r["seed"]): r
        for r in json.loads(
            (Path(__file__).parents[1] / "docs/ppo/fifth/compare_shipped/results.json").read_text()
        )["runs"]
        if r["scenario"] == "paper"
    }
    for filtered, agent in ((True, "ppo+filter"), (False, "ppo")):
        env = policy.make_eval_env("paper", use_filter=filtered)
        summary = rollout(env, policy, seed=0).summary()
        env.close()
        want = documented[(agent, 0)]
        assert summary["reached_goal"] and summary["collided"] is want["collided"], agent
        assert summary["time_to_goal"] == pytest.approx(want["time_to_goal"], abs=0.5), agent
        assert summary["min_clearance"] == pytest.approx(want["min_clearance"], abs=0.01), agent
    assert documented[("ppo+filter", 0)]["min_clearance"] > 0.02


def test_compare_uses_the_shipped_policy_without_model(tmp_path):
    from agents.compare import CompareConditions, run_compare
    from agents.episode import BatchOptions

    scenario = tmp_path / "short.json"
    scenario.write_text(json.dumps(dict(TINY, duration=1.0)))
    records = run_compare(
        ["ppo"],
        [0],
        CompareConditions(scenario=str(scenario)),
        BatchOptions(workers=1, progress=False),
        out=tmp_path,
    )
    assert [r["agent"] for r in records] == ["ppo"] and records[0]["steps"] == 20


def test_the_probe_splits_each_closest_approach_into_across_and_depth():
    """benchmarks/ppo_ablation.py's probe episodes (``inspect``): the shipped policy in the
    pre-training's conditions; the two parts of the miss make up the closest approach."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from ppo_ablation import probe_episodes

    from agents.train_ppo import load_default_policy

    res = probe_episodes(load_default_policy(), n_random=1)
    assert [r[0] for r in res] == ["paper", "paper", "paper", "random:0"]
    for _label, reached, closest, final, t, inside, across, depth in res:
        assert np.hypot(across, depth) == pytest.approx(closest, abs=1e-9)
        assert closest <= final + 1e-12 and 0 < t <= 120.0 + 1e-9 and inside >= 0
        assert reached == (closest < 0.2)
