"""The safety layer's step as one C call: :class:`CompiledController`, a drop-in
:class:`~safety.controller.SafetyController`.

Each control step the Python reference runs dozens of small NumPy and CasADi calls (MHE
update, bounds, slot selection, the RTI QP with its soft retry, the fallbacks); this class
makes one call into the library of :mod:`safety.compiled.build`, which repeats that work in
C, and dresses its output as the same :class:`~safety.controller.ControlStep`, so that
:class:`~safety.report.SafetyReport` and ``info["filter"]`` are built exactly as before.
``tests/test_compiled_step.py`` holds both paths together to 1e-12 over closed loops.

:func:`make_controller` is the switch (``MPCConfig.step``, ``"auto"`` by default): it returns
this class where the C step covers the problem (the RTI solver, the uniform-grid rows cbf,
dcbf and rcbf, the filter's cost, a C compiler) and otherwise the Python controller.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from safety.compiled.binding import CFilter
from safety.compiled.build import Unsupported, library_path
from safety.controller import ControlStep, SafetyController, Task
from safety.mhe import MHEConfig, MHEEstimate
from safety.mpc import MPCConfig, MPCProblem, MPCSolution, ProblemSpec
from safety.ocp import Parameters
from safety.slots import SlotSelection

FALLBACKS = {0: None, 1: "shifted_plan", 2: "brake"}
"""The C step's status -> ``ControlStep.fallback``."""


MIN_CAPACITY = 16
"""Obstacles a C filter is first created for (a larger map recreates it)."""


def step_path(config: MPCConfig) -> str:
    """``"auto"``, ``"compiled"`` or ``"python"``: the configuration's choice."""
    return getattr(config, "step", "python")


class CompiledController(SafetyController):
    """MHE + safe MPC of one problem, each step one call into its C library.

    Same constructor, :meth:`reset` and :meth:`step` as :class:`SafetyController`, and the
    same :class:`~safety.controller.ControlStep`; it builds no CasADi function (the library
    comes from the compile cache, built on a miss). Raises
    :class:`~safety.compiled.build.Unsupported` for a problem the C step does not cover.
    """

    def __init__(self, spec: ProblemSpec, mhe_config: MHEConfig = MHEConfig()) -> None:
        self.spec = spec
        self.method = spec.method
        self.vehicle = spec.vehicle
        self.bounds = spec.bounds
        self.mhe_config = mhe_config
        self._tau_max = spec.bounds.tau_max_array
        self._N = spec.config.horizon
        self._K = spec.config.obstacle_slots
        self._par = Parameters(self._K)
        self._stage_ends = np.cumsum([spec.dt] * self._N)  # the uniform grid's stage ends
        self.library = library_path(spec, mhe_config)
        self._filter = self._new_filter(MIN_CAPACITY)
        self.failures = 0
        self.slot_overflows = 0
        self.steps = 0
        self.task = Task(np.zeros(3), 0.0, np.zeros((0, 3)), np.zeros(0))

    def _new_filter(self, capacity: int) -> CFilter:
        return CFilter(self.library, self._N, self._K, self._par.size, capacity)

    def reset(self, y0: np.ndarray, task: Task) -> None:
        """Start a run at measurement y0 (at rest) on ``task``."""
        self.task = task
        n = task.radii.shape[0]
        if n > self._filter.max_obstacles:
            self._filter = self._new_filter(max(n, 2 * self._filter.max_obstacles))
        self._filter.reset(
            y0, task.goal, task.goal_heading, task.heading_weight, task.centers, task.radii
        )
        self.failures = 0
        self.slot_overflows = 0
        self.steps = 0

    def step(
        self,
        y: np.ndarray,
        u_prop: np.ndarray | None = None,
        u_applied: np.ndarray | None = None,
        x_oracle: np.ndarray | None = None,
    ) -> ControlStep:
        """One control step; see :meth:`SafetyController.step`."""
        self._filter.step(y, u_applied, u_prop, x_oracle)
        return self.finish_step(u_prop)

    def finish_step(self, u_prop: np.ndarray | None) -> ControlStep:
        """The :class:`ControlStep` of the C filter's latest step (which :meth:`step` or a
        batched call, :func:`step_many`, ran), with the counters updated."""
        c = self._filter
        step = control_step(c, self.task, self._par, self._tau_max, u_prop, self._stage_ends)
        self.failures += not step.success
        self.slot_overflows += step.slots.overflow
        self.steps += 1
        return step

    def __getstate__(self) -> dict:
        return {
            k: v for k, v in self.__dict__.items() if k not in ("_filter", "library", "_par")
        } | {
            "_capacity": self._filter.max_obstacles,
            "_state": self._filter.state(),
            "_n": self._filter.n_obstacles,
        }

    def __setstate__(self, state: dict) -> None:
        capacity, saved, n = state.pop("_capacity"), state.pop("_state"), state.pop("_n")
        self.__dict__.update(state)
        self.library = library_path(self.spec, self.mhe_config)  # rebuilt where missing
        self._par = Parameters(self._K)  # symbols: rebuilt, not pickled
        self._filter = self._new_filter(capacity)
        self._filter.load(saved)
        self._filter.n_obstacles = n


def step_many(
    controllers: list[CompiledController],
    y: np.ndarray,
    u_applied: np.ndarray,
    u_prop: np.ndarray,
) -> list[ControlStep]:
    """One step of several compiled controllers of one library in ONE C call (a loop over
    their states in C); rows of ``y``, ``u_applied`` and ``u_prop`` (each n x 4) belong to
    the controllers in order. The same as calling each controller's :meth:`step`."""
    if not controllers:
        return []
    lib = controllers[0]._filter.lib
    handles = np.array([c._filter.handle for c in controllers], dtype=np.uintp)
    y = np.ascontiguousarray(y, float)
    u_applied = np.ascontiguousarray(u_applied, float)
    u_prop = np.ascontiguousarray(u_prop, float)
    status = np.empty(len(controllers), dtype=np.intc)
    for c in controllers:
        if c._filter.lib is not lib:
            raise ValueError("step_many takes controllers of one problem (one library)")
    lib.auv_filter_step_many(
        handles.ctypes.data,
        len(controllers),
        y.ctypes.data,
        u_applied.ctypes.data,
        u_prop.ctypes.data,
        status.ctypes.data,
    )
    return [c.finish_step(u_prop[i].copy()) for i, c in enumerate(controllers)]


def control_step(
    c: CFilter,
    task: Task,
    par: Parameters,
    tau_max: np.ndarray,
    u_prop: np.ndarray | None,
    stage_ends: np.ndarray,
) -> ControlStep:
    """The :class:`ControlStep` of the C filter's last step (arrays copied out)."""
    o, v = c.out, c.view
    K, sl = par.slots, par._slices
    p = v["p"].copy()
    N = v["U"].shape[0] // 4
    k = o.n_slots
    centers = p[sl["centers"]].reshape(K, 3)
    radii, active = p[sl["radii"]], p[sl["active"]]
    slot_e_h, slot_e_grad = p[sl["e_h"]], p[sl["e_grad"]]
    x_hat, w_f = v["x_hat"].copy(), v["w_f"].copy()
    estimate = MHEEstimate(
        x_hat=x_hat,
        w_f=w_f,
        e_h=c.e_h.copy(),
        e_grad=c.e_grad.copy(),
        cost=o.mhe_cost,
        iterations=o.mhe_iterations,
        solve_time=o.mhe_time,
        success=bool(o.mhe_success),
    )
    slots = SlotSelection(
        index=v["slot_index"][:k].astype(np.intp),
        centers=centers,
        radii=radii,
        active=active,
        e_h=slot_e_h,
        e_grad=slot_e_grad,
        reach=o.reach,
        nearest_left_out=o.nearest_left_out,
        nearest=o.nearest,
    )
    problem = MPCProblem(
        x0=x_hat,
        goal=task.goal,
        goal_heading=task.goal_heading,
        centers=centers,
        radii=radii,
        active=active,
        w_f=w_f,
        e_h=slot_e_h,
        e_grad=slot_e_grad,
        u_prop=np.zeros(4) if u_prop is None else np.asarray(u_prop, float),
        heading_weight=task.heading_weight,
    )
    U = v["U"].reshape(N, 4).T.copy()
    success = bool(o.success)
    if success:
        status = "solved (soft)" if o.soft else "solved"
    else:
        status = f"qp {o.qp_exitflag}"
    solution = MPCSolution(
        u0=np.minimum(np.maximum(U[:, 0], -tau_max), tau_max),  # np.clip, without its cost
        X=v["X"].reshape(N + 1, 8).T.copy(),
        U=U,
        cbf_slack=v["cbf_violation"].reshape(N, K).copy(),
        speed_slack=v["speed_violation"].reshape(N, 6).copy(),
        success=success,
        status=status,
        solve_time=o.mpc_time,
        iterations=o.mpc_iterations,
        qp_iterations=o.qp_iterations,
        soft=bool(o.soft),
    )
    first = o.first_slack_stage  # as SafetyController.step: the first stage whose rows
    # needed slack, and whether it lies beyond the next state (the early warning)
    return ControlStep(
        tau=v["tau"].copy(),
        success=success,
        status=status,
        fallback=FALLBACKS[o.status],
        estimate=estimate,
        solution=solution,
        slots=slots,
        problem=problem,
        solve_time=o.step_time,
        cbf_slack=o.cbf_slack,
        foresight=float(stage_ends[first]) if first >= 0 else None,
        warning=first > 0,
    )


def make_controller(
    env: Any,
    method: Any,
    cost: str,
    *,
    mpc_config: MPCConfig = MPCConfig(),
    mhe_config: MHEConfig = MHEConfig(),
) -> SafetyController:
    """The controller ``mpc_config.step`` asks for, as :meth:`SafetyController.for_env`
    builds it: :class:`CompiledController` where the C step covers the problem, else the
    Python :class:`SafetyController`. ``"compiled"`` warns (:class:`RuntimeWarning`, with
    the reason) when it falls back; ``"auto"`` falls back silently where the problem is not
    covered (another solver, method or cost, ``compile=False``) and warns only when a build
    fails."""
    choice = step_path(mpc_config)
    if choice != "python":
        spec = ProblemSpec(env.vehicle, env.dt, method, cost, env.bounds, mpc_config)
        try:
            if cost != "filter":
                raise Unsupported("the compiled step is built for the filter's cost")
            if not mpc_config.compile:
                raise Unsupported("compile=False asks for no compiled code")
            return CompiledController(spec, mhe_config)
        except Unsupported as exc:
            if choice == "compiled":
                _warn(exc)
        except (RuntimeError, OSError) as exc:
            _warn(exc)
    return SafetyController.for_env(env, method, cost, mpc_config=mpc_config, mhe_config=mhe_config)


def _warn(exc: Exception) -> None:
    warnings.warn(
        f"the compiled filter step is not available ({exc}); running the Python step",
        RuntimeWarning,
        stacklevel=3,
    )
