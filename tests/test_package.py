"""The packages' public names: ``agents`` exports its agents, lazily."""

from __future__ import annotations

import subprocess
import sys

import pytest

import agents


@pytest.mark.parametrize("name", agents.__all__)
def test_every_exported_name_resolves_to_its_module(name):
    import importlib

    module = importlib.import_module(agents._EXPORTS[name])
    assert getattr(agents, name) is getattr(module, name)
    assert name in dir(agents)


def test_the_cited_names():
    from agents.mpc_policy import MPCPolicy
    from agents.scripted import GoToGoalPolicy

    assert agents.MPCPolicy is MPCPolicy and agents.GoToGoalPolicy is GoToGoalPolicy
    with pytest.raises(AttributeError, match="no attribute 'NoSuchPolicy'"):
        agents.NoSuchPolicy  # noqa: B018


def test_import_agents_is_cheap():
    code = "import sys, agents; print(sorted(m for m in ('casadi', 'torch') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_all_lists_every_export():
    assert sorted(agents.__all__) == sorted(agents._EXPORTS)


def test_ci_runs_the_readmes_test_command_in_a_fresh_venv():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    readme = (root / "README.md").read_text().splitlines()
    marker = next(i for i, line in enumerate(readme) if "what .ci/run does" in line)
    command = readme[marker + 1].strip()
    assert "pytest" in command and "constraints.txt" in command
    ci = (root / ".ci" / "run").read_text()
    assert command in ci.splitlines()[ci.splitlines().index("# the README's test command:") + 1]
    assert "-m venv" in ci and "MPLBACKEND=Agg" in ci


def test_the_tests_compile_solvers_outside_the_users_cache():
    """tests/conftest.py points the solver cache at pytest's own folder, for this process and
    for the console scripts the tests start."""
    import os
    from pathlib import Path

    from safety import codegen

    folder = codegen.cache_dir()
    assert folder != Path.home() / ".cache" / "auv-safe-gym"
    assert "auv-safe-gym-solvers" in folder.name
    code = "from safety.codegen import cache_dir; print(cache_dir())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert Path(out.stdout.strip()) == folder == Path(os.environ[codegen.CACHE_ENV])
