"""``auv-safe sweep``: bad files and flags refused, the installed console script
(agents/sweep/cli.py)."""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest
from sweep_support import HAS_RAY, assert_png

from agents.cli import main
from agents.sweep import STORE_NAME, ResultStore

BAD_SWEEPS = [
    ("amplitud: [1, 2]\n", "unknown key 'amplitud'; did you mean 'amplitude_scale'"),
    ("method: [cbf]\nwind: 3\n", "unknown key 'wind'"),
    ("cells:\n  - {method: cbf, gust: 1}\n", "cells[0]: unknown key 'gust'"),
    ("method: []\n", "method: no values"),
    ("", "is empty: the grid is empty"),
    ("cells: []\n", "cells: a non-empty list"),
    ("scenario: random:5-2\n", "scenario: 'random:5-2' is an empty range"),
    ("amplitude_scale: [0.5, -1]\n", "amplitude_scale: -1 is out of range (must be >= 0)"),
    ("seed: [-1]\n", "seed: -1 is out of range (must be >= 0)"),
    ("map_radius_error: -1\n", "map_radius_error: -1 is out of range (must be > -1)"),
    ("period: 0\n", "period: 0 is out of range (must be > 0)"),
    ("duration: -5\n", "duration: -5 is out of range (must be > 0)"),
    ("inertia: abc\n", "inertia: 'abc' is not a number"),
    ("seed: 1.5\n", "seed: 1.5 is not an integer"),
    ("period: 40\nomega: 0.1\n", "period, omega: give the current's period or its frequency"),
    ("method: [dcbf:2]\n", "method: bad method 'dcbf:2': gamma must lie in (0, 1]"),
    ("method: [qp]\n", "method: unknown method 'qp'"),
    ("method: [ppo+filter]\n", "method: 'ppo+filter' needs a trained model"),
    ("scenario: [reef]\n", "scenario: unknown scenario 'reef'"),
    ("scenario: [missing.json]\n", "scenario: 'missing.json': scenario file"),
    ("method: [cbf, cbf]\n", "method: 'cbf' is given twice"),
    ("hold_at_goal: maybe\n", "hold_at_goal: 'maybe' is not true or false"),
    ("solver: acados\n", "solver: 'acados'; choose from ('rti', 'ipopt')"),
]


@pytest.mark.parametrize(("text", "message"), BAD_SWEEPS)
def test_bad_sweep_files_are_refused_before_anything_runs(tmp_path, capsys, text, message):
    path = tmp_path / "sweep.yaml"
    path.write_text(text)
    out = tmp_path / "out"
    rc = main(["sweep", "--file", str(path), "--out", str(out), "--no-progress"])
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith("auv-safe sweep: error:"), err
    assert message in err, err
    assert not out.exists()  # nothing ran, nothing was written


def test_bad_flags_are_refused_naming_the_key(tmp_path, capsys):
    rc = main(["sweep", "--yaw-noise-std", "0.1,-0.2", "--out", str(tmp_path / "o")])
    assert rc == 2
    assert "yaw_noise_std: '-0.2' is out of range (must be >= 0)" in capsys.readouterr().err


def test_installed_console_script_runs_a_tiny_sweep(tmp_path):
    exe = shutil.which("auv-safe")
    assert exe is not None, "auv-safe is not installed (pip install -e .)"
    out = tmp_path / "sweep"
    tiny = ["--amplitude-scale", "0.5,1", "--omega", "0.08,0.16", "--method", "rcbf",
            "--seeds", "0", "--duration", "2", "--out", str(out)]  # fmt: skip
    env = {**os.environ, "MPLBACKEND": "Agg"}
    done = subprocess.run([exe, "sweep", *tiny], capture_output=True, text=True, env=env,
                          timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    assert "4 cells run, 0 already done, 0 failed" in done.stdout
    assert ("on ray (2 workers)" if HAS_RAY else "on process (2 workers)") in done.stdout
    assert "| rcbf | 4 |" in done.stdout
    rows = ResultStore(out / STORE_NAME).rows()
    assert len(rows) == 4 and all(r["result"]["steps"] == 40 for r in rows)
    for name in ("heatmap_amplitude_scale_omega.png", "curves_amplitude_scale.png",
                 "curves_omega.png"):  # fmt: skip
        assert_png(out / name)
    assert (out / "summary.md").read_text().startswith("| method |")
