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
from pathlib import Path
from typing import Any

import casadi as ca

CACHE_ENV = "AUV_SAFE_GYM_CACHE"

STATS = {"compiles": 0, "hits": 0, "fallbacks": 0}
"""Counters for this process (the tests read them)."""

LAST: dict[str, Any] = {}
"""What the last call did: ``path``, ``compiled`` (bool), ``compile_time``, ``key``."""


def cache_dir() -> Path:
    """``$AUV_SAFE_GYM_CACHE`` or ``~/.cache/auv-safe-gym`` (created on demand)."""
    env = os.environ.get(CACHE_ENV)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "auv-safe-gym"


def problem_key(
    nlp: dict, plugin: str, compiler: str, flags: tuple[str, ...], extra: Any = None
) -> str:
    """SHA-256 over the serialized NLP and everything else that shapes the library."""
    h = hashlib.sha256()
    fn = ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]], ["x", "p"], ["f", "g"])
    h.update(fn.serialize().encode())
    if extra is not None:
        for item in extra if isinstance(extra, (list, tuple)) else [extra]:
            h.update(
                item.serialize().encode()
                if isinstance(item, ca.Function)
                else json.dumps(item, sort_keys=True, default=repr).encode()
            )
    h.update(json.dumps([plugin, ca.__version__, compiler, list(flags)]).encode())
    return h.hexdigest()[:24]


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


def _compile(
    solver: ca.Function, target: Path, compiler: str, flags: tuple[str, ...], timeout: float
) -> None:
    """Generate C for ``solver``'s dependencies and compile it to ``target`` atomically."""
    exe = shutil.which(compiler)
    if exe is None:
        raise FileNotFoundError(f"compiler {compiler!r} not found")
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
        cmd = [exe, "-fPIC", "-shared", *flags, str(Path(tmp) / c_name), "-o", str(so_tmp)]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed: {proc.stderr.strip()[-500:]}")
        os.replace(so_tmp, target)


def compiled_nlpsol(
    name: str,
    plugin: str,
    nlp: dict,
    opts: dict,
    compiler: str = "gcc",
    flags: tuple[str, ...] = ("-O1",),
    extra_key: Any = None,
    timeout: float = 600.0,
) -> ca.Function:
    """An ``nlpsol`` whose functions are compiled C, from the cache when possible.

    Falls back (with a :class:`RuntimeWarning`) to ``ca.nlpsol(name, plugin, nlp, opts)``.
    """
    flags = tuple(flags)
    LAST.clear()
    try:
        key = problem_key(nlp, plugin, compiler, flags, extra_key)
        directory = cache_dir()
        directory.mkdir(parents=True, exist_ok=True)
        target = directory / f"{name}_{plugin}_{key}.so"
        LAST.update(key=key, path=str(target), compiled=False, compile_time=0.0)
        if not target.exists():
            with _file_lock(directory / f"{name}_{plugin}_{key}.lock"):
                if not target.exists():  # another process may have built it meanwhile
                    t0 = time.perf_counter()
                    _compile(ca.nlpsol(name, plugin, nlp, opts), target, compiler, flags, timeout)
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


def compiled_function(
    fn: ca.Function,
    compiler: str = "gcc",
    flags: tuple[str, ...] = ("-O1",),
    timeout: float = 600.0,
) -> ca.Function:
    """``fn`` as compiled C (``casadi.external``), from the cache when possible.

    The same key, lock and fallback as :func:`compiled_nlpsol`: on any failure a
    :class:`RuntimeWarning` says so and ``fn`` itself is returned.
    """
    flags = tuple(flags)
    try:
        h = hashlib.sha256(fn.serialize().encode())
        h.update(json.dumps([ca.__version__, compiler, list(flags)]).encode())
        key = h.hexdigest()[:24]
        directory = cache_dir()
        directory.mkdir(parents=True, exist_ok=True)
        target = directory / f"{fn.name()}_{key}.so"
        if not target.exists():
            with _file_lock(directory / f"{fn.name()}_{key}.lock"):
                if not target.exists():
                    _compile(fn, target, compiler, flags, timeout)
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
