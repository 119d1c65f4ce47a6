"""``auv-safe export-c``: export the filter as C, build it with make and cc, replay the
recorded closed loop of the Python filter: every step within 1e-8 of tau_max, no allocation
(the replay program's exit status). Builds the generated code once (about a minute)."""

from __future__ import annotations

import shutil
import subprocess

import pytest

from agents.cli import main


@pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                    reason="needs make and cc")  # fmt: skip
def test_export_build_and_replay(tmp_path):
    """Through the installed console script, with its default flags but the folder."""
    exe = shutil.which("auv-safe")
    assert exe is not None, "the auv-safe console script is not installed"
    out = tmp_path / "filter"
    export = subprocess.run([exe, "export-c", "--out", str(out)], capture_output=True,
                            text=True, timeout=900)  # fmt: skip
    assert export.returncode == 0, export.stdout[-2000:] + export.stderr[-2000:]
    assert "make -C" in export.stdout
    for name in ("auv_filter.h", "auv_generated.c", "Makefile", "replay.c", "replay.dat",
                 "README.md", "daqp/include/api.h"):  # fmt: skip
        assert (out / name).is_file(), name
    build = subprocess.run(["make", "-C", str(out), "-j2", "all", "check"], capture_output=True,
                           text=True, timeout=900)  # fmt: skip
    assert build.returncode == 0, build.stdout[-2000:] + build.stderr[-2000:]
    assert "PASS" in build.stdout and "0 allocations outside it" in build.stdout
    assert (out / "libauvfilter.so").is_file()


def test_export_refuses_a_method_the_c_step_does_not_cover(tmp_path, capsys):
    assert main(["export-c", "--out", str(tmp_path), "--method", "vrcbf"]) == 2
    assert "uniform-grid" in capsys.readouterr().err
