"""TrainSettings: the run name says what ran; the checks name the bad value."""

from __future__ import annotations

import pytest
from ppo_common import PLAIN

from agents.ppo.settings import TrainSettings


def test_run_name_says_what_ran():
    assert TrainSettings().run_name(1000) == "ppo_rcbf-filter_paper_s0_1000"  # the recipe
    plain = TrainSettings(**PLAIN)
    assert plain.run_name(9) == (
        "ppo_thrust_rcbf-filter_ip0_cbf0_fs1_ar1_ramp0_no-dir_rl0_rs0_vmaxplanner_pre0_gtol-scenario"
        "_wenv"
        "_paper_s0_9"
    )
    s = TrainSettings(use_filter=False, seed=3, residual=True, **PLAIN)
    assert s.run_name(5) == (
        "ppo_residual_no-filter_cbf0_ar1_ramp0_no-dir_rl0_rs0_gtol-scenario_wenv_paper_s3_5"
    )
    assert s.resolved_terminate_on_collision() is True
    assert TrainSettings().resolved_terminate_on_collision() is False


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
        (dict(intervention_end=-0.1), "intervention_end"),
        (dict(intervention_end=float("nan")), "intervention_end"),
        (dict(filtered_share=0.0), "filtered_share"),
        (dict(filtered_share=1.5), "filtered_share"),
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
    assert "_ie0.1_" in TrainSettings(intervention_end=0.1).run_name(10)
    assert "_ie" not in TrainSettings(intervention_end=0.1, use_filter=False).run_name(10)
    assert "_sr_" in TrainSettings(safe_reset=True).run_name(10)
    assert "_sr" not in TrainSettings(safe_reset=True, use_filter=False).run_name(10)
    assert "_fs1_" in TrainSettings(filtered_share=1.0).run_name(10)
