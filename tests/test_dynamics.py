"""The three evaluations of the model agree; the plant integrates it correctly."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from auv_gym.disturbances import (
    ConstantCurrent,
    NoDisturbance,
    ScaledDisturbance,
    SinusoidalDisturbance,
    SumDisturbance,
    make_disturbance,
)
from auv_gym.dynamics import (
    PlantConstants,
    body_to_earth,
    body_velocity,
    casadi_control_affine,
    casadi_discrete_model,
    casadi_dynamics,
    disturbance_acceleration,
    disturbance_force,
    earth_to_body,
    kinetic_energy,
    plant_step,
    rk4_step,
    rotation_J,
    ssa,
)
from auv_gym.params import BLUEROV2_HEAVY, NPS_AUV_RESCALED, VehicleParams, get_vehicle

PRESETS = [BLUEROV2_HEAVY, NPS_AUV_RESCALED]
ZERO_P = (0.0, 0.0, 0.0, 0.0)


def _random_cases(rng: np.random.Generator, n: int = 100):
    scale_x = np.array([5.0, 5.0, 3.0, math.pi, 0.5, 0.5, 0.3, 0.5])
    for _ in range(n):
        x = rng.uniform(-1.0, 1.0, 8) * scale_x
        tau = rng.uniform(-1.0, 1.0, 4) * np.array([20.0, 15.0, 20.0, 1.0])
        p = rng.normal(0.0, 10.0, 4)
        yield x, tau, p


def _zero_force(t: float) -> tuple[float, float, float, float]:
    return ZERO_P


@pytest.mark.parametrize("params", PRESETS, ids=lambda p: p.name)
def test_body_form_equals_control_affine_form(params: VehicleParams) -> None:
    F = casadi_dynamics(params)
    FG = casadi_control_affine(params)
    worst = 0.0
    for x, tau, p in _random_cases(np.random.default_rng(0)):
        body = np.asarray(F(x, tau, p)).ravel()
        f, g, d_map = (np.asarray(v) for v in FG(x))
        affine = f.ravel() + g @ tau + d_map @ p
        worst = max(worst, float(np.max(np.abs(body - affine))))
    assert worst < 1e-9


def test_rotation_helpers_are_eq_2() -> None:
    # rotation_J (numbers and symbols), earth_to_body and body_velocity are one J(psi)
    import casadi as ca

    rng = np.random.default_rng(7)
    psi_sym = ca.SX.sym("psi")
    J_sym = ca.Function("J", [psi_sym], [rotation_J(psi_sym)])
    X = rng.normal(size=(50, 8))
    for x in X:
        psi = float(x[3])
        J = rotation_J(psi)
        np.testing.assert_allclose(J @ J.T, np.eye(4), atol=1e-15)
        np.testing.assert_allclose(np.asarray(J_sym(psi)), J, atol=1e-15)
        c, s = math.cos(psi), math.sin(psi)
        np.testing.assert_allclose(J[:2, :2], [[c, -s], [s, c]], atol=0)
        np.testing.assert_allclose(earth_to_body(psi, x[4], x[5]), (J.T @ x[4:8])[:2], atol=1e-15)
        np.testing.assert_allclose(body_to_earth(psi, x[4], x[5]), (J @ x[4:8])[:2], atol=1e-15)
        np.testing.assert_allclose(body_to_earth(psi, *earth_to_body(psi, x[0], x[1])), x[:2])
        np.testing.assert_allclose(body_velocity(x), J.T @ x[4:8], atol=1e-15)
    # a batch, and the symbolic form
    np.testing.assert_allclose(body_velocity(X), [body_velocity(x) for x in X], atol=0)
    x_sym = ca.SX.sym("x", 8)
    nu = ca.Function("nu", [x_sym], [body_velocity(x_sym)])
    np.testing.assert_allclose(np.asarray(nu(X[0])).ravel(), body_velocity(X[0]), atol=1e-15)


@pytest.mark.parametrize("params", PRESETS, ids=lambda p: p.name)
def test_disturbance_acceleration_is_eq_10c(params: VehicleParams) -> None:
    rng = np.random.default_rng(8)
    states = rng.normal(size=(30, 8)) * 3.0
    p = rng.normal(0.0, 10.0, size=(30, 4))
    got = disturbance_acceleration(states, p, params)
    m = params.inertia_diag
    for x, pk, dk in zip(states, p, got, strict=True):
        J = rotation_J(float(x[3]))
        np.testing.assert_allclose(dk, J @ np.diag(1.0 / m) @ J.T @ pk, rtol=1e-12, atol=1e-14)
    # yaw and heave do not rotate: p_4 / m_44 and p_3 / m_33 exactly
    np.testing.assert_allclose(got[:, 3], p[:, 3] / m[3], rtol=1e-14)
    np.testing.assert_allclose(got[:, 2], p[:, 2] / m[2], rtol=1e-14)
    assert disturbance_acceleration(np.zeros((0, 8)), np.zeros((0, 4)), params).shape == (0, 4)
    with pytest.raises(ValueError, match="2 states but 3"):
        disturbance_acceleration(states[:2], p[:3], params)


@pytest.mark.parametrize("params", PRESETS, ids=lambda p: p.name)
def test_disturbance_force_inverts_eq_10c(params: VehicleParams) -> None:
    rng = np.random.default_rng(9)
    states = rng.normal(size=(20, 8)) * 3.0
    p = rng.normal(0.0, 10.0, size=(20, 4))
    d = disturbance_acceleration(states, p, params)
    for x, pk, dk in zip(states, p, d, strict=True):
        np.testing.assert_allclose(disturbance_force(x, dk, params), pk, rtol=1e-10, atol=1e-12)
        J = rotation_J(float(x[3]))  # M(eta) = J M J^T (6a)
        m_eta = J @ np.diag(params.inertia_diag) @ J.T
        np.testing.assert_allclose(disturbance_force(x[:4], dk, params), m_eta @ dk, rtol=1e-12)


def test_control_affine_g_is_input_matrix() -> None:
    # g(x) tau must not depend on p, and the input enters only the accelerations
    FG = casadi_control_affine(BLUEROV2_HEAVY)
    _, g, d_map = (np.asarray(v) for v in FG(np.arange(8.0) * 0.1))
    assert np.all(g[:4] == 0.0) and np.all(d_map[:4] == 0.0)
    assert np.linalg.matrix_rank(g[4:]) == 4


def _casadi_plant(params: VehicleParams, x, tau, force, t: float, dt: float, n_substeps: int):
    """The reference plant: rk4_step over casadi_dynamics, p = force(stage time)."""
    F = casadi_dynamics(params)
    h = dt / n_substeps
    x = np.asarray(x, dtype=float)
    for j in range(n_substeps):
        x, _ = rk4_step(lambda s, xx: np.asarray(F(xx, tau, force(s))).ravel(), t + j * h, x, h)
    return x


@pytest.mark.parametrize("params", PRESETS, ids=lambda p: p.name)
@pytest.mark.parametrize("n_substeps", [1, 2, 3])
def test_plant_step_equals_rk4_over_the_casadi_model(params: VehicleParams, n_substeps) -> None:
    # the fast copy (plant_step) against the one symbolic model, with a force that varies
    # inside the step (omega 5 rad/s: p moves by ~1% of its amplitude per stage)
    k = PlantConstants(params, 0.05, n_substeps)
    dist = SinusoidalDisturbance(omega=5.0, phase=0.3)
    rng = np.random.default_rng(2)
    for x, tau, _ in _random_cases(rng, 40):
        dist.begin_step(0.0, rng)
        t = float(rng.uniform(0.0, 100.0))
        got = plant_step(x.tolist(), tau.tolist(), dist.force, t, k)
        ref = _casadi_plant(params, x, tau, dist.force, t, 0.05, n_substeps)
        np.testing.assert_allclose(got, ref, rtol=0.0, atol=1e-12)
        # and the force is read at the stage times: holding it at p(t) is visibly different
        held_force = ConstantCurrent(dist.force(t)).force
        held = _casadi_plant(params, x, tau, held_force, t, 0.05, n_substeps)
        assert np.max(np.abs(held - ref)) > 1e-9


def test_plant_rk4_error_is_fourth_order() -> None:
    dist = SinusoidalDisturbance(yaw_noise_std=0.0, omega=0.5)
    # velocities keep their signs over the interval, so |.| in the damping stays smooth
    x0 = [0.0, 0.0, 0.0, 0.3, 0.25, -0.1, 0.15, 0.4]
    tau = [15.0, -10.0, 12.0, 0.8]
    dt = 1.0
    reference = np.array(
        plant_step(x0, tau, dist.force, 0.0, PlantConstants(BLUEROV2_HEAVY, dt, 8192))
    )
    subs = np.array([8, 16, 32, 64])
    errors = np.array(
        [
            np.max(
                np.abs(
                    np.array(
                        plant_step(
                            x0, tau, dist.force, 0.0, PlantConstants(BLUEROV2_HEAVY, dt, int(n))
                        )
                    )
                    - reference
                )
            )
            for n in subs
        ]
    )
    assert np.all(errors > 1e-13), errors  # above round-off, so the fit means something
    slope = np.polyfit(np.log(dt / subs), np.log(errors), 1)[0]
    assert 3.5 <= slope <= 4.5, (slope, errors)


def test_kinetic_energy_never_increases_without_input() -> None:
    params = dataclasses.replace(BLUEROV2_HEAVY, B=BLUEROV2_HEAVY.W)
    k = PlantConstants(params, 0.05, 2)
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = [0.0, 0.0, 0.0, float(rng.uniform(-math.pi, math.pi))]
        x += rng.uniform(-0.5, 0.5, 4).tolist()
        energy = [kinetic_energy(np.array(x), params)]
        for i in range(400):  # 20 s
            x = plant_step(x, ZERO_P, _zero_force, i * 0.05, k)
            energy.append(kinetic_energy(np.array(x), params))
        energy = np.array(energy)
        assert energy[0] > 1e-3
        assert np.all(np.diff(energy) <= 1e-15), np.max(np.diff(energy))
        assert energy[-1] < 0.5 * energy[0]  # and it is damped, not merely conserved


@pytest.mark.parametrize("params", PRESETS, ids=lambda p: p.name)
def test_casadi_discrete_model_equals_plant_step(params: VehicleParams) -> None:
    dt = 0.05
    Fd = casadi_discrete_model(params, dt)
    k = PlantConstants(params, dt, 1)
    rng = np.random.default_rng(4)
    for x, tau, _ in _random_cases(rng, 30):
        x_next, stages = Fd(x, tau, np.zeros(8))
        plant = plant_step(x.tolist(), tau.tolist(), _zero_force, 0.0, k)
        np.testing.assert_allclose(np.asarray(x_next).ravel(), plant, rtol=0.0, atol=1e-12)
        assert np.asarray(stages).shape == (8, 3)
        # a rate w on the positions only is exactly a drift w dt: the dynamics do not
        # depend on where the vehicle is
        w = np.zeros(8)
        w[:3] = rng.normal(0.0, 0.1, 3)
        drift = np.asarray(Fd(x, tau, w)[0]).ravel() - np.asarray(x_next).ravel()
        np.testing.assert_allclose(drift, np.r_[w[:3] * dt, np.zeros(5)], rtol=0, atol=1e-14)


def test_casadi_discrete_model_w_adds_w_dt_to_first_order() -> None:
    rng = np.random.default_rng(6)
    x, tau, _ = next(_random_cases(rng, 1))
    w = rng.normal(0.0, 1e-4, 8)
    residual = []
    for dt in (0.05, 0.025, 0.0125):
        Fd = casadi_discrete_model(BLUEROV2_HEAVY, dt)
        delta = np.asarray(Fd(x, tau, w)[0]).ravel() - np.asarray(Fd(x, tau, 0.0 * w)[0]).ravel()
        residual.append(np.max(np.abs(delta - w * dt)) / (np.max(np.abs(w)) * dt))
    # the relative residual is O(dt): small, and halving with dt
    assert residual[0] < 0.25
    ratios = np.array(residual[:-1]) / np.array(residual[1:])
    assert np.all((ratios > 1.7) & (ratios < 2.3)), (residual, ratios)


def test_rk4_step_on_linear_and_time_varying_systems() -> None:
    # x' = -x: one RK4 step multiplies by the degree-4 Taylor polynomial of exp(-dt)
    dt = 0.1
    got, stages = rk4_step(lambda t, x: -x, 0.0, np.array([1.0]), dt)
    assert got[0] == pytest.approx(1 - dt + dt**2 / 2 - dt**3 / 6 + dt**4 / 24, abs=1e-15)
    expected_stages = [1 - dt / 2, 1 - dt / 2 + dt**2 / 4, 1 - dt + dt**2 / 2 - dt**3 / 4]
    assert [s[0] for s in stages] == pytest.approx(expected_stages, abs=1e-15)
    # x' = 3 t^2 from t = 1: RK4 integrates a cubic exactly (Simpson's rule)
    got, _ = rk4_step(lambda t, x: 3.0 * t**2, 1.0, np.array([0.0]), 0.5)
    assert got[0] == pytest.approx(1.5**3 - 1.0, abs=1e-15)


def test_ssa_wraps_to_half_open_interval() -> None:
    angles = np.array([0.0, math.pi, -math.pi, 3 * math.pi, 7.0, -7.0])
    wrapped = ssa(angles)
    assert np.all(wrapped >= -math.pi) and np.all(wrapped < math.pi)
    np.testing.assert_allclose(np.sin(wrapped), np.sin(angles), atol=1e-12)
    np.testing.assert_allclose(np.cos(wrapped), np.cos(angles), atol=1e-12)


# --------------------------------------------------------------------------------------------
# Disturbances
# --------------------------------------------------------------------------------------------


def test_paper_disturbance_equals_eq_31() -> None:
    dist = SinusoidalDisturbance()
    dist.reset(np.random.default_rng(0))
    for t in (0.0, 1.0, 12.5, 19.63, 60.0, 119.95):
        s = math.sin(0.08 * t)
        px, py, pz, _ = dist.force(t)
        assert px == pytest.approx(20.0 * s, abs=1e-12)
        assert py == pytest.approx(20.0 * s, abs=1e-12)
        assert pz == pytest.approx(10.0 * s, abs=1e-12)
    assert dist.force(19.634954084936208)[0] == pytest.approx(20.0, abs=1e-9)  # 0.08 t = pi/2


def test_yaw_noise_std_and_hold() -> None:
    dist = SinusoidalDisturbance()
    rng = np.random.default_rng(5)
    draws = []
    for i in range(20000):
        t = i * 0.05
        dist.begin_step(t, rng)
        held = {dist.force(t + s)[3] for s in (0.0, 0.0125, 0.025, 0.05)}
        assert len(held) == 1  # zero-order hold over the control step
        draws.append(held.pop())
    draws = np.array(draws)
    assert np.std(draws) == pytest.approx(0.1, rel=0.03)
    assert abs(np.mean(draws)) < 0.005
    assert len(np.unique(draws)) == len(draws)


def test_disturbance_direction_rotates_horizontal_force() -> None:
    dist = SinusoidalDisturbance(amplitude=(10.0, 0.0, 0.0), direction=math.pi / 2)
    t = 19.634954084936208  # sin = 1
    px, py, pz, _ = dist.force(t)
    assert px == pytest.approx(0.0, abs=1e-9) and py == pytest.approx(10.0, abs=1e-9)


def test_scaled_and_summed_disturbances() -> None:
    base = SinusoidalDisturbance(yaw_noise_std=0.0)
    const = ConstantCurrent((1.0, -2.0, 3.0, 0.5))
    t = 7.3
    scaled = 0.5 * base
    assert isinstance(scaled, ScaledDisturbance)
    np.testing.assert_allclose(scaled.force(t), 0.5 * np.array(base.force(t)), atol=1e-15)
    total = base + const
    assert isinstance(total, SumDisturbance)
    np.testing.assert_allclose(
        total.force(t), np.array(base.force(t)) + np.array(const.force(t)), atol=1e-15
    )
    assert NoDisturbance().force(3.0) == ZERO_P
    # the scale keeps the random draws: noise scaled by 2 is twice the base's
    noisy = SinusoidalDisturbance()
    twice = make_disturbance(noisy, scale=2.0)
    twice.begin_step(0.0, np.random.default_rng(9))
    assert twice.force(0.0)[3] == pytest.approx(2.0 * noisy.force(0.0)[3], abs=1e-15)
    assert twice.force(0.0)[3] != 0.0


def test_disturbance_validation() -> None:
    with pytest.raises(ValueError, match="unknown disturbance 'gale'"):
        make_disturbance("gale")
    with pytest.raises(ValueError, match="finite"):
        make_disturbance("paper", scale=float("nan"))
    with pytest.raises(ValueError, match="amplitude"):
        SinusoidalDisturbance(amplitude=(1.0, 2.0))
    with pytest.raises(ValueError, match="yaw_noise_std"):
        SinusoidalDisturbance(yaw_noise_std=-1.0)
    with pytest.raises(ValueError, match="value must have 4"):
        ConstantCurrent((1.0, 2.0))


# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------


def test_scaled_params() -> None:
    p = BLUEROV2_HEAVY.scaled(inertia=1.2, damping=0.5, buoyancy=1.1)
    np.testing.assert_allclose(p.inertia_diag, 1.2 * BLUEROV2_HEAVY.inertia_diag)
    np.testing.assert_allclose(p.linear_damping, 0.5 * BLUEROV2_HEAVY.linear_damping)
    np.testing.assert_allclose(p.quadratic_damping, 0.5 * BLUEROV2_HEAVY.quadratic_damping)
    assert p.B == pytest.approx(1.1 * BLUEROV2_HEAVY.B)
    assert p.W == BLUEROV2_HEAVY.W  # the restoring term is the buoyancy knob's
    assert "inertia=1.2" in p.name


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_scaled_params_rejects_bad_factor(bad: float) -> None:
    with pytest.raises(ValueError, match="scale 'damping' must be a positive finite number"):
        BLUEROV2_HEAVY.scaled(damping=bad)


def test_get_vehicle() -> None:
    assert get_vehicle("bluerov2_heavy") is BLUEROV2_HEAVY
    assert get_vehicle(NPS_AUV_RESCALED) is NPS_AUV_RESCALED
    with pytest.raises(ValueError, match="unknown vehicle preset 'nope'") as err:
        get_vehicle("nope")
    assert "bluerov2_heavy" in str(err.value) and "nps_auv_rescaled" in str(err.value)


def test_presets_are_dissipative() -> None:
    for params in PRESETS:
        assert np.all(params.linear_damping <= 0.0) and np.all(params.quadratic_damping <= 0.0)
        assert np.all(params.inertia_diag > 0.0)
