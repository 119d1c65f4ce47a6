"""``auv-safe train``'s progress bars: each phase's bar counts to its own total, the decisions
PPO runs (whole rollouts), not past it (agents/ppo/progress.py)."""

from __future__ import annotations

import dataclasses

import pytest
from ppo_common import tiny_settings

import agents.ppo.progress
from agents.ppo.progress import phase_decisions


@pytest.mark.parametrize(
    "decisions, n_steps, n_envs, total",
    [
        (163, 256, 4, 1024),  # auv-safe train --timesteps 1024: 819 steps of pre-training / 5
        (41, 256, 4, 1024),  # and 205 behind the filter
        (1024, 256, 4, 1024),
        (1025, 256, 4, 2048),
        (1, 64, 2, 128),
    ],
)
def test_a_phase_runs_whole_rollouts(decisions, n_steps, n_envs, total):
    assert phase_decisions(decisions, n_steps, n_envs) == total


class _Bar:
    """Stands in for tqdm: records each bar's total and how far it counted."""

    made: list[_Bar] = []

    def __init__(self, total: int, desc: str, unit: str, **_: object) -> None:
        self.total, self.desc, self.unit, self.n, self.closed = total, desc, unit, 0, False
        _Bar.made.append(self)

    def update(self, n: int) -> None:
        self.n += n

    def close(self) -> None:
        self.closed = True


def test_each_phase_bar_counts_to_its_own_total(tmp_path, monkeypatch):
    from agents.ppo.trainer import train

    _Bar.made = []
    monkeypatch.setattr(agents.ppo.progress, "tqdm", _Bar)
    settings = dataclasses.replace(
        tiny_settings(tmp_path, use_filter=True),
        total_timesteps=1024,  # 819 steps = 163 decisions, then 205 = 41 (action repeat 5)
        action_repeat=5,
        pretrain_fraction=0.8,
        progress_bar=True,
        compile=False,
        checkpoint_freq=0,
    )
    model = train(settings)
    bars = [(b.desc, b.total, b.n, b.unit, b.closed) for b in _Bar.made]
    rollout = 64 * 2  # TINY_PPO's n_steps x 2 envs
    assert bars == [
        ("pre-training", 2 * rollout, 2 * rollout, "decision", True),
        ("behind the filter", rollout, rollout, "decision", True),
    ]
    import json

    saved = json.loads((model.parent / "settings.json").read_text())
    assert saved["policy_decisions"] == 3 * rollout  # what the bars counted is what PPO ran
