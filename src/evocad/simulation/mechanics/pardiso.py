"""Sparse Cholesky factorizations through Intel oneMKL PARDISO (the ``mkl`` wheel on PyPI; optional).

PARDISO is a supernodal direct solver: on the mechanics solver's Hessians it factorizes about 2.4-3.9x
faster than QDLDL and solves as fast to 2x faster (``benchmarks/bench_simulate.py``'s per-backend floor, CPU:
40x40 benchmark grid, 36,798 unknowns, 14.1 against 54.9 ms to factorize and 2.3 against 4.5 ms to
solve; 20x20: 2.3 against 5.5 ms and 0.45 against 0.43 ms).  The symbolic
analysis (a METIS nested-dissection ordering) is done once per sparsity pattern and kept; each
:meth:`Cholesky.factor` redoes only the numeric factorization.  MKL runs with its *sequential* threading
layer: one thread, so the same input gives bit-identical output (the mechanics tests demand it) and no
CPU is burnt on threads that bring no wall time on these systems (issue 13).

:func:`available` says whether the library can be loaded; :class:`Cholesky` raises
:class:`PardisoUnavailable` otherwise, and :class:`NotPositiveDefinite` when a factorization meets a
non-positive pivot (the solver then damps the system more, as for a singular QDLDL factorization).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import glob
import os
import site
import sys
from typing import Any

import numpy as np
import scipy.sparse as sp

__all__ = ["available", "free_buffers", "Cholesky", "PardisoUnavailable", "NotPositiveDefinite"]

_MTYPE_SPD = 2  # real symmetric positive definite: Cholesky, no pivoting
_THREADING_SEQUENTIAL = 1  # MKL_THREADING_SEQUENTIAL
_ERRORS = {-1: "input inconsistent", -2: "not enough memory", -3: "reordering problem",
           -4: "zero or negative pivot", -5: "unclassified (internal) error", -6: "reordering failed",
           -7: "diagonal matrix is singular", -8: "32-bit integer overflow", -9: "not enough memory for OOC",
           -10: "error opening OOC files", -11: "read/write error with OOC files"}

_lib: Any = None
_load_error: str | None = None


class PardisoUnavailable(RuntimeError):
    """The oneMKL runtime (``libmkl_rt``) cannot be loaded: ``pip install mkl`` (x86-64 only)."""


class NotPositiveDefinite(RuntimeError):
    """The matrix has a zero or negative pivot: it is not positive definite."""


def _candidates() -> list[str]:
    env = os.environ.get("EVOCAD_MKL_RT")
    if env:
        return [env]
    out = []
    for base in (sys.prefix, site.getuserbase()):
        out += sorted(glob.glob(os.path.join(base, "lib", "libmkl_rt.so*")), key=len)
    found = ctypes.util.find_library("mkl_rt")
    return out + ([found] if found else [])


def _load() -> Any:
    """The loaded ``libmkl_rt`` (sequential threading, prototypes declared), or raise PardisoUnavailable."""
    global _lib, _load_error
    if _lib is not None:
        return _lib
    if _load_error is not None:
        raise PardisoUnavailable(_load_error)
    errors = []
    for path in _candidates():
        try:
            lib = ctypes.CDLL(path)
            lib.pardiso  # noqa: B018 - the symbol must exist
        except (OSError, AttributeError) as exc:
            errors.append(f"{path}: {exc}")
            continue
        lib.MKL_Set_Threading_Layer.argtypes = [ctypes.c_int]
        lib.MKL_Set_Threading_Layer.restype = ctypes.c_int
        lib.MKL_Set_Threading_Layer(_THREADING_SEQUENTIAL)
        i32p = ctypes.POINTER(ctypes.c_int32)
        vp = ctypes.c_void_p
        lib.pardiso.argtypes = [vp, i32p, i32p, i32p, i32p, i32p, vp, vp, vp, vp, i32p, vp, i32p, vp, vp, i32p]
        lib.pardiso.restype = None
        _lib = lib
        return lib
    _load_error = ("oneMKL's libmkl_rt was not found (" + ("; ".join(errors) or "no candidate")
                   + "): `pip install mkl` (x86-64), or set EVOCAD_MKL_RT to the library's path")
    raise PardisoUnavailable(_load_error)


def free_buffers() -> None:
    """Release the buffers oneMKL keeps for reuse (``mkl_free_buffers``; nothing when MKL is not loaded):
    after a 30x30 grid's solve about 17 MiB of freed factorization memory stays with MKL otherwise."""
    if _lib is not None:
        _lib.mkl_free_buffers()


def available() -> bool:
    """Whether PARDISO can be used here (``libmkl_rt`` loads)."""
    try:
        _load()
    except PardisoUnavailable:
        return False
    return True


class Cholesky:
    """``A = L L^T`` of symmetric positive definite matrices sharing one sparsity pattern.

    ``indptr``, ``indices``: the pattern's *upper* triangle in compressed-row form (zero-based, sorted
    column indices in every row, the diagonal present), ``n`` rows.  :meth:`factor` takes the values in
    that layout; :meth:`solve` takes (n,) or (n, k) right-hand sides.  The analysis (ordering and
    symbolic factorization) is computed at the first :meth:`factor` and kept."""

    def __init__(self, n: int, indptr: np.ndarray, indices: np.ndarray):
        self._lib = _load()
        self.n = int(n)
        self.indptr = np.ascontiguousarray(indptr, dtype=np.int32)
        self.indices = np.ascontiguousarray(indices, dtype=np.int32)
        if self.indptr.shape != (self.n + 1,) or self.indices.shape != (int(self.indptr[-1]),):
            raise ValueError(f"Cholesky pattern: indptr must have n + 1 = {self.n + 1} entries ending at the "
                             f"{self.indices.size} column indices, got {self.indptr.size} ending at {self.indptr[-1]}")
        self._pt = np.zeros(64, np.int64)  # PARDISO's internal handle: must not move or change
        self._iparm = np.zeros(64, np.int32)
        self._iparm[0] = 1  # these settings, not the defaults
        self._iparm[1] = 2  # METIS nested-dissection ordering
        self._iparm[7] = 0  # no iterative refinement inside PARDISO (the caller refines where it wants)
        self._iparm[9] = 13  # pivot perturbation 1e-13 (not used by the SPD Cholesky)
        self._iparm[34] = 1  # zero-based indices
        self._perm = np.zeros(self.n, np.int32)
        self._data = np.zeros(self.indices.size)
        self._analysed = self._factored = False

    @classmethod
    def from_matrix(cls, A: sp.spmatrix) -> "Cholesky":
        """A factorization of the symmetric matrix ``A`` (its upper triangle is read)."""
        U = sp.triu(A, format="csr")
        U.sort_indices()
        ch = cls(A.shape[0], U.indptr, U.indices)
        ch.factor(U.data)
        return ch

    def _call(self, phase: int, b: np.ndarray | None = None) -> np.ndarray | None:
        nrhs = 1 if b is None or b.ndim == 1 else b.shape[1]
        if b is not None:
            b = np.asfortranarray(b, dtype=np.float64)
            x = np.zeros_like(b, order="F")
        else:
            b = x = np.zeros(1)
        err = ctypes.c_int32(0)
        c = ctypes.c_int32
        self._lib.pardiso(self._pt.ctypes.data, ctypes.byref(c(1)), ctypes.byref(c(1)), ctypes.byref(c(_MTYPE_SPD)),
                          ctypes.byref(c(phase)), ctypes.byref(c(self.n)), self._data.ctypes.data,
                          self.indptr.ctypes.data, self.indices.ctypes.data, self._perm.ctypes.data,
                          ctypes.byref(c(nrhs)), self._iparm.ctypes.data, ctypes.byref(c(0)), b.ctypes.data,
                          x.ctypes.data, ctypes.byref(err))
        if err.value == -4 or err.value == -7:
            raise NotPositiveDefinite(f"PARDISO: {_ERRORS[err.value]} (the matrix is not positive definite)")
        if err.value != 0:
            raise RuntimeError(f"PARDISO phase {phase} failed: error {err.value} "
                               f"({_ERRORS.get(err.value, 'unknown')})")
        return None if phase != 33 else x

    def factor(self, data: np.ndarray) -> None:
        """Numeric factorization of the matrix with upper-triangle values ``data`` (the pattern's order);
        raises :class:`NotPositiveDefinite` on a non-positive pivot."""
        d = np.asarray(data, dtype=np.float64)
        if d.shape != self._data.shape:
            raise ValueError(f"Cholesky.factor: {d.size} values given, the pattern has {self._data.size}")
        if not np.all(np.isfinite(d)):
            raise NotPositiveDefinite("PARDISO: the matrix has non-finite entries")
        self._data[:] = d
        self._factored = False
        if not self._analysed:
            self._call(11)
            self._analysed = True
        self._call(22)
        self._factored = True

    def solve(self, b: np.ndarray) -> np.ndarray:
        """``A^-1 b`` for ``b`` of shape (n,) or (n, k); the result has the shape of ``b``."""
        if not self._factored:
            raise RuntimeError("Cholesky.solve before a successful factor()")
        b = np.asarray(b, dtype=np.float64)
        if b.shape[0] != self.n or b.ndim not in (1, 2):
            raise ValueError(f"Cholesky.solve: right-hand side of shape {b.shape}, expected ({self.n},) or ({self.n}, k)")
        if b.ndim == 2 and b.shape[1] == 0:
            return b.copy()
        x = self._call(33, b)
        return np.ascontiguousarray(x)

    def __del__(self) -> None:
        try:
            if self._analysed:
                self._call(-1)
        except Exception:  # noqa: BLE001 - interpreter shutdown: the library may be gone
            pass
