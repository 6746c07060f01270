"""Grid layouts: rigid cross nodes, a fold joint on every node arm, bars (with stretch) between.

Flat print: node ``(i, j)`` at the flat grid point, arms along +-X/+-Y of length ``a``; on each arm a fold
joint (printed straight); between two joints a bar section, which holds a stretch primitive in its middle
when the bar must lengthen.

Activated (ideal): each node sits on its aligned target point with its frame from the surface normal and
the best in-plane fit to its neighbours.  A joint's *virtual vertex* (where the axes of its two sides meet)
lies on its arm at ``a + t`` from the node centre, ``t`` the joint's vertex distance at its fold.  The bar
runs between the two virtual vertices of its joints; each joint is the hinge taking its arm direction to
the bar direction, which fixes its fold and plane rotation.  ``t`` depends on the fold, so these are
iterated to a fixed point (machine precision in a few steps).  The bar's rigid length between the joint
flanges follows, and the required stretch is that minus the printed section length.  Rigid round bars
cannot twist: the small rotation about the bar axis that two independently chosen node frames imply is
carried as ``twist_deg`` (a residual, and a warning above ``twist_warning``).
"""

from __future__ import annotations

import math

import numpy as np

from ..align.grid import SurfaceAlignment
from ..profile import Profile
from ..physics import fold_and_plane, hinge_rotation, ideal_gap, ideal_offset, pose4 as _m4, rx4 as _rx4, rz, rz4 as _rz4
from ..physics import fold_vertex_distance as vertex_distances, tx4 as _tx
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


def solve_grid(al: SurfaceAlignment, profile: Profile, *, node_arm: float | None = None, stretch: str = "auto",
               shrink_tolerance: float = 0.05, column: str = "real", twist_warning: float = 2.0,
               name: str = "grid") -> Layout:
    p = profile
    f = p.fold
    grid = al.grid
    nx, ny = grid.cells
    X, Y = grid.X, grid.Y
    sx, sy = grid.spacing
    # default arm: the largest stopper flange on one arm must clear the flanges on the perpendicular arms
    a = default_node_arm(p) if node_arm is None else float(node_arm)
    d, K = f.stopper_thickness, f.gaps
    q = Quantizer(p, column, stretch)
    issues: list[Issue] = []

    R = node_frames(al)
    P = al.points

    # ---- bars and their two end joints ---------------------------------------------------------------
    bars = []  # (jA, iA, jB, iB, armA, armB, spacing)
    for j in range(ny + 1):
        for i in range(nx):
            bars.append((j, i, j, i + 1, 0.0, 180.0, sx))
    for j in range(ny):
        for i in range(nx + 1):
            bars.append((j, i, j + 1, i, 90.0, 270.0, sy))
    nb = len(bars)
    jA = np.array([b[0] for b in bars]); iA = np.array([b[1] for b in bars])
    jB = np.array([b[2] for b in bars]); iB = np.array([b[3] for b in bars])
    armA = np.array([b[4] for b in bars]); armB = np.array([b[5] for b in bars])
    spacing = np.array([b[6] for b in bars])

    MA = R[jA, iA] @ rz(armA)  # (nb,3,3) arm frames at A
    MB = R[jB, iB] @ rz(armB)
    NA, NB = P[jA, iA], P[jB, iB]
    eA, eB = MA[:, :, 0], MB[:, :, 0]

    def solve_vertices(t_a: np.ndarray, t_b: np.ndarray):
        va = NA + eA * (a + t_a)[:, None]
        vb = NB + eB * (a + t_b)[:, None]
        dvec = vb - va
        dist = np.linalg.norm(dvec, axis=1)
        u = dvec / dist[:, None]
        fa, pa = fold_and_plane(np.einsum("nji,nj->ni", MA, u))
        fb, pb = fold_and_plane(np.einsum("nji,nj->ni", MB, -u))
        return dist, u, fa, pa, fb, pb

    # ideal fixed point
    t_a = np.full(nb, d + 0.0)
    t_b = np.full(nb, d + 0.0)
    for it in range(50):
        dist, u, fa, pa, fb, pb = solve_vertices(t_a, t_b)
        ga, gb = ideal_gap(p, fa, column), ideal_gap(p, fb, column)
        oa, ob = ideal_offset(p, np.maximum(ga, 1e-9), column), ideal_offset(p, np.maximum(gb, 1e-9), column)
        na = vertex_distances(ga, oa, d, K, fa)
        nb_ = vertex_distances(gb, ob, d, K, fb)
        change = max(np.abs(na - t_a).max(), np.abs(nb_ - t_b).max())
        t_a, t_b = na, nb_
        if change < 1e-13:
            break
    dist, u, fa, pa, fb, pb = solve_vertices(t_a, t_b)
    la_id = (K + 1) * d + K * ga
    lb_id = (K + 1) * d + K * gb
    act_ideal = dist - t_a - t_b
    flat_ideal = spacing - 2 * a - la_id - lb_id
    ext_ideal = act_ideal - flat_ideal
    # bar twist implied by the two hinges
    HA = MA @ hinge_rotation(fa, pa)
    HB = MB @ hinge_rotation(fb, pb)
    flip = rz(180.0)
    Q = np.einsum("nji,njk->nik", HA, HB) @ flip.T
    twist = np.degrees(np.arctan2(Q[:, 2, 1], Q[:, 1, 1]))

    # ---- quantize ------------------------------------------------------------------------------------
    chA = [q.fold(x) for x in fa]
    chB = [q.fold(x) for x in fb]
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
    va_q = NA + eA * (a + ta_q)[:, None]
    vb_q = NB + eB * (a + tb_q)[:, None]
    act_q = np.linalg.norm(vb_q - va_q, axis=1) - ta_q - tb_q
    flat_q = spacing - 2 * a - la_q - lb_q
    ext_q = act_q - flat_q
    min_piece = 2 * p.resolution
    ring_limit = 0.5 * min(sx, sy) / math.sqrt(2) - p.bar.diameter / 2

    # ---- bodies ----------------------------------------------------------------------------------------
    bodies: list[LayoutBody] = []
    joints: list[Joint] = []
    node_id = lambda j, i: f"n{i}_{j}"  # noqa: E731
    for j in range(ny + 1):
        for i in range(nx + 1):
            arms = tuple(alpha for (di, dj), alpha in _ARM.items() if 0 <= i + di <= nx and 0 <= j + dj <= ny)
            bodies.append(LayoutBody(node_id(j, i), "node", _m4(np.eye(3), np.array([X[i], Y[j], 0.0])),
                                     _m4(R[j, i], P[j, i]), arms=arms, arm_length=a, grid_index=(i, j)))
    flat_node = {b.id: b.flat for b in bodies}
    targ_node = {b.id: b.target for b in bodies}

    bar_info = []
    for k in range(nb):
        bid = f"b{k}"
        A, B = node_id(jA[k], iA[k]), node_id(jB[k], iB[k])
        anchorA = _rz4(armA[k]) @ _tx(a)
        anchorB = _rz4(armB[k]) @ _tx(a)
        sec = flat_q[k]
        if sec < min_piece:
            issues.append(Issue("infeasible", bid, "cell-too-small",
                                f"bar section is {sec:.3f} mm between its joints; cells must be at least "
                                f"{spacing[k] - sec + min_piece:.3f} mm for these joints", float(sec)))
            sec = max(sec, min_piece)
        # stretch
        need = ext_q[k]
        choice = None
        if need < -shrink_tolerance:
            issues.append(Issue("infeasible", bid, "shrink",
                                f"would have to shrink by {-need:.3f} mm; the material only swells", float(need)))
        elif need >= q.linear_step / 2:
            choice = q.stretch(need, sec - 2 * min_piece, ring_limit)
            if choice.problem:
                issues.append(Issue("infeasible", bid, "stretch", choice.problem, float(need)))
            if choice.primitive is None:
                choice = None
        elif abs(need) > 1e-9:
            pass  # below half a linear step: carried as a residual
        # joint A (node A -> first piece)
        ja = Joint(f"j{k}a", "fold", A, bid + ("a" if choice else ""), anchorA, np.eye(4),
                   fold_required=float(fa[k]), fold_realized=float(fa_q[k]), plane_rotation=float(pa[k]), direction=1,
                   ideal={"gap_mm": float(ga[k]), "diameter_mm": f.stopper_diameter, "offset_mm": float(oa[k])},
                   primitive=chA[k].primitive, printed_length=float(la_q[k]), ideal_length=float(la_id[k]),
                   calibrated=chA[k].calibrated)
        # bodies: one bar, or two pieces around the stretch primitive
        bar_flat0 = flat_node[A] @ anchorA @ _tx(la_q[k])
        bar_targ0 = targ_node[A] @ anchorA @ ja.transform(1.0, p, "ideal")
        if choice is None:
            pieces = [LayoutBody(bid, "bar", bar_flat0, bar_targ0, length=float(sec), ideal_length=float(act_ideal[k]))]
            far = pieces[0]
            stretch_j = None
        else:
            plen = choice.printed_length
            half = (sec - plen) / 2
            pa_body = LayoutBody(bid + "a", "bar", bar_flat0, bar_targ0, length=float(half))
            pb_flat = bar_flat0 @ _tx(half + plen)
            stretch_j = Joint(f"s{k}", "stretch", pa_body.id, bid + "b", _tx(half), np.eye(4),
                              primitive=choice.primitive, extension_required=float(ext_ideal[k] + 0.0),
                              extension_realized=float(choice.extension), printed_length=float(plen),
                              ideal_length=float(flat_ideal[k] - 2 * half))
            pb_targ = bar_targ0 @ _tx(half) @ stretch_j.transform(1.0, p, "ideal")
            pb_body = LayoutBody(bid + "b", "bar", pb_flat, pb_targ, length=float(half))
            pieces = [pa_body, pb_body]
            far = pb_body
        if stretch_j is None:
            ideal_far_len = act_ideal[k]
        else:
            ideal_far_len = far.length
        anchor_far = _tx(far.length) @ _rz4(180.0)
        anchor_far_ideal = _tx(ideal_far_len) @ _rx4(twist[k]) @ _rz4(180.0)
        jb = Joint(f"j{k}b", "fold", B, far.id, anchorB, anchor_far, anchor_b_ideal=anchor_far_ideal,
                   fold_required=float(fb[k]), fold_realized=float(fb_q[k]), plane_rotation=float(pb[k]), direction=1,
                   ideal={"gap_mm": float(gb[k]), "diameter_mm": f.stopper_diameter, "offset_mm": float(ob[k])},
                   primitive=chB[k].primitive, printed_length=float(lb_q[k]), ideal_length=float(lb_id[k]),
                   calibrated=chB[k].calibrated)
        if stretch_j is None and abs(ext_ideal[k]) > 0:
            ja.meta["bar_extension_required_mm"] = float(ext_ideal[k])
        bodies.extend(pieces)
        joints.append(ja)
        if stretch_j is not None:
            joints.append(stretch_j)
        joints.append(jb)
        for ch, jj in ((chA[k], ja), (chB[k], jb)):
            if ch.problem:
                issues.append(Issue("infeasible", jj.id, "fold", ch.problem, jj.fold_required))
            if ch.primitive is not None and not ch.calibrated:
                issues.append(Issue("uncalibrated", jj.id, "extrapolated",
                                    f"{180 - jj.fold_realized:.2f} deg between bars lies outside the calibrated "
                                    f"range; built from the geometric model", jj.fold_realized))
        if abs(twist[k]) > twist_warning:
            issues.append(Issue("warning", bid, "twist", f"the node frames imply a {twist[k]:.2f} deg twist the round bar "
                                "cannot take; the joints must absorb it", float(twist[k])))
        bar_info.append({"bar": bid, "twist_deg": float(twist[k]), "extension_required_mm": float(need),
                         "extension_ideal_mm": float(ext_ideal[k]),
                         "extension_realized_mm": float(choice.extension) if choice else 0.0,
                         "section_mm": float(sec)})

    centre = node_id(ny // 2, nx // 2)
    tree = _comb_order(nx, ny, joints, node_id)
    layout = Layout(name, "grid", al.method, p, bodies, joints, issues,
                    target_points=P.reshape(-1, 3),
                    point_bodies=[node_id(j, i) for j in range(ny + 1) for i in range(nx + 1)],
                    alignment=al.summary(),
                    meta={"root": centre, "tree": tree, "grid": {"size_mm": list(grid.size), "cells": list(grid.cells)},
                          "node_arm_mm": a, "bars": bar_info,
                          "twist_max_deg": float(np.abs(twist).max()) if nb else 0.0})
    return layout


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
