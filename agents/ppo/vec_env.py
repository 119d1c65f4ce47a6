"""A stable-baselines3 VecEnv that runs several envs in each worker process.

SB3's :class:`~stable_baselines3.common.vec_env.SubprocVecEnv` gives every env a process
of its own, so one rollout step costs a message round trip per env and the learner's
forward pass is spread over as many envs as there are processes. With 4 envs on a 2-core
machine, 4 processes contend for 2 cores. :class:`WorkerVecEnv` splits the envs into
``n_workers`` contiguous groups instead; each worker steps its group as a
:class:`~stable_baselines3.common.vec_env.DummyVecEnv`, so the envs, their order, seeds,
autoresets, ``terminal_observation`` and ``reset_infos`` are exactly a ``DummyVecEnv``'s
over all of them: a training gives the same model with either (``tests/test_vec_env.py``).

An exception inside a worker is sent back and raised in the learner's process as a
:class:`RuntimeError` that names the worker and carries the worker's traceback.
"""

from __future__ import annotations

import multiprocessing as mp
import traceback
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from stable_baselines3.common.vec_env.base_vec_env import (
    CloudpickleWrapper,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

_ERROR = "error"


def _worker(remote: Any, parent_remote: Any, thunks: CloudpickleWrapper) -> None:
    """Serve one group of envs, built here as a DummyVecEnv, until "close"."""
    parent_remote.close()
    try:
        envs = DummyVecEnv(thunks.var)
    except Exception:  # noqa: BLE001 - reported to the learner, which raises it
        remote.send((_ERROR, traceback.format_exc()))
        remote.close()
        return
    remote.send(("ready", (envs.observation_space, envs.action_space)))
    while True:
        try:
            cmd, data = remote.recv()
        except (EOFError, KeyboardInterrupt):
            break
        try:
            if cmd == "step":
                envs.step_async(data)
                obs, rewards, dones, infos = envs.step_wait()
                reply: Any = (obs, rewards, dones, infos, list(envs.reset_infos))
            elif cmd == "reset":
                seed, options = data
                if seed is not None:
                    envs.seed(seed)  # seeds seed, seed + 1, ... as the whole VecEnv's slice
                envs.set_options(options)
                reply = (envs.reset(), list(envs.reset_infos))
            elif cmd == "call":  # get_attr, set_attr, env_method, env_is_wrapped
                name, args, kwargs = data
                reply = getattr(envs, name)(*args, **kwargs)
            elif cmd == "close":
                envs.close()
                remote.send(("ok", None))
                break
            else:
                raise ValueError(f"unknown command {cmd!r}")
        except Exception:  # noqa: BLE001 - reported to the learner, which raises it
            remote.send((_ERROR, traceback.format_exc()))
            continue
        remote.send(("ok", reply))
    remote.close()


def _concat(parts: Sequence[Any]) -> Any:
    """The workers' stacked observations (arrays, or dicts of arrays) as one batch."""
    if isinstance(parts[0], dict):
        return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
    return np.concatenate(parts)


class WorkerVecEnv(VecEnv):
    """``len(env_fns)`` envs stepped by ``n_workers`` processes, each a ``DummyVecEnv`` of a
    contiguous group of them (the first groups one env larger where they do not divide).

    ## Arguments

    * ``env_fns``: thunks building the envs (called inside the workers).
    * ``n_workers``: worker processes, 1 to ``len(env_fns)``.
    * ``start_method``: the multiprocessing start method; "forkserver" (the default, as
      SB3's) needs a script's entry point under ``if __name__ == "__main__":``.
    """

    def __init__(
        self,
        env_fns: Sequence[Callable[[], gym.Env]],
        n_workers: int,
        start_method: str = "forkserver",
    ) -> None:
        n_envs = len(env_fns)
        if n_envs == 0:
            raise ValueError("WorkerVecEnv needs at least one env")
        if not (isinstance(n_workers, int) and 1 <= n_workers <= n_envs):
            raise ValueError(f"n_workers must be an integer in 1..{n_envs}, got {n_workers!r}")
        ctx = mp.get_context(start_method)
        self.groups = [list(g) for g in np.array_split(np.arange(n_envs), n_workers)]
        """The env indices of each worker."""
        self.waiting = False
        self.closed = False
        self.remotes, self.processes = [], []
        for group in self.groups:
            remote, work_remote = ctx.Pipe()
            thunks = CloudpickleWrapper([env_fns[i] for i in group])
            process = ctx.Process(target=_worker, args=(work_remote, remote, thunks), daemon=True)
            process.start()
            work_remote.close()
            self.remotes.append(remote)
            self.processes.append(process)
        try:
            spaces = self._gather()
        except RuntimeError:
            for process in self.processes:  # the workers that did start
                process.terminate()
                process.join()
            raise
        self.num_envs = n_envs  # VecEnv.__init__ asks the envs for their render mode
        super().__init__(n_envs, *spaces[0])

    def _receive(self, worker: int) -> Any:
        try:
            status, payload = self.remotes[worker].recv()
        except (EOFError, ConnectionResetError) as exc:
            raise RuntimeError(f"WorkerVecEnv: worker {worker} died ({exc!r})") from exc
        if status == _ERROR:
            raise RuntimeError(f"WorkerVecEnv: worker {worker} raised:\n{payload}")
        return payload

    def _gather(self) -> list[Any]:
        """Every worker's reply, in worker order (all read before any error is raised)."""
        replies, error = [], None
        for w in range(len(self.remotes)):
            try:
                replies.append(self._receive(w))
            except RuntimeError as exc:
                error = error or exc
        if error is not None:
            raise error
        return replies

    def step_async(self, actions: np.ndarray) -> None:
        for remote, group in zip(self.remotes, self.groups, strict=True):
            remote.send(("step", actions[group[0] : group[-1] + 1]))
        self.waiting = True

    def step_wait(self) -> VecEnvStepReturn:
        try:
            replies = self._gather()
        finally:
            self.waiting = False  # every reply was read, an error's too
        obs, rewards, dones, infos, reset_infos = zip(*replies, strict=True)
        self.reset_infos = [info for part in reset_infos for info in part]
        return (
            _concat(obs),
            np.concatenate(rewards),
            np.concatenate(dones),
            [info for part in infos for info in part],
        )

    def reset(self) -> VecEnvObs:
        for remote, group in zip(self.remotes, self.groups, strict=True):
            # VecEnv.seed gives env i the seed base + i, so a group's are consecutive
            remote.send(("reset", (self._seeds[group[0]], [self._options[i] for i in group])))
        obs, reset_infos = zip(*self._gather(), strict=True)
        self.reset_infos = [info for part in reset_infos for info in part]
        self._reset_seeds()
        self._reset_options()
        return _concat(obs)

    def close(self) -> None:
        if self.closed:
            return
        if self.waiting:
            self._gather()
        for remote in self.remotes:
            remote.send(("close", None))
        for w in range(len(self.remotes)):
            try:
                self._receive(w)
            except RuntimeError:
                pass  # a worker that already died has nothing left to close
        for process in self.processes:
            process.join()
        for remote in self.remotes:
            remote.close()
        self.closed = True

    def _call(self, name: str, indices: VecEnvIndices, *args: Any, **kwargs: Any) -> list[Any]:
        """``DummyVecEnv.<name>`` on the workers that hold ``indices``, in their order."""
        wanted = [int(i) for i in self._get_indices(indices)]
        if any(not 0 <= i < self.num_envs for i in wanted):
            raise IndexError(f"env indices must lie in 0..{self.num_envs - 1}, got {wanted}")
        asked = []
        for w, group in enumerate(self.groups):
            local = [i - group[0] for i in wanted if i in group]
            if local:
                self.remotes[w].send(("call", (name, args, {**kwargs, "indices": local})))
                asked.append((w, local))
        by_env: dict[int, Any] = {}
        for w, local in asked:
            reply = self._receive(w)
            for j, i in enumerate(local):
                by_env[self.groups[w][0] + i] = None if reply is None else reply[j]
        return [by_env[i] for i in wanted]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._call("get_attr", indices, attr_name)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._call("set_attr", indices, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        return self._call("env_method", indices, method_name, *method_args, **method_kwargs)

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        return self._call("env_is_wrapped", indices, wrapper_class)

    def get_images(self) -> Sequence[np.ndarray | None]:
        for remote in self.remotes:
            remote.send(("call", ("get_images", (), {})))
        return [image for part in self._gather() for image in part]


__all__ = ["WorkerVecEnv"]
