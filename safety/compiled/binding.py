"""ctypes binding of the compiled filter step (``safety/csrc/auv_filter.h``).

:class:`CFilter` owns one ``auv_filter`` of a library built by :mod:`safety.compiled.build`:
``reset`` with a map, ``step`` with a measurement and a proposal (one C call), and NumPy
views of the step's output, read in place (copy what you keep). A :class:`CFilter` pickles
as the bytes of its C state and loads them into a fresh one of the same library.
"""

from __future__ import annotations

import ctypes
from functools import cache
from pathlib import Path

import numpy as np

_D = ctypes.POINTER(ctypes.c_double)
_I = ctypes.POINTER(ctypes.c_int)
_V = ctypes.c_void_p


def output_struct(N: int, K: int, n_p: int) -> type[ctypes.Structure]:
    """The ``auv_filter_output`` of a library with horizon N, K slots, n_p parameters."""
    d, i = ctypes.c_double, ctypes.c_int
    fields = [("tau", d * 4)]
    fields += [
        (name, i)
        for name in (
            "status",
            "success",
            "soft",
            "qp_exitflag",
            "mpc_iterations",
            "qp_iterations",
            "mhe_iterations",
            "mhe_success",
            "n_slots",
            "overflow",
            "first_slack_stage",
        )
    ]
    fields += [("alloc_fallbacks", ctypes.c_long), ("arena_high_water", ctypes.c_long)]
    fields.append(("slot_index", i * K))
    fields += [
        (name, d)
        for name in (
            "mhe_cost",
            "reach",
            "nearest_left_out",
            "nearest",
            "cbf_slack",
            "mhe_time",
            "mpc_time",
            "step_time",
        )
    ]
    fields += [
        ("x_hat", d * 8),
        ("w_f", d * 8),
        ("X", d * (8 * (N + 1))),
        ("U", d * (4 * N)),
        ("cbf_violation", d * (N * K)),
        ("speed_violation", d * (N * 6)),
        ("p", d * n_p),
    ]
    return type("AuvFilterOutput", (ctypes.Structure,), {"_fields_": fields})


@cache
def load_library(path: str, N: int, K: int, n_p: int) -> tuple[ctypes.CDLL, type]:
    """The library at ``path`` with its functions typed, and its output struct (checked
    against the library's own size)."""
    lib = ctypes.CDLL(path)
    lib.auv_filter_create.restype = _V
    lib.auv_filter_create.argtypes = [ctypes.c_int]
    lib.auv_filter_destroy.argtypes = [_V]
    lib.auv_filter_destroy.restype = None
    lib.auv_filter_reset.argtypes = [
        _V,
        _D,
        _D,
        ctypes.c_double,
        ctypes.c_double,
        ctypes.c_int,
        _D,
        _D,
    ]
    lib.auv_filter_step.argtypes = [_V, _V, _V, _V, _V]
    lib.auv_filter_step_many.argtypes = [_V, ctypes.c_int, _V, _V, _V, _V]
    lib.auv_filter_step_many.restype = None
    lib.auv_filter_output_of.restype = _V
    lib.auv_filter_output_of.argtypes = [_V]
    for name in ("auv_filter_e_h", "auv_filter_e_grad"):
        getattr(lib, name).restype = _V
        getattr(lib, name).argtypes = [_V]
    lib.auv_filter_state_size.restype = ctypes.c_long
    lib.auv_filter_state_size.argtypes = [_V]
    lib.auv_filter_save.argtypes = [_V, _V]
    lib.auv_filter_save.restype = None
    lib.auv_filter_load.argtypes = [_V, _V]
    lib.auv_filter_output_size.restype = ctypes.c_long
    lib.auv_filter_key.restype = ctypes.c_char_p
    struct = output_struct(N, K, n_p)
    if ctypes.sizeof(struct) != lib.auv_filter_output_size():
        raise RuntimeError(f"{path}: the output struct's layout differs from the binding's")
    return lib, struct


def _p(a: np.ndarray) -> _D:
    return a.ctypes.data_as(_D)


class CFilter:
    """One C filter: ``reset(y0, goal, goal_heading, heading_weight, centers, radii)``, then
    ``step(y, u_applied, u_prop, x_oracle)`` -> status; ``out`` is the output struct and
    ``e_h`` / ``e_grad`` the per-obstacle bounds of the last step (views)."""

    def __init__(self, path: Path, N: int, K: int, n_p: int, max_obstacles: int) -> None:
        self._args = (str(path), N, K, n_p)
        self.lib, struct = load_library(*self._args)
        self.max_obstacles = int(max_obstacles)
        self.handle = self.lib.auv_filter_create(self.max_obstacles)
        if not self.handle:
            raise MemoryError("auv_filter_create failed")
        self.out = struct.from_address(self.lib.auv_filter_output_of(self.handle))
        self.n_obstacles = 0
        self.view = {
            name: np.ctypeslib.as_array(getattr(self.out, name))
            for name in ("tau", "slot_index", "x_hat", "w_f", "X", "U", "cbf_violation",
                         "speed_violation", "p")
        }  # fmt: skip
        """NumPy views of the output's arrays (read in place: copy what you keep)."""
        n = max(self.max_obstacles, 1)
        self._e_h = np.ctypeslib.as_array(
            ctypes.cast(self.lib.auv_filter_e_h(self.handle), _D), shape=(n,)
        )
        self._e_grad = np.ctypeslib.as_array(
            ctypes.cast(self.lib.auv_filter_e_grad(self.handle), _D), shape=(n,)
        )
        self._y = np.zeros(4)
        self._ua = np.zeros(4)
        self._up = np.zeros(4)
        self._xo = np.zeros(8)
        self._ptr = [a.ctypes.data for a in (self._y, self._ua, self._up, self._xo)]
        self._step = self.lib.auv_filter_step

    @property
    def e_h(self) -> np.ndarray:
        return self._e_h[: self.n_obstacles]

    @property
    def e_grad(self) -> np.ndarray:
        return self._e_grad[: self.n_obstacles]

    def reset(
        self,
        y0: np.ndarray,
        goal: np.ndarray,
        goal_heading: float,
        heading_weight: float,
        centers: np.ndarray,
        radii: np.ndarray,
    ) -> None:
        centers = np.ascontiguousarray(centers, float).reshape(-1, 3)
        radii = np.ascontiguousarray(radii, float).reshape(-1)
        y0 = np.ascontiguousarray(y0, float).reshape(4)
        goal = np.ascontiguousarray(goal, float).reshape(3)
        n = radii.shape[0]
        rc = self.lib.auv_filter_reset(
            self.handle, _p(y0), _p(goal), goal_heading, heading_weight, n, _p(centers), _p(radii)
        )
        if rc != 0:
            raise ValueError(f"a map of {n} obstacles exceeds this filter's {self.max_obstacles}")
        self.n_obstacles = n

    def step(
        self,
        y: np.ndarray,
        u_applied: np.ndarray | None,
        u_prop: np.ndarray | None,
        x_oracle: np.ndarray | None = None,
    ) -> int:
        y_p, ua_p, up_p, xo_p = self._ptr
        self._y[:] = y
        if u_applied is None:
            ua_p = None
        else:
            self._ua[:] = u_applied
        if u_prop is None:
            up_p = None
        else:
            self._up[:] = u_prop
        if x_oracle is None:
            xo_p = None
        else:
            self._xo[:] = x_oracle
        return self._step(self.handle, y_p, ua_p, up_p, xo_p)

    def state(self) -> bytes:
        buf = ctypes.create_string_buffer(self.lib.auv_filter_state_size(self.handle))
        self.lib.auv_filter_save(self.handle, buf)
        return buf.raw

    def load(self, state: bytes) -> None:
        if self.lib.auv_filter_load(self.handle, state) != 0:
            raise ValueError("the saved state belongs to another library or capacity")

    def __del__(self) -> None:
        handle = getattr(self, "handle", None)
        if handle:
            self.lib.auv_filter_destroy(handle)
            self.handle = None

    def __getstate__(self) -> dict:
        return {"args": self._args, "max": self.max_obstacles, "n": self.n_obstacles,
                "state": self.state()}  # fmt: skip

    def __setstate__(self, state: dict) -> None:
        path, N, K, n_p = state["args"]
        self.__init__(Path(path), N, K, n_p, state["max"])
        self.load(state["state"])
        self.n_obstacles = state["n"]
