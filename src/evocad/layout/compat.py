"""Compatibility before quantization: node frames whose hinges need no bar twist (mm, degrees).

A grid's cross nodes are rigid and every fold joint is a one-degree-of-freedom hinge.  Given the node
positions (the alignment's target points) and the node frames, each joint's fold and plane rotation are
fixed (the hinge taking its arm to the bar between the two joints' virtual vertices), and so is the roll
of the bar about its own axis seen from each end.  Where the two ends disagree the bar would have to
*twist*, which neither the round bar nor the hinges can give: in the part the fold strips are twisted
elastically instead, and the equilibrium leaves the target.  Frames that follow the surface normal need
such twist wherever the surface is doubly curved (the holonomy of the normal field).

:func:`compatible_frames` turns every node frame by a rotation vector ``w_n`` (world frame, relative to
the normal-following frame ``R0_n``: ``R_n = exp([w_n]x) R0_n``) to minimise, by a sparse nonlinear least
squares (:func:`scipy.optimize.least_squares`, ``method="trf"``, finite differences over the
``jac_sparsity`` pattern)::

    1/2 sum_bars k_t,b tau_b(w)^2  +  1/2 lambda k_ref sum_nodes |w_n|^2

``tau_b`` the bar twist (rad) the frames imply, ``k_t,b`` the torsional stiffness (N mm/rad) of the bar's
two fold strips in series (St Venant, :class:`evocad.physics.elements.LayeredStrip`, swollen modulus,
each strip ``K g`` long for its ideal stopper gap ``g``): the first term is the elastic energy the part
would store by twisting its fold strips; the second, a small regulariser (``lambda`` relative to the
median ``k_t``), picks the frames closest to the surface-normal ones among the (many) twist-free ones.
A grid has three rotations per node and one twist per bar (about two per node), so twist-free frames
exist: rolling a node about its x arm changes only the twist of the x bars at first order, about its
y arm only that of the y bars, so along every grid line the rolls integrate the twist away.  The node
positions are not moved: the target stays the alignment's, and the folds, plane rotations and stretches
follow from the new frames exactly (the caller re-solves the virtual-vertex fixed point; vertex
distances depend on the folds, so the two are alternated a few times).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix

from ..physics import fold_and_plane, hinge_rotation, rodrigues, rz
from ..physics.elements import LayeredStrip
from ..physics.swelling import swelling
from ..profile import Profile

__all__ = ["BarTopology", "bar_twist", "fold_torsion_stiffness", "compatible_frames", "CompatResult"]


@dataclass(frozen=True)
class BarTopology:
    """The bars of a node graph: end node indices (flat), arm directions (deg, in the node's XY plane)."""

    node_a: np.ndarray
    node_b: np.ndarray
    arm_a: np.ndarray
    arm_b: np.ndarray

    @property
    def n(self) -> int:
        return len(self.node_a)


def bar_twist(MA: np.ndarray, MB: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, ...]:
    """Hinges and bar twist for arm frames ``MA``, ``MB`` (n, 3, 3; +X along the arm, out of the node) and
    unit bar directions ``u`` (n, 3; from A's vertex to B's): ``(fa, pa, fb, pb, twist)``, folds and plane
    rotations in degrees, twist (deg) the rotation about the bar axis from the bar frame hinge A gives to
    the one hinge B gives."""
    fa, pa = fold_and_plane(np.einsum("nji,nj->ni", MA, u))
    fb, pb = fold_and_plane(np.einsum("nji,nj->ni", MB, -u))
    HA = MA @ hinge_rotation(fa, pa)
    HB = MB @ hinge_rotation(fb, pb)
    Q = np.einsum("nji,njk->nik", HA, HB) @ rz(180.0).T
    twist = np.degrees(np.arctan2(Q[:, 2, 1], Q[:, 1, 1]))
    return fa, pa, fb, pb, twist


def fold_torsion_stiffness(profile: Profile, gap: np.ndarray) -> np.ndarray:
    """Torsional stiffness (N mm/rad) about the strip of fold joints with stopper gaps ``gap`` (mm), fully
    activated: ``GJ / (K g)`` of the profile's hinge strip (the mechanics model's fold element)."""
    f = profile.fold
    sw = swelling(profile)
    strip = LayeredStrip(f.strip_width, [(-f.strip_rigid / 2, f.strip_rigid / 2, sw.e_rigid, sw.nu_rigid),
                                         (-f.strip_rigid / 2 - f.strip_expanding, -f.strip_rigid / 2,
                                          sw.modulus(1.0), sw.nu_expanding)])
    floor = profile.printer.xy_resolution  # no printed gap is shorter than a voxel
    return float(strip.gj) / (f.gaps * np.maximum(np.asarray(gap, float), floor))


def fold_hinge_stiffness(profile: Profile, gap: np.ndarray) -> np.ndarray:
    """Hinge (bending) stiffness (N mm/rad) ``EI_y / (K g)`` of the same strips, for comparison."""
    f = profile.fold
    sw = swelling(profile)
    strip = LayeredStrip(f.strip_width, [(-f.strip_rigid / 2, f.strip_rigid / 2, sw.e_rigid, sw.nu_rigid),
                                         (-f.strip_rigid / 2 - f.strip_expanding, -f.strip_rigid / 2,
                                          sw.modulus(1.0), sw.nu_expanding)])
    floor = profile.printer.xy_resolution
    return float(strip.ei_y) / (f.gaps * np.maximum(np.asarray(gap, float), floor))


@dataclass
class CompatResult:
    """Optimized node frames (n, 3, 3) and the record of what the optimizer did (JSON-ready)."""

    frames: np.ndarray
    record: dict[str, Any]


class _Problem:
    """The residuals of one least-squares pass (vertex distances held fixed)."""

    def __init__(self, P: np.ndarray, R0: np.ndarray, topo: BarTopology, a: float, t_a: np.ndarray,
                 t_b: np.ndarray, k_twist: np.ndarray, reg: float):
        self.P, self.R0, self.topo = P, R0, topo
        self.ra, self.rb = a + t_a, a + t_b
        self.Za, self.Zb = rz(topo.arm_a), rz(topo.arm_b)
        self.sq_k = np.sqrt(k_twist)
        self.sq_reg = math.sqrt(reg)

    def frames(self, x: np.ndarray) -> np.ndarray:
        return rodrigues(x.reshape(-1, 3)) @ self.R0

    def twist(self, R: np.ndarray) -> np.ndarray:
        """Bar twists (deg) of node frames ``R``."""
        t = self.topo
        MA, MB = R[t.node_a] @ self.Za, R[t.node_b] @ self.Zb
        va = self.P[t.node_a] + MA[:, :, 0] * self.ra[:, None]
        vb = self.P[t.node_b] + MB[:, :, 0] * self.rb[:, None]
        d = vb - va
        u = d / np.linalg.norm(d, axis=1)[:, None]
        return bar_twist(MA, MB, u)[4]

    def residuals(self, x: np.ndarray) -> np.ndarray:
        tw = np.radians(self.twist(self.frames(x)))
        return np.concatenate([self.sq_k * tw, self.sq_reg * x])

    def sparsity(self) -> coo_matrix:
        t = self.topo
        nb, nv = t.n, 3 * len(self.P)
        rows = np.repeat(np.arange(nb), 6)
        cols = np.concatenate([3 * t.node_a[:, None] + np.arange(3), 3 * t.node_b[:, None] + np.arange(3)], 1).ravel()
        rows = np.concatenate([rows, nb + np.arange(nv)])
        cols = np.concatenate([cols, np.arange(nv)])
        return coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(nb + nv, nv))


def _stats(tw: np.ndarray) -> dict[str, float]:
    a = np.abs(np.asarray(tw, float))
    return {"max": float(a.max()) if a.size else 0.0, "rms": float(np.sqrt(np.mean(a**2))) if a.size else 0.0}


def compatible_frames(P: np.ndarray, R0: np.ndarray, topo: BarTopology, a: float,
                      vertex_distances: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]],
                      profile: Profile, *, regularization: float = 1e-4, passes: int = 4, tol_deg: float = 1e-4,
                      max_nfev: int = 200) -> CompatResult:
    """Node frames (see the module docs) for node centres ``P`` (n, 3, mm) and starting frames ``R0``
    (n, 3, 3).  ``vertex_distances(R)`` returns the virtual-vertex distances ``(t_a, t_b)`` (mm) of every
    bar's two joints and the bar's ideal stopper gaps (nb, 2) for frames ``R`` (the layout's fixed point);
    the least squares holds them fixed and they are re-solved between ``passes`` (at most), until the
    twist changes by less than ``tol_deg``.  ``regularization``: ``lambda`` (dimensionless)."""
    t0, c0 = time.perf_counter(), time.process_time()
    n = len(P)
    R = np.asarray(R0, float)
    x = np.zeros(3 * n)
    t_a, t_b, gaps = vertex_distances(R)
    before = None
    log = []
    k_ref = 1.0
    for k in range(passes):
        kt_joint = fold_torsion_stiffness(profile, gaps)
        k_twist = 1.0 / (1.0 / kt_joint[:, 0] + 1.0 / kt_joint[:, 1])
        if k == 0:
            k_ref = float(np.median(k_twist)) if topo.n else 1.0
        prob = _Problem(P, R0, topo, a, t_a, t_b, k_twist, regularization * k_ref)
        tw0 = prob.twist(prob.frames(x))
        if before is None:
            before = tw0
        cost0 = 0.5 * float(np.sum(prob.residuals(x) ** 2))
        sol = least_squares(prob.residuals, x, jac_sparsity=prob.sparsity(), method="trf", x_scale=1.0,
                            xtol=1e-10, ftol=1e-8, gtol=1e-10, max_nfev=max_nfev)
        x = sol.x
        R = prob.frames(x)
        t_a, t_b, gaps = vertex_distances(R)
        tw = prob.twist(R)
        log.append({"pass": k + 1, "nfev": int(sol.nfev), "njev": int(sol.njev or 0), "cost_start_Nmm": cost0,
                    "cost_end_Nmm": float(sol.cost), "status": int(sol.status)})
        # the twist with the re-solved vertex distances (what the layout will carry)
        prob_after = _Problem(P, R0, topo, a, t_a, t_b, k_twist, regularization * k_ref)
        tw_new = prob_after.twist(R)
        if np.abs(tw_new - tw).max() < tol_deg:
            break
    after = _Problem(P, R0, topo, a, t_a, t_b, np.ones(topo.n), 0.0).twist(R)
    rot = np.degrees(np.linalg.norm(x.reshape(-1, 3), axis=1))
    kh = fold_hinge_stiffness(profile, gaps)
    kt = fold_torsion_stiffness(profile, gaps)
    record = {
        "method": "sparse nonlinear least squares (scipy least_squares, trf, finite differences on the "
                  "jac_sparsity pattern) over node rotation vectors; residuals: bar twist x sqrt(fold-strip "
                  "torsion stiffness), regulariser lambda * median stiffness * |w|^2",
        "variables": int(3 * n), "residuals": int(topo.n + 3 * n), "regularization": regularization,
        "k_ref_Nmm_per_rad": k_ref,
        "torsion_over_hinge_stiffness": float(np.median(kt / kh)) if kh.size else 0.0,
        "passes": log, "iterations": int(sum(p["nfev"] for p in log)),
        "cost_Nmm": log[-1]["cost_end_Nmm"] if log else 0.0,
        "twist_before_deg": _stats(before if before is not None else np.zeros(0)),
        "twist_after_deg": _stats(after),
        "node_rotation_deg": _stats(rot),
        "seconds": time.perf_counter() - t0, "cpu_seconds": time.process_time() - c0,
    }
    return CompatResult(R, record)
