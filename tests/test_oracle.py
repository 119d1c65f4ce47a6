"""The oracle: a long-horizon MPC with the true plant, current and map.

It keeps out of a sphere that a go-to-goal law hits, plans around the true spheres when the
safety layer's map is wrong, reports a state it cannot save as infeasible instead of raising,
survives a solver that never converges, refuses bad arguments by name, and runs through the
episode machinery, the sweep's grid and the installed ``auv-safe compare``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import gymnasium as gym
import numpy as np
import pytest

import auv_gym  # noqa: F401  (registers the env)
from agents.episode import AGENTS, DEFAULT_AGENTS, Conditions, Episode, SafetyCache, run_episode
from agents.evaluate import rollout
from agents.oracle import OracleConfig, OraclePolicy
from agents.scripted import GoToGoalPolicy
from agents.sweep.grid import build_grid
from auv_gym.disturbances import ConstantCurrent
from auv_gym.env import MapError

FAST = OracleConfig(stages=20, stage_steps=10)
"""10 s of look-ahead in 0.5 s stages: half the problem of the default, for short tests."""

SPHERE_IN_THE_WAY = {
    "name": "sphere-in-the-way",
    "start": (0.0, 0.0, 0.0, 0.0),
    "goal": (4.0, 0.0, 0.0),
    "obstacles": [{"center": (2.0, 0.2, 0.0), "radius": 0.5}],
    "duration": 12.0,
}
"""B straight ahead, the line to it 0.3 m deep inside a sphere."""


def make_env(scenario=SPHERE_IN_THE_WAY, current=(0.0, -4.0, 0.0, 0.0), steps=240, **kwargs):
    return gym.make(
        "AUVObstacle-v0",
        scenario=scenario,
        disturbance=ConstantCurrent(current),
        max_episode_steps=steps,
        **kwargs,
    )


def test_the_oracle_keeps_clear_of_a_sphere_that_go_to_goal_hits():
    env = make_env()
    blind = rollout(env, GoToGoalPolicy(env), seed=0)
    assert blind.collided and blind.min_clearance < -0.1
    oracle = OraclePolicy(env, FAST)
    record = rollout(env, oracle, seed=0)
    assert not record.collided
    assert 0.0 < record.min_clearance < 0.05  # around the sphere, close to its surface
    assert record.time_to_goal is not None
    summary = record.summary()
    assert summary["solver_failures"] == 0 and summary["cbf_slack_steps"] == 0
    assert summary["solve_ms_median"] > 0  # the re-plans' times, not the steps between
    assert oracle.counts["solves"] == int(np.isfinite(record.solve_time).sum())


def test_the_oracle_plans_around_the_true_spheres_not_the_erroneous_map():
    env = make_env(map_error=MapError(radius_scale_error=-0.6))
    oracle = OraclePolicy(env, FAST)
    obs, info = env.reset(seed=0)
    oracle.reset(info)
    assert info["map"]["radii"][0] == pytest.approx(0.2)  # what a safety layer believes
    np.testing.assert_allclose(oracle._radii, [0.5])
    record = rollout(env, oracle, seed=0)
    # planned on the map's 0.2 m sphere it would pass 0.3 m inside the true one
    assert not record.collided and 0.0 < record.min_clearance < 0.05


def test_a_state_the_thrusters_cannot_save_is_reported_infeasible_not_raised():
    scenario = {
        "start": (0.0, 0.0, 0.0, 0.0),
        "goal": (-3.0, 0.0, 0.0),
        "obstacles": [{"center": (2.2, 0.3, 0.1), "radius": 2.0}],  # 0.22 m ahead, wide
        "min_clearance": 0.1,
    }
    env = make_env(scenario, current=(60.0, 0.0, 0.0, 0.0), steps=30)  # 3x the surge thrust
    oracle = OraclePolicy(env, FAST)
    record = rollout(env, oracle, seed=0)
    assert record.collided
    assert oracle.counts["infeasible"] == oracle.counts["solves"] == 3
    assert oracle.last_plan.soft and oracle.last_plan.slack > 0.1  # metres into the sphere
    assert record.summary()["cbf_slack_steps"] == 3 and record.summary()["solver_failures"] == 0
    assert np.all(np.abs(record.tau) <= env.unwrapped.bounds.tau_max_array + 1e-9)


def test_a_solver_that_never_converges_keeps_the_rollout_going():
    env = make_env(steps=30)
    oracle = OraclePolicy(env, OracleConfig(stages=20, stage_steps=10, max_iterations=0))
    record = rollout(env, oracle, seed=0)
    assert record.steps == 30
    assert oracle.counts["failures"] == oracle.counts["solves"] == 3
    assert record.summary()["solver_failures"] == 3
    assert np.all(np.isfinite(record.tau))
    assert "Maximum_Iterations_Exceeded" in oracle.last_report.status
    assert oracle.last_report.fallback == "shifted_plan"


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"stages": 0}, "stages must be a positive integer"),
        ({"stage_steps": 2.5}, "stage_steps must be a positive integer"),
        ({"margin": -0.01}, "margin must be a finite number >= 0"),
        ({"input_weights": (1.0, 1.0)}, "input_weights needs 4 entries"),
        ({"max_iterations": -1}, "max_iterations must be >= 0"),
        ({"tolerance": 0.0}, "tolerance must be > 0"),
    ],
)
def test_bad_settings_are_refused_by_name(kwargs, message):
    with pytest.raises(ValueError, match=message):
        OracleConfig(**kwargs)


def test_bad_uses_are_refused_with_what_to_do():
    with pytest.raises(TypeError, match="OraclePolicy needs an AUVObstacle-v0 env"):
        OraclePolicy(gym.make("CartPole-v1"))
    env = make_env()
    with pytest.raises(TypeError, match="config must be an OracleConfig"):
        OraclePolicy(env, {"stages": 10})
    oracle = OraclePolicy(env, FAST)
    obs, info = env.reset(seed=0)
    with pytest.raises(ValueError, match=r"call reset\(info\) after env.reset\(\)"):
        oracle.predict(obs, info=info)
    with pytest.raises(ValueError, match="no 'scenario' in it"):
        oracle.reset({"state": info["state"], "t": 0.0})
    with pytest.raises(ValueError, match="plant, input bounds or period differ"):
        oracle.bind(make_env(model_mismatch={"inertia": 1.2}))


def test_the_oracle_is_an_agent_of_the_episodes_and_the_sweep():
    assert "oracle" in AGENTS and "oracle" not in DEFAULT_AGENTS
    cache = SafetyCache()
    episode = Episode("oracle", seed=0, conditions=Conditions(duration=1.0))
    first = run_episode(episode, cache)
    again = run_episode(episode, cache)  # the built oracle, pointed at the new env
    assert cache.built == 1
    np.testing.assert_array_equal(first.states, again.states)
    assert first.summary()["solver_failures"] == 0
    grid = build_grid({"method": ["oracle", "rcbf"], "duration": 1.0})
    config = grid.cells[0].config()
    assert (config["method"], config["agent"], config["cbf"]) == ("oracle", "oracle", None)


def test_installed_console_script_runs_compare_with_the_oracle(tmp_path):
    exe = shutil.which("auv-safe")
    assert exe is not None, "the auv-safe console script is not installed"
    out = tmp_path / "compare"
    done = subprocess.run(
        [exe, "compare", "--agents", "oracle", "--seeds", "0", "--duration", "5",
         "--no-progress", "--out", str(out)],
        capture_output=True, text=True, timeout=300, env=dict(os.environ, MPLBACKEND="Agg"),
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    (run,) = json.loads((out / "results.json").read_text())["runs"]
    assert run["agent"] == "oracle" and not run["collided"] and run["solver_failures"] == 0
    assert "| oracle |" in (out / "table.md").read_text()
