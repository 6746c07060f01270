"""A compact quasi-static solver for systems of rigid bodies held by links.

Bodies are rigid by construction (pose = rotation + translation; six unknowns each), so a bar's sampled
points never change their distances.  The paper's springs become *constraints* solved in the least-squares
sense at every activation state:

* :class:`Links` - distances between points on two bodies, each with a rest length that moves with the
  activation (the paper's "links" whose rest lengths are updated as the simulation progresses).  Enough
  links between two bodies (the simulator uses twelve per joint) also hold the angles the paper's shear
  and twist constraints held.

:func:`solve_state` minimises ``sum(w r^2)`` over the free bodies' poses with sparse Gauss-Newton and
Levenberg-Marquardt damping, a backtracking line search and warm starts; it stops when the gradient and
the step vanish (to relative tolerances), never on an iteration count alone (a safety cap reports
non-convergence).  Units: mm.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from ..physics import rodrigues

__all__ = ["RigidSystem", "Links", "solve_state", "SolveInfo", "rodrigues"]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (n, 3) arrays (faster than np.cross for many short rows)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _orthonormalize(r: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(r)
    return u @ vt


@dataclass
class Links:
    """Distance constraints between point ``pa`` on body ``a`` and ``pb`` on body ``b`` (local mm).

    ``rest`` (n,) is set before each solve; ``weight`` (n,) scales the residual.
    """

    a: np.ndarray
    b: np.ndarray
    pa: np.ndarray
    pb: np.ndarray
    rest: np.ndarray
    weight: np.ndarray
    group: np.ndarray | None = None  # links of one group (consecutive) join the same two bodies

    @property
    def size(self) -> int:
        return len(self.a)


@dataclass
class RigidSystem:
    """Bodies (poses ``R`` (n,3,3), ``t`` (n,3)) with constraints; ``fixed`` bodies do not move."""

    R: np.ndarray
    t: np.ndarray
    links: Links
    fixed: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))

    @property
    def n(self) -> int:
        return len(self.t)

    def copy_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.R.copy(), self.t.copy()

    def set_state(self, state: tuple[np.ndarray, np.ndarray]) -> None:
        self.R, self.t = state[0].copy(), state[1].copy()

    # ---- residuals and Jacobian ----------------------------------------------------------------------

    def _link_geometry(self, R: np.ndarray, t: np.ndarray):
        """Rotated link points (qa, qb), separation d, length |d| and unit direction u of every link."""
        L = self.links
        qa = np.einsum("nij,nj->ni", R[L.a], L.pa)
        qb = np.einsum("nij,nj->ni", R[L.b], L.pb)
        d = (qa + t[L.a]) - (qb + t[L.b])
        ln = np.linalg.norm(d, axis=1)
        u = d / np.where(ln > 1e-300, ln, 1.0)[:, None]
        return qa, qb, d, ln, u

    def residual(self, R: np.ndarray | None = None, t: np.ndarray | None = None) -> np.ndarray:
        R = self.R if R is None else R
        t = self.t if t is None else t
        L = self.links
        _, _, _, ln, _ = self._link_geometry(R, t)
        return L.weight * (ln - L.rest)

    def _link_pattern(self, free_map: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """CSR structure of the link rows (12 entries each: body a's 6 columns, then body b's), with
        the fixed bodies' columns dropped; cached per free-column map."""
        key = (free_map.tobytes(), self.links.size)
        hit = getattr(self, "_pattern", None)
        if hit is not None and hit[0] == key:
            return hit[1]
        L = self.links
        ca = free_map[6 * L.a[:, None] + np.arange(6)[None, :]]
        cb = free_map[6 * L.b[:, None] + np.arange(6)[None, :]]
        cols = np.concatenate([ca, cb], axis=1)  # (m, 12)
        keep = cols >= 0
        order = np.argsort(np.where(keep, cols, np.iinfo(np.int64).max), axis=1, kind="stable")
        cols_sorted = np.take_along_axis(cols, order, axis=1)
        keep_sorted = np.take_along_axis(keep, order, axis=1)
        counts = keep_sorted.sum(axis=1)
        indptr = np.concatenate([[0], np.cumsum(counts)])
        indices = cols_sorted[keep_sorted]
        pat = (indptr, indices, order, keep_sorted)
        self._pattern = (key, pat)
        return pat

    def jacobian_free(self, free_map: np.ndarray, n_free: int) -> sp.csr_matrix:
        """Jacobian restricted to the free columns (``free_map``: full column -> free column or -1)."""
        R, t = self.R, self.t
        L = self.links
        qa, qb, d, ln, u = self._link_geometry(R, t)
        w = L.weight[:, None]
        vals = np.concatenate([u * w, _cross(qa, u) * w, -u * w, -_cross(qb, u) * w], axis=1)  # (m, 12)
        indptr, indices, order, keep = self._link_pattern(free_map)
        data = np.take_along_axis(vals, order, axis=1)[keep]
        return sp.csr_matrix((data, indices, indptr), shape=(L.size, n_free))

    def newton_system(self, free_map: np.ndarray, n_free: int, second_order: bool = True):
        """Newton normal matrix ``H = J^T J + sum r_i Hess(r_i)`` and gradient ``g = J^T r`` (free columns).

        Links only.  A link between bodies a and b moves with ``delta d = G x``, ``G = [I, -A, -I, B]``
        over (ta, wa, tb, wb) with ``A = [qa]x``, ``B = [qb]x``; its Hessian block is ``G^T M G`` with
        ``M = w^2 u u^T + w r (I - u u^T)/|d|`` plus the rotations' second-order terms.  The 3x3 products
        are summed per link group (all links of a group join the same two bodies) before the 12x12 blocks
        are formed and scattered into a fixed sparsity pattern.
        """
        R, t = self.R, self.t
        L = self.links
        m = L.size
        qa, qb, d, ln, u = self._link_geometry(R, t)
        lsafe = np.where(ln > 1e-300, ln, 1.0)
        w = L.weight
        rho = w * (ln - L.rest)
        uu = u[:, :, None] * u[:, None, :]
        M = (w * w)[:, None, None] * uu
        if second_order:
            M = M + (w * rho / lsafe)[:, None, None] * (np.eye(3)[None] - uu)

        def skew(q: np.ndarray) -> np.ndarray:
            k = np.zeros((len(q), 3, 3))
            k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -q[:, 2], q[:, 1], -q[:, 0]
            k[:, 1, 0], k[:, 2, 0], k[:, 2, 1] = q[:, 2], -q[:, 1], q[:, 0]
            return k

        A, B = skew(qa), skew(qb)
        MA, MB = M @ A, M @ B
        parts = [M, MA, MB, A @ M, A @ MA, A @ MB, B @ M, B @ MA, B @ MB]
        if second_order:
            rot_a = np.zeros((m, 3, 3))
            rot_b = np.zeros((m, 3, 3))
            for q, out, sgn in ((qa, rot_a, 1.0), (qb, rot_b, -1.0)):
                uq = np.einsum("mi,mi->m", u, q)
                out += sgn * (0.5 * (q[:, :, None] * u[:, None, :] + u[:, :, None] * q[:, None, :])
                              - uq[:, None, None] * np.eye(3)[None]) * (rho * w)[:, None, None]
            parts += [rot_a, rot_b]
        gvec = np.concatenate([u, _cross(qa, u), -u, -_cross(qb, u)], axis=1) * (w * rho)[:, None]  # (m, 12)
        grp = L.group if L.group is not None else np.arange(m)
        starts = np.flatnonzero(np.r_[True, grp[1:] != grp[:-1]])
        ga, gb = L.a[starts], L.b[starts]
        S = [np.add.reduceat(x, starts, axis=0) for x in parts]
        g_grp = np.add.reduceat(gvec, starts, axis=0)
        sM, sMA, sMB, sAM, sAMA, sAMB, sBM, sBMA, sBMB = S[:9]
        ng = len(starts)
        blk = np.zeros((ng, 12, 12))
        rows = ((sM, -sMA, -sM, sMB), (sAM, -sAMA, -sAM, sAMB), (-sM, sMA, sM, -sMB), (-sBM, sBMA, sBM, -sBMB))
        for k_, row in enumerate(rows):
            for l_, mat in enumerate(row):
                blk[:, 3 * k_:3 * k_ + 3, 3 * l_:3 * l_ + 3] = mat
        if second_order:
            blk[:, 3:6, 3:6] += S[9]
            blk[:, 9:12, 9:12] += S[10]
        key = (free_map.tobytes(), m, ng)
        hit = getattr(self, "_hpattern", None)
        if hit is None or hit[0] != key:
            cols = np.concatenate([free_map[6 * ga[:, None] + np.arange(6)[None, :]],
                                   free_map[6 * gb[:, None] + np.arange(6)[None, :]]], axis=1)  # (ng, 12)
            ri = np.broadcast_to(cols[:, :, None], (ng, 12, 12)).ravel()
            ci = np.broadcast_to(cols[:, None, :], (ng, 12, 12)).ravel()
            keep = (ri >= 0) & (ci >= 0)
            lin = ri[keep].astype(np.int64) * n_free + ci[keep]
            uniq, inv = np.unique(lin, return_inverse=True)
            rows_u, cols_u = np.divmod(uniq, n_free)
            order = np.lexsort((rows_u, cols_u))  # CSC order: by column, then row
            rank = np.empty_like(order)
            rank[order] = np.arange(len(order))
            indptr = np.concatenate([[0], np.cumsum(np.bincount(cols_u, minlength=n_free))])
            gk = cols.ravel() >= 0
            hit = (key, keep, rank[inv], rows_u[order], indptr, gk, cols.ravel()[gk], len(uniq))
            self._hpattern = hit
        _, keep, pos, indices, indptr, gk, gcols, nnz = hit
        data = np.bincount(pos, weights=blk.ravel()[keep], minlength=nnz)
        H = sp.csc_matrix((data, indices, indptr), shape=(n_free, n_free))
        g = np.bincount(gcols, weights=g_grp.ravel()[gk], minlength=n_free)
        return H, g

    def apply(self, dx: np.ndarray, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        d = dx.reshape(self.n, 6) * scale
        R = rodrigues(d[:, 3:]) @ self.R
        t = self.t + d[:, :3]
        return R, t


@dataclass
class SolveInfo:
    converged: bool
    iterations: int
    cost: float
    residual_max: float
    gradient_max: float
    step_max: float
    seconds: float
    damping: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (strict JSON: a quantity that was never measured, e.g. the step of a solve that
        needed none, is ``None``)."""
        out: dict[str, Any] = {}
        for k, v in self.__dict__.items():
            if isinstance(v, (bool, np.bool_)):
                out[k] = bool(v)
            elif isinstance(v, int):
                out[k] = int(v)
            else:
                f = float(v)
                out[k] = f if math.isfinite(f) else None
        return out


def _factor(A: sp.csc_matrix):
    """LU of a symmetric positive definite matrix: symmetric minimum-degree ordering, diagonal pivots
    (three times faster than SuperLU's default column ordering on grid layouts)."""
    return splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options=dict(SymmetricMode=True))


def _damped_step(sys_: RigidSystem, H: sp.csc_matrix | None, J: sp.csr_matrix | None, g: np.ndarray, fi: np.ndarray,
                 n6: int, cost: float, lam: float, lu: Any, age: int, refactor_every: int):
    """One Levenberg-Marquardt step with a backtracking line search: factorize ``H + lam diag(H)`` (``H``
    the Newton matrix, or ``J^T J`` formed when first needed), or reuse ``lu`` while
    ``age < refactor_every``; refuse non-descent directions by damping more.
    Returns (accepted, lam, lu, age, (dx, step, R, t, residual, cost) or None)."""
    for _attempt in range(30):
        if lu is None or age >= refactor_every:
            if H is None:
                H = (J.T @ J).tocsc()
            diag = np.abs(H.diagonal())
            A = H + sp.diags(lam * np.maximum(diag, 1e-9) + lam * 1e-9, format="csc")
            try:
                lu = _factor(A)
            except RuntimeError:
                lam *= 10
                lu = None
                continue
            age = 0
        dx = np.zeros(n6)
        dx[fi] = -lu.solve(g)
        if not np.all(np.isfinite(dx)) or float(dx[fi] @ g) >= 0:
            # not a descent direction (the Newton matrix is indefinite here): damp more
            lam = max(lam * 10, 1e-9)
            lu = None
            continue
        step = 1.0
        for _ls in range(8):
            Rn, tn = sys_.apply(dx, step)
            rn = sys_.residual(Rn, tn)
            cn = float(rn @ rn)
            if np.isfinite(cn) and cn < cost:
                break
            step *= 0.5
        if np.isfinite(cn) and cn < cost:
            return True, lam, lu, age, (dx, step, Rn, tn, rn, cn)
        # rejected: refactor with the current Jacobian and more damping
        if age == 0:
            lam = max(lam * 10, 1e-9)
        lu = None
    return False, lam, lu, age, None


def solve_state(sys_: RigidSystem, *, tol_grad: float = 1e-11, tol_step: float = 1e-6, tol_cost: float = 1e-24,
                max_iter: int = 200, damping: float = 1e-6, refactor_every: int = 6, newton: bool | None = None) -> SolveInfo:
    """Minimise the system's weighted squared residual from its current state (warm start).

    Newton steps (Gauss-Newton plus the links' second-order terms, which the soft global modes of a grid
    whose links must compromise need for fast convergence; plain Gauss-Newton with ``newton=False``) with Levenberg-Marquardt damping, a descent check and a
    backtracking line search.  In Gauss-Newton mode the factorized normal matrix is reused for up to
    ``refactor_every`` iterations.
    Converged when the cost vanishes (a consistent structure), or the gradient is below ``tol_grad``, or
    the step is below ``tol_step`` mm while the cost has stalled (a structure whose links must compromise).
    """
    t0 = time.perf_counter()
    n6 = 6 * sys_.n
    free = np.ones(n6, dtype=bool)
    for f in sys_.fixed:
        free[6 * f: 6 * f + 6] = False
    fi = np.flatnonzero(free)
    free_map = np.full(n6, -1, dtype=np.int64)
    free_map[fi] = np.arange(len(fi))
    r = sys_.residual()
    cost = float(r @ r)
    lam = damping
    it = 0
    converged = False
    gmax = smax = float("inf")
    scale_len = max(1.0, float(np.abs(sys_.t).max()))
    lu = None
    age = 0
    use_newton = True if newton is None else bool(newton)
    if use_newton:
        refactor_every = 1
    while it < max_iter:
        it += 1
        if use_newton:
            H, g = sys_.newton_system(free_map, len(fi))
        else:
            J = sys_.jacobian_free(free_map, len(fi))
            g = J.T @ r
            H = None
        gmax = float(np.abs(g).max()) if g.size else 0.0
        if cost <= tol_cost or gmax <= tol_grad:
            converged = True
            break
        accepted, lam, lu, age, trial = _damped_step(sys_, H, None if use_newton else J, g, fi, n6, cost, lam, lu,
                                                     age, refactor_every)
        if not accepted:
            # no descent direction left at machine precision: a (numerical) minimum
            converged = gmax <= 1e-6 * max(1.0, math.sqrt(cost)) * scale_len
            break
        dx, step, Rn, tn, rn, cn = trial
        sys_.R, sys_.t = Rn, tn
        smax = float(np.abs(dx * step).max())
        rel = (cost - cn) / max(cost, 1e-300)
        cost, r = cn, rn
        age += 1
        if step < 1.0:
            age = refactor_every  # the line search had to cut the step: refresh the factorization
        else:
            lam = max(lam / 10, 1e-12)
        if cost <= tol_cost or (smax <= tol_step and rel < 1e-8) or rel < 1e-14:
            converged = True
            break
    # keep rotations orthonormal to round-off
    u_, _, vt_ = np.linalg.svd(sys_.R)
    sys_.R = u_ @ vt_
    r = sys_.residual()
    return SolveInfo(converged, it, float(r @ r), float(np.abs(r).max()) if r.size else 0.0, gmax, smax,
                     time.perf_counter() - t0, lam)
