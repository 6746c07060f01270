"""The sparse factorization backends of the mechanics solver: oneMKL PARDISO's Cholesky against SciPy's
dense and sparse solves, its errors, the backend choice, and the same equilibrium from every backend."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from evocad.errors import ParameterError
from evocad.simulation.mechanics import pardiso
from evocad.simulation.mechanics import solver as S

needs_mkl = pytest.mark.skipif(not pardiso.available(), reason="oneMKL (pip install mkl) is not installed")


def _spd(n: int, seed: int, density: float = 0.02) -> sp.csc_matrix:
    """A sparse symmetric positive definite matrix with a spread of magnitudes (ill-conditioned like the
    mechanics Hessians: stiff and soft coordinates side by side)."""
    rng = np.random.default_rng(seed)
    B = sp.random(n, n, density=density, random_state=rng, format="csc")
    scale = sp.diags(10.0 ** rng.uniform(-3, 3, n))
    A = scale @ (B @ B.T + sp.eye(n)) @ scale
    return sp.csc_matrix(A)


@needs_mkl
def test_cholesky_solves_like_scipy_for_vectors_and_blocks_and_refactors_on_the_same_pattern():
    A = _spd(300, 1)
    ch = pardiso.Cholesky.from_matrix(A)
    rng = np.random.default_rng(2)
    b = rng.standard_normal(300)
    x = ch.solve(b)
    ref = spsolve(A, b)
    assert x.shape == (300,)
    assert np.abs(x - ref).max() <= 1e-8 * np.abs(ref).max()
    Bm = rng.standard_normal((300, 5))
    X = ch.solve(Bm)
    assert X.shape == (300, 5)
    for k in range(5):
        assert np.allclose(X[:, k], ch.solve(Bm[:, k]), rtol=1e-12, atol=1e-14 * np.abs(X).max())
    assert ch.solve(np.zeros((300, 0))).shape == (300, 0)
    # new values, same pattern: only the numeric factorization is redone
    U = sp.triu(A, format="csr")
    U.sort_indices()
    A2 = A + sp.diags(np.full(300, 5.0))
    U2 = sp.triu(A2, format="csr")
    U2.sort_indices()
    assert np.array_equal(U.indices, U2.indices) and np.array_equal(U.indptr, U2.indptr)
    ch.factor(U2.data)
    ref2 = spsolve(sp.csc_matrix(A2), b)
    assert np.abs(ch.solve(b) - ref2).max() <= 1e-8 * np.abs(ref2).max()
    assert np.abs(ch.solve(b) - ref).max() > 1e-6 * np.abs(ref).max()  # it did change


@needs_mkl
def test_cholesky_is_bit_identical_for_the_same_input():
    A = _spd(400, 3)
    b = np.random.default_rng(4).standard_normal(400)
    x1 = pardiso.Cholesky.from_matrix(A).solve(b)
    x2 = pardiso.Cholesky.from_matrix(A).solve(b)
    assert np.array_equal(x1, x2)


@needs_mkl
def test_cholesky_rejects_an_indefinite_matrix_and_bad_shapes():
    A = sp.csc_matrix(np.array([[1.0, 2.0], [2.0, 1.0]]))  # eigenvalues 3 and -1
    with pytest.raises(pardiso.NotPositiveDefinite, match="not positive definite"):
        pardiso.Cholesky.from_matrix(A)
    ch = pardiso.Cholesky.from_matrix(sp.csc_matrix(np.eye(3) * 2.0))
    with pytest.raises(ValueError, match=r"expected \(3,\) or \(3, k\)"):
        ch.solve(np.ones(4))
    with pytest.raises(ValueError, match="2 values given, the pattern has 3"):
        ch.factor(np.ones(2))
    with pytest.raises(pardiso.NotPositiveDefinite, match="non-finite"):
        ch.factor(np.array([1.0, np.nan, 1.0]))
    assert np.allclose(ch.solve(np.ones(3)), 0.5)  # refused values leave the factorization as it was
    with pytest.raises(RuntimeError, match="before a successful factor"):
        pardiso.Cholesky(3, np.arange(4), np.arange(3)).solve(np.ones(3))
    with pytest.raises(ValueError, match="indptr must have n \\+ 1 = 4 entries"):
        pardiso.Cholesky(3, np.array([0, 1, 2]), np.array([0, 1]))


def test_backend_choice_follows_the_environment_and_names_the_valid_ones(monkeypatch):
    monkeypatch.setenv("EVOCAD_FACTORIZATION", "cholmod")
    with pytest.raises(ParameterError, match="pardiso, qdldl, superlu"):
        S.factorization_backend()
    monkeypatch.setenv("EVOCAD_FACTORIZATION", "SuperLU")
    assert S.factorization_backend() == "superlu"
    monkeypatch.delenv("EVOCAD_FACTORIZATION")
    assert S.factorization_backend() == ("pardiso" if pardiso.available() else "qdldl" if S._qdldl else "superlu")


def test_a_missing_library_is_reported_with_what_to_install(monkeypatch):
    monkeypatch.setattr(pardiso, "_lib", None)
    monkeypatch.setattr(pardiso, "_load_error", None)
    monkeypatch.setenv("EVOCAD_MKL_RT", "/nonexistent/libmkl_rt.so.3")
    assert not pardiso.available()
    with pytest.raises(pardiso.PardisoUnavailable, match="pip install mkl"):
        pardiso.Cholesky(1, np.array([0, 1]), np.array([0]))
    monkeypatch.setenv("EVOCAD_FACTORIZATION", "pardiso")
    with pytest.raises(ParameterError, match="needs oneMKL"):
        S.factorization_backend()


def test_the_simulation_records_which_factorization_it_used(monkeypatch):
    from evocad import load_design, solve_layout
    from evocad.simulation import simulate

    d = load_design({"name": "sine4", "target": {"surface": "4*sin(2*pi*x/40)"},
                     "grid": {"size": [40.0, 40.0], "cells": [4, 4]}, "alignment": {"method": "length"},
                     "layout": {"stretch": "none"}})
    L = solve_layout(d)
    monkeypatch.setenv("EVOCAD_FACTORIZATION", "qdldl")
    q = simulate(L, frames=3)
    assert q.metrics["solver"]["factorization"] == "qdldl"
    monkeypatch.setenv("EVOCAD_FACTORIZATION", "superlu")
    s = simulate(L, frames=3)
    assert s.metrics["solver"]["factorization"] == "superlu"
    assert np.abs(q.positions[-1] - s.positions[-1]).max() < 1e-6
