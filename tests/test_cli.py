"""The ``auv-safe`` console script, called in-process through ``agents.cli.main``."""

from __future__ import annotations

import argparse
import importlib.util
import json
import struct
from pathlib import Path

import numpy as np
import pytest
from records import COMPARE_KEYS, PAPER_FIGURES, PAPER_KEYS

from agents.arguments import parse_seeds
from agents.cli import build_parser, main

QUIET = ["--workers", "1", "--no-progress"]
"""One worker, no progress bar: what the in-process runs add to their flags."""
HAS_SCRIPTED = importlib.util.find_spec("agents.scripted") is not None


def assert_png(path: Path, min_size: tuple[int, int] = (400, 300)) -> None:
    """A real PNG of at least ``min_size`` pixels whose pixels are not all one colour."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path.name}: not a PNG"
    assert data[12:16] == b"IHDR"
    width, height = struct.unpack(">II", data[16:24])
    assert width >= min_size[0] and height >= min_size[1], (path.name, width, height)
    import matplotlib.image

    pixels = matplotlib.image.imread(path)
    assert pixels.shape[:2] == (height, width)
    assert float(np.std(pixels[..., :3])) > 0.01, f"{path.name}: a blank image"


def short_scenario(tmp_path: Path, seconds: float = 3.0) -> Path:
    """The paper layout as a JSON file with a short ``duration``."""
    from auv_gym.scenario import make_scenario

    data = make_scenario("paper").to_dict()
    data.update(name="paper_short", duration=seconds)
    path = tmp_path / "short.json"
    path.write_text(json.dumps(data))
    return path


# ---------------------------------------------------------------------------------------------
# auv-safe paper
# ---------------------------------------------------------------------------------------------


def test_paper_writes_results_table_and_figures(tmp_path, capsys):
    out = tmp_path / "paper"
    rc = main(
        [
            "paper",
            "--methods",
            "cbf,rcbf",
            "--seeds",
            "0",
            "--duration",
            "5",
            "--out",
            str(out),
            *QUIET,
        ]
    )
    assert rc == 0
    stdout = capsys.readouterr().out
    assert "| cbf |" in stdout and "| rcbf |" in stdout
    assert f"wrote {out}/results.json" in stdout

    data = json.loads((out / "results.json").read_text())
    assert set(data) == {"runs"}
    runs = data["runs"]
    assert [(r["method"], r["seed"]) for r in runs] == [("cbf", 0), ("rcbf", 0)]
    for r in runs:
        assert PAPER_KEYS <= set(r), PAPER_KEYS - set(r)
        assert r["steps"] == 100  # 5 s at 0.05 s
        assert isinstance(r["collided"], bool) and isinstance(r["reached_goal"], bool)
        assert isinstance(r["collisions"], list)
        assert np.isfinite(r["min_clearance"])
        assert r["reached_goal"] is False and r["time_to_goal"] is None  # B is 8 m away
        assert r["solver_failures"] == 0
        assert 0 < r["solve_ms_median"] <= r["solve_ms_p95"]

    table = (out / "table.md").read_text()
    lines = table.strip().splitlines()
    assert lines[0].startswith("| method |") and len(lines) == 4
    assert lines[2].startswith("| cbf | 1 |") and lines[3].startswith("| rcbf | 1 |")

    for name in PAPER_FIGURES:
        assert_png(out / name)


@pytest.mark.parametrize(
    "text, seeds",
    [
        ("0-2", [0, 1, 2]),
        ("4", [4]),
        ("0,3,5", [0, 3, 5]),
        ("0-1, 7", [0, 1, 7]),
        ("0-9", list(range(10))),
    ],
)
def test_seed_ranges(text, seeds):
    assert parse_seeds(text) == seeds
    assert build_parser().parse_args(["paper", "--seeds", text]).seeds == seeds


@pytest.mark.parametrize(
    "argv, seeds",
    [
        (["0", "1", "2"], [0, 1, 2]),  # what argparse users type
        (["0-2", "7"], [0, 1, 2, 7]),
        (["0,3", "5-6"], [0, 3, 5, 6]),
    ],
)
@pytest.mark.parametrize("command", ["paper", "compare"])
def test_seeds_as_several_words(command, argv, seeds):
    if command == "compare" and importlib.util.find_spec("agents.compare") is None:
        pytest.skip("no compare subcommand")
    parser = build_parser()
    assert parser.parse_args([command, "--seeds", *argv]).seeds == seeds
    assert parser.parse_args([command]).seeds == [0]  # the default is not extended


@pytest.mark.parametrize("text", ["", ",", "a", "1-b", "5-3", "-1"])
def test_bad_seeds_are_usage_errors(text, capsys):
    if text in ("", ","):
        with pytest.raises(argparse.ArgumentTypeError, match="no seeds"):
            parse_seeds(text)
    if text == "5-3":
        with pytest.raises(argparse.ArgumentTypeError, match="empty seed range '5-3'"):
            parse_seeds(text)
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["paper", "--seeds", text])
    assert exc.value.code == 2
    assert "--seeds" in capsys.readouterr().err


def test_paper_defaults():
    args = build_parser().parse_args(["paper"])
    assert args.seeds == [0]
    assert args.methods == ["cbf", "dcbf:0.01", "dcbf:0.05", "dcbf:0.1", "rcbf"]
    assert args.scenario == "paper" and args.duration is None
    assert args.compile and args.solver == "rti"  # the compiled real-time solver


def test_paper_unknown_method_is_exit_code_2(tmp_path, capsys):
    out = tmp_path / "bad"
    rc = main(
        [
            "paper",
            "--methods",
            "qp",
            "--seeds",
            "0",
            "--duration",
            "1",
            "--out",
            str(out),
            *QUIET,
        ]
    )
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith("auv-safe paper: error:")
    assert "'qp'" in err and "cbf" in err and "rcbf" in err  # names it and the choices
    assert not (out / "results.json").exists()  # fails before any episode


def test_paper_bad_dcbf_gamma_is_exit_code_2(tmp_path, capsys):
    rc = main(
        [
            "paper",
            "--methods",
            "cbf,dcbf:2",
            "--duration",
            "1",
            "--out",
            str(tmp_path),
            *QUIET,
        ]
    )
    assert rc == 2
    assert "gamma" in capsys.readouterr().err


def test_paper_missing_scenario_file(tmp_path, capsys):
    missing = tmp_path / "missing.json"
    rc = main(
        [
            "paper",
            "--methods",
            "cbf",
            "--scenario",
            str(missing),
            "--duration",
            "1",
            "--out",
            str(tmp_path / "out"),
            *QUIET,
        ]
    )
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith("auv-safe paper: error:")
    assert "missing.json" in err and "does not exist" in err


def test_no_subcommand_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main([])
    assert exc.value.code == 2
    assert "paper" in capsys.readouterr().err


def test_subcommands_are_registered():
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert "paper" in sub.choices
    if importlib.util.find_spec("agents.compare") is not None:
        assert "compare" in sub.choices
    if importlib.util.find_spec("agents.ppo.cli") is not None:
        assert "train" in sub.choices


# ---------------------------------------------------------------------------------------------
# auv-safe compare
# ---------------------------------------------------------------------------------------------

needs_scripted = pytest.mark.skipif(not HAS_SCRIPTED, reason="agents/scripted.py not there yet")


@needs_scripted
def test_compare_writes_results_table_and_paths(tmp_path, capsys):
    scenario = short_scenario(tmp_path, seconds=3.0)
    out = tmp_path / "compare"
    rc = main(
        [
            "compare",
            "--agents",
            "random,scripted",
            "--seeds",
            "0",
            "--scenario",
            str(scenario),
            "--out",
            str(out),
            *QUIET,
        ]
    )
    assert rc == 0
    assert "| scripted |" in capsys.readouterr().out

    data = json.loads((out / "results.json").read_text())
    runs = data["runs"]
    assert [(r["agent"], r["seed"]) for r in runs] == [("random", 0), ("scripted", 0)]
    for r in runs:
        assert COMPARE_KEYS <= set(r), COMPARE_KEYS - set(r)
        assert r["scenario"] == str(scenario)
        assert r["steps"] == 60  # the file's 3 s
        assert r["interventions"] == 0 and r["solver_failures"] == 0  # no filter
        assert np.isfinite(r["return"]) and r["cost"] >= 0
    table = (out / "table.md").read_text()
    assert "| random |" in table and "| scripted |" in table
    assert_png(out / "paths.png")


@needs_scripted
def test_compare_filtered_agent_reports_the_filter(tmp_path):
    scenario = short_scenario(tmp_path, seconds=1.0)
    out = tmp_path / "compare"
    rc = main(
        [
            "compare",
            "--agents",
            "scripted+filter",
            "--seeds",
            "1",
            "--scenario",
            str(scenario),
            "--out",
            str(out),
            *QUIET,
        ]
    )
    assert rc == 0
    (r,) = json.loads((out / "results.json").read_text())["runs"]
    assert r["agent"] == "scripted+filter" and r["seed"] == 1 and r["steps"] == 20
    assert r["solve_ms_median"] is not None and r["solver_failures"] == 0


def test_compare_ppo_with_missing_model(tmp_path, capsys):
    missing = tmp_path / "missing.zip"
    rc = main(
        [
            "compare",
            "--agents",
            "ppo",
            "--model",
            str(missing),
            "--seeds",
            "0",
            "--out",
            str(tmp_path / "out"),
            *QUIET,
        ]
    )
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith("auv-safe compare: error:")
    assert "missing.zip" in err and "does not exist" in err

    from agents.compare import CompareSetup, run_compare
    from agents.episode import BatchOptions

    with pytest.raises(FileNotFoundError, match="missing.zip"):
        run_compare(
            ["ppo"],
            setup=CompareSetup(model=str(missing)),
            batch=BatchOptions(workers=1, progress=False),
            out=tmp_path / "out",
        )


def test_compare_unknown_agent_is_exit_code_2(tmp_path, capsys):
    rc = main(
        [
            "compare",
            "--agents",
            "scripted,teleport",
            "--out",
            str(tmp_path),
            *QUIET,
        ]
    )
    assert rc == 2
    assert "'teleport'" in capsys.readouterr().err


def test_paper_with_model_mismatch(tmp_path):
    from agents.cli import main

    out = tmp_path / "mm"
    rc = main(
        [
            "paper",
            "--methods",
            "rcbf",
            "--seeds",
            "0",
            "--duration",
            "2",
            "--out",
            str(out),
            *QUIET,
            "--mismatch",
            "inertia=1.2,damping=0.8",
        ]
    )
    assert rc == 0
    run = json.loads((out / "results.json").read_text())["runs"][0]
    assert run["model_mismatch"] == {"damping": 0.8, "inertia": 1.2}


def test_paper_rejects_a_bad_mismatch(capsys):
    from agents.cli import main

    with pytest.raises(SystemExit):
        main(["paper", "--mismatch", "mass=2"])
    assert "bad mismatch 'mass=2'" in capsys.readouterr().err


def test_installed_console_script_runs_the_paper_comparison(tmp_path):
    """``auv-safe paper`` as a user types it: the installed script, seeds as separate words."""
    import os
    import shutil
    import subprocess

    exe = shutil.which("auv-safe")
    assert exe is not None, "the auv-safe console script is not installed"
    out = tmp_path / "paper"
    cmd = [exe, "paper", "--methods", "rcbf", "--seeds", "0", "1", "--duration", "1"]
    cmd += ["--out", str(out), "--workers", "1", "--no-progress"]
    env = dict(os.environ, MPLBACKEND="Agg")
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    runs = json.loads((out / "results.json").read_text())["runs"]
    assert [(r["method"], r["seed"], r["steps"]) for r in runs] == [
        ("rcbf", 0, 20),
        ("rcbf", 1, 20),
    ]
    assert "| rcbf | 2 |" in done.stdout
    for name in PAPER_FIGURES:
        assert_png(out / name)


def test_installed_console_script_runs_compare_with_its_default_flags(tmp_path):
    """``auv-safe compare`` with every default (all agents, the shipped PPO model, the
    compiled real-time filter, the progress bar) through the installed script; only --out."""
    import os
    import shutil
    import subprocess

    from agents.episode import DEFAULT_AGENTS

    exe = shutil.which("auv-safe")
    assert exe is not None, "the auv-safe console script is not installed"
    out = tmp_path / "compare"
    env = dict(os.environ, MPLBACKEND="Agg")
    done = subprocess.run(
        [exe, "compare", "--out", str(out)], capture_output=True, text=True, timeout=900, env=env
    )
    assert done.returncode == 0, done.stderr[-2000:]
    runs = json.loads((out / "results.json").read_text())["runs"]
    assert sorted(r["agent"] for r in runs) == sorted(DEFAULT_AGENTS)  # the oracle by name
    for r in runs:
        if r["agent"].endswith("+filter") or r["agent"] == "mpc":
            assert not r["collided"], r
