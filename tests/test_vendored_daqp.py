"""The vendored DAQP (safety/csrc/daqp) is the release its note names, unedited, and the
release the daqp Python package (the Python step's QP solver) is."""

from __future__ import annotations

import hashlib
import re
from importlib.metadata import version
from pathlib import Path

DAQP = Path(__file__).parents[1] / "safety" / "csrc" / "daqp"


def _note() -> tuple[str, dict[str, str]]:
    text = (DAQP / "VENDORED.txt").read_text()
    release = re.match(r"DAQP (\d+\.\d+\.\d+)", text).group(1)
    hashes = dict(
        (path, digest) for digest, path in re.findall(r"^([0-9a-f]{64})  (\S+)$", text, re.M)
    )
    return release, hashes


def test_every_vendored_file_is_the_release_file_the_note_hashes():
    _, hashes = _note()
    files = {p.relative_to(DAQP).as_posix() for p in DAQP.glob("*/*") if p.suffix in (".c", ".h")}
    assert files == set(hashes) and len(files) == 24  # 11 sources, 13 headers
    for path, digest in hashes.items():
        assert hashlib.sha256((DAQP / path).read_bytes()).hexdigest() == digest, path
    assert "MIT License" in (DAQP / "LICENSE").read_text()


def test_the_python_step_runs_the_vendored_release():
    release, _ = _note()
    assert version("daqp").split(".")[:2] == release.split(".")[:2]
    pyproject = (Path(__file__).parents[1] / "pyproject.toml").read_text()
    assert f'"daqp>={release[:-2]},<' in pyproject
