"""The one table writer of the records: grouping, order, and the cells paper and compare share."""

from __future__ import annotations

from agents import tables
from agents.compare import compare_table
from agents.paper import summary_table


def _record(**kw):
    base = {
        "collided": False, "reached_goal": True, "min_clearance": 0.1, "time_to_goal": 40.0,
        "solver_failures": 0, "cbf_slack_steps": 0, "solve_ms_median": 1.0, "solve_ms_p95": 2.0,
        "return": 10.0, "cost": 0.0, "interventions": 3,
    }  # fmt: skip
    return {**base, **kw}


def test_groups_are_rows_in_the_order_their_keys_first_appear():
    records = [{"a": "y", "b": 1}, {"a": "x", "b": 2}, {"a": "y", "b": 2}, {"a": "y", "b": 1}]
    text = tables.markdown_table(
        records,
        by=[tables.field("a"), tables.field("b")],
        columns=[tables.label("a", "a"), tables.label("b", "b"), tables.count("n")],
    )
    assert text.splitlines() == [
        "| a | b | n |",
        "|---|---|---|",
        "| y | 1 | 2 |",
        "| y | 2 | 1 |",
        "| x | 2 | 1 |",  # (x, 1) does not occur: no row
    ]


def test_the_paper_table_pools_seeds_per_method():
    records = [
        _record(method="rcbf", min_clearance=0.03, time_to_goal=45.0),
        _record(method="cbf", collided=True, min_clearance=-0.05, cbf_slack_steps=4),
        _record(method="rcbf", min_clearance=0.01, time_to_goal=None, reached_goal=False,
                solve_ms_median=None, solve_ms_p95=None),
    ]  # fmt: skip
    lines = summary_table(records).splitlines()
    assert lines[2] == "| rcbf | 2 | 0/2 | +0.010 / +0.020 | 1/2 | 45.0 | 0 | 0 | 1.0 / 2.0 |"
    assert lines[3] == "| cbf | 1 | 1/1 | -0.050 / -0.050 | 1/1 | 40.0 | 0 | 4 | 1.0 / 2.0 |"


def test_the_compare_table_pools_random_layouts_per_agent():
    records = [
        _record(agent="scripted", scenario="paper", collided=True, cost=12.0),
        _record(agent="scripted", scenario="random:3", interventions=0),
        _record(agent="scripted", scenario="random:4", collided=True, interventions=0),
        _record(agent="mpc", scenario="random:3", solver_failures=2, warning_steps=5,
                warning_lead=1.5),
        _record(agent="mpc", scenario="random:4", warning_steps=1, warning_lead=0.5),
        _record(agent="mpc", scenario="random:5", warning_steps=2, warning_lead=None),
    ]  # fmt: skip
    lines = compare_table(records).splitlines()
    assert lines[2:] == [
        "| scripted | paper | 1 | 100% | 100% | 10.0 | 12.0 | 3 | 0 | 0 | 0 / - |",
        "| scripted | random | 2 | 50% | 100% | 10.0 | 0.0 | 0 | 0 | 0 | 0 / - |",
        # warnings summed over the episodes; the lead, the median of those whose rows failed
        "| mpc | random | 3 | 0% | 100% | 10.0 | 0.0 | 3 | 2 | 0 | 8 / 1.00 |",
    ]
