"""The safety layer: safety functions, CBF rows, MHE, MPC, controller fallbacks."""

from __future__ import annotations

import dataclasses

import casadi as ca
import gymnasium as gym
import numpy as np
import pytest

import auv_gym  # noqa: F401
from agents.mpc_policy import PLANNER_MPC, MPCPolicy
from auv_gym.dynamics import casadi_control_affine, disturbance_acceleration
from auv_gym.params import BLUEROV2_HEAVY
from safety.cbf import (
    CBFSpec,
    RobustObstacle,
    cbf_row,
    dcbf_row,
    kappa,
    rcbf_row,
    safety_function,
    safety_gradient,
)
from safety.controller import SafetyController, Task
from safety.mhe import MHE, MHEConfig
from safety.mpc import MPCConfig, MPCProblem, ProblemSpec, SafeMPC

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
        obstacle = RobustObstacle(c, r, e_h, e_g)
        assert rcbf_row(x, xi, obstacle, alpha) == pytest.approx(expected, rel=1e-9, abs=1e-9)
    # with e = 0 and alpha = (1,) the robust row reduces to the nominal one
    x, xi = RNG.normal(size=8), RNG.normal(size=8)
    assert rcbf_row(x, xi, RobustObstacle(c, r, 0.0, 0.0), (1.0,)) == pytest.approx(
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
    mhe = MHE(env.vehicle, env.dt, MHEConfig(e_h_floor=0.0))
    mhe.reset(info["measurement"])
    c, r = env.safety_map()
    errs, truth, e_h, e_g, x_err = [], [], [], [], []
    for k in range(steps):
        a = np.array([0.3 * np.sin(0.02 * k), 0.3 * np.cos(0.015 * k), 0.1, 0.05])
        _, _, _, _, info = env.step(a)
        est = mhe.update(info["measurement"], info["tau"], c, r)
        d_true = disturbance_acceleration(info["state"], info["disturbance"], env.vehicle)[0]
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


def test_mhe_refuses_an_empty_memory_or_no_iteration():
    for bad in (dict(bound_memory=0), dict(max_iterations=0)):
        with pytest.raises(ValueError, match=next(iter(bad))):
            MHE(BLUEROV2_HEAVY, 0.05, MHEConfig(**bad))


def test_one_gauss_newton_iteration_stays_on_the_converged_fit():
    # the default MHE takes one warm-started iteration per update; fed the same closed loop,
    # an MHE iterated to convergence must agree with it (the real-time form is an
    # approximation only while the window moves)
    env = gym.make("AUVObstacle-v0", terminate_on_goal=False).unwrapped
    _, info = env.reset(seed=0)
    c, r = env.safety_map()
    one = MHE(env.vehicle, env.dt)
    full = MHE(env.vehicle, env.dt, MHEConfig(max_iterations=20, tolerance=1e-14))
    assert one.config.max_iterations == 1
    for mhe in (one, full):
        mhe.reset(info["measurement"])
    dx, dw, iterations = [], [], []
    for k in range(300):
        a = np.array([0.6 * np.sin(0.03 * k), 0.5 * np.cos(0.02 * k), 0.2, 0.3 * np.sin(0.1 * k)])
        _, _, _, _, info = env.step(a)
        e1 = one.update(info["measurement"], info["tau"], c, r)
        e2 = full.update(info["measurement"], info["tau"], c, r)
        dx.append(np.abs(e1.x_hat - e2.x_hat).max())
        dw.append(np.abs(e1.w_f - e2.w_f).max())
        iterations.append(e2.iterations)
    assert max(iterations) > 1  # the converged fit did need more than one step
    assert max(dx) < 1e-3 and np.median(dx) < 1e-4, (max(dx), np.median(dx))
    assert max(dw) < 1e-2 and np.median(dw) < 1e-3, (max(dw), np.median(dw))


def test_mhe_bounds_are_nonnegative_and_grow_with_the_disturbance():
    _, _, e_h_small, e_g_small, _ = _mhe_run(0.5, steps=300)
    _, _, e_h_big, e_g_big, _ = _mhe_run(2.0, steps=300)
    for arr in (e_h_small, e_g_small, e_h_big, e_g_big):
        assert np.all(arr >= 0.0)
    assert np.median(e_h_big) > 1.5 * np.median(e_h_small)
    assert np.median(e_g_big) > 1.5 * np.median(e_g_small)


def test_mhe_bounds_equal_their_definition_for_every_obstacle():
    # (29d) by brute force: over the window, the largest |h(stage) - h(start)| and
    # |h(measured) - h(estimated)| per sphere, and the largest 2 ||stage - start||
    mhe = MHE(BLUEROV2_HEAVY, 0.05, MHEConfig(horizon=4, e_h_floor=0.0, bound_memory=1))
    mhe.reset(np.zeros(4))
    centers = RNG.normal(size=(7, 3)) * 3
    radii = RNG.uniform(0.2, 1.0, size=7)
    for k in range(6):
        y = np.array([0.02 * k, -0.01 * k, 0.005 * k, 0.01 * k]) + RNG.normal(size=4) * 1e-3
        est = mhe.update(y, np.array([20.0, -5.0, 3.0, 1.0]), centers, radii)
    X, S = (np.asarray(v) for v in mhe._trajectory.fn(mhe._z, mhe._U))
    Y = mhe._Y
    for n in range(7):
        devs = [
            abs(
                safety_function(S[0:3, 3 * i + j], centers[n], radii[n])
                - safety_function(X[0:3, i], centers[n], radii[n])
            )
            for i in range(4)
            for j in range(3)
        ]
        devs += [
            abs(
                safety_function(Y[0:3, i], centers[n], radii[n])
                - safety_function(X[0:3, i], centers[n], radii[n])
            )
            for i in range(5)
        ]
        assert est.e_h[n] == pytest.approx(max(devs), rel=1e-9, abs=1e-15)
    grads = [2 * np.linalg.norm(S[0:3, 3 * i + j] - X[0:3, i]) for i in range(4) for j in range(3)]
    np.testing.assert_allclose(est.e_grad, max(grads), rtol=1e-9)
    assert est.e_h.shape == (7,) and est.e_grad.shape == (7,)


# --- MPC and controller -------------------------------------------------------------------


def _scenario_env(**kw):
    return gym.make("AUVObstacle-v0", terminate_on_goal=False, **kw).unwrapped


def _controller(env, method, cost="track", **config) -> SafetyController:
    return SafetyController.for_env(env, method, cost, mpc_config=MPCConfig(**config))


@pytest.mark.parametrize(
    ("method", "solver"),
    [(m, "rti") for m in ("cbf", "dcbf:0.1", "rcbf")]
    + [("cbf", "ipopt")]
    + [pytest.param(m, "ipopt", marks=pytest.mark.slow) for m in ("dcbf:0.1", "rcbf")],
)  # the reference solver on every variant is slow (two more ipopt builds): cbf stays in CI
def test_mpc_respects_input_bounds_exactly(method, solver):
    env = _scenario_env()
    _, info = env.reset(seed=0)
    ctrl = _controller(env, method, solver=solver)
    ctrl.reset(info["measurement"], Task.from_info(info))
    tau_max = env.bounds.tau_max_array
    saturated = 0
    for _ in range(60):
        step = ctrl.step(info["measurement"], u_applied=info["tau"])
        assert np.all(np.abs(step.tau) <= tau_max)  # what is applied: exactly within
        assert np.all(np.abs(step.solution.U) <= tau_max[:, None] * (1 + 1e-6))  # the plan
        saturated += np.any(np.isclose(np.abs(step.tau), tau_max, atol=1e-6))
        _, _, _, _, info = env.step(step.tau / tau_max)
    assert saturated > 0, "the goal is far: some input should sit on its bound"
    assert ctrl.failures == 0


def test_ipopt_failure_falls_back_and_is_counted():
    env = _scenario_env()
    _, info = env.reset(seed=0)
    # ipopt stops after one iteration: a failure each step
    ctrl = _controller(env, "rcbf", solver="ipopt", max_iterations=1)
    ctrl.reset(info["measurement"], Task.from_info(info))
    fallbacks = set()
    for _ in range(20):
        step = ctrl.step(info["measurement"], u_applied=info["tau"])
        assert not step.success
        fallbacks.add(step.fallback)
        assert np.all(np.abs(step.tau) <= env.bounds.tau_max_array)
        _, _, _, _, info = env.step(step.tau / env.bounds.tau_max_array)
    assert ctrl.failures == 20
    assert fallbacks == {"brake"}  # no feasible plan ever existed


def test_rti_qp_failure_falls_back_to_the_shifted_plan(monkeypatch):
    import safety.rti

    env = _scenario_env()
    _, info = env.reset(seed=0)
    ctrl = _controller(env, "rcbf")
    ctrl.reset(info["measurement"], Task.from_info(info))
    tau_max = env.bounds.tau_max_array
    for _ in range(5):
        step = ctrl.step(info["measurement"], u_applied=info["tau"])
        _, _, _, _, info = env.step(step.tau / tau_max)
    plan = step.solution.U.copy()
    real_solve = safety.rti.daqp.solve

    def failing(*args, **kwargs):  # DAQP's iteration limit
        x, fval, _, extra = real_solve(*args, **kwargs)
        return x, fval, -4, extra

    monkeypatch.setattr(safety.rti.daqp, "solve", failing)
    steps = [ctrl.step(info["measurement"]) for _ in range(3)]
    assert [s.success for s in steps] == [False] * 3
    assert [s.fallback for s in steps] == ["shifted_plan"] * 3
    np.testing.assert_allclose(steps[0].tau, np.clip(plan[:, 1], -tau_max, tau_max))
    np.testing.assert_allclose(steps[2].tau, np.clip(plan[:, 3], -tau_max, tau_max))
    assert ctrl.failures == 3 and "qp -4" in steps[0].status
    monkeypatch.setattr(safety.rti.daqp, "solve", real_solve)
    recovered = ctrl.step(info["measurement"])  # a cold start after the failures
    assert recovered.success and recovered.fallback is None


@pytest.mark.parametrize(("iterations", "median", "p95"), [(1, 0.01, 0.10), (3, 1e-3, 5e-3)])
def test_rti_first_input_agrees_with_ipopt_on_a_closed_loop(iterations, median, p95):
    # the filter on a replay of the default scenario: RTI's first input against ipopt's
    # converged one, on the same estimates (ipopt drives the loop). With more Gauss-Newton
    # steps per step RTI converges to ipopt's solution (this needs the curvature of ||xi||
    # in its Hessian: without it the iteration cycles)
    env = _scenario_env()
    _, info = env.reset(seed=0)
    ref = _controller(env, "rcbf", "filter", solver="ipopt")
    rti = _controller(env, "rcbf", "filter", rti_iterations=iterations)
    for c in (ref, rti):
        c.reset(info["measurement"], Task.from_info(info))
    tau_max = env.bounds.tau_max_array
    diffs = []
    for k in range(300):
        prop = tau_max * np.array([0.8, 0.3 * np.sin(0.05 * k), 0.1, 0.2])
        a = ref.step(info["measurement"], u_prop=prop, u_applied=info["tau"])
        b = rti.step(info["measurement"], u_prop=prop, u_applied=info["tau"])
        assert a.success and b.success
        diffs.append(np.max(np.abs(a.tau - b.tau) / tau_max))
        _, _, _, _, info = env.step(a.tau / tau_max)
    diffs = np.array(diffs)
    assert np.median(diffs) <= median, np.median(diffs)
    assert np.percentile(diffs, 95) <= p95, np.percentile(diffs, 95)


def test_start_inside_an_obstacle_pushes_the_vehicle_out():
    # inside the sphere every robust row is violated: the QP needs its slacks, and the
    # projected input must drive the vehicle outwards (h increases)
    center, radius = np.array([2.0, 0.0, 0.0]), 0.5
    ctrl = SafetyController(ProblemSpec(BLUEROV2_HEAVY, 0.05, "rcbf", "filter"))
    y = np.array([2.1, 0.05, 0.0, 0.0])
    ctrl.reset(y, Task(np.array([4.0, 0.0, 0.0]), 0.0, [center], [radius]))
    env = gym.make(
        "AUVObstacle-v0",
        scenario={
            "start": [2.1, 0.05, 0.0, 0.0],
            "goal": [4.0, 0.0, 0.0],
            "obstacles": [{"center": [9.0, 9.0, 0.0], "radius": 0.5}],
        },
        terminate_on_goal=False,
    )
    _, info = env.reset(seed=0)
    tau_max = env.unwrapped.bounds.tau_max_array
    h = [safety_function(info["state"][:3], center, radius)]
    soft, surge = [], []
    for _ in range(20):
        # the proposal pushes towards the centre; the filter must overrule it
        step = ctrl.step(info["measurement"], u_prop=-tau_max * np.array([1, 0, 0, 0]))
        assert step.success
        soft.append(step.solution.soft)
        surge.append(step.tau[0])
        _, _, _, _, info = env.step(step.tau / tau_max)
        h.append(safety_function(info["state"][:3], center, radius))
    assert soft[0], "the hard rows are infeasible inside the sphere"
    assert surge[0] == pytest.approx(tau_max[0]), "full surge away from the centre"
    assert np.all(np.diff(h) > 0), "h rises at every step, whatever the proposal"
    assert h[-1] > h[0] + 0.05


def test_a_malformed_map_is_refused():
    with pytest.raises(ValueError, match="one radius per centre"):
        Task(goal=np.ones(3), goal_heading=0.0, centers=np.zeros((3, 3)), radii=[1.0])
    with pytest.raises(ValueError, match="cost must be one of"):
        ProblemSpec(BLUEROV2_HEAVY, 0.05, "rcbf", "projection")


def test_mpc_prediction_uses_w_f_only_for_the_robust_variant():
    w = np.zeros(8)
    w[4] = 0.5  # a known acceleration disturbance on x
    K = MPCConfig().obstacle_slots
    problem = MPCProblem(
        x0=np.zeros(8),
        goal=np.zeros(3),
        goal_heading=0.0,
        centers=np.tile([10.0, 10.0, 10.0], (K, 1)),
        radii=np.full(K, 0.5),
        active=np.r_[1.0, np.zeros(K - 1)],
        w_f=w,
        e_h=np.zeros(K),
        e_grad=np.zeros(K),
        u_prop=np.zeros(4),
    )
    for solver in ("rti", "ipopt"):
        preds = {}
        for method in ("dcbf:0.1", "rcbf"):
            config = MPCConfig(solver=solver)
            mpc = SafeMPC(ProblemSpec(BLUEROV2_HEAVY, 0.05, method, "track", config=config))
            sol = mpc.solve(problem)
            assert sol.success
            preds[method] = sol
        # the robust plan pushes against the drift it was told of; the nominal one sees none
        assert abs(preds["dcbf:0.1"].X[0, -1]) < 1e-3
        assert np.all(np.abs(preds["rcbf"].X[0, :]) < 5e-3)  # holds x = 0 against w
        assert preds["rcbf"].u0[0] < -1.0, "the robust MPC opposes the estimated drift"


# --- closed loop: the paper's effect, in short ---------------------------------------------


def _min_clearance(method: str, disturbance: str, steps: int, solver: str) -> np.ndarray:
    env = gym.make("AUVObstacle-v0", disturbance=disturbance, terminate_on_goal=False)
    policy = MPCPolicy(env, method, mpc_config=dataclasses.replace(PLANNER_MPC, solver=solver))
    obs, info = env.reset(seed=0)
    policy.reset(info)
    worst = np.array(info["clearance"])
    for _ in range(steps):
        action, _ = policy.predict(obs, info=info)
        obs, _, _, _, info = env.step(action)
        worst = np.minimum(worst, info["clearance"])
    assert policy.controller.failures == 0
    return worst


@pytest.mark.parametrize("solver", ["rti", pytest.param("ipopt", marks=pytest.mark.slow)])
def test_nominal_cbf_grazes_o2_and_robust_cbf_does_not(solver):
    # passing O2 (index 1) in the first 20 s under the paper's disturbance
    assert _min_clearance("cbf", "paper", 400, solver)[1] < 0.0
    assert _min_clearance("rcbf", "paper", 400, solver)[1] > 0.0


def test_without_disturbance_nominal_cbf_is_safe():
    assert np.all(_min_clearance("cbf", "none", 400, "rti") > 0.0)
