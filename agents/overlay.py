"""What the safety layer knew and did, drawn over the env's frames.

The safety layer emits what it did and draws nothing: a
:class:`~safety.report.SafetyReport` per step (the filter's ``info["filter"]`` is its dict
view, the MPC planner's ``last_report``). This module is the drawing that reads them.
:class:`SafetyView` is one step of a safety layer with the map it held
(:meth:`SafetyView.of`; :func:`filter_view` and :func:`planner_view` build them for a filter
and a planner). :class:`SafetyOverlay` draws it
on an :class:`auv_gym.render.OverlayLayer` over a frame of :class:`auv_gym.render.Renderer`:

* the proposed force (pink) and the applied one (green) as arrows at the vehicle, in the
  top, side and close-up views (the horizontal, resp. x-z, part of tau in earth axes);
* a red ring round the vehicle when the filter changed the proposal;
* the obstacles as the safety layer sees them: its map h_a (dashed, with the map error),
  and for the robust CBF the shell ||p - c||^2 = r^2 + e_h that its margin keeps the
  vehicle out of (dotted; radius sqrt(r^2 + e_h), eqs. 25-28,
  :func:`safety.slots.robust_radius`);
* the MHE's estimated current as a force, p_hat = M(eta_hat) w_f[4:8] with the nominal
  M(eta) = J M J^T (eq. 10c, :func:`auv_gym.dynamics.disturbance_force`), beside the true
  one on the frame's compass;
* the estimated position x_hat and its clearance to the map (and to the shell);
* the MPC's predicted positions over the horizon, when the step has them.

:class:`FilterOverlay` is the Gymnasium wrapper that puts it on ``env.render()``'s frames
(so on what ``RecordVideo`` records); :class:`agents.video.VideoRecorder` draws the same.
The env and the filter know nothing of it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import RecordConstructorArgs
from matplotlib.patches import Circle

from auv_gym.dynamics import disturbance_force
from auv_gym.env import AUVObstacleEnv
from auv_gym.params import VehicleParams
from auv_gym.render import (
    ENV_PANEL_LINES,
    TITLE_OVERLAY_X,
    Arrow,
    OverlayLayer,
    circles_path,
    panel_line,
    rotate_to_earth,
    sphere_slice,
)
from safety.cbf import CBFSpec
from safety.filter import SafetyFilter
from safety.report import SafetyReport
from safety.slots import robust_radius

PROPOSED_COLOR = "deeppink"
APPLIED_COLOR = "tab:green"
INTERVENTION_COLOR = "red"
MAP_COLOR = "navy"
SHELL_COLOR = "darkgoldenrod"
ESTIMATE_COLOR = "darkmagenta"
PLAN_COLOR = "darkviolet"

FORCE_SCALE = {"top": 1.0 / 25.0, "side": 1.0 / 25.0, "close": 0.35 / 25.0}
"""Metres of arrow per newton in each view (25 N is 1 m in the top view)."""

HEAD = {"top": 0.22, "side": 0.22, "close": 0.06}
"""Arrow head lengths (m) per view."""

VIEW_AXES = {"top": (0, 1), "side": (0, 2), "close": (0, 1)}
"""The earth axes (x, y, z as 0, 1, 2) each view plots."""


@dataclass(frozen=True)
class SafetyView:
    """One step of a safety layer, as much of it as is known (``None`` where not)."""

    label: str
    """What the layer is, e.g. ``"rcbf filter"`` or ``"rcbf MPC"``."""
    robust: bool
    """Whether the CBF keeps the margin e_h (the robust CBF)."""
    map_centers: np.ndarray
    map_radii: np.ndarray
    applied: np.ndarray | None = None
    """Applied tau, body frame (N, N, N, N m)."""
    proposed: np.ndarray | None = None
    """Proposed tau (a filter's input), body frame."""
    intervened: bool = False
    interventions: int | None = None
    x_hat: np.ndarray | None = None
    w_f: np.ndarray | None = None
    e_h: np.ndarray | None = None
    predicted_path: np.ndarray | None = None
    """(N + 1, 3) predicted positions."""
    success: bool = True
    fallback: str | None = None
    solve_time: float | None = None

    @classmethod
    def of(
        cls, report: SafetyReport | None, env: AUVObstacleEnv, method: str | CBFSpec, layer: str
    ) -> SafetyView:
        """One step of the ``layer`` (``"filter"`` or ``"mpc"``) with CBF ``method`` on
        ``env``, from its :class:`~safety.report.SafetyReport` (``None`` before the first
        step: the map only)."""
        spec = CBFSpec.parse(report.method if report is not None and report.method else method)
        centers, radii = env.safety_map()
        label = f"{spec.label} {'filter' if layer == 'filter' else 'MPC'}"
        if report is None:
            return cls(label, spec.robust, centers, radii)
        tau_max = env.bounds.tau_max_array
        return cls(
            label=label,
            robust=spec.robust,
            map_centers=centers,
            map_radii=radii,
            applied=report.applied * tau_max,
            proposed=None if report.proposed is None else report.proposed * tau_max,
            intervened=report.intervened,
            interventions=report.interventions,
            x_hat=report.x_hat,
            w_f=report.w_f,
            e_h=report.e_h,
            predicted_path=report.predicted_path,
            success=report.success,
            fallback=report.fallback,
            solve_time=report.solve_time,
        )


def find_safety_filter(env: gym.Env) -> SafetyFilter | None:
    """The :class:`~safety.filter.SafetyFilter` in ``env``'s wrapper stack (the outermost
    one), or None."""
    while isinstance(env, gym.Wrapper):
        if isinstance(env, SafetyFilter):
            return env
        env = env.env
    return None


def filter_view(safety_filter: SafetyFilter, report: Mapping[str, Any] | None) -> SafetyView:
    """What ``safety_filter`` did at the step whose ``info["filter"]`` is ``report`` (None
    after a reset: its map only)."""
    typed = None if report is None else SafetyReport.from_info(report)
    return SafetyView.of(typed, safety_filter.unwrapped, safety_filter.method, "filter")


def planner_view(env: AUVObstacleEnv, policy: Any) -> SafetyView | None:
    """What the MPC planner ``policy`` (:class:`~agents.mpc_policy.MPCPolicy`, stepping
    ``env``) did at its latest step (``policy.last_report``); its map only before the first;
    None for a policy without a CBF ``method``."""
    method = getattr(policy, "method", None)
    if method is None:
        return None
    return SafetyView.of(getattr(policy, "last_report", None), env, method, "mpc")


class SafetyOverlay:
    """Draws :class:`SafetyView` s over :class:`auv_gym.render.Renderer` frames."""

    def __init__(self) -> None:
        self.layer = OverlayLayer()
        self._build()

    def __reduce__(self):
        return (type(self), ())  # a copy (pickle, deepcopy) draws on a fresh layer

    def _build(self) -> None:
        ax = self.layer.axes
        self._proposed = {
            v: Arrow(ax[v], PROPOSED_COLOR, head=HEAD[v], width=0.25 * HEAD[v]) for v in HEAD
        }
        self._applied = {
            v: Arrow(ax[v], APPLIED_COLOR, head=HEAD[v], width=0.35 * HEAD[v]) for v in HEAD
        }
        self._ring = {
            v: ax[v].add_patch(Circle((0, 0), r, fill=False, edgecolor=INTERVENTION_COLOR, lw=2))
            for v, r in (("top", 0.3), ("close", 0.09))
        }
        self._plan = {
            v: ax[v].plot([], [], ".-", color=PLAN_COLOR, lw=1.0, ms=3.5)[0]
            for v in ("top", "side", "close")
        }
        (self._x_hat,) = ax["close"].plot(
            [], [], "o", mfc="none", mec=ESTIMATE_COLOR, ms=9, mew=1.5
        )
        (self._map_clear,) = ax["close"].plot([], [], ":", color=MAP_COLOR, lw=1.2)
        self._estimate = Arrow(ax["compass"], ESTIMATE_COLOR, head=6.0, width=1.2)
        for group in (self._applied, self._proposed):  # the thin proposal on top
            for arrow in group.values():
                self.layer.add(*arrow.artists)
        self.layer.add(*self._ring.values(), *self._plan.values(), self._x_hat, self._map_clear)
        self.layer.add(*self._estimate.artists)
        self._lines = [
            self.layer.text.add("panel", xy=(0.03, panel_line(ENV_PANEL_LINES + k)))
            for k in range(7)
        ]
        self._title = self.layer.text.add(
            "title", xy=(TITLE_OVERLAY_X, 0.5), size=18, bold=True, anchor="lm"
        )
        # the map and the shell: one polyline of all circles per view
        self._outlines = {
            (v, kind): ax[v].plot([], [], ls, color=color, lw=1.2)[0]
            for v in ("top", "side", "close")
            for kind, color, ls in (("map", MAP_COLOR, "--"), ("shell", SHELL_COLOR, ":"))
        }
        self.layer.add(*self._outlines.values())

    def draw(self, frame: np.ndarray, env: Any, view: SafetyView) -> np.ndarray:
        """``frame`` (drawn by ``env``'s renderer now) with ``view`` over it.

        ``env`` is the :class:`~auv_gym.env.AUVObstacleEnv` the frame shows: its scenario,
        path and state fix the views' limits, its nominal vehicle converts w_f to a force.
        """
        centers = np.asarray(view.map_centers, float).reshape(-1, 3)
        radii = np.asarray(view.map_radii, float).reshape(-1)
        x, y, z, psi = (float(v) for v in env.state[:4])
        e_h = view.e_h if view.e_h is not None and len(view.e_h) == len(radii) else None
        shell = robust_radius(radii, e_h) if view.robust and e_h is not None else None
        self._draw_outlines(centers, {"map": radii, "shell": shell}, z)
        forces = {
            name: None if tau is None else rotate_to_earth(tau, psi)
            for name, tau in (("proposed", view.proposed), ("applied", view.applied))
        }
        self._draw_forces(forces, view.intervened, (x, y, z))
        self._draw_plan(view.predicted_path)
        # the panel, below the env's lines; the first two stay short of the compass
        lines = self._status_lines(view, forces)
        lines += self._draw_estimate(view, env.vehicle, centers, radii, shell)
        lines += self._solver_lines(view)
        legend = "map --, shell ··" if shell is not None else "map --"
        if view.predicted_path is not None:
            legend += ", plan ·-·"
        lines.append((legend + ", estimate o", MAP_COLOR))
        self._title.text, self._title.color = lines[0]
        blank = [("", "0.2")] * len(self._lines)
        for item, (text, color) in zip(self._lines, lines + blank, strict=False):
            item.text, item.color = text, color
        return self.layer.compose(frame, env.scenario, env.path, (x, y, z))

    def _draw_outlines(
        self, centers: np.ndarray, radii: Mapping[str, np.ndarray | None], depth: float
    ) -> None:
        """The map's spheres and the robust shell (``None``: not drawn) in every view."""
        for v, dims in VIEW_AXES.items():
            for kind, rad in radii.items():
                line = self._outlines[(v, kind)]
                if rad is None:
                    line.set_data([], [])
                    continue
                if v == "close":  # cut at the vehicle's depth, like the frame's close-up
                    rad = np.array(
                        [sphere_slice(c, r, depth) for c, r in zip(centers, rad, strict=True)]
                    )
                line.set_data(*circles_path(centers, rad, dims))

    def _draw_forces(
        self, forces: Mapping[str, np.ndarray | None], intervened: bool, here: tuple
    ) -> None:
        """The force arrows (earth frame) at the vehicle, and the intervention ring."""
        for v, (i, j) in VIEW_AXES.items():
            for name, group in (("proposed", self._proposed), ("applied", self._applied)):
                f = forces[name]
                if f is None or (name == "proposed" and not intervened):
                    group[v].set_visible(False)  # an unchanged proposal hides under "applied"
                    continue
                s = FORCE_SCALE[v]
                group[v].set(here[i], here[j], here[i] + s * f[i], here[j] + s * f[j])
        for ring in self._ring.values():
            ring.set_center(here[:2])
            ring.set_visible(intervened)

    def _draw_plan(self, path: np.ndarray | None) -> None:
        for v, line in self._plan.items():
            if path is None or not len(path):
                line.set_data([], [])
            else:
                line.set_data(path[:, 0], path[:, VIEW_AXES[v][1]])

    @staticmethod
    def _status_lines(
        view: SafetyView, forces: Mapping[str, np.ndarray | None]
    ) -> list[tuple[str, str]]:
        """What the layer did, and the size of each force."""
        if view.proposed is None:
            lines = [(view.label, "0.2")]
        elif view.intervened:
            lines = [(f"{view.label}: INTERVENED", INTERVENTION_COLOR)]
        else:
            lines = [(f"{view.label}: passes", "0.2")]
        for name, color in (("proposed", PROPOSED_COLOR), ("applied", APPLIED_COLOR)):
            if forces[name] is not None:
                lines.append((f"{name:<8} |f| {np.linalg.norm(forces[name]):4.1f} N", color))
        return lines

    def _draw_estimate(
        self,
        view: SafetyView,
        vehicle: VehicleParams,
        centers: np.ndarray,
        radii: np.ndarray,
        shell: np.ndarray | None,
    ) -> list[tuple[str, str]]:
        """The MHE's current on the compass, x_hat and its clearance; their panel lines."""
        lines = []
        if view.w_f is not None and view.x_hat is not None:
            p_hat = disturbance_force(view.x_hat, np.asarray(view.w_f, float)[4:8], vehicle)
            self._estimate.set(0.0, 0.0, float(p_hat[0]), float(p_hat[1]))
            lines.append((f"MHE current {math.hypot(p_hat[0], p_hat[1]):4.1f} N", ESTIMATE_COLOR))
        else:
            self._estimate.set_visible(False)
        if view.x_hat is None or not len(radii):
            self._x_hat.set_data([], [])
            self._map_clear.set_data([], [])
            return lines
        p = np.asarray(view.x_hat, float)[0:3]
        dist = np.linalg.norm(centers - p, axis=1)
        k = int(np.argmin(dist - radii))
        text = f"estimate to map {dist[k] - radii[k]:+.3f} m"
        if shell is not None:
            text += f", shell {np.min(dist - shell):+.3f}"
        lines.append((text, MAP_COLOR))
        self._x_hat.set_data([p[0]], [p[1]])
        surf = centers[k] + radii[k] * (p - centers[k]) / max(dist[k], 1e-9)
        self._map_clear.set_data([p[0], surf[0]], [p[1], surf[1]])
        return lines

    @staticmethod
    def _solver_lines(view: SafetyView) -> list[tuple[str, str]]:
        if view.applied is None:
            return []
        solver = "solver ok" if view.success else f"solver FAILED: {view.fallback}"
        if view.solve_time is not None:
            solver += f" {1e3 * view.solve_time:.1f} ms"
        if view.interventions is not None:
            solver += f", {view.interventions} interventions"
        return [(solver, "0.2" if view.success else INTERVENTION_COLOR)]


class FilterOverlay(gym.Wrapper, RecordConstructorArgs):
    """Draw what the :class:`~safety.filter.SafetyFilter` below did over ``env.render()``.

    The filter draws nothing: it reports each step in ``info["filter"]``. This wrapper keeps
    the latest report (from ``step``; ``None`` after ``reset``, when the overlay shows the
    filter's map only) and draws it with :class:`SafetyOverlay` over every ``rgb_array``
    frame of the env below: the forces, the intervention, the map and the robust shell, the
    MHE's current and position, the plan. Other render modes pass through unchanged.
    Wrappers between the two are fine as long as they hand ``info["filter"]`` on.

    Args:
        env: an ``AUVObstacle-v0`` env with a ``SafetyFilter`` in its wrapper stack.

    Example::

        import gymnasium as gym
        from gymnasium.wrappers import RecordVideo

        import auv_gym
        from agents.overlay import FilterOverlay
        from safety import SafetyFilter

        env = FilterOverlay(SafetyFilter(gym.make("AUVObstacle-v0", render_mode="rgb_array")))
        obs, info = env.reset(seed=0)
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        frame = env.render()  # the env's frame, what the filter did drawn over it
        env = RecordVideo(env, "videos")  # records the overlaid frames
    """

    def __init__(self, env: gym.Env) -> None:
        RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        safety_filter = find_safety_filter(env)
        if safety_filter is None:
            raise TypeError(
                "FilterOverlay draws what a SafetyFilter reports in info['filter']: wrap a "
                f"SafetyFilter-wrapped env, got {env} with no SafetyFilter in it"
            )
        self.safety_filter = safety_filter
        """The filter whose reports are drawn."""
        self.report: dict[str, Any] | None = None
        """The latest ``info["filter"]`` (``None`` after a reset)."""
        self._overlay: SafetyOverlay | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.report = info.get("filter")
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.report = info.get("filter")
        return obs, reward, terminated, truncated, info

    def render(self) -> Any:
        """The env's frame with the overlay drawn over it (``rgb_array``; other modes'
        results pass through)."""
        frame = self.env.render()
        if not isinstance(frame, np.ndarray):
            return frame
        if self._overlay is None:
            self._overlay = SafetyOverlay()
        view = filter_view(self.safety_filter, self.report)
        return self._overlay.draw(frame, self.safety_filter.unwrapped, view)


__all__ = [
    "FilterOverlay",
    "SafetyOverlay",
    "SafetyView",
    "filter_view",
    "find_safety_filter",
    "planner_view",
]
