"""What every test shares: the compiled-solver cache stays out of the user's home.

The safety layer compiles its CasADi functions to C and caches the shared libraries
(:func:`safety.codegen.cache_dir`, ``$AUV_SAFE_GYM_CACHE``). Tests point that variable at a
folder of pytest's own cache (``.pytest_cache/d/auv-safe-gym-solvers`` in the checkout; a
temporary folder when pytest's cache is switched off), set before any test runs so that
console scripts started in subprocesses inherit it: a test run never writes into
``~/.cache/auv-safe-gym``, and a second run reuses what the first compiled.
"""

from __future__ import annotations

import os
import tempfile

import pytest

from safety.codegen import CACHE_ENV


def pytest_configure(config: pytest.Config) -> None:
    if getattr(config, "cache", None) is not None:
        folder = config.cache.mkdir("auv-safe-gym-solvers")
    else:  # run with -p no:cacheprovider: a folder of this run alone
        folder = tempfile.mkdtemp(prefix="auv-safe-gym-solvers-")
    os.environ[CACHE_ENV] = str(folder)
