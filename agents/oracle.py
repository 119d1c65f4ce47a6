"""The oracle: a long-horizon MPC that knows the truth, to say whether a collision was avoidable.

A reference, not a controller one could deploy. It plans with what no safety layer has:

* the true plant (``env.plant_vehicle``, which differs from the nominal ``env.vehicle``
  under model mismatch);
* the true future current: the force p(t) of the episode's disturbance
  (``env.episode_disturbance.force``) at every future sub-step time. The current of the
  presets is deterministic; their yaw moment is white noise, which the oracle forecasts as
  zero (it needs no forecast of the noise);
* the true obstacle map (``info["scenario"]``'s spheres, not the possibly erroneous
  ``info["map"]`` that the safety layers get);
* the true state (``info["state"]``), in closed loop.

The problem, solved by ipopt (exact Hessian) as a multiple-shooting NLP on a coarse grid:
N stages of ``stage_steps`` control periods (default 40 of 0.25 s: 10 s of look-ahead),
inputs held over each stage within the thrust bounds (eq. 32), RK4 sub-steps of the true
plant with the true force sampled at every sub-step stage. Every sub-step's position keeps
out of every sphere, as a hard row ``h_n = ||p - c_n||^2 - (r_n + margin)^2 >= 0``. The
cost is the planner's tracking cost (position, heading and velocity error, a small input weight; the
heading error as 2 - 2 cos, periodic). The oracle re-plans at every stage boundary from the
true state, warm-started with the previous solution shifted by a stage, and applies the
first stage's input until the next.

Where ipopt finds no input sequence that keeps every row (it says so, or fails otherwise),
the same problem is solved with an L1-penalised slack on each stage's obstacle rows (an
exact penalty: a feasible problem gets zero slack); such a re-plan is an *oracle
infeasible* step, reported as a CBF slack > 0 (``cbf_slack_steps`` of a record: the
re-plans whose rows could not hold). Where that fails too, the previous plan's next input
is applied (``fallback="shifted_plan"``, a solver failure). Nothing raises in a rollout.

A sweep cell where even the oracle enters a sphere is unavoidable within its look-ahead;
every other collision of a safety layer is that layer's. ipopt finds a local optimum: an
oracle collision says that no input was found from the warm-started plan, not a proof that
none exists. Each re-plan takes 50-90 ms on one core (median; the exact Hessian of the
inlined RK4 dominates), an episode of 120 s 40-50 s. The NLP runs in CasADi's virtual
machine: compiling it to C took over ten minutes per problem.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import gymnasium as gym
import numpy as np

from agents.evaluate import BasePolicy
from auv_gym.dynamics import N_INPUTS, N_STATES, casadi_dynamics
from auv_gym.env import unwrap_auv
from auv_gym.params import InputBounds, VehicleParams
from safety.mpc import IPOPT_OPTIONS
from safety.report import CBF_SLACK_TOL, SafetyReport

_USABLE_INF_PR = 1e-6
"""Largest constraint violation of a slacked iterate that is used as a plan."""

ORACLE = "oracle"
"""The oracle's agent name and its records' method label: no CBF, no filter."""


@dataclass(frozen=True)
class OracleConfig:
    """The oracle's horizon, grid, weights and solver; the look-ahead is
    ``stages * stage_steps * dt`` (10 s by default)."""

    stages: int = 40
    """N: stages of the horizon."""
    stage_steps: int = 5
    """Control periods per stage (0.25 s at dt = 0.05 s): the input is held this long, and
    the oracle re-plans this often."""
    substeps: int = 2
    """RK4 sub-steps of the plant per stage; each sub-step's position gets the obstacle rows."""
    margin: float = 0.005
    """Metres added to every radius in the rows. Between re-plans the vehicle leaves its
    plan by a fraction of a millimetre (the yaw noise, the plan's coarser RK4), so a plan
    that grazes a sphere would enter it by that much; the margin keeps the verdict from
    hinging on it. A plan's slack counts as infeasible only beyond it (the true spheres)."""
    position_weight: float = 1.0
    """Weight of ||p - p_B||^2 (the planner's)."""
    velocity_weight: float = 0.5
    """Weight of ||eta_dot||^2 (the planner's)."""
    input_weights: tuple[float, float, float, float] = (1e-5, 1e-5, 1e-5, 1e-2)
    """Diagonal of R (the planner's)."""
    terminal_scale: float = 10.0
    """Terminal cost = this times the state part of the stage cost."""
    slack_weight: float = 1e4
    """L1 weight of the obstacle slacks (per m^2 of h), in the fallback problem only."""
    max_iterations: int = 150
    """ipopt's iteration limit per solve (a warm re-plan takes a few; a cold start from
    rest in front of a sphere up to about 60)."""
    tolerance: float = 1e-6
    """ipopt's tolerance."""

    def __post_init__(self) -> None:
        for name in ("stages", "stage_steps", "substeps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"OracleConfig.{name} must be a positive integer, got {value!r}")
        if isinstance(self.max_iterations, bool) or not isinstance(self.max_iterations, int):
            raise ValueError(
                f"OracleConfig.max_iterations must be an integer, got {self.max_iterations!r}"
            )
        if self.max_iterations < 0:
            raise ValueError(f"OracleConfig.max_iterations must be >= 0, got {self.max_iterations}")
        names = ("margin", "position_weight", "velocity_weight", "terminal_scale", "slack_weight")
        weights = tuple((name, getattr(self, name)) for name in names)
        if len(self.input_weights) != N_INPUTS:
            raise ValueError(
                f"OracleConfig.input_weights needs {N_INPUTS} entries, got {self.input_weights!r}"
            )
        weights += tuple((f"input_weights[{i}]", w) for i, w in enumerate(self.input_weights))
        for name, value in weights:
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"OracleConfig.{name} must be a finite number >= 0, got {value!r}")
        if not (math.isfinite(self.tolerance) and self.tolerance > 0):
            raise ValueError(f"OracleConfig.tolerance must be > 0, got {self.tolerance!r}")

    def lookahead(self, dt: float) -> float:
        """Seconds the oracle looks ahead at control period ``dt``."""
        return self.stages * self.stage_steps * dt


@dataclass
class OraclePlan:
    """One solve of the oracle's problem."""

    X: np.ndarray
    """Planned stage states, (N + 1, 8)."""
    U: np.ndarray
    """Planned inputs, (N, 4), each held over a stage."""
    status: str
    success: bool
    """A usable plan (hard, or the slacked problem)."""
    soft: bool
    """The hard problem failed and the slacked one was solved."""
    slack: float
    """Largest obstacle slack (m) of the plan: > 0 where no input kept every row."""
    iterations: int
    solve_time: float
    """Seconds of this re-plan (both solves, when the slacked one ran)."""


class OracleProblem:
    """The oracle's NLP for one plant, input bounds, period and number of spheres, built
    once: the stage states and inputs as variables, the start, the goal, the spheres and
    the sampled force as parameters, so every episode with as many spheres reuses it.

    Two solvers of it: with hard obstacle rows, and with one L1-penalised slack per stage
    and sphere (the fallback). :meth:`solve` tries the first and falls back on the second.
    """

    def __init__(
        self,
        vehicle: VehicleParams,
        bounds: InputBounds,
        dt: float,
        n_obstacles: int,
        config: OracleConfig = OracleConfig(),
    ) -> None:
        self.config, self.n = config, int(n_obstacles)
        self.N, self.S = config.stages, config.substeps
        self.stage_dt = config.stage_steps * dt
        self.h = self.stage_dt / self.S
        self.tau_max = bounds.tau_max_array
        self.n_forces = 2 * self.S * self.N + 1
        """Force samples: every half sub-step from now to the horizon's end."""
        t0 = time.perf_counter()
        self._F = casadi_dynamics(vehicle)
        self._par = self._parameters()
        self._hard = self._solver(soft=False)
        self._soft = self._solver(soft=True)
        self.build_time = time.perf_counter() - t0
        self.reset()

    # --- the problem in symbols -------------------------------------------------------------
    def _parameters(self) -> dict[str, ca.SX]:
        shapes = {"x0": (N_STATES, 1), "goal": (4, 1), "heading_weight": (1, 1)}
        shapes.update(centers=(3, self.n), radii=(self.n, 1), forces=(N_INPUTS, self.n_forces))
        return {name: ca.SX.sym(name, *shape) for name, shape in shapes.items()}

    def _stage(self, x: ca.SX, u: ca.SX, forces: ca.SX) -> tuple[ca.SX, list[ca.SX]]:
        """x after one stage of RK4 sub-steps with input u held; the position after each
        sub-step. ``forces``: 4 x (2 S + 1), p at every half sub-step of the stage."""
        h, F = self.h, self._F
        positions = []
        for j in range(self.S):
            p0, pm, p1 = forces[:, 2 * j], forces[:, 2 * j + 1], forces[:, 2 * j + 2]
            k1 = F(x, u, p0)
            k2 = F(x + 0.5 * h * k1, u, pm)
            k3 = F(x + 0.5 * h * k2, u, pm)
            k4 = F(x + h * k3, u, p1)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            positions.append(x[0:3])
        return x, positions

    def _state_residual(self, x: ca.SX) -> ca.SX:
        c, par = self.config, self._par
        error = x[3] - par["goal"][3]
        w_psi = ca.sqrt(par["heading_weight"])
        return ca.vertcat(
            math.sqrt(c.position_weight) * (x[0:3] - par["goal"][0:3]),
            w_psi * ca.sin(error),
            w_psi * (1.0 - ca.cos(error)),  # with sin^2: 2 - 2 cos, the wrapped heading error
            math.sqrt(c.velocity_weight) * x[4:8],
        )

    def _nlp(self, soft: bool) -> dict:
        """Variables ``[X (N + 1) x 8, U N x 4, S N x n]`` (S only when ``soft``); rows
        ``[x_0 - x0 (8), the N shooting gaps (8 each), the N stages' obstacle rows (S n
        each)]``."""
        N, n, par, c = self.N, self.n, self._par, self.config
        X = [ca.SX.sym(f"x{k}", N_STATES) for k in range(N + 1)]
        U = [ca.SX.sym(f"u{k}", N_INPUTS) for k in range(N)]
        slacks = [ca.SX.sym(f"s{k}", n) for k in range(N)] if soft else []
        R = np.sqrt(np.asarray(c.input_weights, float))
        J = c.terminal_scale * ca.sumsqr(self._state_residual(X[N]))
        gaps, rows = [X[0] - par["x0"]], []
        for k in range(N):
            forces = par["forces"][:, 2 * self.S * k : 2 * self.S * (k + 1) + 1]
            x_next, positions = self._stage(X[k], U[k], forces)
            gaps.append(X[k + 1] - x_next)
            J += ca.sumsqr(self._state_residual(X[k])) + ca.sumsqr(R * U[k])
            for p in positions:
                for m in range(n):
                    # h = ||p - c||^2 - (r + margin)^2: smooth everywhere, the centre
                    # included (where an unsaveable state may be pushed through)
                    row = ca.sumsqr(p - par["centers"][:, m]) - (par["radii"][m] + c.margin) ** 2
                    rows.append(row + slacks[k][m] if soft else row)
            if soft:
                J += c.slack_weight * ca.sum1(slacks[k])
        w = ca.vertcat(*X, *U, *slacks)
        g = ca.vertcat(*gaps, *rows)
        p = ca.vertcat(*(ca.vec(v) for v in par.values()))
        return {"x": w, "p": p, "f": J, "g": g}

    def _solver(self, soft: bool) -> dict[str, Any]:
        nlp = self._nlp(soft)
        opts = dict(IPOPT_OPTIONS)
        if soft:  # started from a failed hard solve: its duals are no guide
            opts["ipopt.warm_start_init_point"] = "no"
        else:  # the obstacle rows, to start the slacked problem's slacks where they hold
            n_gaps = (self.N + 1) * N_STATES
            self._rows = ca.Function("oracle_rows", [nlp["x"], nlp["p"]], [nlp["g"][n_gaps:]])
        opts["ipopt.max_iter"] = self.config.max_iterations
        opts["ipopt.tol"] = self.config.tolerance
        solver = ca.nlpsol(f"oracle_{'soft' if soft else 'hard'}", "ipopt", nlp, opts)
        N, n, nx, nu = self.N, self.n, N_STATES, N_INPUTS
        n_w, n_g = int(nlp["x"].numel()), int(nlp["g"].numel())
        n_slack = N * n if soft else 0
        lbw, ubw = np.full(n_w, -np.inf), np.full(n_w, np.inf)
        iu = (N + 1) * nx + np.arange(N * nu).reshape(N, nu)
        lbw[iu], ubw[iu] = -self.tau_max, self.tau_max
        lbw[n_w - n_slack :] = 0.0
        n_gaps = (N + 1) * nx
        lbg, ubg = np.zeros(n_g), np.zeros(n_g)
        ubg[n_gaps:] = np.inf
        return {
            "solver": solver,
            "lbw": lbw,
            "ubw": ubw,
            "lbg": lbg,
            "ubg": ubg,
            "ix": np.arange((N + 1) * nx).reshape(N + 1, nx),
            "iu": iu,
            "islack": n_w - n_slack + np.arange(n_slack),
            "rows_per_stage": self.S * n,
            "n_w": n_w,
            "n_g": n_g,
        }

    # --- solving ------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the warm start (a new episode)."""
        self._warm: dict[str, np.ndarray] | None = None
        """The last usable solution of the hard layout: w, lam_x, lam_g."""
        self._soft_first = False

    def solve(
        self,
        x0: np.ndarray,
        goal: np.ndarray,
        heading_weight: float,
        centers: np.ndarray,
        radii: np.ndarray,
        forces: np.ndarray,
        shift: int = 1,
    ) -> OraclePlan:
        """Plan from ``x0``: the hard problem, then (if ipopt fails on it) the slacked one;
        right after a plan that could not keep its rows, the slacked one alone.

        ``goal`` (x, y, z, psi); ``centers`` (n, 3), ``radii`` (n,); ``forces`` (4,
        :attr:`n_forces`), p at every half sub-step from now; ``shift``: stages since the
        warm start was solved (it is moved on by as many).
        """
        centers = np.asarray(centers, float).reshape(self.n, 3).ravel()  # ca.vec of 3 x n
        forces = np.asarray(forces, float).reshape(N_INPUTS, self.n_forces).ravel(order="F")
        parts = (x0, goal, [heading_weight], centers, np.reshape(radii, self.n), forces)
        p = np.concatenate([np.asarray(v, float).ravel() for v in parts])
        t0 = time.perf_counter()
        hard = self._hard
        w0, lam_x, lam_g = self._start(hard, np.asarray(x0, float), shift)
        iterations, status, hard_ok = 0, "", False
        if not self._soft_first:
            w, stats, sol = _run(hard, p, w0, lam_x, lam_g)
            iterations, status = stats["iter_count"], stats["return_status"]
            hard_ok = stats["success"]
        if hard_ok:
            soft, success, slack = False, True, 0.0
            self._warm = {"w": w, "lam_x": sol["lam_x"], "lam_g": sol["lam_g"]}
        else:
            w_soft, stats, sol = _run(self._soft, p, *self._to_soft(w0, p, lam_x, lam_g))
            iterations += stats["iter_count"]
            status = f"{status + '; ' if status else ''}slacked: {stats['return_status']}"
            # any iterate that meets the dynamics is a plan of the slacked problem (its slacks
            # are free): usable at the iteration limit too
            soft = success = stats["success"] or (
                stats["return_status"] == "Maximum_Iterations_Exceeded"
                and stats["inf_pr"] < _USABLE_INF_PR
            )
            w, slack = w0, 0.0
            if success:
                w = w_soft[: hard["n_w"]]
                slack = self._depth(w_soft[self._soft["islack"]], radii)
                # the next warm start; its duals belong to the slacked rows, close enough
                lam = {"lam_x": sol["lam_x"][: hard["n_w"]], "lam_g": sol["lam_g"][: hard["n_g"]]}
                self._warm = {"w": w, **lam}
        # while no plan keeps every row, ipopt would spend most of its iteration limit
        # proving so again at the next re-plan: go to the slacked problem first (its exact
        # penalty gives zero slack as soon as the rows can hold again)
        self._soft_first = success and slack > CBF_SLACK_TOL
        return OraclePlan(
            X=w[hard["ix"]],
            U=np.clip(w[hard["iu"]], -self.tau_max, self.tau_max),
            status=status,
            success=success,
            soft=soft,
            slack=slack,
            iterations=iterations,
            solve_time=time.perf_counter() - t0,
        )

    def _depth(self, slacks: np.ndarray, radii: np.ndarray) -> float:
        """How deep (m) the slacked plan enters the true spheres at most: a slack s on
        ``h >= 0`` admits ``||p - c|| = sqrt((r + margin)^2 - s)``."""
        outer = np.asarray(radii, float).reshape(1, self.n) + self.config.margin
        s = np.asarray(slacks, float).reshape(self.N, self.n)
        reach = np.sqrt(np.maximum(outer**2 - np.maximum(s, 0.0), 0.0))
        return float(np.max(outer - self.config.margin - reach, initial=0.0))

    def _start(
        self, s: dict[str, Any], x0: np.ndarray, shift: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The hard problem's initial guess: the warm start moved on by ``shift`` stages (the
        last stage repeated), x_0 the state now; cold: x0 everywhere, zero inputs."""
        N, ix, iu = self.N, s["ix"], s["iu"]
        if self._warm is None:
            w = np.zeros(s["n_w"])
            w[ix] = x0
            return w, np.zeros(s["n_w"]), np.zeros(s["n_g"])
        old = self._warm
        nodes = np.minimum(np.arange(N + 1) + shift, N)
        stages = np.minimum(np.arange(N) + shift, N - 1)
        w, lam_x = old["w"].copy(), old["lam_x"].copy()
        w[ix], w[iu] = old["w"][ix[nodes]], old["w"][iu[stages]]
        lam_x[iu] = old["lam_x"][iu[stages]]
        w[ix[0]] = x0
        lam_g = old["lam_g"].copy()
        nx, rps = N_STATES, s["rows_per_stage"]
        gaps = lam_g[nx : (N + 1) * nx].reshape(N, nx)
        lam_g[nx : (N + 1) * nx] = gaps[stages].ravel()
        rows = lam_g[(N + 1) * nx :].reshape(N, rps)
        lam_g[(N + 1) * nx :] = rows[stages].ravel()
        return w, lam_x, lam_g

    def _to_soft(
        self, w: np.ndarray, p: np.ndarray, lam_x: np.ndarray, lam_g: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The hard problem's start in the slacked layout: each stage's slack as deep as
        its rows are violated there (so that the start meets them), the same duals."""
        rows = np.asarray(self._rows(w, p)).reshape(self.N, self.S, self.n)
        slacks = np.maximum(-rows.min(axis=1), 0.0) + 1e-3
        extra = self._soft["n_w"] - self._hard["n_w"]
        return (
            np.concatenate([w, slacks.ravel()]),
            np.concatenate([lam_x, np.zeros(extra)]),
            lam_g,
        )


def _run(s: dict[str, Any], p, w0, lam_x, lam_g) -> tuple[np.ndarray, dict[str, Any], dict]:
    """One ipopt solve; never raises: a CasADi error or a non-finite result is a failure
    (the start ``w0`` returned as the solution)."""
    try:
        sol = s["solver"](
            x0=w0, p=p, lbx=s["lbw"], ubx=s["ubw"], lbg=s["lbg"], ubg=s["ubg"],
            lam_x0=lam_x, lam_g0=lam_g,
        )  # fmt: skip
        stats = s["solver"].stats()
        status = str(stats.get("return_status", "unknown"))
        success = bool(stats.get("success", False)) or status == "Solved_To_Acceptable_Level"
        out = {k: np.asarray(sol[k]).ravel() for k in ("x", "lam_x", "lam_g")}
        if not all(np.all(np.isfinite(v)) for v in out.values()):
            return w0, _failed("not finite"), {}
        inf_pr = stats.get("iterations", {}).get("inf_pr") or [math.inf]
        return (
            out["x"],
            {
                "return_status": status,
                "success": success,
                "iter_count": int(stats.get("iter_count", 0)),
                "inf_pr": float(inf_pr[-1]),
            },
            out,
        )
    except Exception as exc:  # noqa: BLE001 - a reference run must never crash on its solver
        return w0, _failed(f"error: {exc}"), {}


def _failed(status: str) -> dict[str, Any]:
    return {"return_status": status, "success": False, "iter_count": 0, "inf_pr": math.inf}


class OraclePolicy(BasePolicy):
    """The oracle as an agent of ``AUVObstacle-v0``: privileged by design.

    It reads what no safety layer may: the true plant (``env.plant_vehicle``, at
    construction), the episode's true current (``env.episode_disturbance``, at every reset:
    a reset option may rescale or shift it), the true spheres (``info["scenario"]`` of the
    reset, not ``info["map"]``) and the true state (``info["state"]`` of every step). It
    needs them to answer one question, whether any input within the bounds kept the vehicle
    out of every sphere, and it wraps no safety filter. Example::

        env = gym.make("AUVObstacle-v0")
        oracle = OraclePolicy(env)
        obs, info = env.reset(seed=0)
        oracle.reset(info)
        action, _ = oracle.predict(obs, info=info)

    One policy serves every episode of its env's plant, bounds and period: :meth:`bind`
    points it at another env of the same kind, and a problem is built once per number of
    spheres. ``last_report`` is a :class:`~safety.report.SafetyReport` of method
    ``"oracle"`` for every step: the re-plan's solve time, success and obstacle slack on the
    step that re-planned (no solve time, no slack on the others), the plan's path, the true
    state as its "estimate" (no MHE: ``w_f``, ``e_h`` and ``e_grad`` are NaN).
    """

    uses_info = True
    """:func:`agents.evaluate.rollout` passes ``info`` to :meth:`reset` and :meth:`predict`."""

    name = ORACLE

    def __init__(self, env: gym.Env, config: OracleConfig = OracleConfig()) -> None:
        if not isinstance(config, OracleConfig):
            raise TypeError(f"config must be an OracleConfig, got {type(config).__name__}")
        self.config = config
        base = unwrap_auv(env, "OraclePolicy")
        self.vehicle, self.bounds, self.dt = base.plant_vehicle, base.bounds, base.dt
        self._tau_max = base.bounds.tau_max_array
        self._problems: dict[int, OracleProblem] = {}
        self._env = base
        self._ready = False
        self.last_report: SafetyReport | None = None
        self.last_plan: OraclePlan | None = None
        self.counts = {"solves": 0, "infeasible": 0, "failures": 0}
        """This episode's re-plans, those whose rows could not all hold, and the failed ones."""

    def bind(self, env: gym.Env) -> None:
        """Plan for ``env`` from now on: an env with the same plant, input bounds and period
        (a ValueError otherwise: its problem would differ)."""
        base = unwrap_auv(env, "OraclePolicy")
        mine = (self.vehicle, self.bounds, self.dt)
        theirs = (base.plant_vehicle, base.bounds, base.dt)
        if theirs != mine:
            raise ValueError(
                "OraclePolicy.bind: the env's plant, input bounds or period differ from the "
                f"ones this oracle was built for ({theirs[0].name} vs {mine[0].name}); build "
                "another OraclePolicy"
            )
        self._env = base
        self._ready = False

    def problem(self, n_obstacles: int) -> OracleProblem:
        """The built problem for ``n_obstacles`` spheres (built on first use)."""
        problem = self._problems.get(n_obstacles)
        if problem is None:
            problem = OracleProblem(self.vehicle, self.bounds, self.dt, n_obstacles, self.config)
            self._problems[n_obstacles] = problem
        return problem

    def reset(self, info: dict[str, Any]) -> None:
        """Start an episode from the info of ``env.reset``: its true scenario (the spheres,
        B and its heading) and the env's episode current."""
        for key in ("scenario", "state", "t"):
            if key not in info:
                raise ValueError(f"OraclePolicy.reset needs the reset's info (no {key!r} in it)")
        scenario = info["scenario"]
        self._centers = np.asarray(scenario.centers, float).reshape(-1, 3)
        self._radii = np.asarray(scenario.radii, float).reshape(-1)
        self._goal = np.array([*scenario.goal, scenario.goal_heading], float)
        self._heading_weight = float(scenario.heading_weight)
        self._force = self._env.episode_disturbance.force
        self._solver = self.problem(len(self._radii))
        self._solver.reset()
        self._plan: np.ndarray | None = None  # the inputs being applied, (N, 4)
        self._age = 0  # stages since self._plan was solved
        self._steps = 0
        self.last_report = None
        self.last_plan = None
        self.counts = {"solves": 0, "infeasible": 0, "failures": 0}
        self._ready = True

    def forecast(self, t: float) -> np.ndarray:
        """The true force p at every half sub-step from ``t`` to the horizon's end, (4, M);
        the yaw moment, white noise in the presets, forecast as zero."""
        h = self._solver.h
        times = t + 0.5 * h * np.arange(self._solver.n_forces)
        forces = np.array([self._force(float(s)) for s in times], float).T
        forces[3] = 0.0
        return forces

    def _predict(self, observation, state, episode_start, deterministic, info=None):
        """The normalised action in [-1, 1]^4: the plan's input for this stage, re-planned
        from ``info["state"]`` at every stage boundary."""
        if info is None or not self._ready:
            raise ValueError(
                "OraclePolicy plans from info['state']: call reset(info) after env.reset() "
                "and predict(obs, info=info) with the latest info"
            )
        replan = self._steps % self.config.stage_steps == 0
        if replan:
            self._replan(np.asarray(info["state"], float), float(info["t"]))
        tau = self._plan[self._age] if self._age < self.config.stages else np.zeros(N_INPUTS)
        self._steps += 1
        action = np.clip(tau / self._tau_max, -1.0, 1.0)
        self.last_report = self._report(action, np.asarray(info["state"], float), replan)
        return action.astype(np.float32), state

    def _replan(self, x: np.ndarray, t: float) -> None:
        if self._plan is not None:
            self._age += 1  # a stage has passed since the plan (and the warm start) was solved
        plan = self._solver.solve(
            x, self._goal, self._heading_weight, self._centers, self._radii,
            self.forecast(t), shift=max(self._age, 1),
        )  # fmt: skip
        self.counts["solves"] += 1
        self.last_plan = plan
        if plan.success:
            self._plan, self._age = plan.U, 0
            if plan.slack > CBF_SLACK_TOL:
                self.counts["infeasible"] += 1
            return
        self.counts["failures"] += 1
        if self._plan is None:  # nothing to fall back on: the failed iterate (else: the old plan)
            self._plan, self._age = plan.U, 0

    def _report(self, action: np.ndarray, x: np.ndarray, replan: bool) -> SafetyReport:
        plan, n = self.last_plan, len(self._radii)
        clearance = np.linalg.norm(x[:3] - self._centers, axis=1) - self._radii
        return SafetyReport(
            method=ORACLE,
            layer="mpc",
            applied=action.astype(float),
            proposed=None,
            intervened=False,
            success=plan.success if replan else True,
            status=plan.status,
            fallback=None if plan.success else "shifted_plan",
            cbf_slack=plan.slack if replan else 0.0,
            x_hat=x.copy(),
            w_f=np.full(N_STATES, math.nan),
            e_h=np.full(n, math.nan),
            e_grad=np.full(n, math.nan),
            predicted_path=plan.X[:, 0:3].copy(),
            slots=np.arange(n),
            reach=math.inf,
            slot_overflow=False,
            clearance=float(clearance.min()) if n else math.inf,
            solve_time=plan.solve_time if replan else math.nan,
            mhe_time=0.0,
            mpc_time=plan.solve_time if replan else math.nan,
            mpc_iterations=plan.iterations if replan else 0,
            qp_iterations=0,
            soft=plan.soft,
        )
