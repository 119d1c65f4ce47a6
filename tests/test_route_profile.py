"""benchmarks/route_profile.py: the route of a trained policy on the default scenario, against
the shipped policy's ``auv-safe compare`` record of the same episode."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import route_profile  # noqa: E402


def test_the_route_of_the_shipped_policy_matches_its_compare_record(tmp_path, capsys):
    out = tmp_path / "route.jsonl"
    route_profile.main(["--policy", "ppo_rcbf", "--seeds", "0", "--out", str(out)])
    (line,) = [json.loads(s) for s in out.read_text().splitlines()]
    (episode,) = line["runs"]
    records = json.loads((ROOT / "docs/ppo/cbf_cost/compare_shipped/results.json").read_text())
    (compare,) = [
        r
        for r in records["runs"]
        if r["agent"] == "ppo+filter" and r["seed"] == 0 and r["scenario"] == "paper"
    ]
    assert episode["time_to_goal"] == pytest.approx(compare["time_to_goal"])
    # until B, so no lower than the least clearance of the whole 120 s
    assert min(episode["least_clearance"]) >= compare["min_clearance"] - 1e-12
    assert len(episode["least_clearance"]) == 4 and not episode["collided"]
    # A lies 8 m from B; the route reaches within the 0.2 m radius and dives under O2
    assert 7.8 <= episode["path_length"] < 20.0 and episode["lowest_z"] < -0.5
    assert 0.0 < episode["corrected"] < 0.05
    assert line["time_to_goal"] == episode["time_to_goal"] and line["reached"] == 1
    printed = capsys.readouterr().out
    assert f"| ppo_rcbf | 1/1 | {compare['time_to_goal']:.1f} |" in printed


def test_a_policy_argument_names_a_shipped_policy_or_a_run():
    assert route_profile.named_policy("g=runs/x") == ("g", Path("runs/x"))
    with pytest.raises(argparse.ArgumentTypeError, match="NAME=RUN_FOLDER"):
        route_profile.named_policy("runs/x")
