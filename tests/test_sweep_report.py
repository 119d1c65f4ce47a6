"""The summary table and the figures of a sweep, from a made-up frame
(agents/sweep/report.py)."""

from __future__ import annotations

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
