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
from dataclasses import dataclass

import numpy as np

from ..align.curve import CurveAlignment
from ..profile import Profile
from ..physics import fold_and_plane, fold_vertex_distance as vertex_distances, hinge_rotation, ideal_gap, ideal_offset
from ..physics import effective_plane, tx4 as _tx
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


def _best_plane(P: np.ndarray, tau0: np.ndarray):
    """Target plane orientation: planar targets fold in their plane; both normals are tried and the one
    whose folds the printed (bent) joints can reach is kept.  Returns (z0, folds, plane rotations)."""
    n = len(P) - 1
    normal = _plane_normal(P)
    candidates = [None] if normal is None else [normal, -normal]
    best = None
    for cand in candidates:
        z0 = cand if cand is not None else _frame(P[1] - P[0], np.array([0.0, 0.0, 1.0]))[:, 2]
        folds, psis, _ = _chain_folds(P, z0)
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
            best = (bad, z0, folds, psis)
    return best[1], best[2], best[3]  # type: ignore[index]


def _vertex_folds(folds: np.ndarray, psis: np.ndarray, tau0: np.ndarray, issues: list[Issue]):
    """Per interior vertex: required fold, printed fold (deg), plane rotation (deg) and direction."""
    req_fold, prt_fold, plane, direc = [], [], [], []
    for k in range(len(folds)):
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
        req_fold.append(abs(target_turn))
        prt_fold.append(dsgn * tau0[k])
        plane.append(90.0)
        direc.append(dsgn)
    return np.array(req_fold), np.array(prt_fold), np.array(plane), np.array(direc, dtype=int)


@dataclass
class _CurveJoints:
    """Ideal and realized joints at the interior vertices (mm, degrees); ``t_*`` are vertex distances,
    activated (``act``) and as printed (``prt``)."""

    req: np.ndarray
    prt: np.ndarray
    plane: np.ndarray
    direc: np.ndarray
    gi: np.ndarray
    oi: np.ndarray
    li: np.ndarray
    t_act_i: np.ndarray
    t_prt_i: np.ndarray
    choices: list
    t_act_q: np.ndarray
    t_prt_q: np.ndarray
    l_q: np.ndarray


def _curve_joints(p: Profile, q: Quantizer, req: np.ndarray, prt: np.ndarray, plane: np.ndarray, direc: np.ndarray,
                  column: str) -> _CurveJoints:
    d, K = p.fold.stopper_thickness, p.fold.gaps
    m = len(req)
    gi = ideal_gap(p, req, column) if m else np.zeros(0)
    oi = ideal_offset(p, np.maximum(gi, 1e-9), column) if m else np.zeros(0)
    li = (K + 1) * d + K * gi
    t_act_i = vertex_distances(gi, oi, d, K, req) if m else np.zeros(0)
    t_prt_i = vertex_distances(gi, oi, d, K, prt) if m else np.zeros(0)
    planes = effective_plane(plane, direc) if m else np.zeros(0)
    choices = [q.fold(float(req[k]), float(prt[k]), float(planes[k])) for k in range(m)]
    t_act_q, t_prt_q, l_q = np.zeros(m), np.zeros(m), np.zeros(m)
    for k, c in enumerate(choices):
        if c.primitive is not None:
            pr = c.primitive
            t_act_q[k] = vertex_distances(np.array(pr["gap_mm"]), np.array(pr["offset_mm"]), d, K,
                                          np.array(c.fold))
            t_prt_q[k] = vertex_distances(np.array(pr["gap_mm"]), np.array(pr["offset_mm"]), d, K,
                                          np.array(prt[k]))
            l_q[k] = pr["length_mm"]
    return _CurveJoints(req, prt, plane, direc, gi, oi, li, t_act_i, t_prt_i, choices, t_act_q, t_prt_q, l_q)


def _ends(arr: np.ndarray, k: int, n: int) -> float:
    """Vertex k (1..n-1) -> arr[k-1]; the curve's ends 0."""
    return float(arr[k - 1]) if 1 <= k <= n - 1 else 0.0


def _curve_bar(k: int, n: int, chord_q: float, chord_p: float, cj: _CurveJoints, q: Quantizer, min_piece: float,
               shrink_tolerance: float, issues: list[Issue]):
    """Bar ``k``'s bodies (one bar, or two pieces around a stretch primitive), stretch joint and info."""
    bid = f"b{k}"
    prt_len = chord_q - _ends(cj.t_prt_q, k, n) - _ends(cj.t_prt_q, k + 1, n)
    act_q = chord_p - _ends(cj.t_act_q, k, n) - _ends(cj.t_act_q, k + 1, n)
    prt_len_i = chord_q - _ends(cj.t_prt_i, k, n) - _ends(cj.t_prt_i, k + 1, n)
    act_i = chord_p - _ends(cj.t_act_i, k, n) - _ends(cj.t_act_i, k + 1, n)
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
        pieces = [LayoutBody(bid, "bar", np.eye(4), np.eye(4), length=float(prt_len), ideal_length=float(act_i))]
        stretch_j = None
    else:
        plen = choice.printed_length
        half = (prt_len - plen) / 2
        pieces = [LayoutBody(bid + "a", "bar", np.eye(4), np.eye(4), length=float(half)),
                  LayoutBody(bid + "b", "bar", np.eye(4), np.eye(4), length=float(half))]
        stretch_j = Joint(f"s{k}", "stretch", bid + "a", bid + "b", _tx(half), np.eye(4), primitive=choice.primitive,
                          extension_required=float(ext_i), extension_realized=float(choice.extension),
                          printed_length=float(plen), ideal_length=float(prt_len_i - 2 * half))
    info = {"bar": bid, "extension_required_mm": float(ext_q), "extension_ideal_mm": float(ext_i),
            "extension_realized_mm": float(choice.extension) if choice else 0.0, "printed_length_mm": float(prt_len)}
    return pieces, stretch_j, info


def _vertex_joint(k: int, prev: LayoutBody, first: str, cj: _CurveJoints, p: Profile, issues: list[Issue]) -> Joint:
    """The fold joint at vertex ``k``: the previous bar's last piece to this bar's first, with its issues."""
    c = cj.choices[k - 1]
    req, prt = cj.req[k - 1], cj.prt[k - 1]
    jt = Joint(f"j{k}", "fold", prev.id, first, _tx(prev.length), np.eye(4),
               anchor_a_ideal=_tx(prev.ideal_length if prev.ideal_length is not None else prev.length),
               fold_required=float(req), fold_realized=float(c.fold), fold_printed=float(prt),
               plane_rotation=float(cj.plane[k - 1]), direction=int(cj.direc[k - 1]),
               ideal={"gap_mm": float(cj.gi[k - 1]), "diameter_mm": p.fold.stopper_diameter,
                      "offset_mm": float(cj.oi[k - 1])},
               primitive=c.primitive, printed_length=float(cj.l_q[k - 1]), ideal_length=float(cj.li[k - 1]),
               calibrated=c.calibrated, meta={"vertex": k})
    if c.problem:
        issues.append(Issue("infeasible", jt.id, "fold", c.problem, float(req)))
    elif prt != 0.0 and not _feasible(prt, req):
        issues.append(Issue("infeasible", jt.id, "fold-direction",
                            f"printed at {prt:.2f} deg toward its stops it must end at "
                            f"{req:.2f} deg, but a joint only folds further toward its stops "
                            f"(and a back-bent print must stay clear of the back rims); it stops at {c.fold:.2f} deg",
                            float(req)))
    if c.primitive is not None and not c.calibrated:
        issues.append(Issue("uncalibrated", jt.id, "extrapolated",
                            f"{180 - c.fold:.2f} deg between bars lies outside the calibrated range", float(c.fold)))
    return jt


def _place_bodies(layout: Layout, Q: np.ndarray, P: np.ndarray, z0: np.ndarray) -> None:
    """Flat poses by forward kinematics from the print's first bar, target poses from the target's."""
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


def solve_curve(al: CurveAlignment, profile: Profile, *, stretch: str = "auto", shrink_tolerance: float = 0.05,
                column: str = "real", name: str = "curve") -> Layout:
    """The chain layout of an aligned curve: a fold joint at every interior vertex (printed bent where the
    initial curve turns), bars with stretch between, flat and target poses by forward kinematics."""
    p = profile
    Q = np.asarray(al.flat, float)
    P = np.asarray(al.points, float)
    n = len(P) - 1
    q = Quantizer(p, column, stretch)
    issues: list[Issue] = []
    tau0 = _signed_turns(Q, np.array([0.0, 0.0, 1.0])) if n > 1 else np.zeros(0)
    z0, folds, psis = _best_plane(P, tau0)
    cj = _curve_joints(p, q, *_vertex_folds(folds, psis, tau0, issues), column)
    chord_q = np.linalg.norm(np.diff(Q, axis=0), axis=1)
    chord_p = np.linalg.norm(np.diff(P, axis=0), axis=1)
    bodies: list[LayoutBody] = []
    bodies_by_id: dict[str, LayoutBody] = {}
    joints: list[Joint] = []
    bar_chain: list[list[str]] = []
    bar_info = []
    for k in range(n):
        pieces, stretch_j, info = _curve_bar(k, n, chord_q[k], chord_p[k], cj, q, 2 * p.resolution, shrink_tolerance,
                                             issues)
        bodies.extend(pieces)
        if k > 0:
            joints.append(_vertex_joint(k, bodies_by_id[bar_chain[-1][-1]], pieces[0].id, cj, p, issues))
        for b in pieces:
            bodies_by_id[b.id] = b
        bar_chain.append([b.id for b in pieces])
        if stretch_j is not None:
            joints.append(stretch_j)
        bar_info.append(info)
    layout = Layout(name, "curve", al.method, p, bodies, joints, issues, target_points=P,
                    point_bodies=[], alignment=al.summary(),
                    meta={"root": bodies[0].id, "tree": [j.id for j in joints], "bar_chain": bar_chain, "bars": bar_info,
                          "print_points": Q.tolist(), "target_normal": z0.tolist()})
    _place_bodies(layout, Q, P, z0)
    return layout


def _feasible(tau0: float, target_turn: float) -> bool:
    """Can a joint printed with turn ``tau0`` reach ``target_turn`` (signed, deg)?  It must fold further
    toward the side of the target turn (a back-bent print must not collide: roughly 3/4 of the stop)."""
    dsgn = 1.0 if target_turn >= 0 else -1.0
    u0 = dsgn * tau0
    u1 = abs(target_turn)
    return u0 < u1 and u0 > -0.75 * u1
