"""The look-ahead variant ``vrcbf``: its stage grid, the warm-start shift on it, the early
warning, and that the paper's variants keep their uniform grid exactly."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_gym.params import BLUEROV2_HEAVY
from safety.cbf import DEFAULT_LOOKAHEAD, CBFSpec
from safety.ocp import MAX_SUBSTEP, ProblemSpec

DT = 0.05


def spec(method: str, horizon: int = 8) -> ProblemSpec:
    from safety.ocp import MPCConfig

    return ProblemSpec(BLUEROV2_HEAVY, DT, method, "filter", config=MPCConfig(horizon=horizon))


def test_parse_vrcbf_and_its_lookahead():
    assert CBFSpec.parse("vrcbf") == CBFSpec("vrcbf", lookahead=DEFAULT_LOOKAHEAD)
    assert CBFSpec.parse("vrcbf:6").lookahead == 6.0
    assert CBFSpec.parse("vrcbf").label == "vrcbf"
    assert CBFSpec.parse("vrcbf:6").label == "vrcbf:6"
    assert CBFSpec.parse("vrcbf").robust and CBFSpec.parse("rcbf").robust
    assert not CBFSpec.parse("dcbf:0.1").robust


@pytest.mark.parametrize("text", ["vrcbf:0", "vrcbf:-2", "vrcbf:nan", "vrcbf:fast"])
def test_bad_lookahead_is_named(text):
    with pytest.raises(ValueError, match="bad method"):
        CBFSpec.parse(text)


@pytest.mark.parametrize("method", ["cbf", "dcbf:0.1", "rcbf"])
def test_paper_variants_keep_the_uniform_grid(method):
    s = spec(method)
    assert s.stage_durations == (DT,) * 8
    assert s.lookahead == 8 * DT
    # one stage on: the previous plan's stage k + 1, the last repeated (the shift of the
    # uniform grid the solvers always used)
    assert s.shift_index().tolist() == [1, 2, 3, 4, 5, 6, 7, 7]
    assert s.shift_nodes().tolist() == list(range(1, 9))
    assert [s.stage_at(k * DT) for k in range(9)] == [0, 1, 2, 3, 4, 5, 6, 7, None]


def test_only_the_filter_on_the_stretched_grid_repairs_by_default():
    from safety.ocp import REPAIR_ITERATIONS, MPCConfig

    for method in ("cbf", "dcbf:0.1", "rcbf", "dobcbf:0.1", "vrcbf:0.2"):  # the grid of dt
        assert spec(method).repair_iterations == 0
    assert spec("vrcbf").repair_iterations == REPAIR_ITERATIONS > 0
    planner = ProblemSpec(BLUEROV2_HEAVY, DT, "vrcbf", "track")
    assert planner.repair_iterations == 0  # the planner iterates twice a step instead
    chosen = ProblemSpec(
        BLUEROV2_HEAVY, DT, "rcbf", "filter", config=MPCConfig(repair_iterations=3)
    )
    assert chosen.repair_iterations == 3
    off = ProblemSpec(BLUEROV2_HEAVY, DT, "vrcbf", "filter", config=MPCConfig(repair_iterations=0))
    assert off.repair_iterations == 0
    with pytest.raises(ValueError, match="repair_iterations must be >= 0, got -1"):
        MPCConfig(repair_iterations=-1)


def test_vrcbf_grid_is_geometric_from_the_control_period_to_the_lookahead():
    durations = np.array(spec("vrcbf").stage_durations)
    assert durations[0] == DT  # the applied input is held over exactly the first stage
    assert math.isclose(durations.sum(), DEFAULT_LOOKAHEAD, rel_tol=1e-9)
    ratios = durations[1:] / durations[:-1]
    assert np.allclose(ratios, ratios[0]) and ratios[0] > 1
    assert math.isclose(sum(spec("vrcbf:6").stage_durations), 6.0, rel_tol=1e-9)
    # a look-ahead the uniform grid already covers leaves it uniform
    assert spec("vrcbf:0.2").stage_durations == (DT,) * 8
    assert MAX_SUBSTEP >= DT


def test_vrcbf_shift_takes_the_stage_that_covered_the_same_time():
    s = spec("vrcbf")
    durations = np.array(s.stage_durations)
    starts = np.r_[0.0, np.cumsum(durations)[:-1]]
    ends = np.cumsum(durations)
    for k, src in enumerate(s.shift_index()):
        t = starts[k] + DT  # stage k of the next plan starts one period later
        assert starts[src] - 1e-9 <= t < ends[src] + 1e-9 or src == len(durations) - 1
    nodes = np.r_[0.0, ends]
    for k, src in enumerate(s.shift_nodes()):
        assert nodes[src] >= nodes[k] + DT - 1e-9
        assert src == k + 1 or nodes[src - 1] < nodes[k] + DT - 1e-9
    assert s.stage_at(0.0) == 0 and s.stage_at(DT) == 1
    assert s.stage_at(DEFAULT_LOOKAHEAD + DT) is None


def test_vrcbf_rollout_matches_the_plant_model_over_long_stages():
    """The sub-stepped RK4 of a long stage is the same model as the control period's."""
    import casadi as ca

    from auv_gym.dynamics import casadi_discrete_model
    from safety.ocp import Parameters, StageModel

    s = spec("vrcbf")
    stage = StageModel(s, Parameters(s.config.obstacle_slots))
    x = np.array([0.0, 0.0, 0.0, 0.3, 0.4, -0.1, 0.05, 0.02])
    u = np.array([10.0, -5.0, 3.0, 0.5])
    k = len(s.stage_durations) - 1
    X = ca.SX.sym("x", 8)
    long_step = ca.Function("f", [X, stage.par.vector], [stage.step(X, u, k)])
    p = np.zeros(stage.par.size)
    coarse = np.asarray(long_step(x, p)).ravel()
    fine_model = casadi_discrete_model(BLUEROV2_HEAVY, 0.01)
    fine = x.copy()
    for _ in range(round(s.stage_durations[k] / 0.01)):
        fine = np.asarray(fine_model(fine, u, np.zeros(8))[0]).ravel()
    assert np.allclose(coarse, fine, atol=2e-3 * (1 + np.abs(fine)))


def test_the_forecast_parameter_is_appended_and_only_for_vrcbf():
    from safety.ocp import Parameters

    plain, forecast = Parameters(8), Parameters(8, forecast=True)
    assert forecast.size == plain.size + 8
    for name in ("x0", "goal", "centers", "w_f", "e_h", "u_prop", "heading_weight"):
        assert forecast._slices[name] == plain._slices[name]  # the layout others pack
    assert CBFSpec.parse("vrcbf").forecast
    assert not any(CBFSpec.parse(m).forecast for m in ("cbf", "dcbf:0.1", "rcbf", "dobcbf"))


def test_the_trend_of_w_f_is_the_least_squares_slope_of_the_last_second():
    from safety.controller import TREND_MAX, TREND_STEPS, SafetyController

    ctrl = SafetyController.__new__(SafetyController)  # the trend needs only its history
    ctrl.spec, ctrl._w_history = spec("vrcbf"), []
    slope = np.array([0.1, 0.0, 0.0, 0.0, 0.3, -0.2, 0.1, 0.4])
    rates = [ctrl._w_trend(1.0 + slope * k * DT) for k in range(TREND_STEPS + 5)]
    assert len(ctrl._w_history) == TREND_STEPS
    assert not np.any(rates[: TREND_STEPS - 1])  # no trend until the window is full
    # a linear w_f (plus an offset): the slope of the translational accelerations, exactly;
    # none for the rate part nor the yaw moment (noise)
    np.testing.assert_allclose(rates[-1], [0, 0, 0, 0, 0.3, -0.2, 0.1, 0], atol=1e-12)
    ctrl._w_history = []
    steep = np.array([0.0, 0, 0, 0, 50.0, -50.0, 0, 0])
    rate = [ctrl._w_trend(steep * k * DT) for k in range(TREND_STEPS)][-1]
    np.testing.assert_allclose(rate[4:6], [TREND_MAX, -TREND_MAX])  # a jump is not a trend


def test_the_command_lines_name_every_cbf_variant():
    from agents.episode import CBF_VARIANTS
    from safety.cbf import METHODS

    named = {v.strip().partition(":")[0].partition("[")[0] for v in CBF_VARIANTS.split(",")}
    assert named == set(METHODS)
