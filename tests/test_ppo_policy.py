"""The trained artefact: loading, acting, the evaluation env, the shipped policy."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from ppo_common import TINY, tiny_settings

from agents.ppo.hyperparams import load_hyperparams
from agents.ppo.policy import TrainedPolicy, load_policy
from agents.ppo.settings import TrainSettings
from agents.ppo.trainer import train


@pytest.fixture(scope="module")
def no_filter_run(tmp_path_factory) -> Path:
    return train(tiny_settings(tmp_path_factory.mktemp("ppo"), use_filter=False))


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
    """A settings.json without the fields whose default is not what older runs had (the
    thrust action, no goal direction, no ramp, no current) loads with the values its run had,
    not today's defaults, and its policy acts in an env of its own observation size."""
    import shutil

    from agents.ppo.policy import SETTINGS_BEFORE_THEY_WERE_SAVED, load_settings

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


def test_trained_policy_holds_its_decisions_for_the_action_repeat(tmp_path, monkeypatch):
    settings = tiny_settings(tmp_path, use_filter=False)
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


def test_a_model_trained_with_another_speed_bound_is_evaluated_behind_it(tmp_path, monkeypatch):
    """The evaluation env takes the filter bounds of the policy's training; an episode run
    through :func:`~agents.episode.run_episode` reads the model's settings.json once (the
    loaded policy carries them to the env)."""
    import agents.ppo.policy
    from agents.episode import Conditions, Episode, SafetyCache, run_episode
    from agents.ppo.policy import learner_bounds, load_settings

    settings = tiny_settings(tmp_path, use_filter=False)
    settings.filter_speed_max = 0.5
    model = train(settings)
    assert learner_bounds(load_settings(model))["bounds"].speed_max == 0.5
    env = Episode(agent="ppo+filter", model=str(model)).make_env()
    assert env.unwrapped.bounds.speed_max == 0.5
    policy = TrainedPolicy(model)
    assert policy.make_eval_env(TINY).unwrapped.bounds.speed_max == 0.5
    episode = Episode(agent="ppo+filter", model=str(model))
    assert episode.make_env(policy).unwrapped.bounds.speed_max == 0.5
    assert Episode(agent="mpc").make_env().unwrapped.bounds.speed_max == 0.2
    # the run folder works too
    assert learner_bounds(load_settings(model.parent)) == learner_bounds(load_settings(model))

    reads = []
    read = agents.ppo.policy.load_settings
    monkeypatch.setattr(
        agents.ppo.policy, "load_settings", lambda path: reads.append(path) or read(path)
    )
    short = tmp_path / "short.json"
    short.write_text(json.dumps(dict(TINY, duration=1.0)))
    episode = Episode(agent="ppo", conditions=Conditions(scenario=str(short)), model=str(model))
    record = run_episode(episode, SafetyCache())
    assert len(reads) == 1 and len(record.rewards) == 20


def test_the_shipped_policy_loads_with_one_call_and_acts_behind_its_bounds():
    """What it was trained with: tests/test_ppo_trainer.py, the documented command."""
    from agents.ppo.policy import DEFAULT_MODEL, load_default_policy
    from agents.ppo.trainer import filtered_collision_episodes

    policy = load_default_policy()
    assert policy.path == DEFAULT_MODEL / "model.zip" and policy.obs_rms is not None
    saved = json.loads((DEFAULT_MODEL / "settings.json").read_text())
    assert saved["env_steps"] <= 1.01 * load_hyperparams(TrainSettings())["n_timesteps"]
    assert saved["seed"] == 101 and saved["total_timesteps"] is None
    assert saved["pretrain_ignore_obstacles"] is False  # solid obstacles in pre-training
    assert sum(filtered_collision_episodes(p) for p in saved["phases"]) == 0  # behind the filter
    env = policy.make_eval_env("paper")
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs)
    assert action.shape == (4,) and env.action_space.contains(action)
    assert env.unwrapped.bounds.speed_max == saved["filter_speed_max"]
    size = sum(p.stat().st_size for p in DEFAULT_MODEL.iterdir())
    assert size < 1_000_000, f"the shipped model takes {size} bytes"


def test_the_shipped_policy_reaches_b_with_and_without_the_filter():
    """The shipped policy's documented result (docs/ppo/cbf_cost/compare_shipped), re-run on the
    default scenario's seed 0: it reaches B at the recorded time without touching a sphere,
    behind the rcbf filter and without it (it keeps out of the spheres itself)."""
    from agents.evaluate import rollout
    from agents.ppo.policy import load_default_policy

    policy = load_default_policy()
    documented = {
        (r["agent"], r["seed"]): r
        for r in json.loads(
            (
                Path(__file__).parents[1] / "docs/ppo/cbf_cost/compare_shipped/results.json"
            ).read_text()
        )["runs"]
        if r["scenario"] == "paper"
    }
    for filtered, agent in ((True, "ppo+filter"), (False, "ppo")):
        env = policy.make_eval_env("paper", use_filter=filtered)
        summary = rollout(env, policy, seed=0).summary()
        env.close()
        want = documented[(agent, 0)]
        assert summary["reached_goal"] and not summary["collided"] and not want["collided"]
        assert summary["time_to_goal"] == pytest.approx(want["time_to_goal"], abs=0.5), agent
        assert summary["min_clearance"] == pytest.approx(want["min_clearance"], abs=0.01), agent
        assert summary["interventions"] == pytest.approx(want["interventions"], abs=3), agent


def test_the_earlier_policy_ships_by_name_and_drives_through_a_sphere_without_the_filter():
    """``ppo_rcbf_ghosts`` (pre-trained on ghost obstacles): its documented result
    (docs/ppo/fifth/compare_shipped) on seed 0, without the filter: B reached through a
    sphere."""
    from agents.evaluate import rollout
    from agents.ppo.policy import SHIPPED_MODELS, load_default_policy

    policy = load_default_policy(name="ppo_rcbf_ghosts")
    assert policy.path == SHIPPED_MODELS["ppo_rcbf_ghosts"] / "model.zip"
    assert policy.settings.pretrain_ignore_obstacles is True
    env = policy.make_eval_env("paper", use_filter=False)
    summary = rollout(env, policy, seed=0).summary()
    env.close()
    assert summary["reached_goal"] and summary["collided"]
    with pytest.raises(ValueError, match="no shipped policy 'ppo'; shipped: ppo_rcbf, "):
        load_default_policy(name="ppo")


def test_compare_uses_the_shipped_policy_without_model(tmp_path):
    from agents.compare import CompareSetup, run_compare
    from agents.episode import BatchOptions, Conditions

    scenario = tmp_path / "short.json"
    scenario.write_text(json.dumps(dict(TINY, duration=1.0)))
    records = run_compare(
        ["ppo"],
        [0],
        CompareSetup(Conditions(scenario=str(scenario))),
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

    from agents.ppo.policy import load_default_policy

    res = probe_episodes(load_default_policy(), n_random=1)
    assert [r[0] for r in res] == ["paper", "paper", "paper", "random:0"]
    for _label, reached, closest, final, t, inside, across, depth in res:
        assert np.hypot(across, depth) == pytest.approx(closest, abs=1e-9)
        assert closest <= final + 1e-12 and 0 < t <= 120.0 + 1e-9 and inside >= 0
        assert reached == (closest < 0.2)


def test_compare_takes_a_shipped_policy_by_name():
    """``auv-safe compare --model ppo_rcbf_ghosts``: a name of SHIPPED_MODELS stands for its
    model.zip; a path that does not exist is refused by name."""
    from agents.compare import _with_model
    from agents.ppo.policy import SHIPPED_MODELS

    agents, model = _with_model(["ppo", "mpc"], "ppo_rcbf_ghosts")
    assert agents == ["ppo", "mpc"]
    assert model == str(SHIPPED_MODELS["ppo_rcbf_ghosts"] / "model.zip")
    with pytest.raises(FileNotFoundError, match="'no_such_model' does not exist"):
        _with_model(["ppo"], "no_such_model")
