"""Where episodes run: this process, a local process pool, or Ray (one machine or a cluster).

Every backend maps a picklable function over picklable items and yields an :class:`Outcome`
per item as it finishes, in completion order. The function runs in a long-lived worker (a
pool process or a Ray actor), so whatever it builds and keeps at module level, such as the
safety layers of :data:`agents.episode.WORKER_CACHE`, is built once per worker and reused by
the items that follow; nothing unpicklable crosses a process boundary, only items and
results do.

:func:`make_backend` is the one place that chooses (``auv-safe paper``, ``compare`` and
``sweep`` all go through it): ``"auto"`` takes Ray when ``--address`` names a cluster or Ray
is importable (a local Ray is started for the run and stopped after it), this process for a
single worker, and the process pool otherwise.

Faults: an exception in the function is caught in the worker and comes back as the
outcome's ``error`` (its traceback); the other items go on. A worker process that dies (a
segfault, the OOM killer, SIGKILL) is replaced and its item retried ``retries`` times, then
reported as an error. Ray does that itself (actors with ``max_restarts`` and
``max_task_retries``); the process pool is rebuilt and the items that were in flight are
submitted again. The other way round, a pool worker does not outlive its driver: killed
with ``kill -9`` or by the OOM killer, the driver takes its workers with it
(:func:`_exit_with_driver`), where they would otherwise sleep on the pool's queue for ever,
holding whatever the driver had open when it forked them.
"""

from __future__ import annotations

import argparse
import ctypes
import multiprocessing
import os
import signal
import socket
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, Protocol

BACKENDS = ("auto", "serial", "process", "ray")


@dataclass
class Outcome:
    """What became of one item."""

    index: int
    """Position of the item in the sequence given."""
    result: Any = None
    error: str | None = None
    """The worker's traceback, or why the worker was lost; None on success."""
    worker: str = ""
    """``host:pid`` of the process that ran it."""
    exception: BaseException | None = None
    """The exception the function raised (None when the worker was lost)."""

    def raise_error(self) -> None:
        """Re-raise the item's exception here, the worker's traceback as its cause."""
        if self.error is None:
            return
        remote = RemoteTraceback(f"item {self.index} on {self.worker or 'a worker'}:\n{self.error}")
        if self.exception is not None:
            raise self.exception from remote
        raise RuntimeError(f"item {self.index} was not run") from remote


class RemoteTraceback(Exception):
    """A worker's traceback, attached as the cause of the exception re-raised here."""


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _call(fn: Callable[[Any], Any], index: int, item: Any) -> Outcome:
    try:
        return Outcome(index, fn(item), None, _worker_name())
    except Exception as exc:  # reported, never lost: the other items go on
        return Outcome(index, None, traceback.format_exc(), _worker_name(), exc)


class Backend(Protocol):
    name: str
    workers: int

    def imap(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[Outcome]:
        """Outcomes of ``fn(item)`` in completion order."""
        ...

    def close(self) -> None: ...


class SerialBackend:
    """Every item in this process, in order (one worker; the easiest to debug)."""

    name = "serial"

    def __init__(self) -> None:
        self.workers = 1

    def imap(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[Outcome]:
        for i, item in enumerate(items):
            yield _call(fn, i, item)

    def close(self) -> None:
        pass


class ProcessBackend:
    """A :class:`~concurrent.futures.ProcessPoolExecutor` of ``workers`` processes, kept for
    the backend's life; at most ``2 * workers`` items in flight.

    The workers end with the driver (:func:`_exit_with_driver`). On Linux they end with the
    thread that started them, too (that is how ``PR_SET_PDEATHSIG`` counts a parent): the
    pool starts them from the first :meth:`imap`, so call it from a thread that outlives
    the backend, such as the main thread.
    """

    name = "process"

    def __init__(self, workers: int | None = None, retries: int = 1) -> None:
        self.workers = workers or os.cpu_count() or 1
        self.retries = retries
        self._pool: ProcessPoolExecutor | None = None

    def _executor(self) -> ProcessPoolExecutor:
        if self._pool is None:
            context = multiprocessing.get_context()
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=context,
                initializer=_exit_with_driver,
                initargs=(os.getpid(), context.get_start_method()),
            )
        return self._pool

    def imap(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[Outcome]:
        todo = list(range(len(items)))[::-1]  # popped from the end: in order
        attempts = [0] * len(items)
        running: dict[Any, int] = {}
        while todo or running:
            while todo and len(running) < 2 * self.workers:
                i = todo.pop()
                running[self._executor().submit(_call, fn, i, items[i])] = i
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            broken = False
            for future in done:
                i = running.pop(future)
                try:
                    yield future.result()
                except BrokenProcessPool:
                    broken = True
                    attempts[i] += 1
                    if attempts[i] > self.retries:
                        yield Outcome(i, None, f"worker process died {attempts[i]} times")
                    else:
                        todo.append(i)
            if broken:  # every future of a broken pool fails: resubmit those in flight
                for future, i in running.items():
                    future.cancel()
                    todo.append(i)
                running.clear()
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = None
                todo.sort(reverse=True)

    def close(self) -> None:
        if self._pool is not None:  # items not started yet are dropped (an interrupt)
            self._pool.shutdown(cancel_futures=True)
            self._pool = None


PR_SET_PDEATHSIG = 1
"""``prctl`` option of ``<linux/prctl.h>``: the signal this process gets when its parent dies."""


def _exit_with_driver(driver: int, start_method: str) -> None:
    """Initializer of a pool worker: end it when its driver (pid ``driver``) ends.

    A worker waits for items on a pipe that it holds both ends of, so it never sees its
    driver die. On Linux the kernel kills it with its parent (``PR_SET_PDEATHSIG``); the
    parent is the driver, or the ``forkserver`` process, which exits with the driver.
    Elsewhere a thread watches for a new parent. A driver gone before that was set up is
    seen here: the parent is no longer the driver.
    """
    watched = _kill_with_parent()
    parent = os.getppid()
    if (parent != driver and start_method != "forkserver") or not _alive(driver):
        os._exit(1)
    if not watched:
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()


def _kill_with_parent() -> bool:
    """SIGKILL this process when its parent ends (Linux); False where that is not possible."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent: int, interval: float = 0.5) -> None:
    """End this process once its parent has changed (the parent died, the orphan was
    adopted): the portable, polling form of ``PR_SET_PDEATHSIG``."""
    while os.getppid() == parent:
        time.sleep(interval)
    os._exit(1)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # a process of another user's
        pass
    return True


class RayBackend:
    """Ray actors, one per CPU given to the run (or ``workers``), each a long-lived process
    that keeps what the function builds. ``address``: join that cluster (``"auto"``: the one
    this machine belongs to); by default a local Ray is started for the run, its workers at
    the driver's priority."""

    name = "ray"

    def __init__(
        self, workers: int | None = None, address: str | None = None, retries: int = 1
    ) -> None:
        try:
            import ray
        except ImportError:
            raise ImportError(
                "the Ray backend needs Ray: pip install -c constraints.txt -e '.[ray]'"
            ) from None
        self._ray = ray
        self._started = False
        if not ray.is_initialized():
            from ray.job_config import JobConfig

            # the workers import what the driver imports (a script's or a test's folder)
            paths = [p for p in sys.path if p and os.path.isdir(p)]
            if address:
                ray.init(address=address, job_config=JobConfig(code_search_path=paths))
            else:
                ray.init(
                    num_cpus=workers or os.cpu_count() or 1,
                    include_dashboard=False,
                    job_config=JobConfig(code_search_path=paths),
                    # workers at the driver's priority, as pool processes are (Ray's default
                    # of +15 lets any other job on the machine starve a sweep)
                    _system_config={"worker_niceness": 0},
                )
            self._started = True
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.workers = workers or cpus
        self._actor_class = ray.remote(num_cpus=1, max_restarts=retries, max_task_retries=retries)(
            _Actor
        )
        self._actors = [self._new_actor() for _ in range(self.workers)]

    def _new_actor(self) -> Any:
        return self._actor_class.remote()

    def imap(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[Outcome]:
        ray = self._ray
        todo = list(range(len(items)))[::-1]
        fn_ref = ray.put(fn)
        idle = list(self._actors)
        running: dict[Any, tuple[int, Any]] = {}
        while todo or running:
            while todo and idle:
                i, actor = todo.pop(), idle.pop()
                running[actor.run.remote(fn_ref, i, items[i])] = (i, actor)
            (ref,), _ = ray.wait(list(running), num_returns=1)
            i, actor = running.pop(ref)
            try:
                outcome = ray.get(ref)
            except ray.exceptions.RayActorError as exc:  # died more than `retries` times
                outcome = Outcome(i, None, f"Ray worker lost: {exc}")
                self._actors.remove(actor)
                actor = self._new_actor()
                self._actors.append(actor)
            idle.append(actor)
            yield outcome

    def close(self) -> None:
        for actor in self._actors:
            self._ray.kill(actor)
        self._actors = []
        if self._started:
            self._ray.shutdown()
            self._started = False


class _Actor:
    """A Ray worker: runs items one at a time in its own process, keeping its module state."""

    def run(self, fn: Callable[[Any], Any], index: int, item: Any) -> Outcome:
        return _call(fn, index, item)


def ray_available() -> bool:
    import importlib.util

    return importlib.util.find_spec("ray") is not None


@dataclass(frozen=True)
class BackendSpec:
    """Which backend runs a batch of episodes (:func:`make_backend`): ``kind`` one of
    :data:`BACKENDS`, ``workers`` (None: one per core, at most one per item), ``address``
    of a Ray cluster to join."""

    kind: str = "auto"
    workers: int | None = None
    address: str | None = None


def make_backend(
    kind: str = "auto", workers: int | None = None, address: str | None = None
) -> Backend:
    """The backend for a run: see the module docstring for what ``"auto"`` picks."""
    if kind not in BACKENDS:
        raise ValueError(f"unknown backend {kind!r}; choose from {BACKENDS}")
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if address and kind not in ("auto", "ray"):
        raise ValueError(f"--address joins a Ray cluster: it needs backend 'ray', not {kind!r}")
    if kind == "auto":
        if address:
            kind = "ray"
        elif workers == 1:
            kind = "serial"
        else:
            kind = "ray" if ray_available() else "process"
    if kind == "serial":
        return SerialBackend()
    if kind == "process":
        return ProcessBackend(workers)
    return RayBackend(workers, address)


def add_backend_arguments(parser: argparse.ArgumentParser) -> None:
    """``--backend`` and ``--address`` of every command that runs episodes."""
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default="auto",
        help="where episodes run: auto (Ray when installed or --address given, else "
        "processes; this process for --workers 1), serial, process, ray",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="join this Ray cluster (e.g. auto, or HEAD_IP:6379) instead of a local Ray",
    )
