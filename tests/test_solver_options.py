"""Solver construction of the safe MPC: compiled vs uncompiled, the cache, the fallback,
obstacle slots (one problem for every map)."""

from __future__ import annotations

import dataclasses
import os
import shutil
import warnings

import casadi as ca
import numpy as np
import pytest

from auv_gym.params import InputBounds, get_vehicle
from safety import codegen
from safety.mpc import MPCConfig, MPCProblem, ProblemSpec, SafeMPC

DT = 0.05
# A small problem (N = 2, two slots) so that compiling takes a few seconds at -O0.
SMALL = dict(horizon=2, obstacle_slots=2)
X0 = np.array([0.0, 0.0, 0.0, 0.05, 0.1, 0.0, 0.0, 0.0])
PROBLEM = MPCProblem(
    x0=X0,
    goal=np.array([5.0, 0.0, 0.0]),
    goal_heading=0.0,
    centers=np.array([[2.0, 0.3, 0.0], [100.0, 0.0, 0.0]]),
    radii=np.array([0.8, 1.0]),
    active=np.array([1.0, 0.0]),
    w_f=np.array([0, 0, 0, 0, 0.01, -0.02, 0.0, 0.0]),
    e_h=np.array([0.05, 0.0]),
    e_grad=np.array([0.01, 0.0]),
    u_prop=np.zeros(4),
)

needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not available")


def _mpc(config: MPCConfig, method: str = "rcbf", cost: str = "track") -> SafeMPC:
    return SafeMPC(
        ProblemSpec(get_vehicle("bluerov2_heavy"), DT, method, cost, InputBounds(), config)
    )


def _solve(mpc: SafeMPC):
    return mpc.solve(PROBLEM)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv(codegen.CACHE_ENV, str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_cache_dir_env(cache):
    assert codegen.cache_dir() == cache
    os.environ.pop(codegen.CACHE_ENV)
    assert codegen.cache_dir() == codegen.Path.home() / ".cache" / "auv-safe-gym"


@needs_gcc
@pytest.mark.parametrize("solver", ["rti", "ipopt"])
def test_compiled_matches_uncompiled_and_cache_hits(cache, solver):
    cfg = MPCConfig(**SMALL, solver=solver, compile=True, compile_flags=("-O0",))
    plain = _mpc(MPCConfig(**SMALL, solver=solver, compile=False))
    compiled = _mpc(cfg)
    assert compiled.compiled
    libs = sorted(cache.glob("*.so"))
    # RTI: the QP data, the rollout and (robust rows) the rates for their curvature
    n_libs = {"rti": 3, "ipopt": 1}[solver]
    assert len(libs) == n_libs
    mtimes = [lib.stat().st_mtime_ns for lib in libs]

    a, b = _solve(plain), _solve(compiled)
    assert a.success and b.success
    np.testing.assert_allclose(b.X, a.X, atol=1e-6, rtol=0)
    np.testing.assert_allclose(b.U, a.U, atol=1e-6 * InputBounds().tau_max_array.max(), rtol=0)

    # second build of the same problem: loaded from the cache, no compiler run
    again = _mpc(cfg)
    assert again.compiled
    assert [lib.stat().st_mtime_ns for lib in sorted(cache.glob("*.so"))] == mtimes
    np.testing.assert_allclose(_solve(again).X, a.X, atol=1e-6, rtol=0)

    # a different problem (another CBF variant) gets its own libraries (no curvature term)
    _mpc(cfg, method="dcbf:0.1")
    assert len(list(cache.glob("*.so"))) == {"rti": 5, "ipopt": 2}[solver]


def test_key_depends_on_problem_not_on_solve_options():
    import casadi as ca

    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 2)
    nlp1 = {"x": x, "p": p, "f": ca.sumsqr(x - p), "g": x[0] * x[1]}
    nlp2 = {"x": x, "p": p, "f": ca.sumsqr(x - 2 * p), "g": x[0] * x[1]}
    gcc = codegen.Compiler("gcc", ("-O1",))
    k1 = codegen.problem_key(nlp1, "ipopt", gcc)
    assert k1 == codegen.problem_key(nlp1, "ipopt", gcc)
    assert k1 != codegen.problem_key(nlp2, "ipopt", gcc)
    assert k1 != codegen.problem_key(nlp1, "ipopt", codegen.Compiler("gcc", ("-O2",)))
    assert k1 != codegen.problem_key(nlp1, "sqpmethod", gcc)
    # how long a compilation may take does not change the library
    assert k1 == codegen.problem_key(nlp1, "ipopt", codegen.Compiler("gcc", ("-O1",), 5.0))


@pytest.mark.parametrize("solver", ["rti", "ipopt"])
def test_broken_compiler_falls_back_with_warning(cache, solver):
    cfg = MPCConfig(**SMALL, solver=solver, compiler="/nonexistent/bin/gcc")
    with pytest.warns(RuntimeWarning, match="uncompiled"):
        mpc = _mpc(cfg)
    assert not mpc.compiled
    assert not list(cache.glob("*.so"))
    ref = _mpc(MPCConfig(**SMALL, solver=solver, compile=False))
    np.testing.assert_allclose(_solve(mpc).X, _solve(ref).X, atol=1e-9, rtol=0)


@needs_gcc
def test_failing_compilation_falls_back(cache):
    # a flag gcc rejects: the compiler runs and fails
    cfg = MPCConfig(**SMALL, compile_flags=("-fno-such-flag-xyz",))
    with pytest.warns(RuntimeWarning, match="uncompiled"):
        mpc = _mpc(cfg, cost="filter")
    assert not mpc.compiled and _solve(mpc).success


@needs_gcc
def test_compiled_rti_by_default(cache):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no fallback warning where gcc exists
        mpc = _mpc(MPCConfig(**SMALL, compile_flags=("-O0",)))
    assert MPCConfig().compile and MPCConfig().solver == "rti"
    assert mpc.compiled and len(list(cache.glob("*.so"))) == 3  # QP, rollout, rates


def test_unknown_solver_and_bad_sizes_are_refused():
    with pytest.raises(ValueError, match="unknown solver 'fatrop'"):
        MPCConfig(solver="fatrop")
    with pytest.raises(ValueError, match="obstacle_slots"):
        MPCConfig(obstacle_slots=0)
    mpc = _mpc(MPCConfig(**SMALL, compile=False))
    bad = dataclasses.replace(PROBLEM, centers=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="holds 2 obstacle slots"):
        mpc.solve(bad)


def test_empty_slots_do_not_change_the_solution():
    # a slot marked inactive is ignored, wherever its sphere is
    mpc = _mpc(MPCConfig(**SMALL, compile=False))
    a = mpc.solve(PROBLEM)
    mpc.reset()
    moved = dataclasses.replace(
        PROBLEM, centers=np.array([[2.0, 0.3, 0.0], [0.0, 0.0, 0.0]]), radii=np.array([0.8, 5.0])
    )
    b = mpc.solve(moved)
    np.testing.assert_allclose(b.U, a.U, atol=1e-9)


def test_buffered_function_equals_a_plain_call():
    from safety.fastcall import BufferedFunction

    x, y = ca.SX.sym("x", 3), ca.SX.sym("y", 2, 2)
    f = ca.Function("f", [x, y], [ca.sin(x) * y[0, 1], ca.jacobian(ca.sin(x) * x[0], x)])
    fast = BufferedFunction(f)  # the sparse Jacobian output is densified
    rng = np.random.default_rng(0)
    for _ in range(3):
        xv, yv = rng.normal(size=3), rng.normal(size=(2, 2))
        a, b = (np.asarray(v) for v in f(xv, yv))
        fa, fb = fast(xv, yv)
        np.testing.assert_array_equal(fa, a)
        np.testing.assert_array_equal(fb, b)
    with pytest.raises(TypeError, match="takes 2 arguments"):
        fast(xv)


@needs_gcc
def test_compiled_mhe_matches_uncompiled(cache):
    from auv_gym.params import BLUEROV2_HEAVY
    from safety.mhe import MHE, MHEConfig

    centers, radii = np.array([[2.0, 1.0, 0.0]]), np.array([0.5])
    estimates = []
    for compile_ in (False, True):
        mhe = MHE(BLUEROV2_HEAVY, 0.05, MHEConfig(horizon=3, compile=compile_))
        assert len(list(cache.glob("*.so"))) == (2 if compile_ else 0)
        mhe.reset(np.zeros(4))
        for k in range(5):
            est = mhe.update(np.array([0.01 * k, 0.0, 0.0, 0.0]), np.ones(4), centers, radii)
        estimates.append(est)
    np.testing.assert_allclose(estimates[1].x_hat, estimates[0].x_hat, atol=1e-10)
    np.testing.assert_allclose(estimates[1].e_h, estimates[0].e_h, atol=1e-10)
    np.testing.assert_allclose(estimates[1].w_f, estimates[0].w_f, atol=1e-10)


def test_pack_puts_every_field_where_the_problem_reads_it():
    from safety.ocp import Parameters

    rng = np.random.default_rng(1)
    par = Parameters(3)
    problem = MPCProblem(
        x0=rng.normal(size=8),
        goal=rng.normal(size=3),
        goal_heading=rng.normal() + 4 * np.pi,
        centers=rng.normal(size=(3, 3)),
        radii=rng.random(3),
        active=np.array([1.0, 1.0, 0.0]),
        w_f=rng.normal(size=8),
        e_h=rng.random(3),
        e_grad=rng.random(3),
        u_prop=rng.normal(size=4),
        heading_weight=0.3,
    )
    p = par.pack(problem)
    assert p.shape == (par.size,)
    for name in ("x0", "radii", "active", "w_f", "e_h", "e_grad", "u_prop"):
        np.testing.assert_array_equal(par.value(p, name), getattr(problem, name), err_msg=name)
    # the symbols read the centres as a 3 x K matrix, column k the centre of slot k
    np.testing.assert_array_equal(
        par.value(p, "centers").reshape(3, 3, order="F").T, problem.centers
    )
    goal = par.value(p, "goal")
    np.testing.assert_array_equal(goal[:3], problem.goal)
    # the goal heading is brought within pi of x0's, the same angle
    assert abs(goal[3] - problem.x0[3]) <= np.pi
    assert np.isclose(np.cos(goal[3]), np.cos(problem.goal_heading))
    assert par.value(p, "heading_weight")[0] == 0.3
