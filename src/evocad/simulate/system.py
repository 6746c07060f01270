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
from typing import Any, Callable, Sequence

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

__all__ = ["RigidSystem", "Links", "Shear", "Twist", "solve_state", "SolveInfo", "rodrigues"]


def rodrigues(w: np.ndarray) -> np.ndarray:
    """Rotation matrices exp([w]x) for rotation vectors w (n, 3)."""
    w = np.asarray(w, float)
    th = np.linalg.norm(w, axis=-1)
    small = th < 1e-12
    k = np.where(small[..., None], 0.0, w / np.where(small, 1.0, th)[..., None])
    c, s = np.cos(th), np.sin(th)
    v = 1 - c
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    out = np.empty(w.shape[:-1] + (3, 3))
    out[..., 0, 0] = c + kx * kx * v
    out[..., 0, 1] = kx * ky * v - kz * s
    out[..., 0, 2] = kx * kz * v + ky * s
    out[..., 1, 0] = ky * kx * v + kz * s
    out[..., 1, 1] = c + ky * ky * v
    out[..., 1, 2] = ky * kz * v - kx * s
    out[..., 2, 0] = kz * kx * v - ky * s
    out[..., 2, 1] = kz * ky * v + kx * s
    out[..., 2, 2] = c + kz * kz * v
    # first-order for tiny rotations (keeps the derivative exact at 0)
    if np.any(small):
        wx, wy, wz = w[small][:, 0], w[small][:, 1], w[small][:, 2]
        m = np.zeros((int(small.sum()), 3, 3))
        m[:, 0, 0] = m[:, 1, 1] = m[:, 2, 2] = 1.0
        m[:, 0, 1], m[:, 0, 2], m[:, 1, 2] = -wz, wy, -wx
        m[:, 1, 0], m[:, 2, 0], m[:, 2, 1] = wz, -wy, wx
        out[small] = m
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

    def residual(self, R: np.ndarray | None = None, t: np.ndarray | None = None) -> np.ndarray:
        R = self.R if R is None else R
        t = self.t if t is None else t
        L = self.links
        qa = np.einsum("nij,nj->ni", R[L.a], L.pa)
        qb = np.einsum("nij,nj->ni", R[L.b], L.pb)
        d = (qa + t[L.a]) - (qb + t[L.b])
        r = [L.weight * (np.linalg.norm(d, axis=1) - L.rest)]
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

    def jacobian(self) -> sp.csr_matrix:
        """Sparse Jacobian w.r.t. (translation, rotation vector) of every body (6 columns each)."""
        R, t = self.R, self.t
        rows, cols, vals = [], [], []
        L = self.links
        qa = np.einsum("nij,nj->ni", R[L.a], L.pa)
        qb = np.einsum("nij,nj->ni", R[L.b], L.pb)
        d = (qa + t[L.a]) - (qb + t[L.b])
        ln = np.linalg.norm(d, axis=1)
        u = d / np.where(ln > 1e-300, ln, 1.0)[:, None]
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
        return {k: (bool(v) if isinstance(v, (bool, np.bool_)) else (int(v) if isinstance(v, int) else float(v)))
                for k, v in self.__dict__.items()}


def solve_state(sys_: RigidSystem, *, tol_grad: float = 1e-10, tol_step: float = 1e-10, tol_cost: float = 1e-24,
                max_iter: int = 60, damping: float = 1e-6) -> SolveInfo:
    """Minimise the system's weighted squared residual from its current state (warm start)."""
    t0 = time.perf_counter()
    n6 = 6 * sys_.n
    free = np.ones(n6, dtype=bool)
    for f in sys_.fixed:
        free[6 * f: 6 * f + 6] = False
    fi = np.flatnonzero(free)
    r = sys_.residual()
    cost = float(r @ r)
    lam = damping
    it = 0
    converged = False
    gmax = smax = float("inf")
    scale_len = max(1.0, float(np.abs(sys_.t).max()))
    while it < max_iter:
        it += 1
        J = sys_.jacobian()[:, fi]
        g = J.T @ r
        gmax = float(np.abs(g).max()) if g.size else 0.0
        if cost <= tol_cost or gmax <= tol_grad * max(1.0, math.sqrt(cost)) * scale_len:
            converged = True
            break
        H = (J.T @ J).tocsc()
        diag = H.diagonal()
        accepted = False
        for _ in range(30):
            A = H + sp.diags(lam * np.maximum(diag, 1e-9) + lam * 1e-9, format="csc")
            try:
                dx_f = -splu(A, permc_spec="COLAMD").solve(g)
            except RuntimeError:
                lam *= 10
                continue
            dx = np.zeros(n6)
            dx[fi] = dx_f
            # backtracking line search on the true cost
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
            lam *= 10
        if not accepted:
            # no descent direction left at machine precision: a (numerical) minimum
            converged = gmax <= 1e-6 * max(1.0, math.sqrt(cost)) * scale_len
            break
        sys_.R, sys_.t = Rn, tn
        smax = float(np.abs(dx * step).max())
        rel = (cost - cn) / max(cost, 1e-300)
        cost, r = cn, rn
        lam = max(lam / 10, 1e-12)
        if cost <= tol_cost or (smax <= tol_step * scale_len and rel < 1e-6) or rel < 1e-14:
            converged = True
            break
    # keep rotations orthonormal to round-off
    u_, _, vt_ = np.linalg.svd(sys_.R)
    sys_.R = u_ @ vt_
    r = sys_.residual()
    return SolveInfo(converged, it, float(r @ r), float(np.abs(r).max()) if r.size else 0.0, gmax, smax,
                     time.perf_counter() - t0, lam)
