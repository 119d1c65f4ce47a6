"""The summary table and the figures of a sweep, from a made-up frame
(agents/sweep/report.py)."""

from __future__ import annotations

import numpy as np
from sweep_support import assert_png

from agents.sweep import plot_curves, plot_heatmap, summary_table


def _frame():
    import pandas as pd

    rows = []
    for method, margin in (("cbf", -0.05), ("rcbf", 0.03)):
        for amp in (0.5, 1.0, 2.0):
            for omega in (0.08, 0.16):
                for seed in (0, 1):
                    clearance = 0.1 + margin * amp - 0.01 * seed
                    rows.append(dict(method=method, amplitude_scale=amp, omega=omega,
                                     seed=seed, min_clearance=clearance,
                                     collided=clearance < 0, reached_goal=True,
                                     solver_failures=0, solve_ms_median=1.0))  # fmt: skip
    return pd.DataFrame(rows)


def test_summary_says_where_each_method_first_collides():
    table = summary_table(_frame(), ["method", "amplitude_scale", "omega", "seed"])
    lines = table.splitlines()
    assert lines[0].startswith("| method | cells | collision rate | worst clearance (m)")
    assert "first collides at amplitude_scale" in lines[0]
    cbf = next(line for line in lines if line.startswith("| cbf |"))
    rcbf = next(line for line in lines if line.startswith("| rcbf |"))
    # cbf: clearance 0.1 - 0.05 amp - 0.01 seed, inside only at amp 2 with seed 1
    assert "| 12 | 17% | -0.010 |" in cbf and "| 2 (50%) |" in cbf
    assert "| 0% |" in rcbf and rcbf.endswith("| none | none |")


def test_heatmap_and_curves_are_drawn(tmp_path):
    plot_heatmap(tmp_path / "h.png", _frame(), "amplitude_scale", "omega")
    plot_curves(tmp_path / "c.png", _frame(), "amplitude_scale")
    assert_png(tmp_path / "h.png")
    assert_png(tmp_path / "c.png")


def _judged_frame():
    """The oracle and two methods over amplitude x seed; at amplitude 2 seed 1 the oracle
    collides too (unavoidable); at amplitude 1 it was not run."""
    import pandas as pd

    rows = []
    collide = {
        "oracle": {(2.0, 1)},
        "rcbf": {(2.0, 0), (2.0, 1)},
        "vrcbf": {(2.0, 1)},
    }
    for method, hits in collide.items():
        for amp in (1.0, 1.5, 2.0):
            for seed in (0, 1):
                if method == "oracle" and amp == 1.0:
                    continue
                hit = (amp, seed) in hits or (method == "rcbf" and amp == 1.0 and seed == 0)
                rows.append(dict(method=method, amplitude_scale=amp, omega=0.08, seed=seed,
                                 min_clearance=-0.02 if hit else 0.05, collided=hit,
                                 reached_goal=True, solver_failures=0,
                                 solve_ms_median=1.0))  # fmt: skip
    return pd.DataFrame(rows)


def test_the_oracle_judges_which_collisions_were_avoidable():
    from agents.sweep.report import with_verdicts

    frame = with_verdicts(_judged_frame())
    rcbf = frame[frame["method"] == "rcbf"].set_index(["amplitude_scale", "seed"])
    assert rcbf.loc[(2.0, 0), "avoidable_collision"] == 1.0  # the oracle kept clear there
    assert rcbf.loc[(2.0, 1), "avoidable_collision"] == 0.0  # the oracle collided too
    assert rcbf.loc[(2.0, 1), "unavoidable"] == 1.0
    assert rcbf.loc[(1.5, 0), "avoidable_collision"] == 0.0  # no collision
    # where the oracle did not run, no verdict (the collision at amplitude 1 is not judged)
    assert np.isnan(rcbf.loc[(1.0, 0), "avoidable_collision"])
    table = summary_table(_judged_frame(), ["method", "amplitude_scale", "seed"]).splitlines()
    assert "| collided though avoidable | oracle collided (unavoidable) |" in table[0]
    assert next(x for x in table if x.startswith("| rcbf |")).count("| 25% of 4 | 25% of 4 |")
    assert next(x for x in table if x.startswith("| vrcbf |")).count("| 0% of 4 | 25% of 4 |")


def test_the_heatmap_adds_a_row_for_the_oracles_verdict(tmp_path):
    from PIL import Image

    plot_heatmap(tmp_path / "judged.png", _judged_frame(), "amplitude_scale", "seed")
    plot_heatmap(tmp_path / "plain.png", _frame(), "amplitude_scale", "seed")
    assert_png(tmp_path / "judged.png")
    judged = Image.open(tmp_path / "judged.png").size
    plain = Image.open(tmp_path / "plain.png").size
    assert judged[1] > plain[1] * 1.3  # three rows of panels against two


def test_without_the_oracle_there_is_no_verdict():
    from agents.sweep.report import with_verdicts

    frame = _frame()
    assert with_verdicts(frame) is frame
    assert "avoidable" not in summary_table(frame, ["method", "amplitude_scale"])
