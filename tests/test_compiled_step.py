"""The compiled filter step (one C call a step) against the Python reference, in closed loop.

Each test runs the same filtered episode twice, once per path (``MPCConfig(step=...)``), and
compares every entry of ``info["filter"]`` at every step: numbers to 1e-12 (relative to
tau_max for the actions and inputs, absolute for the estimates), everything else exactly.
The QP solver's iteration counts agree except on a few soft-form QPs (the slack form is
nearly degenerate, and the last-bit differences between two builds of DAQP take it along
another active-set path to the same solution): they are held equal on 98 % of the steps.
The first run builds each method's C library (about a minute, then cached).
"""

from __future__ import annotations

import copy
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

import auv_gym  # noqa: F401
from agents.scripted import GoToGoalPolicy
from auv_gym.scenario import Scenario, random_scenario
from safety import MPCConfig, SafetyFilter
from safety.compiled.controller import CompiledController
from safety.controller import SafetyController

TOL = 2e-12
"""On the default scenario; 1e-10 where the thrust cannot hold the vehicle (see below)."""
EXACT = ("status", "success", "fallback", "soft", "slots", "slot_overflow", "intervened",
         "failures", "interventions", "slot_overflows", "method", "mpc_iterations",
         "warning")  # fmt: skip
TIMES = ("solve_time", "mhe_time", "mpc_time")
COUNTS = ("qp_iterations",)


def filtered(step: str, method: str, scenario=None) -> SafetyFilter:
    kwargs = {} if scenario is None else {"scenario": scenario}
    return SafetyFilter(gym.make("AUVObstacle-v0", **kwargs), method, MPCConfig(step=step))


def run(env: SafetyFilter, steps: int, proposals=None, seed: int = 0) -> list[dict]:
    """``steps`` filtered steps: the go-to-goal law's proposals, or the given ones."""
    obs, _ = env.reset(seed=seed)
    policy = GoToGoalPolicy(env)
    infos = []
    for k in range(steps):
        action = policy.predict(obs)[0] if proposals is None else proposals[k]
        obs, reward, terminated, truncated, info = env.step(action)
        infos.append({**info["filter"], "obs": obs, "reward": reward})
        if terminated or truncated:
            break
    return infos


def assert_same(reference: list[dict], compiled: list[dict], tol: float = TOL) -> dict[str, float]:
    """Every step's filter info alike; returns the largest difference per numeric key."""
    assert len(reference) == len(compiled)
    worst: dict[str, float] = {}
    for k, (a, b) in enumerate(zip(reference, compiled, strict=True)):
        assert a.keys() == b.keys()
        for key in a:
            if key in TIMES or key in COUNTS:
                continue
            if key in EXACT or a[key] is None or isinstance(a[key], str):
                assert np.array_equal(a[key], b[key]), (k, key, a[key], b[key])
                continue
            diff = float(np.max(np.abs(np.asarray(a[key], float) - np.asarray(b[key], float)),
                                initial=0.0))  # fmt: skip
            worst[key] = max(worst.get(key, 0.0), diff)
            assert diff <= tol * max(1.0, float(np.max(np.abs(a[key]), initial=0.0))), (k, key)
    same = [
        a["qp_iterations"] == b["qp_iterations"] for a, b in zip(reference, compiled, strict=True)
    ]
    assert np.mean(same) >= 0.98
    return worst


@pytest.mark.parametrize("method", ["rcbf", "dcbf:0.05"])
def test_the_default_scenario_closed_loop_matches_the_python_step(method):
    reference = run(filtered("python", method), 600)
    env = filtered("compiled", method)
    compiled = run(env, 600)
    assert isinstance(env.controller, CompiledController)
    worst = assert_same(reference, compiled)
    assert worst["applied"] <= TOL and worst["x_hat"] <= TOL and worst["e_h"] <= TOL
    assert sum(i["intervened"] for i in reference) > 10  # the filter worked on this loop


@pytest.mark.parametrize(("method", "steps"), [("rcbf", 300), ("cbf", 560)])
def test_rows_that_cannot_hold_take_the_soft_form_alike(method, steps):
    """Layout random:93 at 1.5x the current, where the thrust cannot hold the vehicle off a
    sphere: the hard rows become infeasible and the QP's slack form runs (the retry of
    safety.rti) on both paths alike."""
    scenario = random_scenario(np.random.default_rng(93), 4)

    def make(step):
        env = gym.make("AUVObstacle-v0", scenario=scenario, disturbance_scale=1.5)
        return SafetyFilter(env, method, MPCConfig(step=step))

    reference = run(make("python"), steps, seed=7)
    # the states agree to 1e-14; near the limits of thrust the QP's solution is sensitive
    # to them (up to 2e-11 of tau_max on the cbf loop)
    assert_same(reference, run(make("compiled"), steps, seed=7), tol=1e-10)
    assert sum(i["soft"] for i in reference) >= 5


def test_a_map_of_100_spheres_fills_the_slots_alike():
    """More obstacles than slots: the selection, the bounds of every sphere and the reach."""
    rng = np.random.default_rng(5)
    data = random_scenario(np.random.default_rng(1), 4).to_dict()
    extra = [{"center": list(rng.uniform(-6, 14, 3)), "radius": 0.3} for _ in range(96)]
    scenario = Scenario.from_dict({**data, "obstacles": data["obstacles"] + extra})
    reference = run(filtered("python", "rcbf", scenario), 150)
    compiled = run(filtered("compiled", "rcbf", scenario), 150)
    assert_same(reference, compiled)
    assert reference[-1]["e_h"].shape == (100,)


def test_random_proposals_with_a_pickled_copy_midway():
    """A pickled and a deep-copied compiled filter carry on exactly as the original."""
    rng = np.random.default_rng(3)
    proposals = rng.uniform(-1, 1, (80, 4)).astype(np.float32)
    reference = run(filtered("python", "rcbf"), 80, proposals, seed=3)
    env = filtered("compiled", "rcbf")
    first = run(env, 40, proposals, seed=3)
    clone, twin = pickle.loads(pickle.dumps(env)), copy.deepcopy(env)
    rest = [[], [], []]
    for action in proposals[40:]:
        for out, e in zip(rest, (env, clone, twin), strict=True):
            obs, reward, *_, info = e.step(action)
            out.append({**info["filter"], "obs": obs, "reward": reward})
    for out in rest:
        assert_same(reference, first + out)


def test_uncovered_problems_run_the_python_step():
    """ipopt (and any method or cost the C step does not cover) falls back: silently under
    "auto", with the reason under "compiled"."""
    env = SafetyFilter(gym.make("AUVObstacle-v0"), "cbf", MPCConfig(solver="ipopt"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.reset(seed=0)
    assert type(env.controller) is SafetyController
    env = SafetyFilter(
        gym.make("AUVObstacle-v0"), "cbf", MPCConfig(solver="ipopt", step="compiled")
    )
    with pytest.warns(RuntimeWarning, match="runs the RTI solver"):
        env.reset(seed=0)
    assert type(env.controller) is SafetyController
    with pytest.raises(ValueError, match="unknown step"):
        MPCConfig(step="fortran")
    env = SafetyFilter(
        gym.make("AUVObstacle-v0"), "rcbf", MPCConfig(repair_iterations=2, step="compiled")
    )
    with pytest.warns(RuntimeWarning, match="no repair iterations"):
        env.reset(seed=0)
    assert type(env.controller) is SafetyController


def test_failed_solves_fall_back_alike():
    """Ten proposals of NaN (the controller takes what it is given; the filter would refuse
    them): the QP fails, the shifted plan is applied while it lasts, then the braking input,
    and the filter recovers afterwards, on both paths alike."""
    from safety.controller import Task
    from safety.mpc import ProblemSpec

    def loop(cls) -> list:
        env = gym.make("AUVObstacle-v0")
        base = env.unwrapped
        obs, info = env.reset(seed=0)
        ctrl = cls(ProblemSpec(base.vehicle, base.dt, "rcbf", "filter", base.bounds))
        ctrl.reset(info["measurement"], Task.from_info(info))
        policy, tau_max, steps = GoToGoalPolicy(env), base.bounds.tau_max_array, []
        for k in range(70):
            a = policy.predict(obs)[0].astype(float) * (np.nan if 40 <= k < 50 else 1.0)
            st = ctrl.step(info["measurement"], u_prop=a * tau_max, u_applied=info["tau"])
            steps.append(st)
            obs, *_, info = env.step(np.nan_to_num(st.tau / tau_max).astype(np.float32))
        return steps

    reference, compiled = loop(SafetyController), loop(CompiledController)
    fallbacks = [st.fallback for st in reference]
    assert fallbacks[40:50] == ["shifted_plan"] * 7 + ["brake"] * 3
    assert fallbacks[55:] == [None] * 15
    for a, b in zip(reference, compiled, strict=True):
        assert (a.status, a.fallback, a.success) == (b.status, b.fallback, b.success)
        np.testing.assert_allclose(a.tau, b.tau, rtol=0, atol=TOL * 20)
        np.testing.assert_allclose(a.estimate.x_hat, b.estimate.x_hat, rtol=0, atol=TOL)
