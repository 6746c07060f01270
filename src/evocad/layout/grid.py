"""Grid layouts: rigid cross nodes, a fold joint on every node arm, bars (with stretch) between.

Flat print: node ``(i, j)`` at the flat grid point, arms along +-X/+-Y of length ``a``; on each arm a fold
joint (printed straight); between two joints a bar section, which holds a stretch primitive in its middle
when the bar must lengthen.

Activated (ideal): each node sits on its aligned target point.  Its frame starts from the surface normal and
the best in-plane fit to its neighbours (:func:`node_frames`) and is then turned so that the hinges need no
bar twist (:mod:`evocad.layout.compat`, "compatibility before quantization"; ``compatibility=False`` keeps
the normal-following frames; the optimizer's record is ``meta["optimizer"]["compatibility"]``).  A joint's *virtual vertex* (where the axes of its two sides meet)
lies on its arm at ``a + t`` from the node centre, ``t`` the joint's vertex distance at its fold.  The bar
runs between the two virtual vertices of its joints; each joint is the hinge taking its arm direction to
the bar direction, which fixes its fold and plane rotation.  ``t`` depends on the fold, so these are
iterated to a fixed point (machine precision in a few steps).  The bar's rigid length between the joint
flanges follows, and the required stretch is that minus the printed section length.  Rigid round bars
cannot twist: the rotation about the bar axis that the node frames still imply is carried as ``twist_deg``
(a residual, and a warning above ``twist_warning``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..align.grid import SurfaceAlignment
from ..profile import Profile
from ..physics import fold_and_plane, ideal_gap, ideal_offset, pose4 as _m4, rx4 as _rx4, rz, rz4 as _rz4
from ..physics import fold_vertex_distance as vertex_distances, tx4 as _tx
from .compat import BarTopology, bar_twist, compatible_frames, abs_stats
from .model import Issue, Joint, Layout, LayoutBody
from .quantize import Quantizer

__all__ = ["solve_grid"]

_ARM = {(1, 0): 0.0, (0, 1): 90.0, (-1, 0): 180.0, (0, -1): 270.0}


def default_node_arm(p: Profile) -> float:
    """Node centre to joint flange (mm): clears the hub and keeps the biggest stopper flanges of
    perpendicular arms apart (their rims would meet below ``D_max / 2``)."""
    return max(p.bar.node_diameter / 2, p.fold.max_stopper_diameter / 2) + 2 * p.resolution


def node_frames(al: SurfaceAlignment) -> np.ndarray:
    """(ny+1, nx+1, 3, 3) node frames: normal = surface normal; in-plane rotation fitted to neighbours."""
    p, n = al.points, al.normals
    ny, nx = p.shape[0] - 1, p.shape[1] - 1
    out = np.zeros((ny + 1, nx + 1, 3, 3))
    for j in range(ny + 1):
        for i in range(nx + 1):
            nn = n[j, i]
            tx = p[j, min(i + 1, nx)] - p[j, max(i - 1, 0)]
            tx = tx - nn * (tx @ nn)
            tx /= np.linalg.norm(tx)
            ty = np.cross(nn, tx)
            s = c = 0.0
            for (di, dj), alpha in _ARM.items():
                ii, jj = i + di, j + dj
                if 0 <= ii <= nx and 0 <= jj <= ny:
                    d = p[jj, ii] - p[j, i]
                    th = math.atan2(d @ ty, d @ tx)
                    a = math.radians(alpha)
                    s += math.sin(th - a)
                    c += math.cos(th - a)
            g = math.atan2(s, c)
            ex = math.cos(g) * tx + math.sin(g) * ty
            ey = np.cross(nn, ex)
            out[j, i] = np.stack([ex, ey, nn], axis=1)
    return out


@dataclass
class _Bars:
    """Every bar of the grid with its two end nodes and arms: x-bars first, then y-bars."""

    jA: np.ndarray
    iA: np.ndarray
    jB: np.ndarray
    iB: np.ndarray
    armA: np.ndarray  # deg, arm direction at node A (local XY)
    armB: np.ndarray
    spacing: np.ndarray  # mm, flat node-to-node distance
    MA: np.ndarray  # (nb, 3, 3) arm frames at A (activated)
    MB: np.ndarray
    NA: np.ndarray  # (nb, 3) activated node centres
    NB: np.ndarray

    @property
    def n(self) -> int:
        return len(self.jA)

    @property
    def eA(self) -> np.ndarray:
        return self.MA[:, :, 0]

    @property
    def eB(self) -> np.ndarray:
        return self.MB[:, :, 0]


@dataclass
class _IdealBars:
    """The ideal (continuous) joints at both ends of every bar and what the bar must do between them."""

    fa: np.ndarray  # fold (deg) and plane rotation (deg) at A and B
    pa: np.ndarray
    fb: np.ndarray
    pb: np.ndarray
    ga: np.ndarray  # stopper distance (mm) and calibrated offset (mm)
    gb: np.ndarray
    oa: np.ndarray
    ob: np.ndarray
    la: np.ndarray  # joint length (mm)
    lb: np.ndarray
    act: np.ndarray  # activated rigid length between the joint flanges (mm)
    flat: np.ndarray  # printed section length (mm)
    ext: np.ndarray  # required extension (mm)
    twist: np.ndarray  # bar twist the node frames imply (deg)


@dataclass
class _QuantBars:
    """The quantized joints of every bar and the section and stretch left between them."""

    chA: list
    chB: list
    fa: np.ndarray  # realized folds (deg)
    fb: np.ndarray
    la: np.ndarray  # realized joint lengths (mm)
    lb: np.ndarray
    flat: np.ndarray  # printed section (mm)
    ext: np.ndarray  # required extension of the quantized structure (mm)


def _grid_bars(al: SurfaceAlignment, R: np.ndarray) -> _Bars:
    """Bars along x (rows) then along y (columns), with their arm frames on the aligned nodes."""
    grid = al.grid
    nx, ny = grid.cells
    sx, sy = grid.spacing
    bars = []  # (jA, iA, jB, iB, armA, armB, spacing)
    for j in range(ny + 1):
        for i in range(nx):
            bars.append((j, i, j, i + 1, 0.0, 180.0, sx))
    for j in range(ny):
        for i in range(nx + 1):
            bars.append((j, i, j + 1, i, 90.0, 270.0, sy))
    jA = np.array([b[0] for b in bars]); iA = np.array([b[1] for b in bars])
    jB = np.array([b[2] for b in bars]); iB = np.array([b[3] for b in bars])
    armA = np.array([b[4] for b in bars]); armB = np.array([b[5] for b in bars])
    spacing = np.array([b[6] for b in bars])
    P = al.points
    return _Bars(jA, iA, jB, iB, armA, armB, spacing, R[jA, iA] @ rz(armA), R[jB, iB] @ rz(armB), P[jA, iA],
                 P[jB, iB])


def _hinges(bars: _Bars, a: float, t_a: np.ndarray, t_b: np.ndarray):
    """Vertex-to-vertex distance, direction and both hinges (fold, plane) for vertex distances t_a, t_b."""
    va = bars.NA + bars.eA * (a + t_a)[:, None]
    vb = bars.NB + bars.eB * (a + t_b)[:, None]
    dvec = vb - va
    dist = np.linalg.norm(dvec, axis=1)
    u = dvec / dist[:, None]
    fa, pa = fold_and_plane(np.einsum("nji,nj->ni", bars.MA, u))
    fb, pb = fold_and_plane(np.einsum("nji,nj->ni", bars.MB, -u))
    return dist, u, fa, pa, fb, pb


def _topology(al: SurfaceAlignment, bars: _Bars) -> BarTopology:
    """The grid's bars as flat node indices (row-major ``j * (nx + 1) + i``) and arm directions."""
    w = al.grid.cells[0] + 1
    return BarTopology(bars.jA * w + bars.iA, bars.jB * w + bars.iB, bars.armA, bars.armB)


def compatible_node_frames(al: SurfaceAlignment, p: Profile, a: float, column: str = "real",
                           R0: np.ndarray | None = None, **options) -> tuple[np.ndarray, dict]:
    """Node frames (ny+1, nx+1, 3, 3) whose hinges need as little bar twist as possible
    (:func:`evocad.layout.compat.compatible_frames`, from the normal-following :func:`node_frames`), and
    the optimizer's record (``options`` go to it)."""
    R0 = node_frames(al) if R0 is None else R0
    bars = _grid_bars(al, R0)
    q = Quantizer(p, column)

    def pins(fa: np.ndarray, fb: np.ndarray) -> np.ndarray:
        """Folds below the smallest printable one: held at what the quantizer makes of them (0: a rigid
        connection, else its smallest joint's stop)."""
        f = np.stack([fa, fb], 1)
        out = np.full(f.shape, np.nan)
        for idx in zip(*np.nonzero(f < q.min_fold)):
            out[idx] = q.fold(float(f[idx])).fold
        return out

    res = compatible_frames(al.points.reshape(-1, 3), R0.reshape(-1, 3, 3), _topology(al, bars), a, bars.spacing,
                            p, column, fold_pins=pins, **options)
    return res.frames.reshape(R0.shape), res.record


def _ideal_bars(bars: _Bars, p: Profile, a: float, column: str) -> _IdealBars:
    """The ideal joints: vertex distances and hinges iterated to their fixed point, then the bar's
    required length, extension and twist."""
    f = p.fold
    d, K = f.stopper_thickness, f.gaps
    t_a = np.full(bars.n, d + 0.0)
    t_b = np.full(bars.n, d + 0.0)
    for _ in range(50):
        dist, u, fa, pa, fb, pb = _hinges(bars, a, t_a, t_b)
        ga, gb = ideal_gap(p, fa, column), ideal_gap(p, fb, column)
        oa, ob = ideal_offset(p, np.maximum(ga, 1e-9), column), ideal_offset(p, np.maximum(gb, 1e-9), column)
        na = vertex_distances(ga, oa, d, K, fa)
        nb_ = vertex_distances(gb, ob, d, K, fb)
        change = max(np.abs(na - t_a).max(), np.abs(nb_ - t_b).max())
        t_a, t_b = na, nb_
        if change < 1e-13:
            break
    dist, u, fa, pa, fb, pb = _hinges(bars, a, t_a, t_b)
    la_id = (K + 1) * d + K * ga
    lb_id = (K + 1) * d + K * gb
    act_ideal = dist - t_a - t_b
    flat_ideal = bars.spacing - 2 * a - la_id - lb_id
    twist = bar_twist(bars.MA, bars.MB, u)[4]  # the bar twist the two hinges imply
    return _IdealBars(fa, pa, fb, pb, ga, gb, oa, ob, la_id, lb_id, act_ideal, flat_ideal, act_ideal - flat_ideal,
                      twist)


def _quantized_bars(bars: _Bars, ideal: _IdealBars, q: Quantizer, p: Profile, a: float) -> _QuantBars:
    """Printable joints for the ideal folds, and the bar section and stretch they leave."""
    d, K = p.fold.stopper_thickness, p.fold.gaps
    chA = [q.fold(x, plane=psi) for x, psi in zip(ideal.fa, ideal.pa)]  # direction +1: the plane is effective
    chB = [q.fold(x, plane=psi) for x, psi in zip(ideal.fb, ideal.pb)]
    fa_q = np.array([c.fold for c in chA]); fb_q = np.array([c.fold for c in chB])

    def t_of(ch, fold):
        out = np.zeros(len(ch))
        length = np.zeros(len(ch))
        for k, c in enumerate(ch):
            if c.primitive is None:
                continue
            pr = c.primitive
            out[k] = vertex_distances(np.array(pr["gap_mm"]), np.array(pr["offset_mm"]), d, K,
                                      np.array(fold[k]))
            length[k] = pr["length_mm"]
        return out, length

    ta_q, la_q = t_of(chA, fa_q)
    tb_q, lb_q = t_of(chB, fb_q)
    va_q = bars.NA + bars.eA * (a + ta_q)[:, None]
    vb_q = bars.NB + bars.eB * (a + tb_q)[:, None]
    act_q = np.linalg.norm(vb_q - va_q, axis=1) - ta_q - tb_q
    flat_q = bars.spacing - 2 * a - la_q - lb_q
    return _QuantBars(chA, chB, fa_q, fb_q, la_q, lb_q, flat_q, act_q - flat_q)


def _node_bodies(al: SurfaceAlignment, R: np.ndarray, a: float) -> list[LayoutBody]:
    grid = al.grid
    nx, ny = grid.cells
    out = []
    for j in range(ny + 1):
        for i in range(nx + 1):
            arms = tuple(alpha for (di, dj), alpha in _ARM.items() if 0 <= i + di <= nx and 0 <= j + dj <= ny)
            out.append(LayoutBody(_node_id(j, i), "node", _m4(np.eye(3), np.array([grid.X[i], grid.Y[j], 0.0])),
                                  _m4(R[j, i], al.points[j, i]), arms=arms, arm_length=a, grid_index=(i, j)))
    return out


def _node_id(j: int, i: int) -> str:
    return f"n{i}_{j}"


@dataclass
class _BarContext:
    """What every bar's build step shares."""

    p: Profile
    q: Quantizer
    a: float
    shrink_tolerance: float
    twist_warning: float
    min_piece: float
    ring_limit: float
    flat_node: dict
    targ_node: dict


def _bar_stretch(k: int, bid: str, sec: float, need: float, spacing: float, c: _BarContext, issues: list[Issue]):
    """The bar's printable section (mm) and stretch choice (None: none), with their issues."""
    if sec < c.min_piece:
        issues.append(Issue("infeasible", bid, "cell-too-small",
                            f"bar section is {sec:.3f} mm between its joints; cells must be at least "
                            f"{spacing - sec + c.min_piece:.3f} mm for these joints", float(sec)))
        sec = max(sec, c.min_piece)
    choice = None
    if need < -c.shrink_tolerance:
        issues.append(Issue("infeasible", bid, "shrink",
                            f"would have to shrink by {-need:.3f} mm; the material only swells", float(need)))
    elif need >= c.q.linear_step / 2:
        choice = c.q.stretch(need, sec - 2 * c.min_piece, c.ring_limit)
        if choice.problem:
            issues.append(Issue("infeasible", bid, "stretch", choice.problem, float(need)))
        if choice.primitive is None:
            choice = None
    # below half a linear step: carried as a residual
    return sec, choice


def _build_bar(k: int, bars: _Bars, ideal: _IdealBars, qb: _QuantBars, c: _BarContext, issues: list[Issue]):
    """Bodies (one bar, or two pieces around a stretch primitive), joints and bar info of bar ``k``."""
    p, a, f = c.p, c.a, c.p.fold
    bid = f"b{k}"
    A, B = _node_id(bars.jA[k], bars.iA[k]), _node_id(bars.jB[k], bars.iB[k])
    anchorA = _rz4(bars.armA[k]) @ _tx(a)
    anchorB = _rz4(bars.armB[k]) @ _tx(a)
    need = qb.ext[k]
    sec, choice = _bar_stretch(k, bid, qb.flat[k], need, bars.spacing[k], c, issues)
    # joint A (node A -> first piece)
    ja = Joint(f"j{k}a", "fold", A, bid + ("a" if choice else ""), anchorA, np.eye(4),
               fold_required=float(ideal.fa[k]), fold_realized=float(qb.fa[k]), plane_rotation=float(ideal.pa[k]),
               direction=1,
               ideal={"gap_mm": float(ideal.ga[k]), "diameter_mm": f.stopper_diameter, "offset_mm": float(ideal.oa[k])},
               primitive=qb.chA[k].primitive, printed_length=float(qb.la[k]), ideal_length=float(ideal.la[k]),
               calibrated=qb.chA[k].calibrated)
    bar_flat0 = c.flat_node[A] @ anchorA @ _tx(qb.la[k])
    bar_targ0 = c.targ_node[A] @ anchorA @ ja.transform(1.0, p, "ideal")
    if choice is None:
        pieces = [LayoutBody(bid, "bar", bar_flat0, bar_targ0, length=float(sec), ideal_length=float(ideal.act[k]))]
        far = pieces[0]
        stretch_j = None
        ideal_far_len = ideal.act[k]
    else:
        plen = choice.printed_length
        half = (sec - plen) / 2
        pa_body = LayoutBody(bid + "a", "bar", bar_flat0, bar_targ0, length=float(half))
        pb_flat = bar_flat0 @ _tx(half + plen)
        stretch_j = Joint(f"s{k}", "stretch", pa_body.id, bid + "b", _tx(half), np.eye(4),
                          primitive=choice.primitive, extension_required=float(ideal.ext[k] + 0.0),
                          extension_realized=float(choice.extension), printed_length=float(plen),
                          ideal_length=float(ideal.flat[k] - 2 * half))
        pb_targ = bar_targ0 @ _tx(half) @ stretch_j.transform(1.0, p, "ideal")
        pb_body = LayoutBody(bid + "b", "bar", pb_flat, pb_targ, length=float(half))
        pieces = [pa_body, pb_body]
        far = pb_body
        ideal_far_len = far.length
    anchor_far = _tx(far.length) @ _rz4(180.0)
    anchor_far_ideal = _tx(ideal_far_len) @ _rx4(ideal.twist[k]) @ _rz4(180.0)
    jb = Joint(f"j{k}b", "fold", B, far.id, anchorB, anchor_far, anchor_b_ideal=anchor_far_ideal,
               fold_required=float(ideal.fb[k]), fold_realized=float(qb.fb[k]), plane_rotation=float(ideal.pb[k]),
               direction=1,
               ideal={"gap_mm": float(ideal.gb[k]), "diameter_mm": f.stopper_diameter, "offset_mm": float(ideal.ob[k])},
               primitive=qb.chB[k].primitive, printed_length=float(qb.lb[k]), ideal_length=float(ideal.lb[k]),
               calibrated=qb.chB[k].calibrated)
    if stretch_j is None and abs(ideal.ext[k]) > 0:
        ja.meta["bar_extension_required_mm"] = float(ideal.ext[k])
    joints = [ja] + ([stretch_j] if stretch_j is not None else []) + [jb]
    _joint_issues(((qb.chA[k], ja), (qb.chB[k], jb)), issues)
    if abs(ideal.twist[k]) > c.twist_warning:
        issues.append(Issue("warning", bid, "twist", f"the node frames imply a {ideal.twist[k]:.2f} deg twist the "
                            "round bar cannot take; the joints must absorb it", float(ideal.twist[k])))
    info = {"bar": bid, "twist_deg": float(ideal.twist[k]), "extension_required_mm": float(need),
            "extension_ideal_mm": float(ideal.ext[k]),
            "extension_realized_mm": float(choice.extension) if choice else 0.0, "section_mm": float(sec)}
    return pieces, joints, info


def _joint_issues(pairs, issues: list[Issue]) -> None:
    for ch, jj in pairs:
        if ch.problem:
            issues.append(Issue("infeasible", jj.id, "fold", ch.problem, jj.fold_required))
        if ch.primitive is not None and not ch.calibrated:
            issues.append(Issue("uncalibrated", jj.id, "extrapolated",
                                f"{180 - jj.fold_realized:.2f} deg between bars lies outside the calibrated "
                                f"range; built from the geometric model", jj.fold_realized))


def solve_grid(al: SurfaceAlignment, profile: Profile, *, node_arm: float | None = None, stretch: str = "auto",
               shrink_tolerance: float = 0.05, column: str = "real", twist_warning: float = 2.0,
               name: str = "grid", compatibility: bool = True, compat_options: dict | None = None) -> Layout:
    """The grid layout of an aligned surface (see the module docs): nodes on the aligned points, node
    frames that need no bar twist (``compatibility``; else the normal-following ones), ideal joints by the
    vertex fixed point, quantized joints and stretch primitives, bodies and joints.  ``compat_options`` go
    to :func:`evocad.layout.compat.compatible_frames`; the optimizer's record is ``meta["optimizer"]``."""
    p = profile
    grid = al.grid
    nx, ny = grid.cells
    sx, sy = grid.spacing
    # default arm: the largest stopper flange on one arm must clear the flanges on the perpendicular arms
    a = default_node_arm(p) if node_arm is None else float(node_arm)
    q = Quantizer(p, column, stretch)
    issues: list[Issue] = []
    R = node_frames(al)
    optimizer: dict = {}
    if compatibility:
        R, optimizer["compatibility"] = compatible_node_frames(al, p, a, column, R, **(compat_options or {}))
    bars = _grid_bars(al, R)
    ideal = _ideal_bars(bars, p, a, column)
    if compatibility:  # the layout's own (exact) fixed point, not the optimizer's tabulated joints
        optimizer["compatibility"]["twist_after_deg"] = abs_stats(ideal.twist)
    qb = _quantized_bars(bars, ideal, q, p, a)
    bodies = _node_bodies(al, R, a)
    ctx = _BarContext(p, q, a, shrink_tolerance, twist_warning, 2 * p.resolution,
                      0.5 * min(sx, sy) / math.sqrt(2) - p.bar.diameter / 2,
                      {b.id: b.flat for b in bodies}, {b.id: b.target for b in bodies})
    joints: list[Joint] = []
    bar_info = []
    for k in range(bars.n):
        pieces, bar_joints, info = _build_bar(k, bars, ideal, qb, ctx, issues)
        bodies.extend(pieces)
        joints.extend(bar_joints)
        bar_info.append(info)
    centre = _node_id(ny // 2, nx // 2)
    tree = _comb_order(nx, ny, joints, _node_id)
    return Layout(name, "grid", al.method, p, bodies, joints, issues,
                  target_points=al.points.reshape(-1, 3),
                  point_bodies=[_node_id(j, i) for j in range(ny + 1) for i in range(nx + 1)],
                  alignment=al.summary(),
                  meta={"root": centre, "tree": tree, "grid": {"size_mm": list(grid.size), "cells": list(grid.cells)},
                        "node_arm_mm": a, "bars": bar_info,
                        "twist_max_deg": float(np.abs(ideal.twist).max()) if bars.n else 0.0,
                        "twist_rms_deg": float(np.sqrt(np.mean(ideal.twist**2))) if bars.n else 0.0,
                        "optimizer": optimizer})


def _comb_order(nx: int, ny: int, joints: list[Joint], node_id) -> list[str]:
    """Joint ids for a comb spanning tree from the centre node: its column, then each row outward."""
    # group every joint of a bar together (fold A, stretch, fold B) in chain order
    chain: dict[str, list[str]] = {}
    for j in joints:
        key = j.id[1:].rstrip("ab")
        chain.setdefault(key, []).append(j.id)
    order: list[str] = []
    ic, jc = nx // 2, ny // 2
    # bar index helpers: x-bars first then y-bars (as built)
    def xbar(j, i):  # between (i, j) and (i+1, j)
        return str(j * nx + i)

    def ybar(j, i):  # between (i, j) and (i, j+1)
        return str((ny + 1) * nx + j * (nx + 1) + i)

    def add_bar(k: str, reverse: bool) -> None:
        ids = chain[k]
        # chain is [j{k}a, s{k}?, j{k}b]; traversal direction does not matter for FK (both ways handled)
        order.extend(reversed(ids) if reverse else ids)

    for j in range(jc, ny):
        add_bar(ybar(j, ic), False)
    for j in range(jc - 1, -1, -1):
        add_bar(ybar(j, ic), True)
    for j in range(ny + 1):
        for i in range(ic, nx):
            add_bar(xbar(j, i), False)
        for i in range(ic - 1, -1, -1):
            add_bar(xbar(j, i), True)
    return order
