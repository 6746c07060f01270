"""Equilibrium of a :class:`~evocad.simulation.mechanics.model.MechanicsModel`: minimum total elastic energy over the
rigid-body poses, the fold stops as unilateral contacts (augmented Lagrangian).

Unknowns: translation and rotation vector of every body but the root (world-frame increments,
``R <- exp([w]x) R``).  Each state minimises ``Phi = E_elastic + sum psi(g_k; lam_k, rho_k)`` with
``psi = (max(0, lam - rho g)^2 - lam^2) / (2 rho)``, ``g = q_stop - q_eff`` the stop gap, by Gauss-Newton
on SE(3) (exact gradient, Gauss-Newton Hessian assembled sparse, Levenberg-Marquardt damping, Armijo line
search: ``Phi`` decreases at every accepted step); then ``lam <- max(0, lam - rho g)`` until the contact
residuals vanish.  It stops on the gradient and the contact residuals (penetration and complementarity),
never on an iteration count (a safety cap reports non-convergence).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from ...physics.frames import rotation_vector as rotvec
from .model import ElementState, MechanicsModel, fold_family

__all__ = ["Evaluation", "evaluate", "solve", "SolveResult"]

_FD_Q = 1e-6  # rad, central difference of the strain along the fold family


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


def _strain(R, t, ia, ib, Ca, Cb):
    """Strain e (m, 6) = (rotation vector, translation) of frame b against frame a, in frame a, and the
    pieces of its Jacobian."""
    Qa = R[ia] @ Ca[:, :3, :3]
    Qb = R[ib] @ Cb[:, :3, :3]
    ra = np.einsum("mij,mj->mi", R[ia], Ca[:, :3, 3])
    rb = np.einsum("mij,mj->mi", R[ib], Cb[:, :3, 3])
    d = (rb + t[ib]) - (ra + t[ia])
    QaT = np.swapaxes(Qa, 1, 2)
    phi = rotvec(QaT @ Qb)
    u = np.einsum("mij,mj->mi", QaT, d)
    return np.concatenate([phi, u], 1), (Qa, Qb, ra, rb, d, phi)


def _jacobian(parts) -> np.ndarray:
    """d e / d (t_a, w_a, t_b, w_b): (m, 6, 12)."""
    Qa, Qb, ra, rb, d, phi = parts
    m = len(Qa)
    J = np.zeros((m, 6, 12))
    A = jr_inv(phi) @ np.swapaxes(Qb, 1, 2)
    QaT = np.swapaxes(Qa, 1, 2)
    J[:, 0:3, 3:6] = -A
    J[:, 0:3, 9:12] = A
    J[:, 3:6, 0:3] = -QaT
    J[:, 3:6, 3:6] = QaT @ (_skew(ra) + _skew(d))
    J[:, 3:6, 6:9] = QaT
    J[:, 3:6, 9:12] = -QaT @ _skew(rb)
    return J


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


def evaluate(model: MechanicsModel, st: ElementState, R: np.ndarray, t: np.ndarray, lam: np.ndarray,
             rho: np.ndarray, derivatives: bool = False) -> Evaluation:
    """Total energy of the poses ``R`` (n,3,3), ``t`` (n,3) at state ``st`` with contact multipliers ``lam``."""
    mo = model
    parts_f = None
    if mo.fold_ids.size:
        Fa = R[mo.ia_f] @ mo.Aa_f[:, :3, :3]
        Fb = R[mo.ib_f] @ mo.Ab_f[:, :3, :3]
        rel = rotvec(np.swapaxes(Fa, 1, 2) @ Fb)
        Sx = _rx3(mo.psi)
        q = -np.einsum("mj,mj->m", Sx[:, 1, :], rel)

        def strain_at(qq):
            X, M = fold_family(mo.gap, mo.dia, mo.off, mo.thick, mo.gaps, mo.psi, qq)
            return _strain(R, t, mo.ia_f, mo.ib_f, mo.Aa_f @ M, mo.Ab_f @ rigid_inverse(X) @ M)

        e, parts_f = strain_at(q)
        q_eff = q - e[:, 1]
        kf = st.k_fold.copy()
        kf[:, 1] = 0.0
        e_h = 0.5 * st.k_hinge * (q_eff - st.q_nat) ** 2
        e_o = 0.5 * np.einsum("mi,mi->m", kf, e * e)
        g = mo.q_stop - q_eff
        mu = np.maximum(0.0, lam - rho * g)
        psi = (mu**2 - lam**2) / (2 * rho)
    else:
        q_eff = g = mu = np.zeros(0)
        e_h = e_o = psi = np.zeros(0)
    if mo.other_ids.size:
        eo, parts_o = _strain(R, t, mo.ia_o, mo.ib_o, st.Ca, st.Cb)
        en_o = 0.5 * np.einsum("mi,mi->m", st.k_other, eo * eo)
    else:
        en_o = np.zeros(0)
    energy = float(e_h.sum() + e_o.sum() + en_o.sum())
    out = Evaluation(energy + float(psi.sum()), energy, float(e_h.sum()), float(e_o.sum()), en_o, q_eff, g, mu)
    loads = [np.zeros(1)]
    if mo.fold_ids.size:
        loads += [np.abs(st.k_hinge * (q_eff - st.q_nat)), mu, np.abs(kf * e).ravel()]
    if mo.other_ids.size:
        loads.append(np.abs(st.k_other * eo).ravel())
    out.load_scale = float(max(x.max(initial=0.0) for x in loads))
    kmax = max(float(st.k_fold.max(initial=0.0)), float(st.k_other.max(initial=0.0)))
    out.roundoff = 1e-14 * kmax * max(1.0, float(np.abs(t).max(initial=0.0)))
    if not derivatives:
        return out
    blocks_g, blocks_h = [], []
    if mo.fold_ids.size:
        Jf = _jacobian(parts_f)
        ep, _ = strain_at(q + _FD_Q)
        em, _ = strain_at(q - _FD_Q)
        de_dq = (ep - em) / (2 * _FD_Q)  # (nf, 6)
        # d q* / d x: q* = -(Rx(psi) log(Fa^T Fb))_y, d log = Jr^-1 Fb^T (w_b - w_a)
        row = -np.einsum("mj,mjk->mk", Sx[:, 1, :], jr_inv(rel) @ np.swapaxes(Fb, 1, 2))
        a_q = np.zeros((len(q), 12))
        a_q[:, 3:6] = -row
        a_q[:, 9:12] = row
        Jt = Jf + de_dq[:, :, None] * a_q[:, None, :]
        m_h = st.k_hinge * (q_eff - st.q_nat) + mu  # d Phi / d q_eff
        grad_e = kf * e
        grad_e[:, 1] = -m_h
        gblk = np.einsum("mij,mi->mj", Jt, grad_e) + m_h[:, None] * a_q
        a_eff = a_q - Jt[:, 1, :]
        active = (lam - rho * g) >= 0
        kh = st.k_hinge + np.where(active, rho, 0.0)
        hblk = np.einsum("mik,mi,mil->mkl", Jt, kf, Jt) + kh[:, None, None] * a_eff[:, :, None] * a_eff[:, None, :]
        blocks_g.append(gblk)
        blocks_h.append(hblk)
    if mo.other_ids.size:
        Jo = _jacobian(parts_o)
        blocks_g.append(np.einsum("mij,mi->mj", Jo, st.k_other * eo))
        blocks_h.append(np.einsum("mik,mi,mil->mkl", Jo, st.k_other, Jo))
    out.grad_blocks = np.concatenate(blocks_g) if blocks_g else np.zeros((0, 12))
    out.hess_blocks = np.concatenate(blocks_h) if blocks_h else np.zeros((0, 12, 12))
    return out


def _rx3(deg: np.ndarray) -> np.ndarray:
    a = np.radians(np.asarray(deg, float))
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    out[..., 0, 0] = 1
    out[..., 1, 1], out[..., 1, 2], out[..., 2, 1], out[..., 2, 2] = c, -s, s, c
    return out


class _Assembler:
    """Scatter of the element blocks into the free columns (root removed), pattern computed once."""

    def __init__(self, model: MechanicsModel):
        ia = np.concatenate([model.ia_f, model.ia_o])
        ib = np.concatenate([model.ib_f, model.ib_o])
        n6 = 6 * model.n
        free = np.ones(n6, bool)
        free[6 * model.root: 6 * model.root + 6] = False
        self.fi = np.flatnonzero(free)
        fmap = np.full(n6, -1, np.int64)
        fmap[self.fi] = np.arange(len(self.fi))
        cols = np.concatenate([fmap[6 * ia[:, None] + np.arange(6)], fmap[6 * ib[:, None] + np.arange(6)]], 1)
        self.nf = len(self.fi)
        self.gcols = cols.ravel()
        self.gkeep = self.gcols >= 0
        r = np.broadcast_to(cols[:, :, None], (len(cols), 12, 12)).ravel()
        c = np.broadcast_to(cols[:, None, :], (len(cols), 12, 12)).ravel()
        self.hkeep = (r >= 0) & (c >= 0)
        lin = r[self.hkeep] * self.nf + c[self.hkeep]
        uniq, self.hpos = np.unique(lin, return_inverse=True)
        self.hrow, self.hcol = np.divmod(uniq, self.nf)
        self.nnz = len(uniq)

    def gradient(self, blocks: np.ndarray) -> np.ndarray:
        return np.bincount(self.gcols[self.gkeep], weights=blocks.ravel()[self.gkeep], minlength=self.nf)

    def hessian(self, blocks: np.ndarray) -> sp.csc_matrix:
        data = np.bincount(self.hpos, weights=blocks.ravel()[self.hkeep], minlength=self.nnz)
        return sp.csc_matrix((data, (self.hrow, self.hcol)), shape=(self.nf, self.nf))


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

    def to_dict(self) -> dict[str, Any]:
        return {"converged": bool(self.converged), "iterations": int(self.iterations), "outer": int(self.outer),
                "gradient_max": float(self.gradient_max), "penetration_max_deg": math.degrees(self.penetration_max),
                "complementarity_max": float(self.complementarity_max), "seconds": float(self.seconds)}


def _tolerance(ev: Evaluation, tol_grad: float, tol_rel: float) -> float:
    return max(tol_grad, tol_rel * ev.load_scale, ev.roundoff)


def _apply(R, t, dx_free, fi, n, scale):
    dx = np.zeros(6 * n)
    dx[fi] = dx_free * scale
    d = dx.reshape(n, 6)
    return expmap(d[:, 3:]) @ R, t + d[:, :3]


def solve(model: MechanicsModel, st: ElementState, R: np.ndarray, t: np.ndarray, lam: np.ndarray, *,
          tol_grad: float = 1e-12, tol_rel: float = 1e-6, tol_contact: float = 1e-10, rho_factor: float = 1e4, max_iter: int = 500,
          assembler: _Assembler | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, SolveResult]:
    """Minimise from the poses ``R``, ``t`` (warm start) with multipliers ``lam``; returns the new poses,
    multipliers and a :class:`SolveResult`.  The gradient (N, N mm) is converged at ``tol_grad`` or at
    ``tol_rel`` times the largest element force or moment (the internal load scale); ``tol_contact``: rad."""
    t0 = time.perf_counter()
    asm = assembler or _Assembler(model)
    rho = rho_factor * st.k_hinge
    lam = lam.copy()
    it = outer = 0
    history: list[list[float]] = []
    gmax = math.inf
    converged = False
    while it < max_iter:
        outer += 1
        ev = evaluate(model, st, R, t, lam, rho, derivatives=True)
        history.append([ev.phi])
        mu_damp = 1e-10
        while it < max_iter:
            g = asm.gradient(ev.grad_blocks)
            gmax = float(np.abs(g).max()) if g.size else 0.0
            if gmax <= _tolerance(ev, tol_grad, tol_rel):
                break
            H = asm.hessian(ev.hess_blocks)
            accepted = False
            for _ in range(12):
                diag = H.diagonal()
                A = H + sp.diags(mu_damp * np.maximum(diag, 1e-12), format="csc")
                try:
                    lu = splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options=dict(SymmetricMode=True))
                    dx = -lu.solve(g)
                except RuntimeError:
                    dx = np.full_like(g, np.nan)
                slope = float(dx @ g)
                if not np.all(np.isfinite(dx)) or slope >= 0:
                    mu_damp = max(mu_damp * 100, 1e-8)
                    continue
                step = 1.0
                for _ls in range(40):
                    Rn, tn = _apply(R, t, dx, asm.fi, model.n, step)
                    trial = evaluate(model, st, Rn, tn, lam, rho)
                    if np.isfinite(trial.phi) and trial.phi <= ev.phi + 1e-4 * step * slope:
                        accepted = True
                        break
                    step *= 0.5
                if accepted:
                    break
                mu_damp = max(mu_damp * 100, 1e-8)
            it += 1
            if not accepted:
                break
            R, t = Rn, tn
            ev = evaluate(model, st, R, t, lam, rho, derivatives=True)
            history[-1].append(ev.phi)
            mu_damp = max(mu_damp / 10, 1e-12) if step == 1.0 else mu_damp
        g = asm.gradient(ev.grad_blocks)
        gmax = float(np.abs(g).max()) if g.size else 0.0
        if gmax > _tolerance(ev, tol_grad, tol_rel):
            # no descent direction left: converged only at the round-off floor of this model's size
            if gmax > 1e-6 * max(ev.load_scale, 1e-12) * max(1.0, float(np.abs(t).max())):
                break
        new_lam = ev.mu
        pen = float(np.maximum(0.0, -ev.gap).max()) if ev.gap.size else 0.0
        comp = float(np.abs(new_lam * ev.gap).max()) if ev.gap.size else 0.0
        change = float(np.abs(new_lam - lam).max()) if lam.size else 0.0
        lam = new_lam
        if pen <= tol_contact and change <= float(np.max(rho, initial=1.0)) * tol_contact:
            converged = True
            break
    pen = float(np.maximum(0.0, -ev.gap).max()) if ev.gap.size else 0.0
    comp = float(np.abs(lam * ev.gap).max()) if ev.gap.size else 0.0
    # keep rotations orthonormal to round-off
    u_, _, vt_ = np.linalg.svd(R)
    R = u_ @ vt_
    return R, t, lam, SolveResult(converged, it, outer, gmax, pen, comp, time.perf_counter() - t0, history)
