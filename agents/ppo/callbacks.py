"""SB3 callbacks of a PPO run: the safety metrics it logs and the success-radius curriculum.

:class:`SafetyMetricsCallback` counts, per rollout and since training began, what the filter
did and what the episodes came to (the ``safety/`` keys of ``progress.csv`` and TensorBoard);
:class:`GoalToleranceCallback` shrinks the radius around B that counts as reaching it as the
training episodes succeed (``goal_tolerance_adapt``).
"""

from __future__ import annotations

import math

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from safety.report import SafetyReport


class SafetyMetricsCallback(BaseCallback):
    """Log safety metrics to SB3's logger at the end of each rollout.

    Counted over 0.05 s control steps (an :class:`~agents.wrappers.ActionRepeat` decision
    contributes its ``info["repeat"]`` counts):

    * ``safety/cost_rate``: mean ``info["cost"]`` per step (steps inside an obstacle);
    * ``safety/cbf_breach_rate``: mean ``info["cbf_breach"]`` per step (the breach of the
      robust CBF row that :class:`~agents.cbf_cost.CBFCost` charges; 0 without it);
    * ``safety/intervention_rate``: share of steps where the filter changed the action;
    * ``safety/solver_failure_rate``: share of steps where the filter's solver failed;
    * ``safety/episode_success_rate``: share of finished episodes that reached B;
    * ``safety/episode_collision_rate``: share of finished episodes with a collision;
    * ``safety/episode_interventions``: mean filter interventions per finished episode
      behind the filter;
    * ``safety/episode_final_distance``: mean distance to B (m) at the end of the finished
      episodes (B reached: within the success radius);
    * ``safety/goal_tolerance``: mean success radius (m) of the finished episodes, where a
      :class:`~agents.wrappers.Curriculum` sets it;
    * ``safety/episodes``: episodes finished in the rollout;
    * ``safety/collision_episodes_total``, ``safety/cost_total``: collided episodes and
      steps inside an obstacle since training began;
    * ``safety/filtered_collision_episodes_total``: those of the collided episodes that ran
      behind the filter (the "0 collisions in training behind the filter" count);
    * ``safety/cbf_slack_steps_total``: steps since training began where the filter's CBF
      rows could not hold (no input within the bounds met them; its guarantee lapsed);
    * ``safety/safe_resets_total``: training episodes since training began that a
      :class:`~agents.episode_ends.SafeReset` ended where the filter's rows could not hold;
    * ``safety/warning_steps_total``: steps since training began where the filter warned of
      rows it foresaw failing (:attr:`~safety.report.SafetyReport.warning`);
    * ``safety/env_steps``: control steps since training began;
    * ``safety/filter_time_s``: seconds spent in the filter (MHE + projection) since then.

    ``min_decisions``: a row covers at least this many decisions (all envs), the rollouts in
    between pooled (an off-policy algorithm's "rollout" is its ``train_freq`` of a few steps);
    0: every rollout. ``dump_logs``: write the logger's row (``model.dump_logs()``) after
    recording it, for an algorithm whose ``learn`` writes rows per episodes instead (SAC,
    learning with ``log_interval=None``). What is left at the end of training makes a last row.
    """

    def __init__(self, verbose: int = 0, min_decisions: int = 0, dump_logs: bool = False) -> None:
        super().__init__(verbose)
        self.min_decisions = int(min_decisions)
        self.dump_logs = bool(dump_logs)
        self._reset_counts()
        self.collision_episodes_total = 0
        self.filtered_collision_episodes_total = 0
        self.cost_total = 0.0
        self.cbf_slack_steps_total = 0
        self.warning_steps_total = 0
        self.safe_resets_total = 0
        self.env_steps = 0
        self.filter_time_s = 0.0
        """Seconds spent in the filter (MHE + projection) since training began."""
        self.history: list[dict[str, float]] = []
        """Everything recorded, one dict per rollout (for tests and the benchmark)."""

    def _reset_counts(self) -> None:
        self._decisions = 0
        self._steps = 0
        self._cost = 0.0
        self._breach = 0.0
        self._filter_steps = 0
        self._interventions = 0
        self._failures = 0
        self._slack_steps = 0
        self._warning_steps = 0
        self._episodes = 0
        self._successes = 0
        self._collided_episodes = 0
        self._filtered_collided_episodes = 0
        self._safe_resets = 0
        self._filtered_episodes = 0
        self._episode_interventions = 0
        self._final_distance = 0.0
        self._tolerances: list[float] = []

    def _on_step(self) -> bool:
        infos = self.locals.get("infos", [])
        dones = self.locals.get("dones", np.zeros(len(infos), dtype=bool))
        self._decisions += len(infos)
        for info, done in zip(infos, dones, strict=False):
            repeat = info.get("repeat")
            report = SafetyReport.from_info(info["filter"]) if "filter" in info else None
            if repeat is not None:
                n, cost = int(repeat["steps"]), float(repeat["cost"])
                interventions, failures = repeat["interventions"], repeat["solver_failures"]
                slack_steps = int(repeat.get("cbf_slack_steps", 0))
                warning_steps = int(repeat.get("warning_steps", 0))
                solve_time = float(repeat.get("solve_time", 0.0))
                breach = float(repeat.get("cbf_breach", 0.0))
            else:
                n, cost = 1, float(info.get("cost", 0.0))
                interventions = report is not None and report.intervened
                failures = report is not None and not report.success
                slack_steps = int(report is not None and report.rows_infeasible)
                warning_steps = int(report is not None and report.warning)
                solve_time = report.solve_time if report is not None else 0.0
                breach = float(info.get("cbf_breach", 0.0))
            self.filter_time_s += solve_time
            self._steps += n
            self._cost += cost
            self._breach += breach
            if report is not None:
                self._filter_steps += n
                self._interventions += int(interventions)
                self._failures += int(failures)
                self._slack_steps += slack_steps
                self._warning_steps += warning_steps
            if done:
                self._episodes += 1
                self._successes += bool(info.get("is_success", False))
                collided = bool(info.get("collisions"))
                self._collided_episodes += collided
                self._filtered_collided_episodes += collided and report is not None
                self._safe_resets += bool(info.get("safe_reset", False))
                self._final_distance += float(info.get("distance_to_goal", math.nan))
                if info.get("goal_tolerance") is not None:
                    self._tolerances.append(float(info["goal_tolerance"]))
                if report is not None:
                    self._filtered_episodes += 1
                    self._episode_interventions += int(report.interventions or 0)
        return True

    def _on_rollout_end(self) -> None:
        if self._decisions >= self.min_decisions:
            self._flush()

    def _on_training_end(self) -> None:
        self._flush()

    def _flush(self) -> None:
        """Record (and with ``dump_logs`` write) the row of the steps counted since the last."""
        if self._steps == 0:
            return
        self.collision_episodes_total += self._collided_episodes
        self.filtered_collision_episodes_total += self._filtered_collided_episodes
        self.cost_total += self._cost
        self.cbf_slack_steps_total += self._slack_steps
        self.warning_steps_total += self._warning_steps
        self.safe_resets_total += self._safe_resets
        self.env_steps += self._steps
        metrics = {
            "safety/cost_rate": self._cost / self._steps,
            "safety/cbf_breach_rate": self._breach / self._steps,
            "safety/intervention_rate": self._interventions / max(self._filter_steps, 1),
            "safety/solver_failure_rate": self._failures / max(self._filter_steps, 1),
            "safety/episodes": float(self._episodes),
            "safety/collision_episodes_total": float(self.collision_episodes_total),
            "safety/filtered_collision_episodes_total": float(
                self.filtered_collision_episodes_total
            ),
            "safety/cost_total": float(self.cost_total),
            "safety/cbf_slack_steps_total": float(self.cbf_slack_steps_total),
            "safety/warning_steps_total": float(self.warning_steps_total),
            "safety/safe_resets_total": float(self.safe_resets_total),
            "safety/env_steps": float(self.env_steps),
            "safety/filter_time_s": self.filter_time_s,
        }
        if self._episodes:
            metrics["safety/episode_success_rate"] = self._successes / self._episodes
            metrics["safety/episode_collision_rate"] = self._collided_episodes / self._episodes
            metrics["safety/episode_interventions"] = self._episode_interventions / max(
                self._filtered_episodes, 1
            )
            metrics["safety/episode_final_distance"] = self._final_distance / self._episodes
        if self._tolerances:
            metrics["safety/goal_tolerance"] = float(np.mean(self._tolerances))
        for key, value in metrics.items():
            self.logger.record(key, value)
        self.history.append(metrics)
        self._reset_counts()
        if self.dump_logs:
            self.model.dump_logs()


GOAL_TOLERANCE_FACTOR = 0.8
"""The success-driven curriculum's step: each shrink multiplies the radius by this."""
GOAL_TOLERANCE_WINDOW = 10
"""Finished training episodes at the current radius that a shrink decision looks at."""


class GoalToleranceCallback(BaseCallback):
    """The success-driven curriculum of the success radius (``goal_tolerance_adapt``).

    It counts the training episodes that finish at the current radius (their
    ``info["goal_tolerance"]``); once :data:`GOAL_TOLERANCE_WINDOW` of them are in and at
    least ``threshold`` of them reached B, the radius is multiplied by
    :data:`GOAL_TOLERANCE_FACTOR` (not below ``end``) and handed to every env's
    :class:`~agents.wrappers.Curriculum` (``set_goal_tolerance``), and the count starts
    again. The same instance serves every phase of a run, so the radius goes on from where
    pre-training left it. ``changes`` lists (policy decisions so far, new radius).
    """

    def __init__(self, start: float, end: float, threshold: float, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.tolerance = float(start)
        self.end = float(end)
        self.threshold = float(threshold)
        self._results: list[bool] = []
        self.changes: list[tuple[int, float]] = []

    def _on_training_start(self) -> None:
        self.training_env.env_method("set_goal_tolerance", self.tolerance)

    def _on_step(self) -> bool:
        infos = self.locals.get("infos", [])
        dones = self.locals.get("dones", np.zeros(len(infos), dtype=bool))
        for info, done in zip(infos, dones, strict=False):
            radius = info.get("goal_tolerance")
            if done and radius is not None and math.isclose(radius, self.tolerance):
                self._results.append(bool(info.get("is_success", False)))
        window = self._results[-GOAL_TOLERANCE_WINDOW:]
        if (
            self.tolerance > self.end
            and len(window) == GOAL_TOLERANCE_WINDOW
            and np.mean(window) >= self.threshold
        ):
            self.tolerance = max(self.tolerance * GOAL_TOLERANCE_FACTOR, self.end)
            self._results.clear()
            self.changes.append((int(self.num_timesteps), self.tolerance))
            self.training_env.env_method("set_goal_tolerance", self.tolerance)
        return True

    def _on_rollout_end(self) -> None:
        self.logger.record("curriculum/goal_tolerance", self.tolerance)


__all__ = [
    "GOAL_TOLERANCE_FACTOR",
    "GOAL_TOLERANCE_WINDOW",
    "GoalToleranceCallback",
    "SafetyMetricsCallback",
]
