"""Per-step cost of the safety layer (MHE, eq. 29 + RCBF-MPC, eq. 30) against CasADi Opti.

One closed-loop rollout of the default scenario (``AUVObstacle-v0``, ``terminate_on_goal=
False``, seed 0) per configuration, driven by :class:`agents.MPCPolicy` (cost ``"track"``)
or a :class:`safety.controller.SafetyController` (cost ``"filter"``, proposal from a
go-to-goal P controller). Printed per control step, median and p95 in ms:

* ``MHE``: the moving horizon estimator's update;
* ``MPC``: the safe MPC's solve (parameters set, warm start, solve, read back);
* ``MHE+MPC``: the controller's whole step (``SafetyController.step`` wall time).

Rows:

* ``rcbf compiled``: the chosen configuration, ``MPCConfig(compile=True)`` (ipopt, exact
  Hessian, functions compiled to C by :mod:`safety.codegen`, loaded from the cache);
* ``rcbf uncompiled``: ``MPCConfig()``, the same solver in CasADi's SX virtual machine;
* ``rcbf Opti+ipopt``: a straightforward ``casadi.Opti`` formulation of the same problem
  (below, written plainly: MX, default ipopt options except printing, primal warm start with
  ``set_initial`` from the previous solution). After the compiled rollout it is solved on
  that rollout's MHE estimates, step by step in order, so both see identical parameters; its
  ``MHE+MPC`` is the same MHE time plus its own solve. ``|du0|`` is the largest difference of
  its first input from the compiled solver's, relative to tau_max: the two are one problem.
* ``filter``: the safety-filter cost, compiled and uncompiled.

Build times (including any compilation; a second run loads the cached library) are
printed too.

    python benchmarks/bench_safety.py [--steps 400] [--no-opti] [--no-filter]
"""

from __future__ import annotations

import argparse
import math
import time

import casadi as ca
import gymnasium as gym
import numpy as np

import auv_gym  # noqa: F401  (registers AUVObstacle-v0)
from agents.mpc_policy import MPCPolicy
from auv_gym.dynamics import body_velocity, casadi_discrete_model, casadi_dynamics, ssa
from safety.cbf import CBFSpec, rcbf_row
from safety.controller import SafetyController
from safety.mpc import MPCConfig

CHOSEN = MPCConfig(compile=True)
"""The configuration the benchmark reports as chosen (see safety/mpc.py's docstring)."""


class OptiRCBF:
    """The RCBF-MPC of eq. (30), written plainly with ``casadi.Opti``."""

    def __init__(
        self, env, n_obs: int, cfg: MPCConfig | None = None, spec: CBFSpec | None = None
    ) -> None:
        t0 = time.perf_counter()
        cfg = MPCConfig() if cfg is None else cfg
        spec = CBFSpec("rcbf") if spec is None else spec
        N, veh, b = cfg.horizon, env.vehicle, env.bounds
        tau_max = b.tau_max_array
        F_d = casadi_discrete_model(veh, env.dt)
        F_c = casadi_dynamics(veh)
        opti = ca.Opti()
        X, U = opti.variable(8, N + 1), opti.variable(4, N)
        Sc, Sv = opti.variable(n_obs, N), opti.variable(3, N)
        x0, goal = opti.parameter(8), opti.parameter(4)
        C, R = opti.parameter(3, n_obs), opti.parameter(n_obs)
        w_f, e_h, e_g = opti.parameter(8), opti.parameter(n_obs), opti.parameter(n_obs)
        hw = env.scenario.heading_weight

        def l_x(x):
            return (
                cfg.position_weight * ca.sumsqr(x[0:3] - goal[0:3])
                + hw * (x[3] - goal[3]) ** 2
                + cfg.velocity_weight * ca.sumsqr(x[4:8])
            )

        J = cfg.terminal_scale * l_x(X[:, N])
        opti.subject_to(X[:, 0] == x0)
        for k in range(N):
            x1 = X[:, k + 1]
            opti.subject_to(x1 == F_d(X[:, k], U[:, k], w_f)[0])
            opti.subject_to(opti.bounded(-tau_max, U[:, k], tau_max))
            psi = x1[3]
            nu = ca.vertcat(
                ca.cos(psi) * x1[4] + ca.sin(psi) * x1[5],
                -ca.sin(psi) * x1[4] + ca.cos(psi) * x1[5],
                x1[6],
            )
            opti.subject_to(nu <= b.speed_max + Sv[:, k])
            opti.subject_to(-nu <= b.speed_max + Sv[:, k])
            opti.subject_to(Sv[:, k] >= 0)
            opti.subject_to(Sc[:, k] >= 0)
            xi = F_c(x1, U[:, k], ca.DM.zeros(4)) + w_f
            for n in range(n_obs):
                opti.subject_to(
                    rcbf_row(x1, xi, C[:, n], R[n], e_h[n], e_g[n], spec.alpha) + Sc[n, k] >= 0
                )
            J += (
                l_x(X[:, k])
                + ca.sum1(ca.DM(cfg.input_weights) * U[:, k] ** 2)
                + cfg.cbf_slack_weight * ca.sum1(Sc[:, k])
                + cfg.speed_slack_weight * ca.sum1(Sv[:, k])
            )
        opti.minimize(J)
        opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes"})
        self.opti, self.X, self.U, self.Sc, self.Sv = opti, X, U, Sc, Sv
        self.par = (x0, goal, C, R, w_f, e_h, e_g)
        self.prev = None
        self.build_time = time.perf_counter() - t0

    def solve(self, x_hat, goal, goal_heading, centers, radii, w_f, e_h, e_g):
        """Returns (u0, seconds, success, iterations)."""
        t0 = time.perf_counter()
        opti = self.opti
        psi_goal = x_hat[3] + math.remainder(goal_heading - x_hat[3], 2 * math.pi)
        values = (x_hat, np.r_[goal, psi_goal], np.asarray(centers).T, radii, w_f, e_h, e_g)
        for p, v in zip(self.par, values, strict=True):
            opti.set_value(p, v)
        if self.prev is None:
            opti.set_initial(self.X, np.tile(np.asarray(x_hat)[:, None], self.X.shape[1]))
        else:
            for var, val in zip((self.X, self.U, self.Sc, self.Sv), self.prev, strict=True):
                opti.set_initial(var, val)
        try:
            sol = opti.solve()
            success, val = True, sol.value
        except RuntimeError:
            success, val = False, opti.debug.value
        vals = [np.asarray(val(v)).reshape(v.shape) for v in (self.X, self.U, self.Sc, self.Sv)]
        if success:
            self.prev = vals
        it = int(opti.stats().get("iter_count", -1))
        return vals[1][:, 0], time.perf_counter() - t0, success, it


def go_to_goal(x_hat, goal, goal_heading, tau_max):
    """A P(D) controller towards the goal, in the body frame (the filter's proposal)."""
    psi = x_hat[3]
    e = np.asarray(goal) - x_hat[0:3]
    c, s = math.cos(psi), math.sin(psi)
    e_b = np.array([c * e[0] + s * e[1], -s * e[0] + c * e[1], e[2]])
    nu = body_velocity(x_hat)
    lin = np.clip(0.6 * e_b - 2.0 * nu[:3], -1, 1)
    yaw = np.clip(1.0 * ssa(goal_heading - psi) - 0.5 * nu[3], -1, 1)
    return tau_max * np.r_[lin, yaw]


class Rec:
    def __init__(self, name: str, build: float) -> None:
        self.name, self.build = name, build
        self.mhe, self.mpc, self.step, self.its = [], [], [], []
        self.fails = 0
        self.statuses: dict[str, int] = {}
        self.du = 0.0

    def add(self, mhe, mpc, step, it, success, status="") -> None:
        self.mhe.append(mhe)
        self.mpc.append(mpc)
        self.step.append(step)
        self.its.append(it)
        if not success:
            self.fails += 1
            self.statuses[status] = self.statuses.get(status, 0) + 1


def _env():
    return gym.make("AUVObstacle-v0", terminate_on_goal=False)


def run_track(cfg: MPCConfig, steps: int, name: str, opti: bool = False) -> list[Rec]:
    env = _env()
    base = env.unwrapped
    obs, info = env.reset(seed=0)
    t0 = time.perf_counter()
    policy = MPCPolicy(env, "rcbf", mpc_config=cfg)
    policy._sync_episode()  # builds the controller (MHE + MPC) now, outside the loop
    rec = Rec(name, time.perf_counter() - t0)
    recs = [rec]
    if opti:
        centers, radii = base.safety_map()
        o = OptiRCBF(base, len(radii), cfg)
        ro = Rec("rcbf Opti+ipopt", o.build_time)
        recs.append(ro)
    tau_max = base.bounds.tau_max_array
    replay = []  # (estimate, first input, success) of every step, for the Opti replay
    for k in range(steps):
        action, _ = policy.predict(obs)
        st = policy.last_step
        est = st.estimate
        rec.add(
            est.solve_time,
            st.solution.solve_time,
            st.solve_time,
            st.solution.iterations,
            st.success,
            st.status,
        )
        replay.append((est, st.solution.u0.copy(), st.success))
        obs, _, term, trunc, info = env.step(action)
        if term or trunc:
            obs, info = env.reset(seed=k + 1)
    if opti:
        # Solved after the rollout, on the same estimates in the same order (warm-started
        # from its own previous solution), so the two solvers do not share the caches.
        sc = base.scenario
        centers, radii = base.safety_map()
        for est, u_ref, ok_ref in replay:
            u0, t, ok, it = o.solve(
                est.x_hat, sc.goal, sc.goal_heading, centers, radii, est.w_f, est.e_h, est.e_grad
            )
            ro.add(est.solve_time, t, est.solve_time + t, it, ok, "opti failed")
            if ok and ok_ref:
                ro.du = max(ro.du, float(np.max(np.abs(u0 - u_ref) / tau_max)))
    return recs


def run_filter(cfg: MPCConfig, steps: int, name: str) -> Rec:
    env = _env()
    base = env.unwrapped
    obs, info = env.reset(seed=0)
    sc = base.scenario
    centers, radii = base.safety_map()
    t0 = time.perf_counter()
    ctrl = SafetyController(
        base.vehicle,
        base.dt,
        len(radii),
        "rcbf",
        "filter",
        base.bounds,
        cfg,
        heading_weight=sc.heading_weight,
    )
    rec = Rec(name, time.perf_counter() - t0)
    tau_max = base.bounds.tau_max_array
    ctrl.reset(info["measurement"], sc.goal, sc.goal_heading, centers, radii)
    u_applied = np.zeros(4)
    x_hat = None
    for k in range(steps):
        # the proposal is computed from the last estimate (the filter sees no true state)
        prop = (
            np.zeros(4) if x_hat is None else go_to_goal(x_hat, sc.goal, sc.goal_heading, tau_max)
        )
        st = ctrl.step(info["measurement"], u_prop=prop, u_applied=u_applied)
        x_hat = st.estimate.x_hat
        rec.add(
            st.estimate.solve_time,
            st.solution.solve_time,
            st.solve_time,
            st.solution.iterations,
            st.success,
            st.status,
        )
        obs, _, term, trunc, info = env.step(st.tau / tau_max)
        u_applied = info["tau"]
        if term or trunc:
            obs, info = env.reset(seed=k + 1)
            centers, radii = base.safety_map()
            ctrl.reset(info["measurement"], sc.goal, sc.goal_heading, centers, radii)
            u_applied, x_hat = np.zeros(4), None
    return rec


def _ms(a) -> str:
    a = 1e3 * np.asarray(a)
    return f"{np.median(a):6.2f} {np.percentile(a, 95):6.2f}"


def report(recs: list[Rec]) -> None:
    print(
        f"{'configuration':22s} {'build s':>8s} | {'MHE med':>7s} {'p95':>6s} | "
        f"{'MPC med':>7s} {'p95':>6s} | {'MHE+MPC':>7s} {'p95':>6s} | iters med/max | fails"
    )
    for r in recs:
        extra = f"  |du0|/tau_max {r.du:.1e}" if r.name.endswith("Opti+ipopt") else ""
        print(
            f"{r.name:22s} {r.build:8.2f} | {_ms(r.mhe):>14s} | {_ms(r.mpc):>14s} | "
            f"{_ms(r.step):>14s} | {np.median(r.its):5.0f}/{np.max(r.its):<5.0f} | "
            f"{r.fails} {r.statuses if r.fails else ''}{extra}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--no-opti", action="store_true", help="skip the Opti + ipopt baseline")
    ap.add_argument("--no-filter", action="store_true", help="skip the filter-cost rows")
    args = ap.parse_args()
    print(
        f"default scenario, rcbf, {args.steps} closed-loop steps per row; casadi "
        f"{ca.__version__}; times in ms (median, p95)"
    )
    recs = run_track(CHOSEN, args.steps, "rcbf compiled", opti=not args.no_opti)
    recs += run_track(MPCConfig(), args.steps, "rcbf uncompiled")
    if not args.no_filter:
        recs.append(run_filter(CHOSEN, args.steps, "filter compiled"))
        recs.append(run_filter(MPCConfig(), args.steps, "filter uncompiled"))
    report(recs)
    by = {r.name: r for r in recs}
    a = by["rcbf compiled"]
    for other in ("rcbf uncompiled", "rcbf Opti+ipopt"):
        if other in by:
            b = by[other]
            print(
                f"ratio of medians {other} / rcbf compiled: MPC "
                f"{np.median(b.mpc) / np.median(a.mpc):.2f}x, MHE+MPC "
                f"{np.median(b.step) / np.median(a.step):.2f}x"
            )


if __name__ == "__main__":
    main()
