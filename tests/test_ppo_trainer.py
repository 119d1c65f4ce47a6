"""PPO training: tiny runs with and without the filter, their logs and settings.json."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from ppo_common import TINY, TINY_PPO, progress_rows, tiny_settings

from agents.cli import build_parser
from agents.ppo.cli import settings_from_args
from agents.ppo.policy import load_settings
from agents.ppo.settings import TrainSettings
from agents.ppo.trainer import check_run_folder, train


@pytest.fixture(scope="module")
def no_filter_run(tmp_path_factory) -> Path:
    return train(tiny_settings(tmp_path_factory.mktemp("ppo"), use_filter=False))


def test_training_without_filter_writes_model_settings_and_logs(no_filter_run):
    run_dir = no_filter_run.parent
    assert no_filter_run.name == "model.zip" and no_filter_run.is_file()
    assert (
        run_dir.name
        == "ppo_thrust_no-filter_cbf0_ar1_ramp0_no-dir_rl0_rs0_gtol-scenario_wenv_tiny_s0_256"
    )
    saved = json.loads((run_dir / "settings.json").read_text())
    assert saved["use_filter"] is False and saved["seed"] == 0 and saved["env_steps"] == 256
    assert saved["scenario"] == TINY
    assert (run_dir / "vecnormalize.pkl").is_file()
    assert list((run_dir / "checkpoints").glob("ppo_*_steps.zip"))
    assert list(run_dir.glob("events.out.tfevents.*"))
    rows = progress_rows(run_dir)
    assert rows and "safety/cost_rate" in rows[-1] and "safety/episode_success_rate" in rows[-1]
    # 40-step episodes: both rollouts of 2 x 64 steps end episodes
    assert all(float(r["safety/episodes"]) >= 2 for r in rows)
    assert all(float(r["safety/intervention_rate"]) == 0.0 for r in rows)  # no filter


def test_a_run_folder_with_other_settings_is_not_trained_over(no_filter_run, tmp_path):
    run_dir = no_filter_run.parent
    saved = load_settings(run_dir)
    before = no_filter_run.read_bytes()
    # the run name does not encode the hyperparameters or the disturbance: same folder
    other = dataclasses.replace(
        saved, hyperparam_overrides={**TINY_PPO, "gamma": 0.9}, disturbance_scale=1.5
    )
    assert other.run_name(256) == run_dir.name
    with pytest.raises(FileExistsError) as err:
        train(other)
    message = str(err.value)
    assert str(run_dir) in message and "--run-name-suffix" in message
    assert "disturbance_scale: 1.0 there, 1.5 now" in message
    assert "hyperparameter gamma: 0.995 there, 0.9 now" in message
    assert no_filter_run.read_bytes() == before
    # how a run is carried out is not what it learns: a rerun may change it
    rerun = dataclasses.replace(saved, vec_env="subproc", progress_bar=True)
    check_run_folder(rerun)
    # the same hyperparameters from a file elsewhere (another checkout): compared by value
    copy = tmp_path / "ppo.yml"
    copy.write_text(Path(saved.hyperparams).read_text())
    check_run_folder(dataclasses.replace(rerun, hyperparams=str(copy)))
    more_epochs = dataclasses.replace(saved, hyperparam_overrides={**TINY_PPO, "n_epochs": 3})
    with pytest.raises(FileExistsError, match="hyperparameter n_epochs: 2 there, 3 now"):
        check_run_folder(more_epochs)
    check_run_folder(dataclasses.replace(other, out=str(tmp_path)))  # nothing there to lose


def test_training_with_the_filter_records_interventions(tmp_path):
    # wide exploration (std e^1 of the normalised action) drives past the speed bound
    settings = tiny_settings(tmp_path, use_filter=True)
    settings.hyperparam_overrides = {**TINY_PPO, "policy_kwargs": "dict(log_std_init=1.0)"}
    path = train(settings)
    assert (
        path.is_file()
        and path.parent.name
        == "ppo_thrust_rcbf-filter_ip0_cbf0_fs1_ar1_ramp0_no-dir_rl0_rs0_vmaxplanner_pre0"
        "_gtol-scenario_wenv_tiny_s0_256"
    )
    saved = json.loads((path.parent / "settings.json").read_text())
    assert saved["use_filter"] is True and saved["filter_method"] == "rcbf"
    rows = progress_rows(path.parent)
    assert "safety/solver_failure_rate" in rows[-1]
    rates = [float(r["safety/intervention_rate"]) for r in rows]
    assert all(0.0 <= r <= 1.0 for r in rates) and max(rates) > 0.0


def test_training_logs_the_shrinking_success_radius(tmp_path):
    settings = tiny_settings(tmp_path, use_filter=False)
    settings.goal_tolerance_start, settings.goal_tolerance_fraction = 1.5, 1.0
    settings.reward_weights = dict(TrainSettings().reward_weights)
    model = train(settings)
    rows = progress_rows(model.parent)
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
    assert saved["goal_tolerance_start"] == 1.5
    assert saved["reward_weights"] == {"distance": 0.01, "collision": 20.0}
    assert "_gtol1.5-1_tiny_" in model.parent.name  # the reward weights are the recipe's


def test_training_with_the_success_driven_curriculum_goes_on_across_phases(tmp_path):
    settings = tiny_settings(tmp_path, use_filter=True)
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
    logged = [float(r["curriculum/goal_tolerance"]) for r in progress_rows(model.parent)]
    assert logged[0] <= pre["goal_tolerance_at_end"]  # the filtered phase went on from there
    assert "_gtol" not in model.parent.name  # 3 m, success-driven: the recipe's
    with pytest.raises(ValueError, match="needs goal_tolerance_start"):
        TrainSettings(goal_tolerance_start=None).validate()
    with pytest.raises(ValueError, match="goal_tolerance_adapt must lie"):
        TrainSettings(goal_tolerance_start=1.0, goal_tolerance_adapt=1.5).validate()


def test_pretraining_without_the_filter_then_fine_tuning_with_it(tmp_path):
    settings = tiny_settings(tmp_path, use_filter=True)
    settings.hyperparam_overrides = {**TINY_PPO, "policy_kwargs": "dict(log_std_init=1.0)"}
    settings.pretrain_fraction = 0.5
    model = train(settings)
    saved = json.loads((model.parent / "settings.json").read_text())
    assert [p["use_filter"] for p in saved["phases"]] == [False, True]
    assert [p["env_steps"] for p in saved["phases"]] == [128, 128]
    assert (model.parent / "pretrain" / "progress.csv").is_file()
    assert model.parent.name.endswith("_pre0.5_gtol-scenario_wenv_tiny_s0_256")
    rows = progress_rows(model.parent)  # the fine-tuning phase's log, with the filter's counts
    assert max(float(r["safety/intervention_rate"]) for r in rows) > 0.0
    # pre-training envs: obstacles end the episode and cost (the recipe), or are ghosts
    from agents.ppo.envs import EnvRole, make_env

    pre = make_env(settings, role=EnvRole(use_filter=False))().unwrapped
    assert pre.terminate_on_collision and pre.reward_weights.collision == 1.0  # wenv: the env's
    ghosts = make_env(
        dataclasses.replace(settings, pretrain_ignore_obstacles=True),
        role=EnvRole(use_filter=False),
    )().unwrapped
    assert not ghosts.terminate_on_collision and ghosts.reward_weights.collision == 0.0
    assert "_ghosts_" in dataclasses.replace(settings, pretrain_ignore_obstacles=True).run_name(1)
    with pytest.raises(ValueError, match="pretrain_fraction"):
        train(dataclasses.replace(settings, pretrain_fraction=1.0))


def test_the_shipped_policy_was_trained_by_the_documented_command():
    """The training guide (docs/training.md): ``auv-safe train --seed 101`` made the shipped
    policy.
    The settings that command gives are the shipped settings.json's, but for the fields that
    change nothing that is learnt (where the run was written, its console output, the
    hyperparameter file's path); resolved against that file they give the shipped run name,
    budget, envs, normalisation and PPO hyperparameters."""
    from agents.ppo.policy import DEFAULT_MODEL, SETTINGS_FILE, load_settings
    from agents.ppo.trainer import _Run

    command = "auv-safe train --seed 101"
    guide = (Path(__file__).parents[1] / "docs" / "training.md").read_text()
    assert f"came from `{command}`" in " ".join(guide.split())
    settings = settings_from_args(build_parser().parse_args(command.split()[1:]))
    saved = json.loads((DEFAULT_MODEL / SETTINGS_FILE).read_text())
    not_learnt = {"out", "progress_bar", "verbose", "hyperparams"}
    if settings.cost_limit is None:  # no Lagrangian: its step and start change nothing
        not_learnt |= {"lagrangian_lr", "lagrangian_init"}
    documented = {k: v for k, v in dataclasses.asdict(settings).items() if k not in not_learnt}
    loaded = dataclasses.asdict(load_settings(DEFAULT_MODEL))  # a newer field: its default
    assert {k: loaded[k] for k in documented} == documented
    run = _Run.resolve(settings)
    assert run.run_dir.name == saved["run_name"]
    assert (run.total, run.n_envs, run.normalize) == (
        saved["resolved_total_timesteps"],
        saved["resolved_n_envs"],
        saved["resolved_normalize"],
    )
    used = {k: repr(v) if k == "policy_kwargs" else v for k, v in run.hp.items()}
    assert used == saved["hyperparams_used"]


def test_pretraining_can_begin_on_ghost_obstacles_then_go_on_solid(tmp_path):
    """``pretrain_ghost_fraction``: a phase on ghost obstacles (no termination, no collision
    cost, no CBF cost) before the solid pre-training and the filtered phase, the policy and
    the normalisation carried through all three."""
    from agents.cbf_cost import CBFCost
    from agents.ppo.envs import EnvRole, make_env
    from agents.ppo.trainer import _Run

    settings = tiny_settings(tmp_path, use_filter=True)
    settings.total_timesteps, settings.pretrain_fraction = 384, 2 / 3
    settings.pretrain_ghost_fraction, settings.cbf_cost = 1 / 3, 3.0
    model = train(settings)
    saved = json.loads((model.parent / "settings.json").read_text())
    assert [(p["ghosts"], p["use_filter"]) for p in saved["phases"]] == [
        (True, False),
        (False, False),
        (False, True),
    ]
    assert [p["env_steps"] for p in saved["phases"]] == [128, 128, 128]
    for log in ("ghosts", "pretrain", "."):
        assert (model.parent / log / "progress.csv").is_file()
    assert "_ghosts0.333333_" in model.parent.name

    def layers(env) -> list[type]:
        found = []
        while hasattr(env, "env"):
            found.append(type(env))
            env = env.env
        return found

    ghosts = make_env(settings, role=EnvRole(use_filter=False, ghosts=True))()
    solid = make_env(settings, role=EnvRole(use_filter=False))()
    assert not ghosts.unwrapped.terminate_on_collision
    assert ghosts.unwrapped.reward_weights.collision == 0.0 and CBFCost not in layers(ghosts)
    assert solid.unwrapped.terminate_on_collision and CBFCost in layers(solid)
    # PPO-Lagrangian's multiplier and its penalised reward stay out of the ghosts' phase
    lagrangian = dataclasses.replace(settings, cost_limit=5.0)
    run = _Run.resolve(lagrangian)
    assert [run.penalised(p) for p in run.phases()] == [False, True, True]
    from agents.ppo.lagrangian import CostPenalty

    assert CostPenalty not in layers(
        make_env(lagrangian, role=EnvRole(use_filter=False, ghosts=True))()
    )
    assert CostPenalty in layers(make_env(lagrangian, role=EnvRole(use_filter=False))())


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"pretrain_ghost_fraction": 0.75}, r"lie in \[0, pretrain_fraction = 0.75\)"),
        ({"pretrain_ghost_fraction": -0.1}, r"lie in \[0, pretrain_fraction"),
        ({"pretrain_ghost_fraction": True}, "must be a number"),
        ({"pretrain_ghost_fraction": 0.25, "use_filter": False}, "needs the filter"),
        (
            {"pretrain_ghost_fraction": 0.25, "pretrain_ignore_obstacles": True},
            "on ghosts already",
        ),
    ],
)
def test_a_ghost_pretraining_that_cannot_run_is_refused(changes, message):
    with pytest.raises(ValueError, match=message):
        TrainSettings(**changes).validate()
