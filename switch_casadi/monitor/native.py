"""A compiled CasADi Function called through ctypes on numpy buffers: the per-sample fast path.

Calling a Function from Python converts every argument to CasADi's own matrices and back, which
for the bank's memory vector (a few thousand numbers) costs more than the step itself. Here the
generated C function ``name(arg, res, iw, w, mem)`` is called directly, its arguments and results
pointing at numpy arrays that stay put between calls.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import casadi as ca
import numpy as np

_INT = ctypes.c_longlong        # casadi_int of the generated code
_REAL_P = ctypes.POINTER(ctypes.c_double)


class NativeFunction:
    """``fn`` from the compiled library at ``path``: ``inputs`` and ``outputs`` are its numpy
    buffers (dense, column-major, one per argument); ``__call__(*args)`` fills the inputs, runs
    the C function and returns the output buffers (overwritten by the next call)."""

    def __init__(self, path: Path, fn: ca.Function):
        self._lib = ctypes.CDLL(str(path))
        name = fn.name()
        self._f = getattr(self._lib, name)
        sizes = [_INT() for _ in range(4)]
        getattr(self._lib, f"{name}_work")(*[ctypes.byref(v) for v in sizes])
        n_arg, n_res, n_iw, n_w = (v.value for v in sizes)
        for i in range(fn.n_in()):
            if fn.nnz_in(i) != fn.numel_in(i):
                raise ValueError(f"{name}: input {i} is sparse; NativeFunction takes dense arguments")
        self.inputs = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.outputs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self._iw, self._w = np.zeros(max(n_iw, 1), dtype=np.int64), np.zeros(max(n_w, 1))
        self._arg = (_REAL_P * max(n_arg, fn.n_in()))(*[a.ctypes.data_as(_REAL_P) for a in self.inputs])
        self._res = (_REAL_P * max(n_res, fn.n_out()))(*[r.ctypes.data_as(_REAL_P) for r in self.outputs])
        self._f.argtypes = [ctypes.POINTER(_REAL_P), ctypes.POINTER(_REAL_P), ctypes.POINTER(_INT), _REAL_P,
                            ctypes.c_int]
        self._f.restype = ctypes.c_int
        self._iw_p, self._w_p = self._iw.ctypes.data_as(ctypes.POINTER(_INT)), self._w.ctypes.data_as(_REAL_P)

    def __call__(self, *args):
        for buffer, value in zip(self.inputs, args, strict=True):
            buffer[:] = value
        self.run()
        return self.outputs

    def run(self) -> None:
        """Evaluate on the input buffers as they stand, into the output buffers."""
        if self._f(self._arg, self._res, self._iw_p, self._w_p, 0):
            raise RuntimeError(f"the compiled {self._f.__name__} failed")
