"""Recording a filtered episode that collided, and replaying it to the same steps
(``benchmarks/record_collisions.py``, ``benchmarks/replay_filter_episode.py``)."""

from __future__ import annotations

import sys
from pathlib import Path

import gymnasium as gym
import pytest

from agents.episode import load_scenario
from agents.scripted import GoToGoalPolicy
from safety import SafetyFilter
from safety.mpc import MPCConfig

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from record_collisions import Enough, recording  # noqa: E402
from replay_filter_episode import load_episode, replay  # noqa: E402

ENV = {
    "terminate_on_goal": True,
    "terminate_on_collision": True,
    "disturbance": "paper",
    "disturbance_scale": 1.5,
    "max_episode_steps": None,
    "speed_max": None,
}
"""Go-to-goal behind rcbf on ``random:37`` at 1.5x: driven into a sphere within 10 s."""


def test_a_recorded_collision_replays_to_the_same_steps(tmp_path):
    scenario = load_scenario("random:37")
    kwargs = {k: v for k, v in ENV.items() if v is not None and k != "speed_max"}
    filtered = SafetyFilter(gym.make("AUVObstacle-v0", **kwargs), "rcbf")
    policy = GoToGoalPolicy(filtered)
    clearances = []
    with recording(tmp_path, 2, ENV, "test") as written:
        filtered.reset(seed=0)  # then an unseeded reset: the generator's state is recorded
        obs, info = filtered.reset(options={"scenario": scenario})
        terminated = truncated = False
        while not (terminated or truncated):
            obs, _, terminated, truncated, info = filtered.step(policy.predict(obs)[0])
            clearances.append(info["min_clearance"])
        assert [p.name for p in written] == ["episode_1.npz"]
        obs, _ = filtered.reset(seed=0)  # a seeded episode that collides too: the last
        with pytest.raises(Enough):
            while True:
                obs, *_ = filtered.step(policy.predict(obs)[0])
        assert [p.name for p in written] == ["episode_1.npz", "episode_2.npz"]
    assert load_episode(written[1]).seed == 0
    assert SafetyFilter.step.__name__ == "step"  # the recorder is off again
    episode = load_episode(written[0])
    assert episode.scenario == scenario and episode.method == "rcbf" and episode.seed is None
    assert episode.rng_state is not None and len(episode.proposals) == len(clearances)
    assert min(clearances) < 0.0
    out, *_ = replay(episode, "rcbf", MPCConfig())
    assert out["least clearance (m)"] == min(clearances)  # the same steps, to the bit
