"""The paper's result on the default scenario, over seeds 0-9 (slow: about 10 minutes on two
cores with compiled solvers; run with ``pytest -m slow``)."""

from __future__ import annotations

import pytest

from agents.episode import BatchOptions, Conditions
from agents.paper import DEFAULT_METHODS, run_paper

QUIET = BatchOptions(progress=False)


@pytest.mark.slow
def test_robust_cbf_alone_is_collision_free_and_reaches_b(tmp_path):
    records = run_paper(DEFAULT_METHODS, range(10), batch=QUIET, out=tmp_path)
    by = {m: [r for r in records if r["method"] == m] for m in DEFAULT_METHODS}
    assert all(not r["collided"] and r["reached_goal"] for r in by["rcbf"])
    for m in ("cbf", "dcbf:0.01", "dcbf:0.05", "dcbf:0.1"):
        assert sum(r["collided"] for r in by[m]) >= 8, m
    assert all(r["solver_failures"] == 0 for r in records)


@pytest.mark.slow
def test_without_disturbance_nobody_collides(tmp_path):
    conditions = Conditions(disturbance="none")
    records = run_paper(DEFAULT_METHODS, [0], conditions, QUIET, out=tmp_path)
    assert not any(r["collided"] for r in records)
