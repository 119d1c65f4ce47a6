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
