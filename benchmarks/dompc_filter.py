"""The safety filter of eq. (30) written in do-mpc, the way a do-mpc user would: a baseline.

An optional benchmark dependency (``pip install -c constraints.txt -e ".[bench]"``);
``benchmarks/bench_safety.py`` replays its closed-loop problems through :class:`DoMPCFilter`
next to the project's solvers. The problem is the project's ``cost="filter"`` MPC
(:mod:`safety.ocp`, docs/design.md "Safety layer"), expressed through do-mpc's own path:

* a ``model_type="discrete"`` model with states ``eta`` and ``eta_dot`` and input ``tau``,
  ``x_{k+1} = F_d(x_k, tau_k, w)``: one RK4 step (:func:`auv_gym.dynamics.casadi_discrete_model`),
  w = w_f for the robust ``rcbf``, 0 for ``cbf`` and ``dcbf`` (30b);
* time-varying parameters (``_tvp``), set every step through ``set_tvp_fun``: the obstacles'
  centres, radii and activity flags, w_f, e_h, e_grad, and the stage weight and reference of
  the cost;
* the hard input bounds as ``bounds['lower'/'upper', '_u', 'tau']`` (30d);
* the rows as ``set_nl_cons(..., soft_constraint=True, penalty_term_cons=...)`` (30e-g). do-mpc
  imposes a stage's nonlinear constraint on x_k (the stage's start, k = 0..N-1) and has no
  terminal nonlinear constraint, whereas the project's rows concern x_1..x_N; so they are
  written in the stage-local form, on ``x_{k+1} = F_d(x_k, u_k, w)``, by
  :meth:`safety.ocp.StageModel.rows` itself (fed do-mpc's symbols, so the rows have one source),
  which gives exactly the rows on x_1..x_N;
* the cost as one ``lterm`` (do-mpc's stage cost is one expression for every stage):
  ``weight_k ||(u_k - u_ref_k) / tau_max||^2`` with the tvp ``weight`` = 1, ``u_ref`` = u_prop
  at stage 0 and ``weight`` = epsilon, ``u_ref`` = 0 after, i.e. ``||(u_0 - u_prop) /
  tau_max||^2 + epsilon sum_{k>=1} ||u_k / tau_max||^2``; ``mterm`` = 0 and
  ``set_rterm(tau=0)`` (no input-change penalty);
* ipopt with do-mpc's defaults (``supress_ipopt_output()``: print level 0); warm start as do-mpc
  does it: its previous solution (unshifted) and multipliers are the next initial guess.

How it differs from the project's ipopt formulation (:class:`safety.mpc.SafeMPC` with
``MPCConfig(solver="ipopt")``):

* Slacks: do-mpc's soft constraints are L1 too (``m(x, u) - eps <= ub``, ``0 <= eps``, cost
  ``penalty * sum(eps)`` per stage), the same exact penalty as the project's, with the same
  weights (CBF 1e4, speed 1e3). do-mpc gives every row its own slack, so the two speed rows
  of an axis (+-) have two where the project shares one; both signs cannot be violated at
  once (speed_max > 0), so the optimum is the same. do-mpc also allows an upper bound on a
  slack (``maximum_violation``, left at infinity here).
* Rows through the model: the rows are functions of (x_k, u_k) through an RK4 step (the
  project writes them on the variable x_{k+1}); the solution is the same, but the Hessian of
  the Lagrangian carries RK4's second derivatives in every row, and most of do-mpc's solve
  time is spent evaluating it (ipopt's ``t_wall_nlp_hess_l``).
* Warm start: do-mpc reuses its previous solution as it is (the project shifts it by one
  stage) and leaves ipopt's options at their defaults (tol 1e-8, no
  ``warm_start_init_point``, so ipopt takes the primal guess but not the multipliers).
* ``make_step`` (what :meth:`DoMPCFilter.solve` times) also runs the tvp function (a loop
  over the stages, as do-mpc's documentation writes it) and logs the step in ``mpc.data``.
* Every row is expressible; none is left out.

Run as a script, it replays a closed loop of the default scenario through this filter and
through the project's ipopt (compiled and not), and prints the per-solve medians and the
agreement of the first inputs::

    python benchmarks/dompc_filter.py [--steps 240] [--start 120]

Example::

    dm = DoMPCFilter(env.vehicle, env.dt, env.bounds, n_obstacles=4, method="rcbf")
    u0, seconds, success, iterations = dm.solve(step.problem)   # a safety.mpc.MPCProblem
"""

from __future__ import annotations

import argparse
import time
import warnings

import casadi as ca
import numpy as np

with warnings.catch_warnings():  # do-mpc warns about its optional ONNX and OPC UA parts
    warnings.filterwarnings("ignore", message=r"The \w+ feature is not available")
    import do_mpc

from auv_gym.dynamics import N_INPUTS, N_STATES, casadi_discrete_model
from auv_gym.params import InputBounds, VehicleParams
from safety.cbf import CBFSpec
from safety.mpc import MPCConfig, MPCProblem
from safety.ocp import ProblemSpec, StageModel

_TVP_SHAPES = {
    "centers": lambda K: (3, K),
    "radii": lambda K: (K, 1),
    "active": lambda K: (K, 1),
    "e_h": lambda K: (K, 1),
    "e_grad": lambda K: (K, 1),
    "w_f": lambda K: (N_STATES, 1),
}


class _TVPRows:
    """do-mpc's time-varying parameters under the names :meth:`safety.ocp.StageModel.rows` reads."""

    def __init__(self, model: do_mpc.model.Model, slots: int) -> None:
        self._model, self.slots = model, slots

    def __getitem__(self, name: str) -> ca.SX:
        return self._model.tvp[name]


class DoMPCFilter:
    """The safety filter of eq. (30) as a do-mpc ``MPC``, built once for ``n_obstacles``.

    Args:
        vehicle, dt, bounds: the nominal model, the control period and the input and speed
            bounds (as :class:`safety.mpc.SafeMPC` takes them).
        n_obstacles: how many obstacles the problem holds; :meth:`solve` takes the active
            slots of a :class:`~safety.mpc.MPCProblem` (at most this many; fewer leave the
            rest inactive).
        method: the CBF variant (``"rcbf"``, ``"cbf"``, ``"dcbf:GAMMA"``).
        config: horizon, slack weights and epsilon (``MPCConfig``'s solver options are the
            project's and are not used: this is do-mpc's ipopt).
    """

    def __init__(
        self,
        vehicle: VehicleParams,
        dt: float,
        bounds: InputBounds,
        n_obstacles: int,
        method: CBFSpec | str = "rcbf",
        config: MPCConfig = MPCConfig(),
    ) -> None:
        if n_obstacles < 1:
            raise ValueError(f"n_obstacles must be >= 1, got {n_obstacles}")
        self.method = spec = CBFSpec.parse(method)
        self.n_obstacles = K = int(n_obstacles)
        self.N = config.horizon
        self.epsilon = config.filter_regularisation
        self._tau_max = tau_max = bounds.tau_max_array
        self._slot_values: dict[str, np.ndarray] = {}
        self._u_prop = np.zeros(N_INPUTS)

        model = do_mpc.model.Model("discrete", "SX")
        eta = model.set_variable("_x", "eta", shape=(4, 1))
        eta_dot = model.set_variable("_x", "eta_dot", shape=(4, 1))
        tau = model.set_variable("_u", "tau", shape=(N_INPUTS, 1))
        for name, shape in _TVP_SHAPES.items():
            model.set_variable("_tvp", name, shape=shape(K))
        model.set_variable("_tvp", "weight")
        model.set_variable("_tvp", "u_ref", shape=(N_INPUTS, 1))
        F_d = casadi_discrete_model(vehicle, dt)

        def step(x, u, tvp):  # x_{k+1} = F_d(x_k, u_k, w), w = w_f for the robust variant
            return F_d(x, u, tvp["w_f"] if spec.robust else ca.SX.zeros(N_STATES))[0]

        x_next = step(ca.vertcat(eta, eta_dot), tau, model.tvp)
        model.set_rhs("eta", x_next[0:4])
        model.set_rhs("eta_dot", x_next[4:8])
        model.setup()
        # after setup, expressions are written in the model's structured symbols
        x, u, tvp = ca.vertcat(model.x["eta"], model.x["eta_dot"]), model.u["tau"], model.tvp

        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = self.N
        mpc.settings.t_step = dt
        mpc.settings.store_full_solution = False
        mpc.settings.supress_ipopt_output()
        mpc.set_objective(
            mterm=ca.DM(0.0), lterm=tvp["weight"] * ca.sumsqr((u - tvp["u_ref"]) / tau_max)
        )
        mpc.set_rterm(tau=0.0)  # no penalty on input changes (the filter cost has none)
        mpc.bounds["lower", "_u", "tau"] = -tau_max
        mpc.bounds["upper", "_u", "tau"] = tau_max
        # the rows >= 0 on x_{k+1}, as do-mpc's "expr <= ub" on the stage's (x_k, u_k)
        stage = StageModel(
            ProblemSpec(vehicle, dt, spec, "filter", bounds, config), _TVPRows(model, K)
        )
        speed, cbf = stage.rows(x, step(x, u, tvp), u)
        mpc.set_nl_cons(
            "speed",
            -speed,
            ub=0.0,
            soft_constraint=True,
            penalty_term_cons=config.speed_slack_weight,
        )
        mpc.set_nl_cons(
            "cbf", -cbf, ub=0.0, soft_constraint=True, penalty_term_cons=config.cbf_slack_weight
        )
        self._tvp = mpc.get_tvp_template()
        mpc.set_tvp_fun(self._tvp_fun)
        with warnings.catch_warnings():  # do-mpc's own use of numpy on CasADi values
            warnings.filterwarnings("ignore", category=FutureWarning, module="casadi")
            mpc.setup()
        self.mpc = mpc
        self.size = {"variables": mpc.n_opt_x, "rows": mpc.n_opt_lagr}
        self._started = False

    def reset(self) -> None:
        """Forget the warm start: the next :meth:`solve` sets do-mpc's initial guess again."""
        self.mpc.reset_history()
        self._started = False

    def _tvp_fun(self, t_now: float):
        tvp = self._tvp
        for k in range(self.N + 1):
            for name, value in self._slot_values.items():
                tvp["_tvp", k, name] = value
            tvp["_tvp", k, "weight"] = 1.0 if k == 0 else self.epsilon
            tvp["_tvp", k, "u_ref"] = self._u_prop if k == 0 else np.zeros(N_INPUTS)
        return tvp

    def solve(self, problem: MPCProblem) -> tuple[np.ndarray, float, bool, int]:
        """(u0, seconds of the ``make_step`` call, success, ipopt iterations).

        Uses the active slots of ``problem`` (``problem.active == 1``) as its obstacles.
        """
        index = np.flatnonzero(np.asarray(problem.active) == 1)
        if index.size > self.n_obstacles:
            raise ValueError(
                f"this filter holds {self.n_obstacles} obstacles, the problem has {index.size} "
                "active slots"
            )
        K, n = self.n_obstacles, index.size
        x0 = np.asarray(problem.x0, float).reshape(N_STATES, 1)
        centers = np.tile(x0[0:3, 0, None] + [[1e3], [0.0], [0.0]], (1, K))
        centers[:, :n] = np.asarray(problem.centers, float)[index].T
        active = np.zeros(K)
        active[:n] = 1.0
        self._slot_values = {
            "centers": centers,
            "radii": np.r_[np.asarray(problem.radii, float)[index], np.ones(K - n)],
            "active": active,
            "e_h": np.r_[np.asarray(problem.e_h, float)[index], np.zeros(K - n)],
            "e_grad": np.r_[np.asarray(problem.e_grad, float)[index], np.zeros(K - n)],
            "w_f": np.asarray(problem.w_f, float),
        }
        self._u_prop = np.asarray(problem.u_prop, float).reshape(N_INPUTS)
        mpc = self.mpc
        if not self._started:  # a do-mpc user's first step: states at x0, inputs at the proposal
            mpc.x0 = x0
            mpc.u0 = np.clip(problem.u_prop, -self._tau_max, self._tau_max)
            mpc.set_initial_guess()
            self._started = True
        t0 = time.perf_counter()
        u0 = mpc.make_step(x0)
        seconds = time.perf_counter() - t0
        stats = mpc.solver_stats
        return (
            np.asarray(u0, float).reshape(N_INPUTS),
            seconds,
            bool(stats["success"]),
            int(stats["iter_count"]),
        )


def closed_loop_problems(steps: int, seed: int = 0) -> tuple[list[MPCProblem], object]:
    """The MPC problems of ``steps`` steps of the default scenario, filtered by the project's
    default safety layer with the go-to-goal controller proposing (and the env)."""
    import gymnasium as gym

    import auv_gym  # noqa: F401  (registers AUVObstacle-v0)
    from agents.scripted import GoToGoalPolicy
    from safety.controller import SafetyController, Task

    env = gym.make("AUVObstacle-v0", terminate_on_goal=False)
    obs, info = env.reset(seed=seed)
    base = env.unwrapped
    ctrl = SafetyController.for_env(base, "rcbf", "filter")
    ctrl.reset(info["measurement"], Task.from_info(info))
    policy = GoToGoalPolicy(env)
    tau_max = base.bounds.tau_max_array
    problems = []
    for _ in range(steps):
        action, _ = policy.predict(obs)
        step = ctrl.step(info["measurement"], u_prop=action * tau_max, u_applied=info["tau"])
        problems.append(step.problem)
        obs, _, _, _, info = env.step(step.tau / tau_max)
    return problems, base


def main() -> None:
    from safety.mpc import SafeMPC

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=240, help="closed-loop steps")
    parser.add_argument("--start", type=int, default=120, help="first replayed step")
    args = parser.parse_args()
    problems, env = closed_loop_problems(args.steps)
    problems = problems[args.start :]
    tau_max = env.bounds.tau_max_array
    t0 = time.perf_counter()
    dm = DoMPCFilter(env.vehicle, env.dt, env.bounds, len(env.map_radii), "rcbf")
    print(f"do-mpc build {time.perf_counter() - t0:.2f} s, {dm.size}")
    refs = {
        name: SafeMPC(ProblemSpec(env.vehicle, env.dt, "rcbf", "filter", env.bounds, config))
        for name, config in (
            ("ipopt", MPCConfig(solver="ipopt")),
            ("ipopt uncompiled", MPCConfig(solver="ipopt", compile=False)),
        )
    }
    rows = {name: ([], [], []) for name in ("do-mpc", *refs)}
    diffs, projected = [], []
    for problem in problems:
        u0, seconds, ok, iterations = dm.solve(problem)
        for row, value in zip(rows["do-mpc"], (seconds, ok, iterations), strict=True):
            row.append(value)
        for name, mpc in refs.items():
            sol = mpc.solve(problem)
            for row, value in zip(
                rows[name], (sol.solve_time, sol.success, sol.iterations), strict=True
            ):
                row.append(value)
            if name == "ipopt":
                diffs.append(np.max(np.abs(u0 - sol.u0) / tau_max))
                projected.append(np.max(np.abs(sol.u0 - problem.u_prop) / tau_max))
    print(f"{len(problems)} solves (steps {args.start}-{args.steps - 1} of the default scenario)")
    print(f"{'solver':18s} {'median ms':>9s} {'p95 ms':>7s} {'iterations':>10s} {'fails':>5s}")
    for name, (seconds, ok, iterations) in rows.items():
        ms = 1e3 * np.asarray(seconds)
        print(
            f"{name:18s} {np.median(ms):9.1f} {np.percentile(ms, 95):7.1f} "
            f"{np.median(iterations):10.0f} {len(ok) - sum(ok):5d}"
        )
    ratio = np.median(rows["do-mpc"][0]) / np.median(rows["ipopt"][0])
    print(f"ratio of medians, do-mpc / ipopt: {ratio:.1f}x")
    diffs = np.asarray(diffs)
    print(
        f"|u0 do-mpc - u0 ipopt| / tau_max (max-norm), %: median {100 * np.median(diffs):.4f}, "
        f"worst {100 * diffs.max():.4f}; the filter moved the proposal by > 1% of tau_max "
        f"in {int(np.sum(np.asarray(projected) > 0.01))} of {len(projected)} steps"
    )


if __name__ == "__main__":
    main()
