"""The safety layer: safety functions, CBF rows, MHE, MPC, controller fallbacks."""

from __future__ import annotations

import casadi as ca
import gymnasium as gym
import numpy as np
import pytest

import auv_gym  # noqa: F401
from agents.mpc_policy import MPCPolicy
from auv_gym.dynamics import casadi_control_affine, rotation_J
from auv_gym.params import BLUEROV2_HEAVY
from safety.cbf import (
    CBFSpec,
    cbf_row,
    dcbf_row,
    kappa,
    rcbf_row,
    safety_function,
    safety_gradient,
)
from safety.controller import SafetyController
from safety.mhe import MHE, MHEConfig
from safety.mpc import MPCConfig, SafeMPC

RNG = np.random.default_rng(1234)


# --- safety functions and CBF rows --------------------------------------------------------


def test_gradient_matches_finite_differences():
    for _ in range(20):
        x = RNG.normal(size=8) * 3
        c, r = RNG.normal(size=3) * 2, RNG.uniform(0.3, 2.0)
        grad = safety_gradient(x, c)
        eps = 1e-6
        fd = np.array(
            [
                (
                    safety_function((x + eps * e)[:3], c, r)
                    - safety_function((x - eps * e)[:3], c, r)
                )
                / (2 * eps)
                for e in np.eye(8)
            ]
        )
        np.testing.assert_allclose(grad, fd, atol=1e-6)
        assert np.all(grad[3:] == 0.0), "h depends on position only"


def test_gradient_is_orthogonal_to_input_matrix():
    FG = casadi_control_affine(BLUEROV2_HEAVY)
    for _ in range(10):
        x = RNG.normal(size=8)
        _, g, _ = FG(x)
        np.testing.assert_allclose(safety_gradient(x, RNG.normal(size=3)) @ np.asarray(g), 0.0)


def test_casadi_and_numpy_safety_function_agree():
    p, c = ca.SX.sym("p", 3), ca.SX.sym("c", 3)
    f = ca.Function("h", [p, c], [safety_function(p, c, 0.7)])
    for _ in range(10):
        pv, cv = RNG.normal(size=3), RNG.normal(size=3)
        assert float(f(pv, cv)) == pytest.approx(safety_function(pv, cv, 0.7), rel=1e-12)


def test_cbf_row_equals_eq15():
    FG = casadi_control_affine(BLUEROV2_HEAVY)
    for _ in range(10):
        x, u = RNG.normal(size=8), RNG.normal(size=4) * 5
        c, r = RNG.normal(size=3), 0.8
        f, g, _ = (np.asarray(v) for v in FG(x))
        xdot = f.ravel() + g @ u
        h = np.sum((x[:3] - c) ** 2) - r**2
        expected = 2 * (x[:3] - c) @ xdot[:3] + h  # grad h^T (f + g u) + kappa(h), kappa = id
        assert cbf_row(x, xdot, c, r) == pytest.approx(expected, rel=1e-12)


def test_dcbf_row_equals_eq17():
    for gamma in (0.01, 0.05, 0.1, 1.0):
        x0, x1 = RNG.normal(size=8), RNG.normal(size=8)
        c, r = RNG.normal(size=3), 0.5
        h0 = np.sum((x0[:3] - c) ** 2) - r**2
        h1 = np.sum((x1[:3] - c) ** 2) - r**2
        assert dcbf_row(x0, x1, c, r, gamma) == pytest.approx((h1 - h0) + gamma * h0)


def test_rcbf_row_equals_eq25_with_odd_powers():
    for _ in range(10):
        x, xi = RNG.normal(size=8), RNG.normal(size=8)
        c, r = RNG.normal(size=3), 0.9
        e_h, e_g = RNG.uniform(0, 0.3), RNG.uniform(0, 0.3)
        alpha = (1.0, 1.0)
        h = np.sum((x[:3] - c) ** 2) - r**2
        s = h - e_h
        expected = 2 * (x[:3] - c) @ xi[:3] + (s + s**3) - np.linalg.norm(xi) * e_g
        assert rcbf_row(x, xi, c, r, e_h, e_g, alpha, norm_eps=0.0) == pytest.approx(expected)
    # with e = 0 and alpha = (1,) the robust row reduces to the nominal one
    x, xi = RNG.normal(size=8), RNG.normal(size=8)
    assert rcbf_row(x, xi, c, r, 0.0, 0.0, (1.0,), norm_eps=0.0) == pytest.approx(
        cbf_row(x, xi, c, r)
    )


def test_kappa_is_odd_and_increasing():
    s = np.linspace(-3, 3, 61)
    k = kappa(s, (1.0, 1.0))
    np.testing.assert_allclose(k, -kappa(-s, (1.0, 1.0)))
    assert np.all(np.diff(k) > 0)


def test_cbf_spec_parsing_and_errors():
    assert CBFSpec.parse("dcbf:0.05").gamma == 0.05
    assert CBFSpec.parse("rcbf").robust
    assert CBFSpec.parse("dcbf:0.05").label == "dcbf:0.05"
    with pytest.raises(ValueError, match="unknown CBF method"):
        CBFSpec.parse("qp")
    with pytest.raises(ValueError, match="gamma"):
        CBFSpec.parse("dcbf:1.5")
    with pytest.raises(ValueError, match="takes no argument"):
        CBFSpec.parse("rcbf:2")


# --- MHE -----------------------------------------------------------------------------------


def _mhe_run(scale: float, steps: int = 400, seed: int = 0):
    env = gym.make("AUVObstacle-v0", disturbance_scale=scale, terminate_on_goal=False).unwrapped
    _, info = env.reset(seed=seed)
    mhe = MHE(env.vehicle, env.dt, 4, MHEConfig(e_h_floor=0.0))
    mhe.reset(info["measurement"])
    c, r = env.safety_map()
    m_inv = 1.0 / env.vehicle.inertia_diag
    errs, truth, e_h, e_g, x_err = [], [], [], [], []
    for k in range(steps):
        a = np.array([0.3 * np.sin(0.02 * k), 0.3 * np.cos(0.015 * k), 0.1, 0.05])
        p = np.asarray(env.disturbance.force(env.t + 0.5 * env.dt))
        _, _, _, _, info = env.step(a)
        est = mhe.update(info["measurement"], info["tau"], c, r)
        J = rotation_J(info["state"][3])
        d_true = J @ (m_inv * (J.T @ p))
        if k >= 2 * mhe.config.horizon:
            errs.append(est.w_f[4:8] - d_true)
            truth.append(d_true)
            x_err.append(est.x_hat - info["state"])
        e_h.append(est.e_h)
        e_g.append(est.e_grad)
    return (np.array(errs), np.array(truth), np.array(e_h), np.array(e_g), np.array(x_err))


def test_mhe_tracks_the_true_perturbation():
    errs, truth, e_h, e_g, x_err = _mhe_run(1.0)
    amplitude = np.abs(truth[:, :3]).max(axis=0)  # x, y, z of the sinusoid (m/s^2)
    rms = np.sqrt((errs[:, :3] ** 2).mean(axis=0))
    assert np.all(amplitude > 0.3)
    assert np.all(rms < amplitude / 5), (rms, amplitude)
    # the state estimate (velocities are not measured) is accurate too
    assert np.sqrt((x_err[:, 4:7] ** 2).mean()) < 5e-3


def test_mhe_bounds_are_nonnegative_and_grow_with_the_disturbance():
    _, _, e_h_small, e_g_small, _ = _mhe_run(0.5, steps=300)
    _, _, e_h_big, e_g_big, _ = _mhe_run(2.0, steps=300)
    for arr in (e_h_small, e_g_small, e_h_big, e_g_big):
        assert np.all(arr >= 0.0)
    assert np.median(e_h_big) > 1.5 * np.median(e_h_small)
    assert np.median(e_g_big) > 1.5 * np.median(e_g_small)


# --- MPC and controller -------------------------------------------------------------------


def _scenario_env(**kw):
    return gym.make("AUVObstacle-v0", terminate_on_goal=False, **kw).unwrapped


@pytest.mark.parametrize("method", ["cbf", "dcbf:0.1", "rcbf"])
def test_mpc_respects_input_bounds_exactly(method):
    env = _scenario_env()
    _, info = env.reset(seed=0)
    ctrl = SafetyController(env.vehicle, env.dt, 4, method, bounds=env.bounds)
    c, r = env.safety_map()
    ctrl.reset(info["measurement"], env.scenario.goal, env.scenario.goal_heading, c, r)
    tau_max = env.bounds.tau_max_array
    saturated = 0
    for _ in range(60):
        step = ctrl.step(env.last_measurement, u_applied=env.last_tau)
        assert np.all(np.abs(step.tau) <= tau_max)  # what is applied: exactly within
        assert np.all(np.abs(step.solution.U) <= tau_max[:, None] * (1 + 1e-6))  # the plan
        saturated += np.any(np.isclose(np.abs(step.tau), tau_max, atol=1e-6))
        env.step(step.tau / tau_max)
    assert saturated > 0, "the goal is far: some input should sit on its bound"
    assert ctrl.failures == 0


def test_solver_failure_falls_back_and_is_counted():
    env = _scenario_env()
    _, info = env.reset(seed=0)
    cfg = MPCConfig(max_iterations=1)  # ipopt stops after one iteration: a failure each step
    ctrl = SafetyController(env.vehicle, env.dt, 4, "rcbf", bounds=env.bounds, mpc_config=cfg)
    c, r = env.safety_map()
    ctrl.reset(info["measurement"], env.scenario.goal, env.scenario.goal_heading, c, r)
    fallbacks = set()
    for _ in range(20):
        step = ctrl.step(env.last_measurement, u_applied=env.last_tau)
        assert not step.success
        fallbacks.add(step.fallback)
        assert np.all(np.abs(step.tau) <= env.bounds.tau_max_array)
        env.step(step.tau / env.bounds.tau_max_array)
    assert ctrl.failures == 20
    assert fallbacks == {"brake"}  # no feasible plan ever existed


def test_start_inside_an_obstacle_never_raises():
    scenario = {
        "start": [0.0, 0.0, 0.0, 0.0],
        "goal": [4.0, 0.0, 0.0],
        "obstacles": [{"center": [2.0, 0.0, 0.0], "radius": 0.5}],
    }
    env = gym.make("AUVObstacle-v0", scenario=scenario, terminate_on_goal=False).unwrapped
    env.reset(seed=0)
    # put the vehicle inside the obstacle by hand: the safety layer must cope
    env._state = [2.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    policy = MPCPolicy(env, "rcbf")
    env.last_measurement = np.array([2.1, 0.0, 0.0, 0.0])
    for _ in range(10):
        action, _ = policy.predict(None)
        assert action.shape == (4,) and np.all(np.abs(action) <= 1.0)
        env.step(action)
    step = policy.last_step
    assert step.success or step.fallback in ("shifted_plan", "brake")
    assert policy.controller.steps == 10


def test_controller_rejects_a_map_of_the_wrong_size():
    ctrl = SafetyController(BLUEROV2_HEAVY, 0.05, 2, "cbf")
    with pytest.raises(ValueError, match="built for 2 obstacles"):
        ctrl.reset(np.zeros(4), np.ones(3), 0.0, np.zeros((3, 3)), np.ones(3))


def test_mpc_prediction_uses_w_f_only_for_the_robust_variant():
    c, r = np.array([[10.0, 10.0, 10.0]]), np.array([0.5])
    w = np.zeros(8)
    w[4] = 0.5  # a known acceleration disturbance on x
    preds = {}
    for method in ("dcbf:0.1", "rcbf"):
        mpc = SafeMPC(BLUEROV2_HEAVY, 0.05, 1, method)
        sol = mpc.solve(np.zeros(8), np.zeros(3), 0.0, c, r, w, np.zeros(1), np.zeros(1))
        assert sol.success
        preds[method] = sol.X
    # the robust plan pushes against the drift it was told of; the nominal one sees none
    assert abs(preds["dcbf:0.1"][0, -1]) < 1e-3
    assert np.all(np.abs(preds["rcbf"][0, :]) < 5e-3)  # holds x = 0 against w
    rc = SafeMPC(BLUEROV2_HEAVY, 0.05, 1, "rcbf")
    u0 = rc.solve(np.zeros(8), np.zeros(3), 0.0, c, r, w, np.zeros(1), np.zeros(1)).u0
    assert u0[0] < -1.0, "the robust MPC opposes the estimated drift"


# --- closed loop: the paper's effect, in short ---------------------------------------------


def _min_clearance(method: str, disturbance: str, steps: int) -> np.ndarray:
    env = gym.make("AUVObstacle-v0", disturbance=disturbance, terminate_on_goal=False)
    policy = MPCPolicy(env, method)
    obs, info = env.reset(seed=0)
    worst = np.array(info["clearance"])
    for _ in range(steps):
        action, _ = policy.predict(obs)
        obs, _, _, _, info = env.step(action)
        worst = np.minimum(worst, info["clearance"])
    assert policy.controller.failures == 0
    return worst


def test_nominal_cbf_grazes_o2_and_robust_cbf_does_not():
    # passing O2 (index 1) in the first 20 s under the paper's disturbance
    assert _min_clearance("cbf", "paper", 400)[1] < 0.0
    assert _min_clearance("rcbf", "paper", 400)[1] > 0.0


def test_without_disturbance_nominal_cbf_is_safe():
    assert np.all(_min_clearance("cbf", "none", 400) > 0.0)
