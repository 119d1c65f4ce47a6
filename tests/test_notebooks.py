"""The tutorial notebooks execute top to bottom with small settings and produce their outputs.

Each notebook reads its parameters from ``AUV_NB_*`` environment variables (the cell tagged
``parameters``); the kernel inherits them from this process. Every notebook runs in a fresh
temporary working directory, so nothing is written into the repository.
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path

import pytest
from records import PAPER_FIGURES, PAPER_KEYS

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"
CELL_TIMEOUT = 180  # s per cell: the first safety-filter step builds the CasADi solvers
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _execute(name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, **params: object):
    """Run notebook ``name`` in ``tmp_path`` with ``AUV_NB_*`` parameters; the executed nb."""
    for key, value in params.items():
        monkeypatch.setenv(f"AUV_NB_{key.upper()}", str(value))
    # the kernel imports the project from the checkout even when it is not pip-installed
    monkeypatch.setenv(
        "PYTHONPATH", os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    )
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    client = nbclient.NotebookClient(
        nb,
        timeout=CELL_TIMEOUT,
        kernel_name="python3",
        resources={"metadata": {"path": str(tmp_path)}},
    )
    client.execute()
    return nb


def _outputs(nb, output_type: str | None = None) -> list[dict]:
    return [
        o
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.get("outputs", [])
        if output_type is None or o["output_type"] == output_type
    ]


def _stdout(nb) -> str:
    return "".join(o["text"] for o in _outputs(nb, "stream") if o["name"] == "stdout")


def _images(nb) -> list[dict]:
    return [
        o
        for o in _outputs(nb)
        if o["output_type"] in ("display_data", "execute_result")
        and "image/png" in o.get("data", {})
    ]


def _assert_png(path: Path, min_bytes: int = 10_000) -> None:
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC, f"{path.name} is not a PNG"
    assert len(data) > min_bytes, f"{path.name} is suspiciously small ({len(data)} bytes)"


@pytest.mark.parametrize(
    "name", ["01_quickstart.ipynb", "02_paper_reproduction.ipynb", "03_ppo_with_filter.ipynb"]
)
def test_notebook_is_clean(name):
    """Stored with the outputs of one run top to bottom (for readers on a code host: in
    order, no errors, small images), python3 kernel, a tagged parameters cell reading env
    vars."""
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    nbformat.validate(nb)
    assert nb.metadata["kernelspec"]["name"] == "python3"
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert [c.execution_count for c in code] == list(range(1, len(code) + 1)), "not one run"
    assert not _outputs(nb, "error"), "an error stored"
    for image in _images(nb):
        assert len(image["data"]["image/png"]) < 200_000, "a stored image over ~150 kB"
    assert (NOTEBOOKS / name).stat().st_size < 1_500_000
    params = [c for c in code if "parameters" in c.metadata.get("tags", [])]
    assert len(params) == 1 and params[0] is code[0], "the first code cell is the parameters"
    assert 'os.environ.get("AUV_NB_' in params[0].source
    assert sum(c.cell_type == "markdown" for c in nb.cells) >= len(code) // 2


def test_quickstart(tmp_path, monkeypatch):
    # 170 steps: long enough for the unfiltered run to enter O2 (at about 7.6 s)
    nb = _execute("01_quickstart.ipynb", tmp_path, monkeypatch, steps=170)
    out = _stdout(nb)
    unsafe, safe = out.split("go-to-goal behind SafetyFilter")[:2]
    assert "obstacles entered        ['O2']" in unsafe
    assert "obstacles entered        []" in safe
    assert "action space:" in out and "Box(-1.0, 1.0, (4,), float32)" in out
    assert "observation space: (21,)" in out
    assert "go-to-goal, no filter" in out
    assert "go-to-goal behind SafetyFilter(method='rcbf')" in out
    assert "min clearance (m)" in out and "interventions" in out
    assert "solve time median (ms)" in out
    # the first frame, and the two final frames side by side
    assert len(_images(nb)) >= 2
    assert not _outputs(nb, "error")


def test_paper_reproduction(tmp_path, monkeypatch):
    out = tmp_path / "paper"
    methods = ["cbf", "dcbf:0.05", "rcbf"]
    nb = _execute(
        "02_paper_reproduction.ipynb",
        tmp_path,
        monkeypatch,
        duration=2,
        methods=",".join(methods),
        seeds="0",
        out=out,
    )
    runs = json.loads((out / "results.json").read_text())["runs"]
    assert [r["method"] for r in runs] == methods
    for r in runs:
        assert PAPER_KEYS <= set(r)
        assert r["seed"] == 0 and r["steps"] == 40
    table = (out / "table.md").read_text()
    assert all(f"| {m} |" in table for m in methods)
    for png in PAPER_FIGURES:
        _assert_png(out / png)
    # the four figures are displayed, and the table rendered as Markdown; then the committed
    # 120 s run's table, obstacles entered and Fig. 1 (docs/paper_rti/, in the checkout)
    assert len(_images(nb)) == 5
    assert any("text/markdown" in o.get("data", {}) for o in _outputs(nb, "display_data"))
    text = _stdout(nb)
    assert "3 runs of 2 s" in text
    assert re.search(r"^rcbf +10 +0/10 +0/10 +\+0\.\d+, \+0\.\d+$", text, flags=re.M), text
    assert not _outputs(nb, "error")


def test_ppo_with_filter(tmp_path, monkeypatch):
    pytest.importorskip("agents.ppo.trainer")
    out = tmp_path / "runs"
    nb = _execute(
        "03_ppo_with_filter.ipynb",
        tmp_path,
        monkeypatch,
        timesteps=128,
        n_envs=2,
        n_steps=64,
        episode_steps=40,
        eval_episodes=1,
        shipped_episode_steps=40,
        out=out,
    )
    models = list(out.glob("*/model.zip"))
    assert len(models) == 1, list(out.rglob("*"))
    run_dir = models[0].parent
    assert run_dir.name.startswith("ppo_rcbf-filter_paper_s0_")
    assert (run_dir / "settings.json").is_file()
    text = _stdout(nb)
    assert "PPO + filter" in text and "solve_ms_median" in text
    rows = re.findall(r"^(PPO|PPO \+ filter) +0 +(\S+) ", text, flags=re.M)
    assert [r[0] for r in rows] == ["PPO", "PPO + filter"]  # one episode each
    assert all(math.isfinite(float(r[1])) for r in rows)  # the returns
    # the shipped policy behind the filter: one episode of 40 steps, and its path
    assert "shipped policy + rcbf filter, seed 0: 40 steps" in text
    assert len(_images(nb)) == 1
    assert not _outputs(nb, "error")


@pytest.mark.slow
@pytest.mark.parametrize(
    "name", ["01_quickstart.ipynb", "02_paper_reproduction.ipynb", "03_ppo_with_filter.ipynb"]
)
def test_notebook_with_default_parameters(name, tmp_path, monkeypatch):
    """The notebooks as a reader runs them (a minute or so each)."""
    for key in [k for k in os.environ if k.startswith("AUV_NB_")]:
        monkeypatch.delenv(key)
    nb = _execute(name, tmp_path, monkeypatch)
    assert not _outputs(nb, "error")
