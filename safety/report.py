"""What one step of a safety layer did, as one typed record.

:class:`SafetyReport` is emitted by both safety layers: the filter
(:class:`~safety.filter.SafetyFilter`, which puts its plain-dict view :meth:`SafetyReport.as_info`
in ``info["filter"]`` for Gymnasium users) and the paper's planner
(:class:`~agents.mpc_policy.MPCPolicy`, as ``policy.last_report``). Whatever reads a step of a
safety layer (the evaluation loop, the training wrappers and callbacks, the drawing of the
overlay) reads this record, through :meth:`SafetyReport.from_info` where all it has is an
``info`` dict. The dict view carries the same keys it always had.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from safety.ocp import CBF_SLACK_TOL

if TYPE_CHECKING:
    from safety.controller import ControlStep


def rows_infeasible(cbf_slack: float) -> bool:
    """Whether CBF rows that needed this slack could not all hold: it is above
    :data:`CBF_SLACK_TOL`."""
    return cbf_slack > CBF_SLACK_TOL


@dataclass(frozen=True)
class SafetyReport:
    """One step of a safety layer: what it was asked, what it applied, how sure it was.

    Actions are normalised (``tau / tau_max``, in [-1, 1]^4) as the env takes them; the
    estimate, the margins and the plan are the MHE's and the MPC's of this step.
    """

    method: str
    """The CBF variant's label, e.g. ``"rcbf"`` or ``"dcbf:0.05"``."""
    layer: str
    """``"filter"`` (projects a proposal) or ``"mpc"`` (the planner)."""
    applied: np.ndarray
    """The normalised action applied, (4,)."""
    proposed: np.ndarray | None
    """The normalised action proposed to a filter, (4,); ``None`` for the planner."""
    intervened: bool
    """Whether the filter changed the proposal (beyond a solver tolerance)."""
    success: bool
    """Whether the MPC solve succeeded (else the step applied a fallback)."""
    status: str
    fallback: str | None
    """``None``, ``"shifted_plan"`` or ``"brake"``."""
    cbf_slack: float
    """Largest slack the CBF rows took: 0 where every row held, > 0 where no input within the
    bounds met them (the least violation was applied; the guarantee lapses there)."""
    x_hat: np.ndarray
    """The MHE's state estimate, (8,)."""
    w_f: np.ndarray
    """The MHE's perturbation estimate w_f, (8,) (eq. 29)."""
    e_h: np.ndarray
    """The robust margins e_h per map obstacle (eq. 25)."""
    e_grad: np.ndarray
    predicted_path: np.ndarray
    """The plan's positions, (N + 1, 3)."""
    slots: np.ndarray
    """Indices of the map obstacles the MPC held this step."""
    reach: float
    slot_overflow: bool
    clearance: float
    """m: the estimated position's clearance to the nearest obstacle's robust surface
    sqrt(r^2 + e_h), as the MHE saw it this step (inf without obstacles)."""
    solve_time: float
    """Seconds: MHE + MPC of this step."""
    mhe_time: float
    mpc_time: float
    mpc_iterations: int
    qp_iterations: int
    soft: bool
    failures: int | None = None
    """Failed solves so far this episode (a filter's count)."""
    interventions: int | None = None
    """Interventions so far this episode (a filter's count)."""
    slot_overflows: int | None = None
    """Steps so far this episode with more obstacles in reach than slots (a filter's count)."""
    env_reward: float | None = None
    """The env's reward before the filter's intervention penalty."""
    foresight: float | None = None
    """Seconds ahead to the first predicted state whose CBF rows could not hold in this
    step's plan (``None`` when every row held)."""
    warning: bool = False
    """The early warning: the plan foresees, ``foresight`` s ahead, a state whose rows cannot
    hold, while those of the next state still do. A look-ahead variant (``vrcbf``) sees
    seconds ahead; the paper's horizon, 0.4 s."""

    @property
    def rows_infeasible(self) -> bool:
        """Whether the CBF rows could not all hold (:func:`rows_infeasible`)."""
        return rows_infeasible(self.cbf_slack)

    @classmethod
    def from_step(
        cls,
        step: ControlStep,
        method: str,
        tau_max: np.ndarray,
        **filtered: Any,
    ) -> SafetyReport:
        """The report of a :class:`~safety.controller.ControlStep`. A filter passes what it
        adds (``proposed``, ``applied``, ``intervened``, its episode counters and
        ``env_reward``); without them it is the planner's report, which applied the step's
        tau (normalised)."""
        est, sol = step.estimate, step.solution
        if "proposed" not in filtered:
            filtered = {"proposed": None, "intervened": False, **filtered}
        filtered.setdefault("applied", np.clip(step.tau / tau_max, -1.0, 1.0))
        return cls(
            method=method,
            layer="mpc" if filtered["proposed"] is None else "filter",
            success=step.success,
            status=step.status,
            fallback=step.fallback,
            cbf_slack=step.cbf_slack,
            x_hat=est.x_hat.copy(),
            w_f=est.w_f.copy(),
            e_h=est.e_h.copy(),
            e_grad=est.e_grad.copy(),
            predicted_path=sol.X[0:3].T.copy(),
            slots=step.slots.index.copy(),
            reach=step.slots.reach,
            slot_overflow=step.slots.overflow,
            clearance=step.slots.nearest,
            solve_time=step.solve_time,
            mhe_time=est.solve_time,
            mpc_time=sol.solve_time,
            mpc_iterations=sol.iterations,
            qp_iterations=sol.qp_iterations,
            soft=sol.soft,
            foresight=step.foresight,
            warning=step.warning,
            **filtered,
        )

    def as_info(self) -> dict[str, Any]:
        """The plain-dict view (``info["filter"]``): every field but ``layer``, by name; a
        planner's report leaves out the filter's fields (proposal, counters, env reward)."""
        info = {
            "status": self.status,
            "success": self.success,
            "fallback": self.fallback,
            "solve_time": self.solve_time,
            "mhe_time": self.mhe_time,
            "mpc_time": self.mpc_time,
            "mpc_iterations": self.mpc_iterations,
            "qp_iterations": self.qp_iterations,
            "soft": self.soft,
            "cbf_slack": self.cbf_slack,
            "x_hat": self.x_hat,
            "w_f": self.w_f,
            "e_h": self.e_h,
            "e_grad": self.e_grad,
            "slots": self.slots,
            "reach": self.reach,
            "slot_overflow": self.slot_overflow,
            "predicted_path": self.predicted_path,
            "clearance": self.clearance,
            "foresight": self.foresight,
            "warning": self.warning,
        }
        if self.layer == "filter":
            info.update(
                proposed=self.proposed,
                applied=self.applied,
                intervened=self.intervened,
                failures=self.failures,
                interventions=self.interventions,
                slot_overflows=self.slot_overflows,
                method=self.method,
                env_reward=self.env_reward,
            )
        return info

    @classmethod
    def from_info(cls, info: Mapping[str, Any]) -> SafetyReport:
        """The report behind a plain-dict view (``info["filter"]``); a KeyError names a
        missing entry."""
        filtered = "proposed" in info
        return cls(
            method=info.get("method", ""),
            layer="filter" if filtered else "mpc",
            applied=np.asarray(info["applied"], float) if "applied" in info else np.zeros(4),
            proposed=np.asarray(info["proposed"], float) if filtered else None,
            intervened=bool(info.get("intervened", False)),
            success=bool(info["success"]),
            status=str(info["status"]),
            fallback=info["fallback"],
            cbf_slack=float(info["cbf_slack"]),
            x_hat=np.asarray(info["x_hat"], float),
            w_f=np.asarray(info["w_f"], float),
            e_h=np.asarray(info["e_h"], float),
            e_grad=np.asarray(info["e_grad"], float),
            predicted_path=np.asarray(info["predicted_path"], float).reshape(-1, 3),
            slots=np.asarray(info["slots"]),
            reach=float(info["reach"]),
            slot_overflow=bool(info["slot_overflow"]),
            clearance=float(info["clearance"]),
            solve_time=float(info["solve_time"]),
            mhe_time=float(info["mhe_time"]),
            mpc_time=float(info["mpc_time"]),
            mpc_iterations=int(info["mpc_iterations"]),
            qp_iterations=int(info["qp_iterations"]),
            soft=bool(info["soft"]),
            failures=info.get("failures"),
            interventions=info.get("interventions"),
            slot_overflows=info.get("slot_overflows"),
            env_reward=info.get("env_reward"),
            foresight=info.get("foresight"),
            warning=bool(info.get("warning", False)),
        )
