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
squares (:func:`levenberg_marquardt`: a forward-difference Jacobian on the known sparsity pattern, one
residual evaluation per node colour and axis, sparse direct solves; or scipy's ``least_squares`` "trf")::

    1/2 sum_bars k_t,b tau_b(w)^2  +  1/2 lambda k_ref sum_nodes |w_n|^2
      [ + 1/2 sum_bars w_l,b (e_b(w) - e_b(0))^2  + 1/2 sum_pinned k_h (phi_j(w) - phi_pin,j)^2 ]

``tau_b`` the bar twist (rad) the frames imply, ``k_t,b`` the torsional stiffness (N mm/rad) of the bar's
two fold strips in series (St Venant, :class:`evocad.physics.elements.LayeredStrip`, swollen modulus,
each strip ``K g`` long for its ideal stopper gap ``g``, at least a voxel): the first term is the elastic
energy the part would store by twisting its fold strips; the second, a small regulariser (``lambda``
relative to the median ``k_t``), picks the frames closest to the surface-normal ones among the (many)
twist-free ones.  A grid has three rotations per node and one twist per bar (about two per node), so
twist-free frames exist: rolling a node about its x arm changes only the twist of the x bars at first
order, about its y arm only that of the y bars, so along every grid line the rolls integrate the twist
away.  The bracketed terms are optional (off by default): keeping each bar's required extension ``e_b``
(tilted arms lengthen bars and longer folds shorten the printed section), and holding folds below the
smallest printable one at what the quantizer makes of them (0 = a rigid connection).  Measured on
models/double_curvature.toml (mechanics equilibrium, % of the diagonal, RMS): normal frames 5.11, twist
only 0.50 (the same from the design configuration and along a 4-step path), with the extension term
(1 deg per 0.1 mm) 0.33 from the design configuration but 2.35 from the solver's default start (another
equilibrium branch), with pins 0.85: hence the default.

The node positions are not moved: the target stays the alignment's, and the folds, plane rotations and
stretches follow from the new frames exactly (the layout re-solves its virtual-vertex fixed point).
Inside the least squares the ideal joints (stopper gap, length, vertex distance against the fold) are
cubic splines (:class:`IdealJoints`) and the vertex distances take three fixed-point sweeps.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix, csr_matrix, diags
from scipy.sparse.linalg import spsolve

from ..errors import ParameterError
from ..physics import (fold_and_plane, fold_length, fold_vertex_distance, hinge_rotation, ideal_gap, ideal_offset,
                       rodrigues, rz)
from ..physics.elements import LayeredStrip
from ..physics.swelling import swelling
from ..profile import Profile

__all__ = ["BarTopology", "IdealJoints", "bar_twist", "abs_stats", "fold_torsion_stiffness", "fold_hinge_stiffness",
           "compatible_frames", "CompatResult"]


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


class IdealJoints:
    """The profile's ideal (continuous) fold joints against the fold (deg): stopper gap, joint length and
    virtual-vertex distance (mm), as cubic splines through 0.05 deg samples (smooth, so that the least
    squares' finite differences see smooth residuals; the layout's own fixed point,
    :func:`evocad.layout.grid._ideal_bars`, gives the final values)."""

    STEP = 0.05

    def __init__(self, profile: Profile, column: str = "real", max_fold: float = 180.0):
        f = profile.fold
        fold = np.arange(0.0, max_fold + self.STEP, self.STEP)
        g = ideal_gap(profile, fold, column)
        off = ideal_offset(profile, np.maximum(g, 1e-9), column)
        self.gap = CubicSpline(fold, g)
        self.length = CubicSpline(fold, fold_length(g, f.stopper_thickness, f.gaps))
        self.vertex = CubicSpline(fold, np.asarray(fold_vertex_distance(g, off, f.stopper_thickness, f.gaps, fold),
                                                   float))

    SMOOTH = 0.25  # deg

    def smooth(self, fold: np.ndarray) -> np.ndarray:
        """``sqrt(fold^2 + s^2) - s`` (deg): the fold with its cone point at 0 rounded off over ``SMOOTH``
        (folds that small are printed as rigid connections anyway), so the residuals are differentiable."""
        return np.sqrt(fold**2 + self.SMOOTH**2) - self.SMOOTH


class _Problem:
    """The residuals of the least squares: bar twist, change of the bar's required extension, regulariser."""

    def __init__(self, P: np.ndarray, R0: np.ndarray, topo: BarTopology, a: float, spacing: np.ndarray,
                 joints: IdealJoints, k_twist: np.ndarray, w_length: np.ndarray, reg: float,
                 t_start: tuple[np.ndarray, np.ndarray], pins: np.ndarray | None = None,
                 k_pin: np.ndarray | None = None):
        self.P, self.R0, self.topo, self.a, self.spacing, self.joints = P, R0, topo, a, spacing, joints
        # pinned folds (nb, 2) deg, NaN where free; a pin at 0 holds the whole hinge rotation (a rigid connection)
        self.pins = np.full((topo.n, 2), np.nan) if pins is None else np.asarray(pins, float)
        self.sq_pin = np.sqrt(np.zeros((topo.n, 2)) if k_pin is None else np.asarray(k_pin, float))
        self.sq_pin = np.where(np.isnan(self.pins), 0.0, self.sq_pin)
        self.Za, self.Zb = rz(topo.arm_a), rz(topo.arm_b)
        self.sq_k = np.sqrt(k_twist)
        self.sq_w = np.sqrt(w_length)
        self.sq_reg = math.sqrt(reg)
        self.t_start = t_start
        self.ext0 = self.evaluate(np.zeros(3 * len(P)))["ext"]

    def frames(self, x: np.ndarray) -> np.ndarray:
        return rodrigues(x.reshape(-1, 3)) @ self.R0

    def evaluate(self, x: np.ndarray, sweeps: int = 3) -> dict[str, np.ndarray]:
        """Folds (deg), twist (deg), vertex distances and required extension (mm) of every bar for the
        rotation vectors ``x``, with ``sweeps`` steps of the vertex-distance fixed point from ``t_start``."""
        t, J = self.topo, self.joints
        R = self.frames(x)
        MA, MB = R[t.node_a] @ self.Za, R[t.node_b] @ self.Zb
        ta, tb = self.t_start
        for _ in range(sweeps):
            va = self.P[t.node_a] + MA[:, :, 0] * (self.a + ta)[:, None]
            vb = self.P[t.node_b] + MB[:, :, 0] * (self.a + tb)[:, None]
            d = vb - va
            dist = np.linalg.norm(d, axis=1)
            u = d / dist[:, None]
            fa, pa, fb, pb, tw = bar_twist(MA, MB, u)
            sa, sb = J.smooth(fa), J.smooth(fb)
            ta, tb = J.vertex(sa), J.vertex(sb)
        flat = self.spacing - 2 * self.a - J.length(sa) - J.length(sb)
        ba, bb = np.einsum("nji,nj->ni", MA, u), np.einsum("nji,nj->ni", MB, -u)
        return {"fa": fa, "fb": fb, "twist": tw, "ta": ta, "tb": tb, "ext": dist - ta - tb - flat,
                "gap_a": J.gap(sa), "gap_b": J.gap(sb), "ba": ba, "bb": bb}

    def _pin_residuals(self, e: dict[str, np.ndarray]) -> np.ndarray:
        """(nb, 4): per end, a pin at 0 -> the bar direction's two components across the arm (sin fold,
        smooth through 0), a pin at f > 0 -> (fold - f) (rad) and 0; free ends 0."""
        out = np.zeros((self.topo.n, 4))
        for k, (b, f) in enumerate(((e["ba"], e["fa"]), (e["bb"], e["fb"]))):
            pin = np.nan_to_num(self.pins[:, k])
            zero = pin == 0.0
            out[:, 2 * k] = np.where(zero, b[:, 1], np.radians(f - pin)) * self.sq_pin[:, k]
            out[:, 2 * k + 1] = np.where(zero, b[:, 2], 0.0) * self.sq_pin[:, k]
        return out.ravel()

    def residuals(self, x: np.ndarray) -> np.ndarray:
        e = self.evaluate(x)
        return np.concatenate([self.sq_k * np.radians(e["twist"]), self.sq_w * (e["ext"] - self.ext0),
                               self._pin_residuals(e), self.sq_reg * x])

    def sparsity(self) -> coo_matrix:
        t = self.topo
        nb, nv = t.n, 3 * len(self.P)
        bar_cols = np.concatenate([3 * t.node_a[:, None] + np.arange(3), 3 * t.node_b[:, None] + np.arange(3)], 1)
        rows = np.concatenate([np.repeat(np.arange(2 * nb), 6), 2 * nb + np.repeat(np.arange(4 * nb), 6),
                               6 * nb + np.arange(nv)])
        pin_cols = np.repeat(bar_cols, 4, axis=0)
        cols = np.concatenate([bar_cols.ravel(), bar_cols.ravel(), pin_cols.ravel(), np.arange(nv)])
        return coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(6 * nb + nv, nv))


def node_colors(n: int, topo: BarTopology) -> np.ndarray:
    """A greedy colouring (deterministic) of the nodes such that no bar joins two of one colour."""
    nbr: list[list[int]] = [[] for _ in range(n)]
    for u, v in zip(topo.node_a.tolist(), topo.node_b.tolist()):
        nbr[u].append(v)
        nbr[v].append(u)
    color = np.full(n, -1, int)
    for u in range(n):
        used = {int(color[v]) for v in nbr[u]}
        c = 0
        while c in used:
            c += 1
        color[u] = c
    return color


@dataclass
class LMResult:
    x: np.ndarray
    cost: float
    iterations: int
    evaluations: int
    converged: bool
    message: str


def levenberg_marquardt(fun: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, pattern: coo_matrix,
                        column_color: np.ndarray, *, max_iterations: int = 50, ftol: float = 1e-10,
                        gtol: float = 1e-10, step: float = 1e-7) -> LMResult:
    """Levenberg-Marquardt (Marquardt's diagonal scaling) with a sparse forward-difference Jacobian on the
    nonzero ``pattern`` (rows x columns): one evaluation per colour of ``column_color`` (columns of one
    colour share no row), each step one sparse direct solve (deterministic)."""
    rows, cols = pattern.row, pattern.col
    colors = int(column_color.max()) + 1 if len(column_color) else 0
    x = np.asarray(x0, float).copy()
    r = fun(x)
    cost = 0.5 * float(r @ r)
    nfev, mu, converged, msg = 1, None, False, "iteration limit"
    it = 0
    for it in range(1, max_iterations + 1):
        vals = np.empty(len(rows))
        for c in range(colors):
            sel = column_color == c
            rp = fun(x + np.where(sel, step, 0.0))
            m = sel[cols]
            vals[m] = (rp[rows[m]] - r[rows[m]]) / step
        nfev += colors
        J = csr_matrix((vals, (rows, cols)), shape=pattern.shape)
        g = J.T @ r
        if np.abs(g).max(initial=0.0) < gtol:
            converged, msg = True, "gradient below tolerance"
            break
        A = (J.T @ J).tocsc()
        d = np.maximum(A.diagonal(), 1e-12 * max(A.diagonal().max(initial=0.0), 1e-300))
        mu = 1e-3 if mu is None else mu
        while True:
            dx = spsolve(A + diags(mu * d, format="csc"), -g)
            r_new = fun(x + dx)
            nfev += 1
            c_new = 0.5 * float(r_new @ r_new)
            if np.isfinite(c_new) and c_new < cost:
                break
            mu *= 4.0
            if mu > 1e12:
                return LMResult(x, cost, it, nfev, True, "no descent step: at a minimum to round-off")
        x, r, old, cost = x + dx, r_new, cost, c_new
        mu = max(mu / 3.0, 1e-12)
        if old - cost <= ftol * old:
            converged, msg = True, "cost change below tolerance"
            break
    return LMResult(x, cost, it, nfev, converged, msg)


def abs_stats(tw: np.ndarray) -> dict[str, float]:
    a = np.abs(np.asarray(tw, float))
    return {"max": float(a.max()) if a.size else 0.0, "rms": float(np.sqrt(np.mean(a**2))) if a.size else 0.0}


def compatible_frames(P: np.ndarray, R0: np.ndarray, topo: BarTopology, a: float, spacing: np.ndarray,
                      profile: Profile, column: str = "real", *,
                      fold_pins: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
                      regularization: float = 1e-4, length_weight: float = 0.0, pin_rounds: int = 0,
                      max_iterations: int = 60, solver: str = "lm") -> CompatResult:
    """Node frames (see the module docs) for node centres ``P`` (n, 3, mm), starting frames ``R0``
    (n, 3, 3) and the bars' flat node-to-node ``spacing`` (mm).

    ``fold_pins(fa, fb)`` (optional) gives, for the ideal folds (deg) at both ends of every bar, the fold
    each end must be held at because no printable joint makes it (NaN: free), e.g. 0 for folds the
    quantizer replaces by a rigid connection; pins are added (and kept) over at most ``pin_rounds`` re-solves.
    ``regularization``: ``lambda`` (dimensionless); ``length_weight``: how much a change of a bar's
    required extension costs, as the deg of twist that cost as much as 0.1 mm (0: extensions are free);
    ``solver``: ``"lm"`` (:func:`levenberg_marquardt`) or ``"trf"`` (scipy's)."""
    t0, c0 = time.perf_counter(), time.process_time()
    n, nb = len(P), topo.n
    joints = IdealJoints(profile, column)
    zero = np.zeros(nb)
    e0 = _Problem(P, R0, topo, a, spacing, joints, np.ones(nb), zero, 0.0, (zero, zero)).evaluate(np.zeros(3 * n), 8)
    kt_joint = fold_torsion_stiffness(profile, np.stack([e0["gap_a"], e0["gap_b"]], 1))
    k_twist = 1.0 / (1.0 / kt_joint[:, 0] + 1.0 / kt_joint[:, 1])
    k_ref = float(np.median(k_twist)) if nb else 1.0
    w_length = k_twist * (math.radians(length_weight) / 0.1) ** 2
    k_pin = np.broadcast_to(fold_hinge_stiffness(profile, np.zeros(1)), (nb, 2))
    pins = np.full((nb, 2), np.nan)
    x = np.zeros(3 * n)
    rounds = []
    for k in range(pin_rounds + 1):
        prob = _Problem(P, R0, topo, a, spacing, joints, k_twist, w_length, regularization * k_ref,
                        (e0["ta"], e0["tb"]), pins, k_pin)
        cost0 = 0.5 * float(np.sum(prob.residuals(x) ** 2))
        sol = _solve(prob, x, n, topo, solver, max_iterations)
        x = sol.x
        e1 = prob.evaluate(x, sweeps=8)
        rounds.append({"pins": int(np.count_nonzero(~np.isnan(pins))), "iterations": sol.iterations,
                       "evaluations": sol.evaluations, "converged": sol.converged, "message": sol.message,
                       "cost_start_Nmm": cost0, "cost_Nmm": sol.cost})
        if fold_pins is None or k == pin_rounds:
            break
        new = np.asarray(fold_pins(e1["fa"], e1["fb"]), float)
        add = np.isnan(pins) & ~np.isnan(new)
        if not add.any():
            break
        pins = np.where(add, new, pins)
    r = prob.residuals(x)
    gaps = np.stack([e1["gap_a"], e1["gap_b"]], 1)
    kh, kt = fold_hinge_stiffness(profile, gaps), fold_torsion_stiffness(profile, gaps)
    pinned = ~np.isnan(pins)
    pin_err = np.abs(np.stack([e1["fa"], e1["fb"]], 1) - np.nan_to_num(pins))[pinned]
    record = {
        "method": "sparse nonlinear least squares over node rotation vectors (world frame, from the "
                  "surface-normal frames): " + ("Levenberg-Marquardt, sparse direct solves" if solver == "lm" else
                                                "scipy least_squares trf") +
                  ", finite differences on the sparsity pattern; residuals: bar twist x sqrt(fold-strip torsion "
                  "stiffness), change of the required bar extension, unprintable folds pinned to the printable "
                  "ones x sqrt(hinge stiffness), regulariser",
        "variables": int(3 * n), "residuals": int(6 * nb + 3 * n), "regularization": regularization,
        "length_weight_deg_per_0.1mm": length_weight, "k_ref_Nmm_per_rad": k_ref,
        "torsion_over_hinge_stiffness": float(np.median(kt / kh)) if kh.size else 0.0,
        "rounds": rounds, "iterations": int(sum(q["iterations"] for q in rounds)),
        "evaluations": int(sum(q["evaluations"] for q in rounds)),
        "converged": bool(rounds[-1]["converged"]),
        "cost_start_Nmm": rounds[0]["cost_start_Nmm"], "cost_Nmm": float(rounds[-1]["cost_Nmm"]),
        "cost_twist_Nmm": 0.5 * float(np.sum(r[:nb] ** 2)),
        "cost_length_Nmm": 0.5 * float(np.sum(r[nb:2 * nb] ** 2)),
        "cost_pins_Nmm": 0.5 * float(np.sum(r[2 * nb:6 * nb] ** 2)),
        "pinned_folds": int(pinned.sum()), "pinned_fold_error_deg": abs_stats(pin_err),
        "twist_before_deg": abs_stats(e0["twist"]), "twist_after_deg": abs_stats(e1["twist"]),
        "extension_change_mm": abs_stats(e1["ext"] - e0["ext"]),
        "node_rotation_deg": abs_stats(np.degrees(np.linalg.norm(x.reshape(-1, 3), axis=1))),
        "seconds": time.perf_counter() - t0, "cpu_seconds": time.process_time() - c0,
    }
    return CompatResult(prob.frames(x), record)


def _solve(prob: _Problem, x0: np.ndarray, n: int, topo: BarTopology, solver: str, max_iterations: int) -> LMResult:
    if solver == "trf":
        sol = least_squares(prob.residuals, x0, jac_sparsity=prob.sparsity(), method="trf", x_scale=1.0,
                            xtol=1e-10, ftol=1e-8, gtol=1e-10, max_nfev=max_iterations)
        return LMResult(sol.x, float(sol.cost), int(sol.nfev), int(sol.nfev), sol.status > 0, str(sol.message))
    if solver != "lm":
        raise ParameterError("solver", solver, "must be 'lm' or 'trf'")
    colour = (3 * node_colors(n, topo)[:, None] + np.arange(3)).ravel()
    return levenberg_marquardt(prob.residuals, x0, prob.sparsity(), colour, max_iterations=max_iterations)
