"""Obstacle slots: one built problem for every map, and the reach bound that makes it safe."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import auv_gym  # noqa: F401
from auv_gym.dynamics import casadi_discrete_model
from auv_gym.params import BLUEROV2_HEAVY, InputBounds
from auv_gym.scenario import random_scenario
from safety import SafetyFilter
from safety.controller import SafetyController, Task
from safety.mhe import MHEEstimate
from safety.mpc import MPCConfig, ProblemSpec
from safety.report import SafetyReport
from safety.slots import ReachBound, select_slots

DT = 0.05
RNG = np.random.default_rng(7)


def test_reach_bounds_every_motion_within_the_horizon():
    # bang-bang inputs from random states under a known constant disturbance: the vehicle
    # never moves farther in N dt than the bound says
    bounds = InputBounds()
    N = 8
    reach = ReachBound(BLUEROV2_HEAVY, bounds, N * DT)
    F = casadi_discrete_model(BLUEROV2_HEAVY, DT)
    tau_max = bounds.tau_max_array
    ratios = []
    for _ in range(200):
        x = np.r_[RNG.normal(size=3), RNG.uniform(-np.pi, np.pi), RNG.normal(size=4) * 0.3]
        w = np.r_[np.zeros(4), RNG.normal(size=4) * 0.2]
        bound = reach(x, w)
        sign = np.sign(RNG.normal(size=4))  # a corner of the input box, held
        xk = x.copy()
        for _ in range(N):
            if RNG.random() < 0.2:
                sign = np.sign(RNG.normal(size=4))
            xk = np.asarray(F(xk, sign * tau_max, w)[0]).ravel()
        moved = np.linalg.norm(xk[:3] - x[:3])
        ratios.append(moved / bound)
    assert max(ratios) <= 1.0, max(ratios)
    assert max(ratios) > 0.2, "the bound should not be vacuous"


def test_select_slots_takes_the_nearest_and_parks_the_rest():
    centers = RNG.uniform(-10, 10, size=(30, 3))
    radii = RNG.uniform(0.2, 1.0, size=30)
    e_h = RNG.uniform(0, 0.1, size=30)
    p = np.zeros(3)
    sel = select_slots(centers, radii, _estimate(p, e_h), 8, reach=0.1)
    clearance = np.linalg.norm(centers - p, axis=1) - np.sqrt(radii**2 + e_h)
    np.testing.assert_array_equal(sel.index, np.argsort(clearance)[:8])
    np.testing.assert_allclose(sel.centers, centers[sel.index])
    assert sel.nearest_left_out == pytest.approx(np.sort(clearance)[8])
    assert sel.overflow == (np.sort(clearance)[8] <= 0.1)
    few = select_slots(centers[:3], radii[:3], _estimate(p, e_h[:3]), 8, reach=1e9)
    np.testing.assert_array_equal(few.active, [1, 1, 1, 0, 0, 0, 0, 0])
    assert not few.overflow and few.nearest_left_out == np.inf
    assert np.all(np.linalg.norm(few.centers[3:] - p, axis=1) > 50), "empty slots far away"


def _estimate(position: np.ndarray, e_h: np.ndarray) -> MHEEstimate:
    n = e_h.shape[0]
    x = np.r_[position, np.zeros(5)]
    return MHEEstimate(x, np.zeros(8), e_h, np.zeros(n), 0.0, 1, 0.0, True)


def _map(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    centers = rng.uniform([1, -6, -3], [12, 6, 3], size=(n, 3))
    return centers, rng.uniform(0.2, 0.6, size=n)


def test_one_problem_serves_4_and_100_obstacles():
    ctrl = SafetyController(ProblemSpec(BLUEROV2_HEAVY, DT, "rcbf", "filter"))
    mpc, size = ctrl.mpc, dict(ctrl.mpc.size)
    tau_max = ctrl.bounds.tau_max_array
    for n in (4, 100, 0, 16):
        centers, radii = _map(n, seed=n)
        ctrl.reset(np.zeros(4), Task(np.array([14.0, 0, 0]), 0.0, centers, radii))
        for _ in range(5):
            step = ctrl.step(np.zeros(4), u_prop=tau_max * np.array([1, 0, 0, 0]))
            assert step.success
        assert ctrl.mpc is mpc and ctrl.mpc.size == size
        assert step.estimate.e_h.shape == (n,), "the MHE bounds every obstacle of the map"
        assert step.slots.index.shape == (min(n, 8),)
    assert size["rows"] == 8 * (6 + MPCConfig().obstacle_slots)


def test_a_crowd_within_reach_is_reported_as_overflow():
    # 12 small spheres around the start, all within reach: 8 slots cannot hold them
    angles = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    centers = np.c_[0.33 * np.cos(angles), 0.33 * np.sin(angles), np.zeros(12)]
    ctrl = SafetyController(ProblemSpec(BLUEROV2_HEAVY, DT, "rcbf", "filter"))
    ctrl.reset(np.zeros(4), Task(np.array([5.0, 0, 0]), 0.0, centers, np.full(12, 0.05)))
    step = ctrl.step(np.zeros(4))
    report = SafetyReport.from_step(step, "rcbf", InputBounds().tau_max_array)
    assert step.slots.overflow and report.slot_overflow and report.as_info()["slot_overflow"]
    assert ctrl.slot_overflows == 1


def test_filter_resets_to_new_layouts_without_rebuilding():
    env = SafetyFilter(gym.make("AUVObstacle-v0"), method="rcbf")
    env.reset(seed=0)
    controller = env.controller
    for n, seed in ((2, 1), (7, 2), (4, 3)):
        scenario = random_scenario(np.random.default_rng(seed), n_obstacles=n)
        _, info = env.reset(seed=seed, options={"scenario": scenario})
        assert env.controller is controller
        for _ in range(3):
            _, _, _, _, info = env.step(np.array([1.0, 0.0, 0.0, 0.0], np.float32))
        assert info["filter"]["e_h"].shape == (n,)
        assert info["filter"]["success"] and not info["filter"]["slot_overflow"]
        assert info["filter"]["predicted_path"].shape == (9, 3)


def test_a_live_filtered_env_pickles_and_its_copy_continues_identically():
    import copy
    import pickle

    env = SafetyFilter(gym.make("AUVObstacle-v0"), method="rcbf")
    env.reset(seed=3)
    action = np.array([0.8, 0.2, 0.0, 0.1], np.float32)
    for _ in range(30):
        env.step(action)
    clone = pickle.loads(pickle.dumps(env))  # the solvers are rebuilt, the state kept
    twin = copy.deepcopy(env)
    for _ in range(20):
        a = env.step(action)[4]["filter"]
        b = clone.step(action)[4]["filter"]
        c = twin.step(action)[4]["filter"]
        np.testing.assert_array_equal(a["applied"], b["applied"])
        np.testing.assert_array_equal(a["applied"], c["applied"])
        np.testing.assert_array_equal(a["x_hat"], b["x_hat"])
    assert clone.controller is not env.controller
