"""Per-step cost of the safety filter (MHE, eq. 29 + the safe MPC, eq. 30) for every solver.

One closed loop of the default scenario (``AUVObstacle-v0``, seed 0, the paper's current),
the rcbf filter with the default configuration (RTI, compiled) projecting the proposals of
the scripted go-to-goal controller. Every step's MPC problem is recorded; afterwards each
other solver is run on the same problems, in order, warm-starting from its own previous
solution, so all rows see identical closed-loop states:

* ``rti``: the Python step (:mod:`safety.rti`): one Gauss-Newton step on the condensed QP,
  DAQP;
* ``compiled step``: the same step as one C call (:mod:`safety.compiled`, the default), in its
  own closed loop of the same scenario (it follows the Python one to 1e-12); timed around
  the whole ``step()`` call;
* ``rti uncompiled``: the same in CasADi's virtual machine (``MPCConfig(compile=False)``);
* ``rti 2 iter``, ``rti 3 iter``: at most 2 or 3 Gauss-Newton steps a step
  (``MPCConfig(rti_iterations=...)``), what further convergence buys;
* ``ipopt``: the exact reference, ``MPCConfig(solver="ipopt")``, compiled;
* ``Opti+ipopt``: the same problem written plainly with ``casadi.Opti`` (MX, default ipopt
  options but printing, primal warm start with ``set_initial``), the map's 4 obstacles;
* ``do-mpc``: written as a do-mpc user would (``benchmarks/dompc_filter.py``), when do-mpc
  is installed (``pip install -e ".[bench]"``);
* the C library of ``auv-safe export-c`` (:func:`safety.compiled.export.export_c`), built
  with ``make`` and run by its own replay program on a recorded loop of the same scenario,
  with no Python: the step's median as the program measures it (``--no-c`` skips it).

Printed per row, in ms: the solve (median, p99) and ``MHE+MPC``, the whole filter step (for
``rti`` its measured ``SafetyController.step``; for a replayed row the recorded MHE and slot
time plus its own solve). Agreement: the first input against ipopt's converged one, max-norm
relative to tau_max (median, p95, worst). Targets: rti MHE+MPC median <= 1 ms,
p99 <= 3 ms, >= 15x faster than Opti+ipopt, agreement median <= 1%; the compiled step
median <= 0.25 ms, p99 <= 1 ms.

``--qp`` adds the QP solvers that were candidates for the RTI step, on the QPs of the same
loop: DAQP cold and warm-started (chosen), proxsuite (dense, built once and updated), and
CasADi's ``conic`` plugins qrqp, osqp and hpipm; time per QP and the largest difference
from DAQP's solution. (HPIPM takes only the stage-wise structure of an uncondensed OCP, so
the condensed QP is refused; the multiple-shooting form it needs was not built.)

    python benchmarks/bench_safety.py [--steps 1500] [--no-opti] [--qp]
"""

from __future__ import annotations

import argparse
import re
import subprocess
import tempfile
import time

import casadi as ca
import gymnasium as gym
import numpy as np

import auv_gym  # noqa: F401  (registers AUVObstacle-v0)
from agents.scripted import GoToGoalPolicy
from auv_gym.dynamics import casadi_discrete_model, casadi_dynamics
from safety.cbf import CBFSpec, RobustObstacle, rcbf_row
from safety.controller import SafetyController, Task
from safety.mpc import MPCConfig, MPCProblem, ProblemSpec, SafeMPC
from safety.ocp import body_speed


class OptiFilter:
    """The rcbf safety filter of eq. (30), written plainly with ``casadi.Opti``."""

    def __init__(self, env, n_obs: int, cfg: MPCConfig = MPCConfig()) -> None:
        t0 = time.perf_counter()
        spec = CBFSpec("rcbf")
        N, veh, b = cfg.horizon, env.vehicle, env.bounds
        tau_max = b.tau_max_array
        F_d = casadi_discrete_model(veh, env.dt)
        F_c = casadi_dynamics(veh)
        opti = ca.Opti()
        X, U = opti.variable(8, N + 1), opti.variable(4, N)
        Sc, Sv = opti.variable(n_obs, N), opti.variable(3, N)
        x0, u_prop = opti.parameter(8), opti.parameter(4)
        C, R = opti.parameter(3, n_obs), opti.parameter(n_obs)
        w_f, e_h, e_g = opti.parameter(8), opti.parameter(n_obs), opti.parameter(n_obs)
        J = 0
        opti.subject_to(X[:, 0] == x0)
        for k in range(N):
            x1 = X[:, k + 1]
            opti.subject_to(x1 == F_d(X[:, k], U[:, k], w_f)[0])
            opti.subject_to(opti.bounded(-tau_max, U[:, k], tau_max))
            nu = body_speed(x1)
            opti.subject_to(nu <= b.speed_max + Sv[:, k])
            opti.subject_to(-nu <= b.speed_max + Sv[:, k])
            opti.subject_to(Sv[:, k] >= 0)
            opti.subject_to(Sc[:, k] >= 0)
            xi = F_c(x1, U[:, k], ca.DM.zeros(4)) + w_f
            for n in range(n_obs):
                opti.subject_to(
                    rcbf_row(x1, xi, RobustObstacle(C[:, n], R[n], e_h[n], e_g[n]), spec.alpha)
                    + Sc[n, k]
                    >= 0
                )
            du = (U[:, k] - u_prop) / tau_max if k == 0 else U[:, k] / tau_max
            J += (1.0 if k == 0 else cfg.filter_regularisation) * ca.sumsqr(du)
            J += cfg.cbf_slack_weight * ca.sum1(Sc[:, k]) + cfg.speed_slack_weight * ca.sum1(
                Sv[:, k]
            )
        opti.minimize(J)
        opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes"})
        self.opti, self.vars = opti, (X, U, Sc, Sv)
        self.par = (x0, u_prop, C, R, w_f, e_h, e_g)
        self.prev = None
        self.build_time = time.perf_counter() - t0

    def solve(self, problem: MPCProblem) -> tuple[np.ndarray, bool, int]:
        on = problem.active > 0
        values = (
            problem.x0,
            problem.u_prop,
            problem.centers[on].T,
            problem.radii[on],
            problem.w_f,
            problem.e_h[on],
            problem.e_grad[on],
        )
        opti = self.opti
        for p, v in zip(self.par, values, strict=True):
            opti.set_value(p, v)
        if self.prev is None:
            opti.set_initial(self.vars[0], np.tile(problem.x0[:, None], self.vars[0].shape[1]))
        else:
            for var, val in zip(self.vars, self.prev, strict=True):
                opti.set_initial(var, val)
        try:
            sol = opti.solve()
            success, value = True, sol.value
        except RuntimeError:
            success, value = False, opti.debug.value
        vals = [np.asarray(value(v)).reshape(v.shape) for v in self.vars]
        if success:
            self.prev = vals
        return vals[1][:, 0], success, int(opti.stats().get("iter_count", -1))


QP_COUNT = 120
"""QPs of the loop that ``--qp`` solves with every candidate (a run of 400 did not finish in
45 min on a loaded machine: some CasADi plugin took very long on one of them)."""

MHE_CPU = [0.0]
"""Median CPU seconds of the closed loop's MHE and slot selection, added to replayed rows."""


class Row:
    def __init__(self, name: str, build: float) -> None:
        self.name, self.build = name, build
        self.solve, self.step, self.du = [], [], []
        self.cpu = []  # process CPU seconds of the whole filter step (load-independent)
        self.fails = 0

    def report(self) -> str:
        ms = 1e3 * np.asarray(self.solve)
        st = 1e3 * np.asarray(self.step)
        du = np.asarray(self.du) if self.du else np.array([np.nan])
        cpu = 1e3 * np.median(self.cpu) if self.cpu else np.nan
        return (
            f"{self.name:16s} {self.build:7.2f} | {np.median(ms):7.3f} {np.percentile(ms, 99):7.3f}"
            f" | {np.median(st):7.3f} {np.percentile(st, 99):7.3f} | {cpu:7.3f} | {self.fails:5d} |"
            f" {100 * np.median(du):6.3f} {100 * np.percentile(du, 95):6.3f} {100 * du.max():6.2f}"
        )


def closed_loop(steps: int) -> tuple[object, list, Row]:
    """The rcbf filter (defaults) on the default scenario; returns the env, steps, RTI row."""
    env = gym.make("AUVObstacle-v0")
    base = env.unwrapped
    obs, info = env.reset(seed=0)
    t0 = time.perf_counter()
    ctrl = SafetyController.for_env(base, "rcbf", "filter")
    row = Row("rti", time.perf_counter() - t0)
    ctrl.reset(info["measurement"], Task.from_info(info))
    proposer = GoToGoalPolicy(env)
    tau_max = base.bounds.tau_max_array
    record, mhe_cpu = [], []
    for _ in range(steps):
        action, _ = proposer.predict(obs)
        c0 = time.process_time()
        st = ctrl.step(info["measurement"], u_prop=action * tau_max, u_applied=info["tau"])
        row.cpu.append(time.process_time() - c0)
        # the MHE and slot share of the step's CPU time, for the replayed rows
        mhe_cpu.append(row.cpu[-1] * (1.0 - st.solution.solve_time / st.solve_time))
        row.solve.append(st.solution.solve_time)
        row.step.append(st.solve_time)
        row.fails += not st.success
        record.append(st)
        obs, _, term, trunc, info = env.step(st.tau / tau_max)
        if term or trunc:
            break
    MHE_CPU[0] = float(np.median(mhe_cpu))
    return base, record, row


def compiled_loop(steps: int) -> tuple[Row, list]:
    """The same loop through the compiled step (:class:`CompiledController`): its own
    closed loop, which follows the Python one to 1e-12. The row's times are the whole
    ``step()`` call (the C step and the ControlStep dressed in Python)."""
    from safety.compiled.controller import CompiledController

    env = gym.make("AUVObstacle-v0")
    base = env.unwrapped
    obs, info = env.reset(seed=0)
    t0 = time.perf_counter()
    spec = ProblemSpec(base.vehicle, base.dt, "rcbf", "filter", base.bounds, MPCConfig())
    ctrl = CompiledController(spec)
    row = Row("compiled step", time.perf_counter() - t0)
    ctrl.reset(info["measurement"], Task.from_info(info))
    proposer = GoToGoalPolicy(env)
    tau_max = base.bounds.tau_max_array
    record = []
    for _ in range(steps):
        action, _ = proposer.predict(obs)
        t0, c0 = time.perf_counter(), time.process_time()
        st = ctrl.step(info["measurement"], u_prop=action * tau_max, u_applied=info["tau"])
        row.cpu.append(time.process_time() - c0)
        row.step.append(time.perf_counter() - t0)
        row.solve.append(st.solution.solve_time)
        row.fails += not st.success
        record.append(st)
        obs, _, term, trunc, info = env.step(st.tau / tau_max)
        if term or trunc:
            break
    return row, record


def standalone_c(steps: int) -> str:
    """Export the default scenario's rcbf filter as C, build it with ``make`` and run its
    replay program; returns the program's two lines of results (match and step time)."""
    from safety.compiled.export import export_c

    env = gym.make("AUVObstacle-v0")
    policy = GoToGoalPolicy(env)
    with tempfile.TemporaryDirectory(prefix="auv_filter_c_") as out:
        export_c(out, env, "rcbf", lambda obs: policy.predict(obs)[0], steps=steps, seed=0)
        subprocess.run(["make", "-s", "-C", out], check=True, capture_output=True)
        run = subprocess.run(
            [f"{out}/replay", f"{out}/replay.dat"], capture_output=True, text=True, check=False
        )
    lines = [line for line in run.stdout.splitlines() if re.match(r"rcbf filter|step time", line)]
    return "\n".join(lines) + ("" if run.returncode == 0 else f"\nreplay FAILED ({run.returncode})")


def replay(name: str, solve, build: float, record: list, ref: list | None, tau_max) -> Row:
    row = Row(name, build)
    mhe_cpu = MHE_CPU[0]
    for k, st in enumerate(record):
        t0, c0 = time.perf_counter(), time.process_time()
        u0, ok = solve(st.problem)
        dt = time.perf_counter() - t0
        row.cpu.append(mhe_cpu + time.process_time() - c0)
        row.solve.append(dt)
        row.step.append(st.solve_time - st.solution.solve_time + dt)  # recorded MHE + slots
        row.fails += not ok
        if ref is not None and ok:
            row.du.append(float(np.max(np.abs(u0 - ref[k]) / tau_max)))
    return row


def _mpc_solver(base, config: MPCConfig):
    t0 = time.perf_counter()
    mpc = SafeMPC(ProblemSpec(base.vehicle, base.dt, "rcbf", "filter", base.bounds, config))
    build = time.perf_counter() - t0

    def solve(problem):
        sol = mpc.solve(problem)
        return sol.u0, sol.success

    return solve, build


def qp_candidates(base, record: list) -> None:
    """The RTI step's QPs, solved by each candidate QP solver."""
    import daqp

    from safety.rti import INF, RTISolver

    cfg = MPCConfig()
    rti = SafeMPC(ProblemSpec(base.vehicle, base.dt, "rcbf", "filter", base.bounds, cfg))
    solver: RTISolver = rti._solver.rti  # the benchmark looks inside on purpose
    qps = []
    prev_U = None
    for st in record[:QP_COUNT]:
        U = st.solution.U if prev_U is None else np.column_stack([prev_U[:, 1:], prev_U[:, -1]])
        p = solver.par.pack(st.problem)
        H, f, g, J_g = solver.qp_data(np.asfortranarray(U), p)
        u = U.ravel(order="F")
        qps.append((H, f.ravel(), J_g, -g.ravel(), np.r_[solver._lb_u - u], solver._ub_u - u))
        prev_U = st.solution.U
    n, m = qps[0][0].shape[0], qps[0][2].shape[0]
    print(f"\nQP candidates on {len(qps)} RTI QPs ({n} variables, {m} rows + bounds), ms per QP")

    def run_daqp(warm: bool):
        out, times, lam = [], [], None
        for H, f, A, lo, lb, ub in qps:
            lower, upper = np.r_[lb, lo], np.r_[ub, np.full(m, INF)]
            t0 = time.perf_counter()
            x, _, flag, info = daqp.solve(
                H, f, A, upper, lower, np.zeros(n + m, np.int32), dual_start=lam if warm else None
            )
            times.append(time.perf_counter() - t0)
            lam = info["lam"] if flag == 1 else None
            out.append(x if flag == 1 else None)
        return out, times

    ref, t_ref = run_daqp(False)
    rows = [("daqp", ref, t_ref), ("daqp warm", *run_daqp(True))]
    try:
        import proxsuite

        out, times = [], []
        qp = proxsuite.proxqp.dense.QP(n, 0, m, True)  # built once, updated per QP
        qp.settings.eps_abs = 1e-9
        H, f, A, lo, lb, ub = qps[0]
        qp.init(H, f, None, None, A, lo, np.full(m, 1e20), lb, ub)
        for H, f, A, lo, lb, ub in qps:
            t0 = time.perf_counter()
            qp.update(H, f, None, None, A, lo, np.full(m, 1e20), lb, ub)
            qp.solve()
            times.append(time.perf_counter() - t0)
            ok = qp.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
            out.append(qp.results.x.copy() if ok else None)
        rows.append(("proxsuite dense", out, times))
    except ImportError:
        print("  proxsuite not installed: skipped")
    H0, _, A0, *_ = qps[0]
    for plugin, opts in (
        (
            "qrqp",
            {"print_iter": False, "print_header": False, "error_on_fail": False, "max_iter": 1000},
        ),
        (
            "osqp",
            {
                "osqp.verbose": False,
                "osqp.eps_abs": 1e-9,
                "osqp.eps_rel": 1e-9,
                "osqp.max_iter": 10000,
                "error_on_fail": False,
            },
        ),
        ("hpipm", {"error_on_fail": False, "hpipm.iter_max": 100}),
    ):
        try:
            S = ca.conic(
                "q", plugin, {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(m, n)}, opts
            )
        except RuntimeError as exc:
            print(f"  {plugin}: {exc}")
            continue
        out, times = [], []
        for H, f, A, lo, lb, ub in qps:
            t0 = time.perf_counter()
            r = S(h=H, g=f, a=A, lba=lo, uba=np.inf, lbx=lb, ubx=ub)
            times.append(time.perf_counter() - t0)
            out.append(np.asarray(r["x"]).ravel() if S.stats()["success"] else None)
        rows.append((f"casadi {plugin}", out, times))
    print(f"{'solver':16s} {'median':>7s} {'p99':>7s} | fails | max |x - x_daqp|")
    for name, out, times in rows:
        fails = sum(x is None for x in out)
        diffs = [
            np.max(np.abs(x - r))
            for x, r in zip(out, ref, strict=True)
            if x is not None and r is not None
        ]
        t = 1e3 * np.asarray(times)
        print(
            f"{name:16s} {np.median(t):7.3f} {np.percentile(t, 99):7.3f} | {fails:5d} | "
            f"{max(diffs) if diffs else float('nan'):.1e}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--no-opti", action="store_true", help="skip Opti+ipopt and do-mpc")
    ap.add_argument("--qp", action="store_true", help="add the QP solver candidates")
    ap.add_argument("--no-c", action="store_true", help="skip the exported C library's replay")
    ap.add_argument(
        "--dompc-steps", type=int, default=300, help="replay do-mpc on the first N steps"
    )
    ap.add_argument(
        "--iterations",
        type=int,
        nargs="*",
        default=[2, 3],
        help="also replay RTI with at most this many Gauss-Newton steps per step",
    )
    args = ap.parse_args()
    print(
        f"default scenario, rcbf filter projecting the go-to-goal controller, casadi "
        f"{ca.__version__}; times in ms"
    )
    base, record, rti = closed_loop(args.steps)
    tau_max = base.bounds.tau_max_array
    print(f"{len(record)} closed-loop steps (RTI drives; the other rows replay its problems)")
    ipopt_solve, build = _mpc_solver(base, MPCConfig(solver="ipopt"))
    ref_u, ipopt_row = [], Row("ipopt", build)
    mhe_cpu = MHE_CPU[0]
    for st in record:
        t0, c0 = time.perf_counter(), time.process_time()
        u0, ok = ipopt_solve(st.problem)
        dt = time.perf_counter() - t0
        ipopt_row.cpu.append(mhe_cpu + time.process_time() - c0)
        ipopt_row.solve.append(dt)
        ipopt_row.step.append(st.solve_time - st.solution.solve_time + dt)
        ipopt_row.fails += not ok
        ref_u.append(u0)
    rti.du = [
        float(np.max(np.abs(st.solution.u0 - u) / tau_max))
        for st, u in zip(record, ref_u, strict=True)
    ]
    rows = [rti]
    solve, build = _mpc_solver(base, MPCConfig(compile=False))
    rows.append(replay("rti uncompiled", solve, build, record, ref_u, tau_max))
    for iterations in args.iterations:
        solve, build = _mpc_solver(base, MPCConfig(rti_iterations=iterations))
        rows.append(replay(f"rti {iterations} iter", solve, build, record, ref_u, tau_max))
    rows.append(ipopt_row)
    compiled, compiled_record = compiled_loop(len(record))
    compiled.du = [
        float(np.max(np.abs(st.solution.u0 - u) / tau_max))
        for st, u in zip(compiled_record, ref_u, strict=True)
    ]
    rows.insert(1, compiled)
    if not args.no_opti:
        opti = OptiFilter(base, len(base.map_radii))

        def opti_solve(problem):
            u0, ok, _ = opti.solve(problem)
            return u0, ok

        rows.append(replay("Opti+ipopt", opti_solve, opti.build_time, record, ref_u, tau_max))
        try:
            from dompc_filter import DoMPCFilter
        except ImportError as exc:
            print(f"do-mpc row skipped ({exc})")
        else:
            t0 = time.perf_counter()
            dm = DoMPCFilter(base.vehicle, base.dt, base.bounds, len(base.map_radii), "rcbf")
            build = time.perf_counter() - t0

            def dompc_solve(problem):
                u0, _, ok, _ = dm.solve(problem)
                return u0, ok

            n = min(args.dompc_steps, len(record))  # ~0.25 s a solve: the first n steps
            rows.append(replay(f"do-mpc ({n})", dompc_solve, build, record[:n], ref_u, tau_max))
    print(
        f"\n{'solver':16s} {'build s':>7s} | {'solve':>7s} {'p99':>7s} | {'MHE+MPC':>7s} "
        f"{'p99':>7s} | {'CPU':>7s} | fails | |du0|/tau_max vs ipopt, %: median p95 worst"
    )
    for row in rows:
        print(row.report())
    mhe = 1e3 * np.asarray([st.estimate.solve_time for st in record])
    print(f"\nMHE update: median {np.median(mhe):.3f} ms, p99 {np.percentile(mhe, 99):.3f} ms")
    soft = sum(st.solution.soft for st in record)
    print(f"RTI steps that needed the slack form: {soft}/{len(record)}")
    same = max(
        float(np.max(np.abs(a.tau - b.tau) / tau_max))
        for a, b in zip(record, compiled_record, strict=True)
    )
    c_time = 1e3 * np.asarray([st.solve_time for st in compiled_record])
    c_cpu = 1e3 * np.asarray(compiled.cpu)
    print(
        f"compiled step, process CPU time per step() call: median {np.median(c_cpu):.3f} ms, "
        f"p99 {np.percentile(c_cpu, 99):.3f} ms (the wall p99 includes the machine's load)"
    )
    print(
        f"compiled step: inside C median {np.median(c_time):.3f} ms, p99 "
        f"{np.percentile(c_time, 99):.3f} ms; applied input vs the Python step: largest "
        f"difference {same:.1e} of tau_max over {len(record)} steps"
    )
    print(
        f"ratio of MHE+MPC medians, rti / compiled step: "
        f"{np.median(rti.step) / np.median(compiled.step):.1f}x wall, "
        f"{np.median(rti.cpu) / np.median(compiled.cpu):.1f}x CPU"
    )
    by = {r.name: r for r in rows}
    for other in by:
        if other != "rti":
            print(
                f"ratio of MHE+MPC medians, {other} / rti: "
                f"{np.median(by[other].step) / np.median(rti.step):.1f}x wall, "
                f"{np.median(by[other].cpu) / np.median(rti.cpu):.1f}x CPU"
            )
    if not args.no_c:
        print(f"\nthe exported C library, its replay program:\n{standalone_c(len(record))}")
    if args.qp:
        qp_candidates(base, record)


if __name__ == "__main__":
    main()
