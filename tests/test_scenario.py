"""Scenarios: validation, data round trips, random layouts."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from auv_gym.env import AUVObstacleEnv
from auv_gym.scenario import (
    SCENARIOS,
    RandomLayout,
    Scenario,
    Sphere,
    make_scenario,
    random_scenario,
)

BASE = {
    "name": "t",
    "start": (0.0, 0.0, 0.0, 0.0),
    "goal": (5.0, 0.0, 0.0),
    "goal_heading": 0.0,
    "obstacles": [{"center": (2.5, 0.0, 0.0), "radius": 1.0}],
}


def _with(**changes) -> dict:
    d = dict(BASE)
    d.update(changes)
    return d


def test_goal_inside_obstacle() -> None:
    bad = _with(
        obstacles=[
            {"center": (2.5, 0.0, 0.0), "radius": 1.0},
            {"center": (5.0, 0.2, 0.0), "radius": 0.5},
        ]
    )
    with pytest.raises(ValueError, match=r"goal .* lies inside obstacle 1"):
        Scenario.from_dict(bad)


def test_start_inside_obstacle() -> None:
    bad = _with(obstacles=[{"center": (0.3, 0.0, 0.0), "radius": 0.5}])
    with pytest.raises(ValueError, match=r"start .* lies inside obstacle 0"):
        Scenario.from_dict(bad)


def test_start_too_close_to_obstacle() -> None:
    bad = _with(obstacles=[{"center": (0.55, 0.0, 0.0), "radius": 0.5}])
    with pytest.raises(ValueError, match=r"start .* too close to obstacle 0"):
        Scenario.from_dict(bad)


@pytest.mark.parametrize("radius", [-1.0, 0.0, float("nan")])
def test_bad_radius(radius: float) -> None:
    with pytest.raises(ValueError, match="obstacle radius must be positive"):
        Sphere((1.0, 2.0, 3.0), radius)
    with pytest.raises(ValueError, match="obstacle radius must be positive"):
        Scenario.from_dict(_with(obstacles=[{"center": (2.5, 0, 0), "radius": radius}]))


def test_bad_centre_and_start() -> None:
    with pytest.raises(ValueError, match="obstacle centre must be 3 finite numbers"):
        Sphere((1.0, 2.0), 1.0)
    with pytest.raises(ValueError, match="start must be 4 finite numbers"):
        Scenario.from_dict(_with(start=(0.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match="goal must be 3 finite numbers"):
        Scenario.from_dict(_with(goal=(0.0, math.inf, 0.0)))


def test_unknown_and_missing_keys() -> None:
    with pytest.raises(ValueError, match=r"unknown scenario keys \['colour'\]"):
        Scenario.from_dict(_with(colour="red"))
    d = dict(BASE)
    del d["goal"]
    with pytest.raises(ValueError, match=r"missing \['goal'\]"):
        Scenario.from_dict(d)


def test_unknown_scenario_name_lists_choices() -> None:
    with pytest.raises(ValueError, match="unknown scenario 'reef'") as err:
        make_scenario("reef")
    for name in [*SCENARIOS, "random"]:
        assert name in str(err.value)


def test_named_scenarios() -> None:
    paper = make_scenario("paper")
    assert paper == make_scenario("sandwich")
    assert len(paper.obstacles) == 4
    assert math.dist(paper.start[:3], paper.goal) == pytest.approx(8.0, abs=1e-3)
    # B sits 5 cm from the surfaces of O1 and O4
    clear = np.linalg.norm(paper.centers - np.array(paper.goal), axis=1) - paper.radii
    assert clear[0] == pytest.approx(0.05, abs=2e-3) and clear[3] == pytest.approx(0.05, abs=2e-3)
    assert make_scenario("diagonal").goal == (8.0, 8.0, 4.0)


def test_dict_round_trip() -> None:
    for name in ("paper", "diagonal"):
        s = make_scenario(name)
        d = s.to_dict()
        assert Scenario.from_dict(d) == s
        assert make_scenario(d) == s
        json.dumps(d)  # plain data


def test_from_dict_defaults() -> None:
    d = {k: v for k, v in BASE.items() if k not in ("name", "goal_heading")}
    s = Scenario.from_dict(d)
    assert s.name == "custom" and s.goal_heading == 0.0 and s.duration == 120.0


def test_json_and_yaml_files(tmp_path) -> None:
    s = make_scenario("paper")
    data = s.to_dict()
    del data["name"]
    path_json = tmp_path / "layout.json"
    path_json.write_text(json.dumps(data))
    path_yaml = tmp_path / "layout.yaml"
    yaml_data = json.loads(json.dumps(data))  # tuples as lists, as a person would write them
    path_yaml.write_text(yaml.safe_dump(yaml_data))
    from_json = Scenario.from_file(path_json)
    from_yaml = make_scenario(str(path_yaml))
    assert from_json.name == "layout" and from_yaml.name == "layout"
    for loaded in (from_json, from_yaml):
        assert loaded.obstacles == s.obstacles
        assert loaded.start == s.start and loaded.goal == s.goal
    env = AUVObstacleEnv(scenario=path_json)
    env.reset(seed=0)
    assert env.scenario == from_json
    with pytest.raises(FileNotFoundError, match="does not exist"):
        Scenario.from_file(tmp_path / "missing.json")


def test_random_scenarios_reproducible_and_valid() -> None:
    layouts = []
    for seed in range(50):
        a = random_scenario(np.random.default_rng(seed))
        b = random_scenario(np.random.default_rng(seed))
        assert a == b
        assert len(a.obstacles) == 4
        assert math.dist(a.start[:3], a.goal) == pytest.approx(8.0)
        for point in (np.array(a.start[:3]), np.array(a.goal)):
            assert np.all(np.linalg.norm(a.centers - point, axis=1) - a.radii >= 0.5 - 1e-12)
        assert np.all((a.radii >= 0.4) & (a.radii <= 1.0))
        d = np.linalg.norm(a.centers[:, None] - a.centers[None], axis=-1)
        gap = d - a.radii[:, None] - a.radii[None] + np.eye(4) * 10
        assert np.all(gap >= 0.3 - 1e-12)
        layouts.append(a.goal)
    assert len(set(layouts)) == 50


def test_random_scenario_arguments() -> None:
    with pytest.raises(ValueError, match="n_obstacles"):
        random_scenario(np.random.default_rng(0), n_obstacles=-1)
    with pytest.raises(ValueError, match="radius_range"):
        RandomLayout(radius_range=(1.0, 0.5))
    with pytest.raises(ValueError, match="extent"):
        RandomLayout(extent=-1.0)
    wide = random_scenario(np.random.default_rng(0), 3, RandomLayout(extent=12.0, duration=60.0))
    assert math.dist(wide.start[:3], wide.goal) == pytest.approx(12.0)
    assert wide.duration == 60.0 and len(wide.obstacles) == 3
    with pytest.raises(ValueError, match="needs an rng"):
        make_scenario("random")
    assert len(random_scenario(np.random.default_rng(0), n_obstacles=0).obstacles) == 0


def test_env_random_scenario_per_seed() -> None:
    env = AUVObstacleEnv(scenario="random")
    _, info0 = env.reset(seed=0)
    _, info1 = env.reset(seed=1)
    _, info0b = env.reset(seed=0)
    assert info0["scenario"] != info1["scenario"]
    assert info0["scenario"] == info0b["scenario"]
    np.testing.assert_array_equal(info0["map"]["centers"], info0["scenario"].centers)
    _, info_next = env.reset()  # without a seed: the next draw of the same generator
    assert info_next["scenario"] != info0["scenario"]


def test_reset_option_switches_scenario() -> None:
    env = AUVObstacleEnv()
    _, info = env.reset(seed=0, options={"scenario": "diagonal"})
    assert info["scenario"].name == "diagonal"
    assert env.state[:3].tolist() == [0.0, 0.0, 0.0]
