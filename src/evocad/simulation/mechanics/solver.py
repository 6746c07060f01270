"""Equilibrium of a :class:`~evocad.simulation.mechanics.model.MechanicsModel`: minimum total elastic energy over the
rigid-body poses, the fold stops as unilateral contacts (augmented Lagrangian).

Unknowns: translation and rotation vector of every body but the root (world-frame increments,
``R <- exp([w]x) R``).  Each state minimises ``Phi = E_elastic + sum psi(g_k; lam_k, rho_k)`` with
``psi = (max(0, lam - rho g)^2 - lam^2) / (2 rho)``, ``g = q_stop - q_eff`` the stop gap, by Gauss-Newton
on SE(3) (exact gradient, Gauss-Newton Hessian assembled sparse, Levenberg-Marquardt damping, Armijo line
search: ``Phi`` decreases at every accepted step), each step first tried as a full Newton step (the
Gauss-Newton Hessian plus the loads' geometric stiffness, where that is positive definite); then
``lam <- max(0, lam - rho g)`` until the contact residuals vanish.  It stops on the gradient and the
contact residuals (penetration and complementarity), never on an iteration count (a safety cap reports
non-convergence).
"""

from __future__ import annotations

import contextlib
import math
import os
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Iterator

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from ...errors import ParameterError
from ...physics.frames import rotation_vector as rotvec

try:  # sparse LDL^T with a reusable symbolic analysis (optional: SuperLU otherwise)
    import qdldl as _qdldl
except ImportError:  # pragma: no cover - depends on the environment
    _qdldl = None
from . import pardiso as _pardiso
from .model import ElementState, MechanicsModel
from .newton import secant_direction

__all__ = ["Evaluation", "evaluate", "solve", "SolveResult", "FACTORIZATIONS", "factorization_backend"]

FACTORIZATIONS = ("pardiso", "qdldl", "superlu")  # fastest first (see _Factorization)


def factorization_backend() -> str:
    """The sparse factorization the solver uses here: ``EVOCAD_FACTORIZATION`` (one of
    :data:`FACTORIZATIONS`) when set, else the fastest one installed: oneMKL PARDISO's supernodal
    Cholesky (the optional ``mkl`` package), QDLDL's LDL^T, SciPy's SuperLU."""
    name = os.environ.get("EVOCAD_FACTORIZATION", "").strip().lower()
    if name:
        if name not in FACTORIZATIONS:
            raise ParameterError("EVOCAD_FACTORIZATION", name, f"must be one of {', '.join(FACTORIZATIONS)}")
        if name == "pardiso" and not _pardiso.available():
            raise ParameterError("EVOCAD_FACTORIZATION", name, "needs oneMKL: `pip install mkl` (x86-64)")
        if name == "qdldl" and _qdldl is None:
            raise ParameterError("EVOCAD_FACTORIZATION", name, "needs the qdldl package: `pip install qdldl`")
        return name
    if _pardiso.available():
        return "pardiso"
    return "qdldl" if _qdldl is not None else "superlu"

def _skew(v: np.ndarray) -> np.ndarray:
    k = np.zeros(v.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return k


def expmap(w: np.ndarray) -> np.ndarray:
    th = np.linalg.norm(w, axis=-1)
    K = _skew(w)
    small = th < 1e-6
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1 - th**2 / 6, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th**2 / 24, (1 - np.cos(ths)) / ths**2)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def jr_inv(phi: np.ndarray) -> np.ndarray:
    """Inverse right Jacobian of SO(3): ``d log(R exp(w)) = Jr^-1 w``."""
    th = np.linalg.norm(phi, axis=-1)
    K = _skew(phi)
    small = th < 1e-4
    ths = np.where(small, 1.0, th)
    c = np.where(small, 1 / 12 + th**2 / 720, 1 / ths**2 - (1 + np.cos(ths)) / (2 * ths * np.sin(ths)))
    return np.eye(3) + 0.5 * K + c[..., None, None] * (K @ K)


def rigid_inverse(X: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4)."""
    out = np.zeros_like(X)
    RT = np.swapaxes(X[..., :3, :3], -1, -2)
    out[..., :3, :3] = RT
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", RT, X[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def _strain(Ra, ta, Rb, tb, Ca, Cb):
    """Strain e (m, 6) = (rotation vector, translation) of frame b against frame a, in frame a, and the
    pieces of its Jacobian; ``Ra``, ``ta`` (``Rb``, ``tb``): the poses of each element's bodies."""
    Qa = Ra @ Ca[:, :3, :3]
    Qb = Rb @ Cb[:, :3, :3]
    ra = np.einsum("mij,mj->mi", Ra, Ca[:, :3, 3])
    rb = np.einsum("mij,mj->mi", Rb, Cb[:, :3, 3])
    d = (rb + tb) - (ra + ta)
    QaT = np.swapaxes(Qa, 1, 2)
    phi = rotvec(QaT @ Qb)
    u = np.einsum("mij,mj->mi", QaT, d)
    return np.concatenate([phi, u], 1), (Qa, Qb, ra, rb, d, phi)


def _strain_rate(parts, e: np.ndarray, twists, jri: np.ndarray | None = None) -> np.ndarray:
    """d e / d q (m, 6) at fixed poses when the element frames move along their family by the body twists
    ``(omega_a, v_a, omega_b, v_b)`` per unit ``q``: the relative transform ``T = Ca^-1 Z Cb`` changes by
    ``T eta``, ``eta = xi_b - Ad(T^-1) xi_a``; ``d phi = Jr^-1(phi) eta_w``, ``d u = R_T eta_v``."""
    Qa, Qb, _, _, _, phi = parts
    wa, va, wb, vb = twists
    Rt = np.swapaxes(Qa, 1, 2) @ Qb
    u = e[:, 3:]
    RtT = np.swapaxes(Rt, 1, 2)
    eta_w = wb - np.einsum("mij,mj->mi", RtT, wa)
    eta_v = vb - np.einsum("mij,mj->mi", RtT, np.cross(wa, u) + va)
    jri = jr_inv(phi) if jri is None else jri
    return np.concatenate([np.einsum("mij,mj->mi", jri, eta_w), np.einsum("mij,mj->mi", Rt, eta_v)], 1)


def _jacobian(parts, jri: np.ndarray | None = None) -> np.ndarray:
    """d e / d (t_a, w_a, t_b, w_b): (m, 6, 12); ``jri``: ``jr_inv(phi)`` when already computed."""
    Qa, Qb, ra, rb, d, phi = parts
    m = len(Qa)
    J = np.zeros((m, 6, 12))
    A = (jr_inv(phi) if jri is None else jri) @ np.swapaxes(Qb, 1, 2)
    QaT = np.swapaxes(Qa, 1, 2)
    J[:, 0:3, 3:6] = -A
    J[:, 0:3, 9:12] = A
    J[:, 3:6, 0:3] = -QaT
    J[:, 3:6, 3:6] = QaT @ (_skew(ra) + _skew(d))
    J[:, 3:6, 6:9] = QaT
    J[:, 3:6, 9:12] = -QaT @ _skew(rb)
    return J


def _geometric(parts, f: np.ndarray, jri: np.ndarray) -> np.ndarray:
    """Geometric stiffness blocks (m, 12, 12) of the element loads ``f`` (m, 6) (moment N mm, force N, in
    the element's mid frame): the Hessian of ``f . e`` over (t_a, w_a, t_b, w_b) with ``f`` and the element
    frames held, what the Gauss-Newton Hessian ``J^T K J`` leaves out.  From the second-order expansion of
    ``u = Qa^T d`` (``F = Qa f_u``, the world force) and of ``phi = log(Qa^T Qb)`` (BCH: ``-1/2 w_a x w_b``,
    ``M = Qb Jr^-T f_phi``), dropping the log map's own curvature (about ``|f_phi| |phi|``, ``phi`` the
    strain's rotation: measured at most 0.17 of that, 1.8 % of the block, against finite differences)::

        w_a w_a: sym(F pa^T) - (F.pa) I,  pa = d + ra    w_b w_b: sym(F rb^T) - (F.rb) I
        w_a w_b: (F.rb) I - rb F^T + [M]x / 2           w_a t_b: [F]x,  w_a t_a: -[F]x

    (symmetric; ``sym(a b^T) = (a b^T + b a^T) / 2``)."""
    Qa, Qb, ra, rb, d, _phi = parts
    F = np.einsum("mij,mj->mi", Qa, f[:, 3:])
    M = np.einsum("mij,mj->mi", Qb, np.einsum("mji,mj->mi", jri, f[:, :3]))
    pa = d + ra
    eye = np.eye(3)
    G = np.zeros((len(Qa), 12, 12))
    for (i, v) in ((3, pa), (9, rb)):
        o = F[:, :, None] * v[:, None, :]
        G[:, i:i + 3, i:i + 3] = 0.5 * (o + np.swapaxes(o, 1, 2)) - np.einsum("mi,mi->m", F, v)[:, None, None] * eye
    ab = np.einsum("mi,mi->m", F, rb)[:, None, None] * eye - rb[:, :, None] * F[:, None, :] + 0.5 * _skew(M)
    G[:, 3:6, 9:12] = ab
    G[:, 9:12, 3:6] = np.swapaxes(ab, 1, 2)
    sF = _skew(F)
    G[:, 3:6, 6:9] = G[:, 0:3, 3:6] = sF
    G[:, 6:9, 3:6] = G[:, 3:6, 0:3] = -sF
    return G


@dataclass
class Evaluation:
    """Energy (N mm) and, when asked, its gradient and Gauss-Newton Hessian blocks at one set of poses."""

    phi: float  # total merit: elastic energy + contact terms
    energy: float  # elastic energy
    energy_fold_hinge: float
    energy_fold_other: float
    energy_other: np.ndarray  # per non-fold element
    q_eff: np.ndarray  # fold hinge coordinates (rad)
    gap: np.ndarray  # q_stop - q_eff (rad)
    mu: np.ndarray  # contact multiplier estimate max(0, lam - rho g) (N mm)
    load_scale: float = 0.0  # largest element force (N) or moment (N mm), contact moments included
    roundoff: float = 0.0  # gradient at round-off: 1e-14 x largest stiffness x model size
    grad_blocks: np.ndarray | None = None  # (m, 12)
    hess_blocks: np.ndarray | None = None  # (m, 12, 12)
    geo_blocks: np.ndarray | None = None  # (m, 12, 12) geometric stiffness (``hessian="geometric"``)
    dq_blocks: np.ndarray | None = None  # (nf, 12) d q_eff / d x of the fold elements (the stop gaps' -gradient)
    terms: tuple | None = field(default=None, repr=False, compare=False)  # the element terms, for ``base``


def evaluate(model: MechanicsModel, st: ElementState, R: np.ndarray, t: np.ndarray, lam: np.ndarray,
             rho: np.ndarray, derivatives: bool = False, hessian: str = "gn",
             base: Evaluation | None = None) -> Evaluation:
    """Total energy of the poses ``R`` (n,3,3), ``t`` (n,3) at state ``st`` with contact multipliers ``lam``.

    With ``derivatives`` also the element gradient blocks and (``hessian="gn"``) the Gauss-Newton Hessian
    blocks ``J^T K J`` (``hessian="geometric"``: and the geometric stiffness blocks, :func:`_geometric`, the
    elements' frames held at their current hinge coordinates; ``hessian="none"``: gradient only).
    ``base``: an evaluation without derivatives of these same poses, state and multipliers (an accepted
    line-search trial): its element terms are reused, only the derivatives are computed (the same numbers
    as a fresh evaluation)."""
    mo = model
    hess = hessian in ("gn", "geometric")
    geo = hessian == "geometric"
    if base is not None and base.terms is not None:
        fold, other = base.terms
    else:
        el = _element_poses(mo, R, t)
        fold = _fold_terms(mo, st, el[:4], lam, rho) if mo.fold_ids.size else None
        other = _other_terms(st, el[4:]) if mo.other_ids.size else None
    if derivatives:
        fold = _fold_derivatives(mo, st, fold, lam, rho, hess, geo) if fold is not None else None
        other = _other_derivatives(st, other, hess, geo) if other is not None else None
    if fold is not None:
        q_eff, g, mu, e_h, e_o, psi = fold["q_eff"], fold["gap"], fold["mu"], fold["e_h"], fold["e_o"], fold["psi"]
    else:
        q_eff = g = mu = e_h = e_o = psi = np.zeros(0)
    en_o = other["energy"] if other is not None else np.zeros(0)
    energy = float(e_h.sum() + e_o.sum() + en_o.sum())
    out = Evaluation(energy + float(psi.sum()), energy, float(e_h.sum()), float(e_o.sum()), en_o, q_eff, g, mu)
    loads = [np.zeros(1)]
    if fold is not None:
        loads += [np.abs(st.k_hinge * (q_eff - st.q_nat)), mu, np.abs(fold["kf"] * fold["e"]).ravel()]
    if other is not None:
        loads.append(np.abs(st.k_other * other["e"]).ravel())
    out.load_scale = float(max(x.max(initial=0.0) for x in loads))
    kmax = max(float(st.k_fold.max(initial=0.0)), float(st.k_other.max(initial=0.0)))
    out.roundoff = 1e-14 * kmax * max(1.0, float(np.abs(t).max(initial=0.0)))
    if not derivatives:
        out.terms = (fold, other)
        return out
    parts = [x for x in (fold, other) if x is not None]
    out.grad_blocks = np.concatenate([x["grad"] for x in parts]) if parts else np.zeros((0, 12))
    out.dq_blocks = fold["dq"] if fold is not None else np.zeros((0, 12))
    if hess:
        out.hess_blocks = np.concatenate([x["hess"] for x in parts]) if parts else np.zeros((0, 12, 12))
    if geo:
        out.geo_blocks = np.concatenate([x["geo"] for x in parts]) if parts else np.zeros((0, 12, 12))
    return out


def _element_poses(mo: MechanicsModel, R: np.ndarray, t: np.ndarray) -> list[np.ndarray]:
    """The poses of each element's two bodies: fold (Ra, ta, Rb, tb), then the other elements'."""
    return [R[mo.ia_f], t[mo.ia_f], R[mo.ib_f], t[mo.ib_f], R[mo.ia_o], t[mo.ia_o], R[mo.ib_o], t[mo.ib_o]]


def _fold_terms(mo: MechanicsModel, st: ElementState, el, lam, rho) -> dict[str, Any]:
    """Energies and gap of the fold elements, from the poses ``el`` = (Ra, ta, Rb, tb) of their bodies
    (with what :func:`_fold_derivatives` needs for the gradient and Hessian blocks)."""
    Ra, ta, Rb, tb = el
    Fa = Ra @ mo.Aa_f[:, :3, :3]
    Fb = Rb @ mo.Ab_f[:, :3, :3]
    rel = rotvec(np.swapaxes(Fa, 1, 2) @ Fb)
    Sx = mo.hinge_rx
    q = -np.einsum("mj,mj->m", Sx[:, 1, :], rel)

    Ca, Cb, twists = mo.fold_frames.at(q)
    e, parts_f = _strain(Ra, ta, Rb, tb, Ca, Cb)
    q_eff = q - e[:, 1]
    kf = st.k_fold.copy()
    kf[:, 1] = 0.0
    g = mo.q_stop - q_eff
    mu = np.maximum(0.0, lam - rho * g)
    out = {"q_eff": q_eff, "gap": g, "mu": mu, "e": e, "kf": kf, "e_h": 0.5 * st.k_hinge * (q_eff - st.q_nat) ** 2,
           "e_o": 0.5 * np.einsum("mi,mi->m", kf, e * e), "psi": (mu**2 - lam**2) / (2 * rho),
           "_x": (Fb, rel, Sx, q, twists, parts_f)}
    return out


def _fold_derivatives(mo: MechanicsModel, st: ElementState, terms: dict[str, Any], lam, rho,
                      hessian: bool = True, geometric: bool = False) -> dict[str, Any]:
    """The fold ``terms`` of :func:`_fold_terms` with their gradient and Gauss-Newton Hessian blocks (and
    the geometric stiffness of their loads, the element frames held at the current hinge coordinate)."""
    Fb, rel, Sx, q, twists, parts_f = terms["_x"]
    e, kf, g, mu, q_eff = terms["e"], terms["kf"], terms["gap"], terms["mu"], terms["q_eff"]
    out = dict(terms)
    jri = jr_inv(parts_f[5])
    Jf = _jacobian(parts_f, jri)
    de_dq = _strain_rate(parts_f, e, twists, jri)  # (nf, 6)
    # d q* / d x: q* = -(Rx(psi) log(Fa^T Fb))_y, d log = Jr^-1 Fb^T (w_b - w_a)
    row = -np.einsum("mj,mjk->mk", Sx[:, 1, :], jr_inv(rel) @ np.swapaxes(Fb, 1, 2))
    a_q = np.zeros((len(q), 12))
    a_q[:, 3:6] = -row
    a_q[:, 9:12] = row
    Jt = Jf + de_dq[:, :, None] * a_q[:, None, :]
    m_h = st.k_hinge * (q_eff - st.q_nat) + mu  # d Phi / d q_eff
    grad_e = kf * e
    grad_e[:, 1] = -m_h
    out["grad"] = np.einsum("mij,mi->mj", Jt, grad_e) + m_h[:, None] * a_q
    a_eff = a_q - Jt[:, 1, :]  # d q_eff / d x
    out["dq"] = a_eff
    if hessian:
        active = (lam - rho * g) >= 0
        kh = st.k_hinge + np.where(active, rho, 0.0)
        out["hess"] = ((np.swapaxes(Jt, 1, 2) * kf[:, None, :]) @ Jt
                       + kh[:, None, None] * a_eff[:, :, None] * a_eff[:, None, :])
    if geometric:
        out["geo"] = _geometric(parts_f, grad_e, jri)
    return out


def _other_terms(st: ElementState, el) -> dict[str, Any]:
    """Energies of the stretch and rigid elements, from the poses ``el`` = (Ra, ta, Rb, tb) of their
    bodies (with what :func:`_other_derivatives` needs)."""
    eo, parts_o = _strain(*el, st.Ca, st.Cb)
    return {"e": eo, "energy": 0.5 * np.einsum("mi,mi->m", st.k_other, eo * eo), "_x": parts_o}


def _other_derivatives(st: ElementState, terms: dict[str, Any], hessian: bool = True,
                       geometric: bool = False) -> dict[str, Any]:
    """The stretch and rigid ``terms`` of :func:`_other_terms` with their gradient and Hessian blocks (and
    their loads' geometric stiffness)."""
    out = dict(terms)
    eo = out["e"]
    jri = jr_inv(out["_x"][5])
    Jo = _jacobian(out["_x"], jri)
    load = st.k_other * eo
    out["grad"] = np.einsum("mij,mi->mj", Jo, load)
    if hessian:
        out["hess"] = (np.swapaxes(Jo, 1, 2) * st.k_other[:, None, :]) @ Jo
    if geometric:
        out["geo"] = _geometric(out["_x"], load, jri)
    return out


class _Pattern:
    """The scatter of a model's element blocks into its free columns (root removed): the free coordinates,
    the Hessian's compressed-column pattern, the sparse sum that scatters the blocks into it and the
    triangle the factorization reads.  It depends only on the element connectivity, the root and the
    factorization backend (read only: shared by assemblers of models with the same connectivity, see
    :func:`shared_patterns`)."""

    def __init__(self, n: int, root: int, ia: np.ndarray, ib: np.ndarray, backend: str):
        n6 = 6 * n
        free = np.ones(n6, bool)
        free[6 * root: 6 * root + 6] = False
        self.fi = np.flatnonzero(free)
        fmap = np.full(n6, -1, np.int64)
        fmap[self.fi] = np.arange(len(self.fi))
        cols = np.concatenate([fmap[6 * ia[:, None] + np.arange(6)], fmap[6 * ib[:, None] + np.arange(6)]], 1)
        self.nf = nf = len(self.fi)
        self.cols = cols
        self.gcols = cols.ravel()
        self.gkeep = self.gcols >= 0
        # the stored entries of the flattened 12x12 blocks (root coordinates dropped), keyed column-major:
        # their sorted unique keys are the compressed-column order itself, the inverse each one's slot.
        # Built with few full-size temporaries: 30x30 build grid (4,962 elements), peak +93 -> +44 MiB, held 28 -> 16
        keep = (cols[:, :, None] >= 0) & (cols[:, None, :] >= 0)
        src = np.flatnonzero(keep)  # flattened block entries that are stored, increasing
        del keep
        e, k = np.divmod(src, 144)
        key = cols[e, k % 12] * nf  # the entry's column (its block column) ...
        key += cols[e, k // 12]  # ... and row
        del e, k
        uniq, rows = np.unique(key, return_inverse=True)
        del key
        col, row = np.divmod(uniq, nf)
        del uniq
        self.nnz = len(row)
        self.indices = row.astype(np.int32)
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(col, minlength=nf))]).astype(np.int32)
        self.diag_pos = np.flatnonzero(row == col)
        # the scatter as one sparse sum: row r of ``scatter`` adds the block entries that land on the r-th
        # stored entry, in the order of the flattened blocks (the same additions as a bincount, so the
        # same numbers; ~2.5x faster at 40x40)
        order = np.argsort(rows, kind="stable")
        ptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=self.nnz))])
        del rows
        idx = src[order]
        del order, src
        itype = np.int32 if 144 * len(cols) < 2**31 else np.int64
        self.scatter = sp.csr_matrix((np.ones(len(idx)), idx.astype(itype), ptr.astype(itype)),
                                     shape=(self.nnz, 144 * len(cols)))
        self.scatter.has_sorted_indices = True
        del idx, ptr
        if len(self.diag_pos) != nf:
            raise ValueError("mechanics model has a free coordinate on no element")
        # the triangle (with the diagonal) the factorization reads: the upper one in compressed columns for
        # QDLDL; for PARDISO the lower one in compressed columns, which is the upper one in compressed rows
        self.backend = backend
        self.tri = np.flatnonzero(row >= col if backend == "pardiso" else row <= col)
        self.tri_indices = self.indices[self.tri]
        self.tri_indptr = np.concatenate([[0], np.cumsum(np.bincount(col[self.tri], minlength=nf))]).astype(np.int32)
        for a in (self.fi, self.cols, self.gkeep, self.indices, self.indptr, self.diag_pos, self.tri,
                  self.tri_indices, self.tri_indptr, self.scatter.data, self.scatter.indices, self.scatter.indptr):
            a.flags.writeable = False  # shared: nothing may change it


#: per thread, the patterns by connectivity while a :func:`shared_patterns` block runs (``patterns``
#: unset or None: no sharing)
_SHARED = threading.local()


@contextlib.contextmanager
def shared_patterns() -> Iterator[None]:
    """Within the block, assemblers of models with the same element connectivity share one
    :class:`_Pattern` (the correction solves dozens of layouts that differ only in element parameters:
    at 30x30 a pattern costs 0.15-0.25 s, 16 MiB to hold and 44 MiB to build).  One pattern is kept at a
    time, for this thread only, and dropped when the block ends; nested blocks share the outer one's."""
    if getattr(_SHARED, "patterns", None) is not None:
        yield
        return
    _SHARED.patterns = {}
    try:
        yield
    finally:
        _SHARED.patterns = None


def _pattern(model: MechanicsModel, backend: str) -> _Pattern:
    """``model``'s pattern for ``backend``: the shared one of its connectivity inside
    :func:`shared_patterns`, else a new one."""
    ia = np.concatenate([model.ia_f, model.ia_o])
    ib = np.concatenate([model.ib_f, model.ib_o])
    shared = getattr(_SHARED, "patterns", None)
    if shared is None:
        return _Pattern(model.n, model.root, ia, ib, backend)
    key = (int(model.n), int(model.root), backend, ia.astype(np.int64).tobytes(), ib.astype(np.int64).tobytes())
    pat = shared.get(key)
    if pat is None:
        shared.clear()  # one at a time: an enabled fold changes the connectivity, and the old one goes
        pat = shared[key] = _Pattern(model.n, model.root, ia, ib, backend)
    return pat


class _Assembler:
    """A model's gradient and Hessian assembly (its :class:`_Pattern`, shared where possible) and its own
    factorization state (``ldl``: the symbolic analysis kept between factorizations; never shared)."""

    def __init__(self, model: MechanicsModel):
        pat = _pattern(model, factorization_backend())
        self.pattern = pat
        self.fi, self.nf, self.cols, self.gcols, self.gkeep = pat.fi, pat.nf, pat.cols, pat.gcols, pat.gkeep
        self.nnz, self.indices, self.indptr, self.diag_pos = pat.nnz, pat.indices, pat.indptr, pat.diag_pos
        self.scatter, self.backend = pat.scatter, pat.backend
        self.tri, self.tri_indices, self.tri_indptr = pat.tri, pat.tri_indices, pat.tri_indptr
        self.nfold = len(model.ia_f)
        self.ldl: Any = None  # the QDLDL or PARDISO solver (symbolic analysis kept between factorizations)
        anchors = [A[:, :3, 3] for A in (model.Aa_f, model.Ab_f, model.Aa_o, model.Ab_o) if len(A)]
        self.lever = float(np.linalg.norm(np.concatenate(anchors), axis=1).max()) if anchors else 0.0

    def gradient(self, blocks: np.ndarray) -> np.ndarray:
        return np.bincount(self.gcols[self.gkeep], weights=blocks.ravel()[self.gkeep], minlength=self.nf)

    def hessian(self, blocks: np.ndarray) -> sp.csc_matrix:
        data = self.scatter @ np.ascontiguousarray(blocks).ravel()
        H = sp.csc_matrix((data, self.indices, self.indptr), shape=(self.nf, self.nf))
        H.has_sorted_indices = True
        return H


@dataclass
class SolveResult:
    converged: bool
    iterations: int
    outer: int
    gradient_max: float
    penetration_max: float  # rad
    complementarity_max: float  # N mm rad
    seconds: float
    phi_history: list[list[float]] = field(default_factory=list)  # merit at every accepted step, per inner solve
    secant_steps: int = 0  # steps whose direction the secant pairs corrected
    factorizations: int = 0  # Hessian factorizations (fewer than iterations when one serves several)
    criterion: str = "gradient"  # what ended the last inner solve: "gradient" or "step" (``tol_step``)
    step_mm: float = math.inf  # the last accepted step's largest body-point displacement (mm; inf: not measured)

    def to_dict(self) -> dict[str, Any]:
        return {"converged": bool(self.converged), "iterations": int(self.iterations), "outer": int(self.outer),
                "criterion": self.criterion,
                "step_mm": float(self.step_mm) if math.isfinite(self.step_mm) else None,
                "gradient_max": float(self.gradient_max), "penetration_max_deg": math.degrees(self.penetration_max),
                "complementarity_max": float(self.complementarity_max), "seconds": float(self.seconds),
                "secant_steps": int(self.secant_steps), "factorizations": int(self.factorizations)}


def _tolerance(ev: Evaluation, tol_grad: float, tol_rel: float) -> float:
    return max(tol_grad, tol_rel * ev.load_scale, ev.roundoff)


#: how many times the gradient tolerance a stop's penalty force may carry before its gap counts as resolved
CONTACT_RESOLUTION = 2.0


def _contact_tolerance(ev: Evaluation, tol_grad: float, tol_rel: float, tol_contact: float,
                       rho: np.ndarray) -> np.ndarray:
    """Per stop, the penetration (rad) the outer loop accepts: ``tol_contact``, but no finer than the inner
    solve resolves.  Through the penalty a gap ``g_k`` adds ``rho_k g_k`` to the gradient, so an inner
    solve converged to the gradient tolerance ``tol_g`` leaves gaps of order ``tol_g / rho_k``: below
    :data:`CONTACT_RESOLUTION` times that the outer loop only shifted multipliers by amounts the inner
    solve did not see.  Measured on the last state of the 20x20 simulation benchmark: penetrations
    hovered at 1.5-6e-10 rad against 1e-10 for 27 multiplier updates (33 iterations); now 3 (18), the
    poses within 8.5e-5 mm, inside the 1.4e-4 mm by which two activation paths (25 and 9 frames) differ."""
    return np.maximum(tol_contact, CONTACT_RESOLUTION * _tolerance(ev, tol_grad, tol_rel) / np.maximum(rho, 1e-300))


def _displacement(asm: "_Assembler", model: MechanicsModel, s: np.ndarray) -> float:
    """Largest displacement (mm) of a body's attachment points under the step ``s`` (free coordinates):
    ``|dt| + lever |dw|`` per body, ``lever`` the longest anchor offset from a body origin (mm)."""
    d = _per_body(s, asm.fi, model.n)
    return float((np.linalg.norm(d[:, :3], axis=1) + asm.lever * np.linalg.norm(d[:, 3:], axis=1)).max(initial=0.0))


def _step_small(d: float, d_prev: float | None, tol_step: float) -> bool:
    """The remaining displacement predicted after a full step of size ``d`` (mm), the previous full
    step ``d_prev``, is within ``tol_step``: the step itself and, at the linear rate ``r = d / d_prev``
    the two steps show, the sum of the steps still to come ``d r / (1 - r)``."""
    if d_prev is None or d > tol_step or d_prev <= 0.0:
        return False
    r = d / d_prev
    return r < 1.0 and d * r / (1.0 - r) <= tol_step


def _per_body(s: np.ndarray, fi: np.ndarray, n: int) -> np.ndarray:
    """The free coordinates ``s`` (indices ``fi`` of the 6n) as (n, 6) per body: translation, rotation."""
    d = np.zeros(6 * n)
    d[fi] = s
    return d.reshape(n, 6)


def _apply(R, t, dx_free, fi, n, scale):
    d = _per_body(dx_free * scale, fi, n)
    return expmap(d[:, 3:]) @ R, t + d[:, :3]


class _Factorization:
    """``A^-1`` of one damped Hessian (the assembler's ``backend``): PARDISO's supernodal Cholesky
    (:mod:`.pardiso`) or QDLDL's sparse LDL^T, both with the symbolic analysis done once per assembler and
    one step of iterative refinement for a vector (these systems are ill-conditioned); or SuperLU with a
    symmetric ordering.  ``solve`` takes (n,) or (n, k)."""

    def __init__(self, ldl: Any = None, A: sp.csc_matrix | None = None, lu: Any = None):
        self.ldl, self.A, self.lu = ldl, A, lu

    def _ldl_solve(self, b: np.ndarray) -> np.ndarray:
        if b.ndim == 1 or isinstance(self.ldl, _pardiso.Cholesky):
            return self.ldl.solve(b)
        return np.stack([self.ldl.solve(np.ascontiguousarray(c)) for c in b.T], 1) if b.shape[1] else b.copy()

    def solve(self, b: np.ndarray, refine: bool | None = None) -> np.ndarray:
        """``A^-1 b``; by default a vector gets the refinement step and the columns of a block do not
        (``refine`` False: neither; the contact model's low-rank update only shapes the step)."""
        if self.lu is not None:
            return self.lu.solve(b)
        x = self._ldl_solve(b)
        return x + self._ldl_solve(b - self.A @ x) if (b.ndim == 1 if refine is None else refine) else x


def _factorize(asm: "_Assembler", A: sp.csc_matrix) -> _Factorization:
    """Factorize ``A`` (SPD, ``asm``'s pattern); raises RuntimeError when it is singular."""
    if asm.backend == "pardiso":
        if asm.ldl is None:
            asm.ldl = _pardiso.Cholesky(asm.nf, asm.tri_indptr, asm.tri_indices)
        try:
            asm.ldl.factor(A.data[asm.tri])
        except _pardiso.NotPositiveDefinite as exc:
            raise RuntimeError(str(exc)) from None
        return _Factorization(ldl=asm.ldl, A=A)
    if asm.backend == "superlu":
        return _Factorization(lu=splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                      options=dict(SymmetricMode=True)))
    U = sp.csc_matrix((A.data[asm.tri], asm.tri_indices, asm.tri_indptr), shape=A.shape)
    if asm.ldl is None:
        asm.ldl = _qdldl.Solver(U, upper=True)
    else:
        asm.ldl.update(U, upper=True)
    return _Factorization(ldl=asm.ldl, A=A)


def _factorize_definite(asm: "_Assembler", A: sp.csc_matrix) -> _Factorization | None:
    """The factorization of ``A`` when it is positive definite, else None (also None where the backend
    cannot tell: SuperLU).  PARDISO's Cholesky stops at a non-positive pivot; QDLDL's ``D`` is read."""
    if asm.backend == "superlu":
        return None
    try:
        lu = _factorize(asm, A)
    except (RuntimeError, ValueError):
        return None
    if asm.backend == "qdldl" and not np.all(asm.ldl.factors()[1] > 0):
        return None
    return lu


def _damped(asm: "_Assembler", H: sp.csc_matrix, mu: float) -> sp.csc_matrix:
    """``H + mu diag(H)`` (a copy, ``asm``'s pattern; diagonal entries below 1e-12 damped as 1e-12)."""
    A = H.copy()
    diag = H.data[asm.diag_pos]
    A.data[asm.diag_pos] = diag + mu * np.maximum(diag, 1e-12)
    return A


def _direction(asm: "_Assembler", H: sp.csc_matrix, g: np.ndarray, mu_damp: float):
    """Levenberg-Marquardt direction ``-(H + mu diag(H))^-1 g`` and the factorization (None if singular)."""
    try:
        lu = _factorize(asm, _damped(asm, H, mu_damp))
        return -lu.solve(g), lu
    except (RuntimeError, ValueError):
        return np.full_like(g, np.nan), None


def _contact_direction(asm: _Assembler, ev: Evaluation, lam, rho, g, dx, lu, rounds: int = 4,
                       max_rank: int = 64):
    """The quadratic model with the stops' active set predicted along the step (primal-dual active set): a
    stop whose linearised gap ``g - dq.dx`` would close (``lam - rho g_lin >= 0``) gets its penalty term in
    the model, one predicted to open loses it; the changed terms are a low-rank update of the factorized
    Hessian (Woodbury: one triangular solve per changed stop, no refactorization).  Returns the model's
    gradient, its inverse Hessian as a function and the model's step ``(g_model, solve, -solve(g_model))``,
    or None when the prediction keeps the current active set or changes more than ``max_rank`` stops.
    Each changed stop costs one solve with the factorization (2.3 ms at 40x40, about 1/20 of refactorizing):
    the solver's ``contact_rank`` sets ``max_rank``."""
    nf = asm.nfold
    if nf == 0:
        return None
    cols = asm.cols[:nf]
    keep = cols >= 0
    idx = np.where(keep, cols, 0)
    a0 = (lam - rho * ev.gap) >= 0
    cur, out = a0, None
    solved: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for _ in range(rounds):
        g_lin = ev.gap - np.einsum("mj,mj->m", ev.dq_blocks, np.where(keep, dx[idx], 0.0))
        new = (lam - rho * g_lin) >= 0
        if np.array_equal(new, cur):
            break
        cur = new
        ch = np.flatnonzero(cur != a0)
        if len(ch) == 0:
            return None
        if len(ch) > max_rank:
            return out
        sign = np.where(cur[ch], 1.0, -1.0)
        new_k = [int(k) for k in ch if k not in solved]  # each stop's column and its solve, once per call
        if new_k:  # (the rounds share them; one block solve: PARDISO solves many right-hand sides at once)
            Unew = np.zeros((len(g), len(new_k)))
            for c, k in enumerate(new_k):
                np.add.at(Unew[:, c], cols[k][keep[k]], ev.dq_blocks[k][keep[k]])
            Xnew = lu.solve(Unew, refine=False)
            for c, k in enumerate(new_k):
                solved[k] = (Unew[:, c], Xnew[:, c])
        U = np.stack([solved[k][0] for k in ch], 1)
        HU = np.stack([solved[k][1] for k in ch], 1)
        S = np.diag(1.0 / (sign * rho[ch])) + U.T @ HU
        try:
            S_lu = scipy.linalg.lu_factor(S, check_finite=True)
        except (np.linalg.LinAlgError, ValueError):
            return out
        if not np.all(np.isfinite(S_lu[0])) or np.any(np.diag(S_lu[0]) == 0):
            return out

        def model_solve(r, HU=HU, U=U, S_lu=S_lu):
            Hr = lu.solve(r)
            return Hr - HU @ scipy.linalg.lu_solve(S_lu, U.T @ Hr)

        g_model = g + U @ (sign * (lam - rho * ev.gap)[ch])
        dx = -model_solve(g_model)
        out = (g_model, model_solve, dx)
    return out


def _slope(d: np.ndarray | None, g: np.ndarray) -> float | None:
    """``d . g`` when ``d`` is a finite descent direction for the gradient ``g``, else None."""
    if d is None or not np.all(np.isfinite(d)):
        return None
    s = float(d @ g)
    return s if s < 0 else None


MERIT_NOISE = 1e-12  # relative round-off of the merit (observed ~2e-14 x its terms at 40x40; a 50x margin)


def _merit_noise(ev: Evaluation) -> float:
    """Round-off level of the merit ``Phi`` (N mm): :data:`MERIT_NOISE` times the size of its terms (the
    elastic energy and the contact terms).  Below it the Armijo test is decided by round-off: measured on
    the 40x40 benchmark grid's last state, trial merits came out 1e-12 N mm *above* the current one (of
    57.5) at every step length from 1 down to 1e-10, so a line search on ``Phi`` alone crept at tiny
    accepted steps to the iteration cap."""
    return MERIT_NOISE * max(abs(ev.energy) + abs(ev.phi - ev.energy), 1e-300)


def _full_step(model, st, R, t, lam, rho, ev, asm, d: np.ndarray, slope: float):
    """``(R, t, trial)`` after the step ``d`` at full length when it passes the Armijo test on the merit
    (``slope = d . g``), else None."""
    Rn, tn = _apply(R, t, d, asm.fi, model.n, 1.0)
    trial = evaluate(model, st, Rn, tn, lam, rho)
    if np.isfinite(trial.phi) and trial.phi <= ev.phi + 1e-4 * slope:
        return Rn, tn, trial
    return None


def _newton_step(model, st, R, t, lam, rho, ev, g, asm, mu_damp: float, contacts: bool, contact_rank: int):
    """The full Newton step: Gauss-Newton plus the geometric stiffness (``ev.geo_blocks``), taken at full
    length when that Hessian is positive definite (its factorization says so), the step a descent
    direction (on the contact-predicted model when the prediction changes the stops' active set) and
    the Armijo test passes.  Returns :func:`_step`'s tuple, or None (one factorization spent; the caller
    takes the Gauss-Newton step)."""
    H = asm.hessian(ev.hess_blocks + ev.geo_blocks)
    lu = _factorize_definite(asm, _damped(asm, H, mu_damp))
    if lu is None:
        return None
    dx = -lu.solve(g)
    slope = _slope(dx, g)
    if slope is None:
        return None
    if contacts:
        model_ = _contact_direction(asm, ev, lam, rho, g, dx, lu, max_rank=contact_rank)
        sm = _slope(model_[2], g) if model_ is not None else None
        if sm is not None:
            dx, slope = model_[2], sm
    full = _full_step(model, st, R, t, lam, rho, ev, asm, dx, slope)
    return None if full is None else (True, full[0], full[1], 1.0, mu_damp, dx, lu, 1, full[2])


def _step(model, st, R, t, lam, rho, ev, g, asm, mu_damp: float, pairs: list, contacts: bool, reuse=None,
          contact_rank: int = 64):
    """One damped (Gauss-)Newton step with Armijo backtracking on the merit.  Returns
    ``(accepted, R, t, step, mu_damp, dx, lu, fresh, trial)`` (``trial``: the accepted point's evaluation);
    with secant ``pairs`` the Gauss-Newton direction (on the contact-predicted model, when the prediction
    changes the stops' active set) is corrected by them
    (:func:`~evocad.simulation.mechanics.newton.secant_direction`); the corrected direction is tried at
    full length only, and when that fails the Armijo test the step is the one taken without pairs (a
    backtrack along a failed secant direction accepted 1e-3..1e-5 of it).  Measured on the simulation
    benchmark's layouts, 25 frames: 40x40 414 -> 375 iterations, 10x10 529 -> 458 and 20x20 1163 ->
    1104 summed over four bump heights; the final states within 8.2e-6 mm.  ``reuse``: a factorization of an
    earlier iterate's damped Hessian to try first (the secant pairs then also carry the Hessian's change
    since); a full step must pass with it, else the current Hessian is factorized (``fresh``: how many
    factorizations the step made)."""
    H = None
    made = 0
    for _ in range(12):
        fresh = reuse is None
        if fresh:
            H = asm.hessian(ev.hess_blocks) if H is None else H
            dx, lu = _direction(asm, H, g, mu_damp)
            made += 1
        else:
            lu, reuse = reuse, None
            dx = -lu.solve(g)
        slope = float(dx @ g)
        if not np.all(np.isfinite(dx)) or slope >= 0:
            mu_damp = max(mu_damp * 100, 1e-8) if fresh else mu_damp
            continue
        model_ = _contact_direction(asm, ev, lam, rho, g, dx, lu, max_rank=contact_rank) if contacts else None
        g_model, solve_, dx_model = model_ if model_ is not None else (g, lu.solve, None)
        noise = _merit_noise(ev)
        ds = secant_direction(g_model, solve_, pairs) if pairs else None  # two solves with the factorization
        ss = _slope(ds, g)
        full = _full_step(model, st, R, t, lam, rho, ev, asm, ds, ss) if ss is not None else None
        if full is not None:  # the secant direction: at full length only
            return True, full[0], full[1], 1.0, mu_damp, ds, lu, made, full[2]
        sm = _slope(dx_model, g)
        if sm is not None:  # the contact model's step, else the plain one, with backtracking
            dx, slope = dx_model, sm
        step = 1.0
        for _ls in range(40 if fresh else 1):
            Rn, tn = _apply(R, t, dx, asm.fi, model.n, step)
            trial = evaluate(model, st, Rn, tn, lam, rho)
            if np.isfinite(trial.phi) and trial.phi <= ev.phi + 1e-4 * step * slope:
                return True, Rn, tn, step, mu_damp, step * dx, lu, made, trial
            if step == 1.0 and fresh and trial.phi <= ev.phi + noise:
                # the merit cannot show the decrease (round-off): take the full step if it lowers the gradient
                full = evaluate(model, st, Rn, tn, lam, rho, derivatives=True, base=trial,
                                hessian="gn" if ev.geo_blocks is None else "geometric")
                if np.linalg.norm(asm.gradient(full.grad_blocks)) < np.linalg.norm(g):
                    return True, Rn, tn, step, mu_damp, step * dx, lu, made, full
            step *= 0.5
            if step * -slope < 0.1 * noise:  # no decrease left that the merit could resolve: a stall
                return False, R, t, 0.0, mu_damp, None, None, made, None
        mu_damp = max(mu_damp * 100, 1e-8) if fresh else mu_damp
    return False, R, t, 0.0, mu_damp, None, None, made, None


def solve(model: MechanicsModel, st: ElementState, R: np.ndarray, t: np.ndarray, lam: np.ndarray, *,
          tol_grad: float = 1e-12, tol_rel: float = 1e-6, tol_contact: float = 1e-10, rho_factor: float = 1e4, max_iter: int = 500,
          assembler: _Assembler | None = None, newton: bool = True, memory: int = 8,
          secant_keep: int = 2, refactor_every: int = 1, tol_step: float = 0.0,
          contact_rank: int = 64, geometric: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray, SolveResult]:
    """Minimise from the poses ``R``, ``t`` (warm start) with multipliers ``lam``; returns the new poses,
    multipliers and a :class:`SolveResult`.  The gradient (N, N mm) is converged at ``tol_grad`` or at
    ``tol_rel`` times the largest element force or moment (the internal load scale); ``tol_contact``: rad
    (penetration and multiplier change; per stop no finer than the gradient tolerance resolves, see
    :func:`_contact_tolerance`).
    ``newton``: once full Gauss-Newton steps are accepted, refine them toward full-Hessian Newton steps
    (False: Gauss-Newton only, the previous algorithm).  ``secant_keep``: the secant pairs survive a step
    that changes the active set of at most this many stops (0: any change restarts them).
    ``refactor_every``: while full steps pass and the active set holds, one Hessian factorization serves
    up to this many iterations (the secant pairs carry the change; 1, the default: factorize every
    iteration).  Measured: reuse (3) saved ~30 % of the factorizations on the simulation benchmarks but
    stalled the 30x30 build grid of benchmarks/bench_layout.py at the 500-iteration cap (its fallback path
    then cost 225 s CPU, and it ended in another state), where one factorization per iteration converges
    in 108 iterations, 12.3 s.
    ``contact_rank``: the most stop changes a step's contact prediction takes as a low-rank update of
    the factorization (one solve each; more: the plain direction); the previews of the activation path
    use 16 (40x40 benchmark grid, 25 frames: 64 -> 16 took 438 -> 414 iterations, 71.8 -> 63.4 s CPU, the
    same final state to 7e-6 mm), full solves keep 64 (16 there changed which moves the correction of the
    10x10 benchmark grid accepted, and made it five times slower).
    ``tol_step`` (mm, 0: off): an inner solve also ends when the displacement still to come, predicted
    from the last two full steps (:func:`_step_small`), is within it (a preview's accuracy: a fraction of
    the printer's voxel); ``SolveResult.criterion`` says which rule ended the last inner solve.
    ``geometric``: each iteration first tries the full Newton step, the Gauss-Newton Hessian plus the
    loads' geometric stiffness (:func:`_geometric`), where that Hessian is positive definite (PARDISO or
    QDLDL tell; not with SuperLU), and takes the Gauss-Newton step where it is not or the step fails the
    Armijo test (False, or ``newton=False``: Gauss-Newton only).  ``SolveResult.factorizations`` counts
    both kinds."""
    t0 = time.perf_counter()
    asm = assembler or _Assembler(model)
    mode = "geometric" if geometric and newton and asm.backend != "superlu" else "gn"
    rho = rho_factor * st.k_hinge
    lam = lam.copy()
    it = outer = products = factorizations = 0
    history: list[list[float]] = []
    gmax = math.inf
    converged = False
    criterion, d_last = "gradient", math.inf
    while it < max_iter:
        outer += 1
        small, d_prev = False, None
        ev = evaluate(model, st, R, t, lam, rho, derivatives=True, hessian=mode)
        history.append([ev.phi])
        mu_damp = 1e-10
        pairs: list[tuple[np.ndarray, np.ndarray]] = []
        active = keep = None
        age = 0
        misses = wait = 0  # full Newton steps failed in a row; Gauss-Newton steps still to take before the next try
        while it < max_iter:
            g = asm.gradient(ev.grad_blocks)
            gmax = float(np.abs(g).max()) if g.size else 0.0
            if gmax <= _tolerance(ev, tol_grad, tol_rel):
                break
            if small:
                break
            reuse = keep if keep is not None and age < refactor_every else None
            out = None
            if reuse is None and ev.geo_blocks is not None and wait == 0:
                out = _newton_step(model, st, R, t, lam, rho, ev, g, asm, mu_damp, newton, contact_rank)
                factorizations += out is None  # (a passing step counts its factorization below)
                misses = 0 if out is not None else misses + 1
                wait = 2 ** misses - 1 if misses > 1 else 0  # back off after failures: 0, 1, 3, 7 steps
            else:
                wait = max(wait - 1, 0)
            if out is None:
                out = _step(model, st, R, t, lam, rho, ev, g, asm, mu_damp, pairs, newton, reuse, contact_rank)
                products += bool(pairs)
            accepted, R, t, step, mu_damp, s_k, lu, fresh, trial = out
            factorizations += fresh
            it += 1
            if not accepted:
                break
            if tol_step > 0.0:
                d_last = _displacement(asm, model, s_k)
                small = step == 1.0 and _step_small(d_last, d_prev, tol_step)
                d_prev = d_last if step == 1.0 else None
            ev = trial if trial.grad_blocks is not None else evaluate(model, st, R, t, lam, rho, derivatives=True,
                                                                          base=trial, hessian=mode)
            act = (lam - rho * ev.gap) >= 0
            if newton and step == 1.0 and active is not None and int((act != active).sum()) <= secant_keep:
                pairs = (pairs + [(s_k, asm.gradient(ev.grad_blocks) - g)])[-memory:]
                keep, age = lu, (1 if fresh else age + 1)
            else:
                pairs = []
                keep = None
            active = act
            history[-1].append(ev.phi)
            mu_damp = max(mu_damp / 10, 1e-12) if step == 1.0 else mu_damp
        g = asm.gradient(ev.grad_blocks)
        gmax = float(np.abs(g).max()) if g.size else 0.0
        criterion = "step" if small and gmax > _tolerance(ev, tol_grad, tol_rel) else "gradient"
        if gmax > _tolerance(ev, tol_grad, tol_rel) and not small:
            # no descent direction left: converged only at the round-off floor of this model's size
            if gmax > 1e-6 * max(ev.load_scale, 1e-12) * max(1.0, float(np.abs(t).max())):
                break
        new_lam = ev.mu
        tol_c = _contact_tolerance(ev, tol_grad, tol_rel, tol_contact, rho)
        done = bool(np.all(np.maximum(0.0, -ev.gap) <= tol_c) and np.all(np.abs(new_lam - lam) <= rho * tol_c))
        lam = new_lam
        if done:
            converged = True
            break
    pen = float(np.maximum(0.0, -ev.gap).max()) if ev.gap.size else 0.0
    comp = float(np.abs(lam * ev.gap).max()) if ev.gap.size else 0.0
    # keep rotations orthonormal to round-off
    u_, _, vt_ = np.linalg.svd(R)
    R = u_ @ vt_
    return R, t, lam, SolveResult(converged, it, outer, gmax, pen, comp, time.perf_counter() - t0, history, products,
                                  factorizations, criterion, d_last)
