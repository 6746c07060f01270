"""Curve layouts: a chain of bars with one fold joint at every interior vertex.

The printed curve lies in the print plane; each joint sits centred on its vertex, printed bent to the
printed curve's turn there (``fold_printed``), and folds in the print plane of its bars to the target's
turn.  Because a joint's virtual vertex (where its two bar axes meet) stays on the vertex, the chain
passes through the printed vertices as printed and through the target vertices when activated: bar ``k``
has printed length ``|Q[k+1] - Q[k]| - t(printed)`` at both ends and activated length
``|P[k+1] - P[k]| - t(stop)``; a difference is stretch.

Physics limits what a joint can do: it only folds further toward its stoppers.  A vertex whose target
turn is gentler than its printed turn on the same side cannot be made (nor one bent back so far that the
back rims would touch in print) and is flagged; a target turn to the other side is made by a joint that
folds through straight.  A fold whose plane is not the joint's printed plane (3D targets from bent
prints) is flagged too.  Straight-printed joints may fold in
any plane, so 3D targets from straight prints are exact.
"""

from __future__ import annotations

import math

import numpy as np

from ..align.curve import CurveAlignment
from ..profile import Profile
from ..physics import fold_and_plane, fold_vertex_distance as vertex_distances, hinge_rotation, ideal_gap, ideal_offset
from ..physics import tx4 as _tx
from .model import Issue, Joint, Layout, LayoutBody
from .quantize import Quantizer

__all__ = ["solve_curve"]

STRAIGHT_DEG = 1e-6  # a printed turn below this (coordinate round-off) prints straight



def _frame(x: np.ndarray, z_hint: np.ndarray) -> np.ndarray:
    x = x / np.linalg.norm(x)
    z = z_hint - x * (z_hint @ x)
    if np.linalg.norm(z) < 1e-9:
        alt = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        z = alt - x * (alt @ x)
    z /= np.linalg.norm(z)
    return np.stack([x, np.cross(z, x), z], axis=1)


def _signed_turns(pts: np.ndarray, normal: np.ndarray) -> np.ndarray:
    d = np.diff(pts, axis=0)
    a, b = d[:-1], d[1:]
    cr = np.cross(a, b) @ normal
    dt = np.einsum("ij,ij->i", a, b)
    return np.degrees(np.arctan2(cr, dt))


def _plane_normal(pts: np.ndarray) -> np.ndarray | None:
    c = pts - pts.mean(0)
    if len(pts) < 3:
        return None
    _, s, vt = np.linalg.svd(c, full_matrices=False)
    if s[-1] > 1e-9 * max(s[0], 1.0):
        return None
    return vt[-1]


def _chain_folds(P: np.ndarray, z0: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Folds (deg) and plane rotations (deg) of hinges at the interior vertices of polyline ``P`` taking
    each bar direction to the next; frames propagate from bar 0 with z along ``z0``."""
    n = len(P) - 1
    frames = [_frame(P[1] - P[0], z0)]
    folds, psis = [], []
    for k in range(1, n):
        out = P[k + 1] - P[k]
        out /= np.linalg.norm(out)
        fr = frames[-1]
        fd, ps = fold_and_plane(fr.T @ out)
        folds.append(float(fd))
        psis.append(float(ps))
        frames.append(fr @ hinge_rotation(np.array(fd), np.array(ps)))
    return np.array(folds), np.array(psis), frames


def solve_curve(al: CurveAlignment, profile: Profile, *, stretch: str = "auto", shrink_tolerance: float = 0.05,
                column: str = "real", name: str = "curve") -> Layout:
    p = profile
    f = p.fold
    d, K = f.stopper_thickness, f.gaps
    Q = np.asarray(al.flat, float)
    P = np.asarray(al.points, float)
    n = len(P) - 1
    q = Quantizer(p, column, stretch)
    issues: list[Issue] = []
    zQ = np.array([0.0, 0.0, 1.0])
    tau0 = _signed_turns(Q, zQ) if n > 1 else np.zeros(0)

    # target plane orientation: planar targets fold in their plane; try both normals, keep the feasible one
    normal = _plane_normal(P)
    if normal is None:
        candidates = [None]
    else:
        candidates = [normal, -normal]

    best = None
    for cand in candidates:
        z0 = cand if cand is not None else _frame(P[1] - P[0], np.array([0.0, 0.0, 1.0]))[:, 2]
        folds, psis, frames = _chain_folds(P, z0)
        # in-plane check: printed-bent joints must fold in the print plane: psi = +-90
        bad = 0
        for k in range(n - 1):
            if abs(tau0[k]) > STRAIGHT_DEG:
                s_in = math.sin(math.radians(psis[k]))
                if abs(abs(s_in) - 1.0) > 1e-6 and folds[k] > 1e-9:
                    bad += 1  # the fold would leave the joint's printed plane
                elif not _feasible(tau0[k] * (1.0 if folds[k] * s_in >= 0 else -1.0), folds[k]):
                    bad += 1
        if best is None or bad < best[0]:
            best = (bad, z0, folds, psis, frames)
    _, z0, folds, psis, frames = best  # type: ignore[misc]

    # ---- per vertex: direction, printed fold, stop ------------------------------------------------------
    req_fold, prt_fold, plane, direc = [], [], [], []
    for k in range(n - 1):
        s_in = math.sin(math.radians(psis[k]))
        in_plane = abs(abs(s_in) - 1.0) <= 1e-6 or folds[k] < 1e-9
        if abs(tau0[k]) < STRAIGHT_DEG or not in_plane:
            # straight print (or out of plane: the print bend is dropped and reported)
            req_fold.append(folds[k])
            plane.append(psis[k])
            direc.append(1)
            prt_fold.append(0.0)
            if abs(tau0[k]) >= STRAIGHT_DEG and not in_plane:
                issues.append(Issue("infeasible", f"v{k + 1}", "fold-plane",
                                    f"the joint is printed bent {tau0[k]:.2f} deg in the print plane but must fold "
                                    f"out of it (plane {psis[k]:.1f} deg); printed straight instead", float(tau0[k])))
            continue
        # in-plane: fold normal +Y (left turn) or -Y (right turn)
        target_turn = folds[k] * (1.0 if s_in > 0 else -1.0)
        dsgn = 1 if target_turn >= 0 else -1
        u0 = dsgn * tau0[k]
        u1 = abs(target_turn)
        req_fold.append(u1)
        prt_fold.append(u0)
        plane.append(90.0)
        direc.append(dsgn)

    req_fold = np.array(req_fold)
    prt_fold = np.array(prt_fold)
    plane = np.array(plane)
    direc = np.array(direc, dtype=int)

    # ideal joints
    gi = ideal_gap(p, req_fold, column) if n > 1 else np.zeros(0)
    oi = ideal_offset(p, np.maximum(gi, 1e-9), column) if n > 1 else np.zeros(0)
    li = (K + 1) * d + K * gi
    t_act_i = vertex_distances(gi, oi, d, K, req_fold) if n > 1 else np.zeros(0)
    t_prt_i = vertex_distances(gi, oi, d, K, prt_fold) if n > 1 else np.zeros(0)

    # realized joints
    choices = [q.fold(float(req_fold[k]), float(prt_fold[k])) for k in range(n - 1)]
    t_act_q = np.zeros(n - 1)
    t_prt_q = np.zeros(n - 1)
    l_q = np.zeros(n - 1)
    for k, c in enumerate(choices):
        if c.primitive is not None:
            pr = c.primitive
            t_act_q[k] = vertex_distances(np.array(pr["gap_mm"]), np.array(pr["offset_mm"]), d, K,
                                          np.array(c.fold))
            t_prt_q[k] = vertex_distances(np.array(pr["gap_mm"]), np.array(pr["offset_mm"]), d, K,
                                          np.array(prt_fold[k]))
            l_q[k] = pr["length_mm"]

    def ends(arr: np.ndarray, k: int) -> float:  # vertex k (1..n-1) -> arr[k-1]; ends 0
        return float(arr[k - 1]) if 1 <= k <= n - 1 else 0.0

    chord_q = np.linalg.norm(np.diff(Q, axis=0), axis=1)
    chord_p = np.linalg.norm(np.diff(P, axis=0), axis=1)

    bodies: list[LayoutBody] = []
    bodies_by_id: dict[str, LayoutBody] = {}
    joints: list[Joint] = []
    bar_chain: list[list[str]] = []
    bar_info = []
    min_piece = 2 * p.resolution
    for k in range(n):
        bid = f"b{k}"
        prt_len = chord_q[k] - ends(t_prt_q, k) - ends(t_prt_q, k + 1)
        act_q = chord_p[k] - ends(t_act_q, k) - ends(t_act_q, k + 1)
        prt_len_i = chord_q[k] - ends(t_prt_i, k) - ends(t_prt_i, k + 1)
        act_i = chord_p[k] - ends(t_act_i, k) - ends(t_act_i, k + 1)
        ext_q = act_q - prt_len
        ext_i = act_i - prt_len_i
        if prt_len < min_piece:
            issues.append(Issue("infeasible", bid, "bar-too-short",
                                f"only {prt_len:.3f} mm between its joints; use fewer, longer bars", float(prt_len)))
            prt_len = max(prt_len, min_piece)
        choice = None
        if ext_q < -shrink_tolerance:
            issues.append(Issue("infeasible", bid, "shrink", f"would have to shrink by {-ext_q:.3f} mm; the material only swells",
                                float(ext_q)))
        elif ext_q >= q.linear_step / 2:
            choice = q.stretch(ext_q, prt_len - 2 * min_piece, float("inf"))
            if choice.problem:
                issues.append(Issue("infeasible", bid, "stretch", choice.problem, float(ext_q)))
            if choice.primitive is None:
                choice = None
        if choice is None:
            bodies.append(LayoutBody(bid, "bar", np.eye(4), np.eye(4), length=float(prt_len), ideal_length=float(act_i)))
            pieces = [bid]
            stretch_j = None
        else:
            plen = choice.printed_length
            half = (prt_len - plen) / 2
            bodies.append(LayoutBody(bid + "a", "bar", np.eye(4), np.eye(4), length=float(half)))
            bodies.append(LayoutBody(bid + "b", "bar", np.eye(4), np.eye(4), length=float(half)))
            stretch_j = Joint(f"s{k}", "stretch", bid + "a", bid + "b", _tx(half), np.eye(4), primitive=choice.primitive,
                              extension_required=float(ext_i), extension_realized=float(choice.extension),
                              printed_length=float(plen), ideal_length=float(prt_len_i - 2 * half))
            pieces = [bid + "a", bid + "b"]
        # the joint at vertex k joins the previous bar's last piece to this bar's first piece
        if k > 0:
            c = choices[k - 1]
            prev = bodies_by_id[bar_chain[-1][-1]]
            jt = Joint(f"j{k}", "fold", prev.id, pieces[0], _tx(prev.length), np.eye(4),
                       anchor_a_ideal=_tx(prev.ideal_length if prev.ideal_length is not None else prev.length),
                       fold_required=float(req_fold[k - 1]), fold_realized=float(c.fold), fold_printed=float(prt_fold[k - 1]),
                       plane_rotation=float(plane[k - 1]), direction=int(direc[k - 1]),
                       ideal={"gap_mm": float(gi[k - 1]), "diameter_mm": f.stopper_diameter, "offset_mm": float(oi[k - 1])},
                       primitive=c.primitive, printed_length=float(l_q[k - 1]), ideal_length=float(li[k - 1]),
                       calibrated=c.calibrated, meta={"vertex": k})
            joints.append(jt)
            if c.problem:
                issues.append(Issue("infeasible", jt.id, "fold", c.problem, float(req_fold[k - 1])))
            elif prt_fold[k - 1] != 0.0 and not _feasible(prt_fold[k - 1], req_fold[k - 1]):
                issues.append(Issue("infeasible", jt.id, "fold-direction",
                                    f"printed at {prt_fold[k - 1]:.2f} deg toward its stops it must end at "
                                    f"{req_fold[k - 1]:.2f} deg, but a joint only folds further toward its stops "
                                    f"(and a back-bent print must stay clear of the back rims); it stops at {c.fold:.2f} deg",
                                    float(req_fold[k - 1])))
            if c.primitive is not None and not c.calibrated:
                issues.append(Issue("uncalibrated", jt.id, "extrapolated",
                                    f"{180 - c.fold:.2f} deg between bars lies outside the calibrated range", float(c.fold)))
        for pid in pieces:
            bodies_by_id[pid] = bodies[[b.id for b in bodies].index(pid)]
        bar_chain.append(pieces)
        if stretch_j is not None:
            joints.append(stretch_j)
        bar_info.append({"bar": bid, "extension_required_mm": float(ext_q), "extension_ideal_mm": float(ext_i),
                         "extension_realized_mm": float(choice.extension) if choice else 0.0,
                         "printed_length_mm": float(prt_len)})

    layout = Layout(name, "curve", al.method, p, bodies, joints, issues, target_points=P,
                    point_bodies=[], alignment=al.summary(),
                    meta={"root": bodies[0].id, "tree": [j.id for j in joints], "bar_chain": bar_chain, "bars": bar_info,
                          "print_points": Q.tolist(), "target_normal": z0.tolist()})
    f0 = np.eye(4)
    f0[:3, :3] = _frame(Q[1] - Q[0], np.array([0.0, 0.0, 1.0]))
    f0[:3, 3] = Q[0]
    flat = layout.pose(0.0, "realized", root_pose=f0)
    t0 = np.eye(4)
    t0[:3, :3] = _frame(P[1] - P[0], z0)
    t0[:3, 3] = P[0]
    targ = layout.pose(1.0, "ideal", root_pose=t0)
    for bd in layout.bodies:
        bd.flat = flat[bd.id]
        bd.target = targ[bd.id]
    return layout


def _feasible(tau0: float, target_turn: float) -> bool:
    """Can a joint printed with turn ``tau0`` reach ``target_turn`` (signed, deg)?  It must fold further
    toward the side of the target turn (a back-bent print must not collide: roughly 3/4 of the stop)."""
    dsgn = 1.0 if target_turn >= 0 else -1.0
    u0 = dsgn * tau0
    u1 = abs(target_turn)
    return u0 < u1 and u0 > -0.75 * u1
