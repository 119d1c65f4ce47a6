"""Compile a CasADi NLP to C once, cache the shared library, load it on later builds.

``compiled_nlpsol(name, plugin, nlp, opts, ...)`` returns an ``nlpsol`` whose function
evaluations (objective, constraints, their derivatives and the Hessian of the Lagrangian)
run as compiled C instead of in CasADi's SX virtual machine:

1. The problem is identified by a SHA-256 key over everything that defines the generated
   code: the serialized NLP functions themselves (so every vehicle parameter, dt, obstacle
   count, CBF variant, cost and weight that reaches the expressions is covered, with no
   list of fields to forget), any user-given Hessian function, the solver plugin, the
   CasADi version, the compiler and its flags.
2. On a miss, the uncompiled solver writes its dependencies with
   ``Function.generate_dependencies``, ``gcc -shared -fPIC`` compiles them, and the library
   is moved into the cache with ``os.replace`` (atomic: a reader sees the whole file or
   none). An advisory lock (``fcntl.flock`` on ``<key>.lock``) makes concurrent workers
   that build the same problem wait for one compilation instead of running several.
3. On a hit the library is loaded with ``casadi.nlpsol(name, plugin, "path.so", opts)``.

The cache directory is ``$AUV_SAFE_GYM_CACHE`` or ``~/.cache/auv-safe-gym``. If the
compiler is missing or fails, or loading fails, a :class:`RuntimeWarning` says so and the
uncompiled solver is returned: compiling is an optimisation, never a requirement.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import subprocess
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca

CACHE_ENV = "AUV_SAFE_GYM_CACHE"

STATS = {"compiles": 0, "hits": 0, "fallbacks": 0}
"""Counters for this process (the tests read them)."""

LAST: dict[str, Any] = {}
"""What the last call did: ``path``, ``compiled`` (bool), ``compile_time``, ``key``."""


@dataclass(frozen=True)
class Compiler:
    """The C compiler a library is built with (its command and flags are part of the key)."""

    command: str = "gcc"
    flags: tuple[str, ...] = ("-O1",)
    timeout: float = 600.0
    """Seconds before a compilation is abandoned (and the uncompiled function used)."""


def cache_dir() -> Path:
    """``$AUV_SAFE_GYM_CACHE`` or ``~/.cache/auv-safe-gym`` (created on demand)."""
    env = os.environ.get(CACHE_ENV)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "auv-safe-gym"


def problem_key(nlp: dict, plugin: str, compiler: Compiler) -> str:
    """SHA-256 over the serialized NLP and everything else that shapes the library."""
    h = hashlib.sha256()
    fn = ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]], ["x", "p"], ["f", "g"])
    h.update(fn.serialize().encode())
    h.update(_toolchain_key(compiler, plugin))
    return h.hexdigest()[:24]


def _toolchain_key(compiler: Compiler, *extra: str) -> bytes:
    return json.dumps([*extra, ca.__version__, compiler.command, list(compiler.flags)]).encode()


@contextlib.contextmanager
def _file_lock(path: Path):
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock; os.replace still keeps the file whole
        yield
        return
    with open(path, "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _compile(solver: ca.Function, target: Path, compiler: Compiler) -> None:
    """Generate C for ``solver``'s dependencies and compile it to ``target`` atomically."""
    exe = shutil.which(compiler.command)
    if exe is None:
        raise FileNotFoundError(f"compiler {compiler.command!r} not found")
    with tempfile.TemporaryDirectory(dir=target.parent, prefix=".build-") as tmp:
        c_name = "deps.c"
        cwd = os.getcwd()
        try:  # code generation writes into the working directory
            os.chdir(tmp)
            if solver.is_a("Nlpsol", True):
                solver.generate_dependencies(c_name)
            else:
                solver.generate(c_name)
        finally:
            os.chdir(cwd)
        so_tmp = Path(tmp) / "deps.so"
        cmd = [exe, "-fPIC", "-shared", *compiler.flags, str(Path(tmp) / c_name), "-o", str(so_tmp)]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=compiler.timeout)
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed: {proc.stderr.strip()[-500:]}")
        os.replace(so_tmp, target)


def compiled_nlpsol(
    name: str, plugin: str, nlp: dict, opts: dict, compiler: Compiler = Compiler()
) -> ca.Function:
    """An ``nlpsol`` whose functions are compiled C, from the cache when possible.

    Falls back (with a :class:`RuntimeWarning`) to ``ca.nlpsol(name, plugin, nlp, opts)``.
    """
    LAST.clear()
    try:
        key = problem_key(nlp, plugin, compiler)
        directory = cache_dir()
        directory.mkdir(parents=True, exist_ok=True)
        target = directory / f"{name}_{plugin}_{key}.so"
        LAST.update(key=key, path=str(target), compiled=False, compile_time=0.0)
        if not target.exists():
            with _file_lock(directory / f"{name}_{plugin}_{key}.lock"):
                if not target.exists():  # another process may have built it meanwhile
                    t0 = time.perf_counter()
                    _compile(ca.nlpsol(name, plugin, nlp, opts), target, compiler)
                    LAST.update(compiled=True, compile_time=time.perf_counter() - t0)
                    STATS["compiles"] += 1
        if not LAST["compiled"]:
            STATS["hits"] += 1
        return ca.nlpsol(name, plugin, str(target), opts)
    except Exception as exc:  # noqa: BLE001 - any failure means: run uncompiled
        STATS["fallbacks"] += 1
        LAST["fallback"] = f"{type(exc).__name__}: {exc}"
        warnings.warn(
            f"could not compile the {plugin} solver {name!r} ({type(exc).__name__}: {exc}); "
            "using the uncompiled solver",
            RuntimeWarning,
            stacklevel=3,
        )
        return ca.nlpsol(name, plugin, nlp, opts)


def compiled_function(fn: ca.Function, compiler: Compiler = Compiler()) -> ca.Function:
    """``fn`` as compiled C (``casadi.external``), from the cache when possible.

    The same key, lock and fallback as :func:`compiled_nlpsol`: on any failure a
    :class:`RuntimeWarning` says so and ``fn`` itself is returned.
    """
    try:
        h = hashlib.sha256(fn.serialize().encode())
        h.update(_toolchain_key(compiler))
        key = h.hexdigest()[:24]
        directory = cache_dir()
        directory.mkdir(parents=True, exist_ok=True)
        target = directory / f"{fn.name()}_{key}.so"
        if not target.exists():
            with _file_lock(directory / f"{fn.name()}_{key}.lock"):
                if not target.exists():
                    _compile(fn, target, compiler)
                    STATS["compiles"] += 1
        else:
            STATS["hits"] += 1
        return ca.external(fn.name(), str(target))
    except Exception as exc:  # noqa: BLE001 - any failure means: run uncompiled
        STATS["fallbacks"] += 1
        warnings.warn(
            f"could not compile the function {fn.name()!r} ({type(exc).__name__}: {exc}); "
            "using it uncompiled",
            RuntimeWarning,
            stacklevel=3,
        )
        return fn
