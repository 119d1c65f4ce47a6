"""Call CasADi Functions from NumPy without the per-call conversion cost, and pickle the
objects that hold them.

``Function.__call__`` converts every argument to a ``DM`` and every result back, which costs
about 60 us per call here: more than a compiled MHE residual takes to evaluate. A
:class:`BufferedFunction` binds preallocated, Fortran-ordered NumPy arrays to the function's
inputs and outputs once (``Function.buffer``), so a call is a copy into the input arrays and
a trigger (about 2 us).
"""

from __future__ import annotations

import casadi as ca
import numpy as np


class BufferedFunction:
    """``f(*args) -> tuple of arrays`` for a CasADi Function with dense inputs and outputs.

    The returned arrays are reused by the next call: copy them to keep them.
    """

    def __init__(self, fn: ca.Function) -> None:
        ins = [fn.sparsity_in(i) for i in range(fn.n_in())]
        outs = [fn.sparsity_out(i) for i in range(fn.n_out())]
        if not all(s.is_dense() for s in ins + outs):
            args = [ca.MX.sym(fn.name_in(i), s.shape) for i, s in enumerate(ins)]
            res = fn.call(args)
            fn = ca.Function(fn.name(), args, [ca.densify(r) for r in res])
            ins = [fn.sparsity_in(i) for i in range(fn.n_in())]
            outs = [fn.sparsity_out(i) for i in range(fn.n_out())]
        self.fn = fn
        self._in = [np.zeros(s.shape, order="F") for s in ins]
        self._out = [np.zeros(s.shape, order="F") for s in outs]
        self._buffer, self._trigger = fn.buffer()
        for i, a in enumerate(self._in):
            self._buffer.set_arg(i, memoryview(a.reshape(-1, order="F")))
        for i, a in enumerate(self._out):
            self._buffer.set_res(i, memoryview(a.reshape(-1, order="F")))

    def __call__(self, *args: np.ndarray) -> tuple[np.ndarray, ...]:
        if len(args) != len(self._in):
            raise TypeError(f"{self.fn.name()} takes {len(self._in)} arguments, got {len(args)}")
        for dst, src in zip(self._in, args, strict=True):
            np.copyto(dst, np.reshape(src, dst.shape, order="F"))
        self._trigger()
        return tuple(self._out)


class RebuildsFunctions:
    """Pickling (and ``copy.deepcopy``) for an object that holds CasADi functions.

    Built solvers cannot be pickled (a compiled library, a SWIG handle). A subclass names
    the attributes that hold them in ``_functions`` and creates them in ``_build()``; the
    pickled state is everything else (warm starts, windows, counters), and unpickling
    rebuilds the functions (from the compile cache where there is one).
    """

    _functions: tuple[str, ...] = ()

    def _build(self) -> None:
        raise NotImplementedError

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        for name in self._functions:
            state.pop(name, None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._build()
