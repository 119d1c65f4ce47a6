"""One description of an episode's conditions: the flags of paper and compare, the env it
makes, and the flat form the sweep's rows store."""

from __future__ import annotations

import pytest

from agents.cli import build_parser
from agents.episode import Conditions, Episode


@pytest.mark.parametrize("command", ["paper", "compare"])
def test_paper_and_compare_read_the_same_condition_flags(command):
    args = build_parser().parse_args(
        [command, "--scenario", "random", "--scenario-seed", "7", "--disturbance-scale", "1.5",
         "--duration", "5", "--mismatch", "inertia=1.2", "--solver", "ipopt", "--no-compile"]
    )  # fmt: skip
    assert Conditions.from_args(args) == Conditions(
        scenario="random:7",
        disturbance_scale=1.5,
        duration=5.0,
        mismatch=(("inertia", 1.2),),
        solver="ipopt",
        compile=False,
    )
    defaults = Conditions.from_args(build_parser().parse_args([command]))
    assert defaults == Conditions()


def test_a_random_scenario_without_its_seed_is_layout_0():
    args = build_parser().parse_args(["compare", "--scenario", "random"])
    assert Conditions.from_args(args).scenario == "random:0"


def test_a_mismatch_dict_is_checked_and_sorted():
    assert Conditions(mismatch={"inertia": 1.2, "damping": 0.8}).mismatch == (
        ("damping", 0.8),
        ("inertia", 1.2),
    )
    with pytest.raises(ValueError, match="unknown mismatch 'mass'"):
        Conditions(mismatch={"mass": 1.1})


def test_the_conditions_make_the_env():
    c = Conditions(scenario="random:3", disturbance_scale=0.5, duration=2.0, amplitude_scale=2.0)
    env = c.make_env(hold_at_goal=True)
    base = env.unwrapped
    assert env.spec.max_episode_steps == 40 and not base.terminate_on_goal
    assert base.scenario.name.startswith("random") and base.disturbance.scale == 0.5
    assert base.disturbance.base.amplitude == (40.0, 40.0, 20.0)
    env.close()
    with pytest.raises(ValueError, match="apply to the 'paper' current only"):
        Conditions(disturbance="constant", omega=0.1).make_env()


def test_an_episode_flattens_its_conditions_for_the_rows():
    episode = Episode("mpc", "cbf", 3, Conditions(scenario="diagonal", duration=4.0))
    flat = episode.flat()
    assert flat["agent"] == "mpc" and flat["seed"] == 3 and "conditions" not in flat
    assert flat["scenario"] == "diagonal" and flat["duration"] == 4.0 and flat["solver"] == "rti"
