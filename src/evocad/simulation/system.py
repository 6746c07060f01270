"""A compact quasi-static solver for systems of rigid bodies held by links.

Bodies are rigid by construction (pose = rotation + translation; six unknowns each), so a bar's sampled
points never change their distances.  The paper's springs become *constraints* solved in the least-squares
sense at every activation state:

* :class:`Links` - distances between points on two bodies, each with a rest length that moves with the
  activation (the paper's "links" whose rest lengths are updated as the simulation progresses);
* :class:`Shear` - two body axes kept symmetric about the line joining two points (the paper's angle
  constraints between edges: shear held);
* :class:`Twist` - two body axes kept parallel (the angle between the normals of two surfaces: twist held).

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

__all__ = ["RigidSystem", "Links", "Shear", "Twist", "solve_state", "SolveInfo", "rodrigues"]


def rodrigues(w: np.ndarray) -> np.ndarray:
    """Rotation matrices exp([w]x) for rotation vectors w (n, 3); first order below 1e-12 rad."""
    from ..layout.kinematics import rot_axis

    w = np.asarray(w, float)
    th = np.linalg.norm(w, axis=-1)
    small = th < 1e-12
    axis = np.where(small[..., None], np.array([1.0, 0.0, 0.0]), w / np.where(small, 1.0, th)[..., None])
    out = rot_axis(axis, np.where(small, 0.0, th))
    if np.any(small):
        ws = w[small]
        m = np.broadcast_to(np.eye(3), (len(ws), 3, 3)).copy()
        m[:, 0, 1], m[:, 0, 2], m[:, 1, 2] = -ws[:, 2], ws[:, 1], -ws[:, 0]
        m[:, 1, 0], m[:, 2, 0], m[:, 2, 1] = ws[:, 2], -ws[:, 1], ws[:, 0]
        out[small] = m
    return out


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
class Shear:
    """Residual ``w (Ra ua . c + Rb ub . c)``: axes ``ua``/``ub`` symmetric about ``c = unit(Xb - Xa)``,
    with ``Xa = Ra qa + ta`` and ``Xb`` likewise (points ``qa`` / ``qb``)."""

    a: np.ndarray
    b: np.ndarray
    ua: np.ndarray
    ub: np.ndarray
    qa: np.ndarray
    qb: np.ndarray
    weight: np.ndarray

    @property
    def size(self) -> int:
        return len(self.a)


@dataclass
class Twist:
    """Residual ``w (Ra ua - Rb ub)`` (3 rows each): two body axes kept parallel."""

    a: np.ndarray
    b: np.ndarray
    ua: np.ndarray
    ub: np.ndarray
    weight: np.ndarray

    @property
    def size(self) -> int:
        return 3 * len(self.a)


@dataclass
class RigidSystem:
    """Bodies (poses ``R`` (n,3,3), ``t`` (n,3)) with constraints; ``fixed`` bodies do not move."""

    R: np.ndarray
    t: np.ndarray
    links: Links
    shear: Shear | None = None
    twist: Twist | None = None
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
        r = [L.weight * (ln - L.rest)]
        if self.shear is not None and self.shear.size:
            S = self.shear
            xa = np.einsum("nij,nj->ni", R[S.a], S.qa) + t[S.a]
            xb = np.einsum("nij,nj->ni", R[S.b], S.qb) + t[S.b]
            c = xb - xa
            c /= np.linalg.norm(c, axis=1)[:, None]
            va = np.einsum("nij,nj->ni", R[S.a], S.ua)
            vb = np.einsum("nij,nj->ni", R[S.b], S.ub)
            r.append(S.weight * (np.einsum("ni,ni->n", va, c) + np.einsum("ni,ni->n", vb, c)))
        if self.twist is not None and self.twist.size:
            T = self.twist
            va = np.einsum("nij,nj->ni", R[T.a], T.ua)
            vb = np.einsum("nij,nj->ni", R[T.b], T.ub)
            r.append((T.weight[:, None] * (va - vb)).ravel())
        return np.concatenate(r)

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
        if (self.shear is not None and self.shear.size) or (self.twist is not None and self.twist.size):
            fi = np.flatnonzero(free_map >= 0)
            return self.jacobian()[:, fi]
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

    def jacobian(self) -> sp.csr_matrix:
        """Sparse Jacobian w.r.t. (translation, rotation vector) of every body (6 columns each)."""
        R, t = self.R, self.t
        rows, cols, vals = [], [], []
        L = self.links
        qa, qb, d, ln, u = self._link_geometry(R, t)
        w = L.weight[:, None]
        ra = np.cross(qa, u) * w
        rb = -np.cross(qb, u) * w
        ua = u * w
        ub = -u * w
        idx = np.arange(L.size)
        for blk_body, tr, rot in ((L.a, ua, ra), (L.b, ub, rb)):
            for k in range(3):
                rows.append(idx)
                cols.append(6 * blk_body + k)
                vals.append(tr[:, k])
                rows.append(idx)
                cols.append(6 * blk_body + 3 + k)
                vals.append(rot[:, k])
        off = L.size
        if self.shear is not None and self.shear.size:
            S = self.shear
            xa = np.einsum("nij,nj->ni", R[S.a], S.qa)
            xb = np.einsum("nij,nj->ni", R[S.b], S.qb)
            c0 = (xb + t[S.b]) - (xa + t[S.a])
            cl = np.linalg.norm(c0, axis=1)
            c = c0 / cl[:, None]
            va = np.einsum("nij,nj->ni", R[S.a], S.ua)
            vb = np.einsum("nij,nj->ni", R[S.b], S.ub)
            s = va + vb
            # d(s.c): ds = w_a x va + w_b x vb ; dc = (I - c c^T)/|c0| d(c0), d(c0) = dtb + w_b x xb - dta - w_a x xa
            proj = (s - c * np.einsum("ni,ni->n", s, c)[:, None]) / cl[:, None]  # gradient wrt c0
            w_ = S.weight[:, None]
            g_ta = -proj * w_
            g_tb = proj * w_
            g_wa = (np.cross(va, c) - np.cross(xa, proj)) * w_
            g_wb = (np.cross(vb, c) + np.cross(xb, proj)) * w_
            idx = off + np.arange(S.size)
            for body, gt, gw in ((S.a, g_ta, g_wa), (S.b, g_tb, g_wb)):
                for k in range(3):
                    rows += [idx, idx]
                    cols += [6 * body + k, 6 * body + 3 + k]
                    vals += [gt[:, k], gw[:, k]]
            off += S.size
        if self.twist is not None and self.twist.size:
            T = self.twist
            va = np.einsum("nij,nj->ni", R[T.a], T.ua)
            vb = np.einsum("nij,nj->ni", R[T.b], T.ub)
            # d(R u)/dw = -[R u]x ; residual rows: va - vb
            for m, (body, v, sgn) in enumerate(((T.a, va, 1.0), (T.b, vb, -1.0))):
                skew = np.zeros((len(v), 3, 3))
                skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
                skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
                jac = -sgn * skew * T.weight[:, None, None]
                for i in range(3):
                    for k in range(3):
                        rows.append(off + 3 * np.arange(T.a.size) + i)
                        cols.append(6 * body + 3 + k)
                        vals.append(jac[:, i, k])
            off += T.size
        m = off
        return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(m, 6 * self.n))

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


def solve_state(sys_: RigidSystem, *, tol_grad: float = 1e-11, tol_step: float = 1e-6, tol_cost: float = 1e-24,
                max_iter: int = 200, damping: float = 1e-6, refactor_every: int = 6, newton: bool | None = None) -> SolveInfo:
    """Minimise the system's weighted squared residual from its current state (warm start).

    Newton steps (Gauss-Newton plus the links' second-order terms, which the soft global modes of a grid
    whose links must compromise need for fast convergence; plain Gauss-Newton with ``newton=False`` or
    for systems with shear/twist constraints) with Levenberg-Marquardt damping, a descent check and a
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
    links_only = not ((sys_.shear is not None and sys_.shear.size) or (sys_.twist is not None and sys_.twist.size))
    use_newton = links_only if newton is None else (newton and links_only)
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
        accepted = False
        for attempt in range(30):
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
                accepted = True
                break
            # rejected: refactor with the current Jacobian and more damping
            if age == 0:
                lam = max(lam * 10, 1e-9)
            lu = None
        if not accepted:
            # no descent direction left at machine precision: a (numerical) minimum
            converged = gmax <= 1e-6 * max(1.0, math.sqrt(cost)) * scale_len
            break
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
