"""Edits of a quantized layout that stay printable: one fold joint's stopper gap or stopper diameter by
whole XY voxels, or its fold-plane rotation by a continuous angle (mm, degrees).

A gap change makes the joint longer or shorter along the bar by ``K dg`` (``K`` gaps); the flat print keeps
its node spacing, so the bar pieces beside the joint give or take that length: a bar piece whose frame
starts at the joint has its frame moved along its axis (``shift``), one that ends at the joint is
shortened (``shorten``); with bar pieces on both sides (curves) each takes half.  Every anchor that
refers to a moved frame is re-expressed so that nothing else moves, and the ideal model (``*_ideal``
anchors, the target poses, the ideal plane rotation kept in ``Joint.ideal["plane_rotation_deg"]``) is
left exactly as it was: only the realized, printable part changes.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...physics import fold_length
from ...physics.frames import tx4
from ...primitives import FoldParams
from ...physics.joints import effective_plane
from ...primitives.fold_choice import MAX_FOLD_DEG
from ...primitives.lever import MARGIN_VOXELS, lever_tip_offset

__all__ = ["Move", "MoveSet", "apply_moves", "fold_primitive", "candidate_moves", "joints_by_body"]

KINDS = ("gap", "diameter", "plane", "enable")


@dataclass(frozen=True)
class Move:
    """Change fold joint ``joint`` (index into ``layout.joints``): ``gap`` / ``diameter`` by ``step``
    whole XY voxels, ``plane`` rotation by ``step`` degrees, or ``enable`` a rigid connection (a fold too
    small to print) as the smallest printable fold joint (one-voxel gap, largest stoppers)."""

    joint: int
    kind: str
    step: float


@dataclass
class MoveSet:
    """The layout after some moves: which bodies' frames moved along their axes (body index -> mm) and,
    per move, which joints' elements changed (the move's own joint and the joints on moved frames)."""

    layout: Any  # None when applied with ``materialize=False`` (then only ``bodies`` / ``joints`` are set)
    shifts: dict[int, float]
    touched: list[set[int]]
    bodies: list = field(default_factory=list)  # the edited layout's bodies and joints (same order)
    joints: list = field(default_factory=list)


def fold_primitive(profile: Any, gap: float, diameter: float, *, column: str, printed: float,
                   calibrated_only: bool, lever: float = 0.0, lever_offset: float = 0.0) -> dict[str, Any] | None:
    """The fold primitive of stopper ``gap`` and ``diameter`` (mm), or None where the profile cannot print
    it (the rules of :meth:`evocad.primitives.FoldJoint.choose_geometry`: whole voxels of at least one,
    diameter within the stopper range and clear of strip and bar, stop below the largest fold, inside
    Table 1 when ``calibrated_only``).  A lever joint (:mod:`evocad.primitives.lever`: rib tip ``lever``
    mm above the bar axis, lean ``lever_offset``) keeps its ribs: its contact radius is the rib's."""
    shape = _fold_shape(profile, float(gap), float(diameter), column, bool(calibrated_only), float(lever),
                        float(lever_offset))
    if shape is None:
        return None
    off, stop, calibrated, length, lever, lever_offset = shape
    if stop <= printed + 0.2:
        return None
    prim = FoldParams(gap_mm=float(gap), stopper_diameter_mm=float(diameter), offset_mm=off, gaps=profile.fold.gaps,
                      stop_fold_deg=stop, calibrated=calibrated, column=column, length_mm=length,
                      printed_fold_deg=printed, lever_mm=lever, lever_offset_mm=lever_offset)
    return prim.to_dict()


#: :func:`_fold_shape`'s results per (id(profile), arguments), with the profile kept to check identity
_SHAPES: dict[tuple, tuple[Any, tuple | None]] = {}


def _fold_shape(p: Any, gap: float, diameter: float, column: str, calibrated_only: bool, lever: float,
                lever_offset: float) -> tuple | None:
    """The part of :func:`fold_primitive` that does not depend on the printed fold: (offset, stop fold deg,
    calibrated, length mm, lever, lever offset) or None (unprintable, or a stop at the largest fold).
    Remembered: the correction asks for the same few voxel pairs thousands of times a round."""
    key = (id(p), gap, diameter, column, calibrated_only, lever, lever_offset)
    hit = _SHAPES.get(key)
    if hit is not None and hit[0] is p:
        return hit[1]
    if len(_SHAPES) > 20000:
        _SHAPES.clear()
    out = _compute_fold_shape(p, gap, diameter, column, calibrated_only, lever, lever_offset)
    _SHAPES[key] = (p, out)
    return out


def _compute_fold_shape(p: Any, gap: float, diameter: float, column: str, calibrated_only: bool, lever: float,
                        lever_offset: float) -> tuple | None:
    """:func:`_fold_shape` computed (the printability rules of :func:`fold_primitive`)."""
    f = p.fold
    res = p.printer.xy_resolution
    if gap < res - 1e-9 or not f.min_stopper_diameter - 1e-9 <= diameter <= f.max_stopper_diameter + 1e-9:
        return None
    if calibrated_only and not p.is_calibrated_distance(gap):
        return None
    corner = math.hypot(f.strip_width / 2, f.strip_rigid / 2 + f.strip_expanding)
    if diameter / 2 <= corner or diameter / 2 <= p.bar.diameter / 2 + res:
        return None
    off = float(p.fold_offset(gap, column))
    if lever <= diameter / 2:  # a rib inside the disk's rim does nothing: a plain joint
        lever = lever_offset = 0.0
    c = max(diameter / 2, lever) - off
    if c <= res:
        return None
    stop = math.degrees(f.gaps * gap / c)
    if stop >= MAX_FOLD_DEG - 0.5:
        return None
    length = float(fold_length(gap, f.stopper_thickness, f.gaps))
    return off, stop, p.is_calibrated_distance(gap) and not lever, length, float(lever), float(lever_offset)


def candidate_moves(layout: Any, kinds: tuple[str, ...] = KINDS, plane_step: float = 0.25) -> list[Move]:
    """Every neighbouring move of every fold joint that has a primitive: gap and diameter +-1 voxel,
    plane rotation by ``plane_step`` degrees (a difference step: the plane is continuous)."""
    out = []
    for k, j in enumerate(layout.joints):
        if j.kind != "fold":
            continue
        if j.primitive is None:
            if "enable" in kinds:
                out.append(Move(k, "enable", 1.0))
            continue
        for kind in kinds:
            if kind == "enable":
                continue
            steps = (plane_step,) if kind == "plane" else (1.0, -1.0)
            out += [Move(k, kind, s) for s in steps]
    return out


def _clone(obj: Any) -> Any:
    """A shallow copy of a plain (``__dict__``) dataclass instance, without ``copy.copy``'s protocol
    lookups (the correction copies tens of thousands of joints a round)."""
    new = object.__new__(type(obj))
    new.__dict__.update(obj.__dict__)
    return new


def joints_by_body(layout: Any) -> dict[int, list[int]]:
    """Body index -> indices of the joints on that body (what :func:`apply_moves` re-expresses when a
    body's frame moves); pass it to repeated :func:`apply_moves` calls on the same layout."""
    out: dict[int, list[int]] = {}
    for k, j in enumerate(layout.joints):
        out.setdefault(layout.body_index(j.a), []).append(k)
        out.setdefault(layout.body_index(j.b), []).append(k)
    return out


class _Editor:
    """Copy-on-write edits of one layout (bodies and joints are copied when first changed)."""

    def __init__(self, layout: Any, own_meta: bool = True, by_body: dict[int, list[int]] | None = None):
        self.src = layout
        self.own_meta = own_meta  # copied joints get their own (deep-copied) ``meta``; False: shared, read only
        self.bodies = list(layout.bodies)
        self.joints = list(layout.joints)
        self._copied_b: set[int] = set()
        self._copied_j: set[int] = set()
        self.by_body = joints_by_body(layout) if by_body is None else by_body  # read only
        self.shifts: dict[int, float] = {}
        self.min_piece = 2 * layout.profile.resolution

    def joint(self, k: int) -> Any:
        if k not in self._copied_j:
            j = self.joints[k]
            new = _clone(j)  # the dataclass's fields, shallow; then the dicts an edit may change
            new.ideal = dict(j.ideal)
            if self.own_meta:
                new.meta = copy.deepcopy(j.meta)
            self.joints[k] = new
            self._copied_j.add(k)
        return self.joints[k]

    def body(self, i: int) -> Any:
        if i not in self._copied_b:
            self.bodies[i] = _clone(self.bodies[i])
            self._copied_b.add(i)
        return self.bodies[i]

    def result(self) -> Any:
        lay = copy.copy(self.src)
        lay.bodies, lay.joints, lay.issues = self.bodies, self.joints, list(self.src.issues)
        lay.meta = copy.deepcopy(self.src.meta)
        lay.predicted = {}
        lay.__post_init__()
        return lay

    # ---- moves -------------------------------------------------------------------------------------

    def plane(self, k: int, step: float) -> set[int] | None:
        j = self.joint(k)
        new = float((j.plane_rotation + step + 180.0) % 360.0 - 180.0)
        lever = float((j.primitive or {}).get("lever_mm", 0.0))
        if lever > 0.0:  # the ribs must stay inside their reach at the new plane (they lean to do so)
            lean = lever_tip_offset(lever, float(effective_plane(new, j.direction)), self.src.profile)
            if lean is None:
                return None
            j.primitive = {**j.primitive, "lever_offset_mm": float(lean)}
        j.ideal.setdefault("plane_rotation_deg", float(j.plane_rotation))
        j.plane_rotation = new
        return {k}

    def fold_geometry(self, k: int, dgap: float, ddia: float) -> set[int] | None:
        j = self.joints[k]
        p = self.src.profile
        res = p.printer.xy_resolution
        pr = j.primitive
        if pr is None:  # enable a rigid connection: the smallest fold the printer makes
            gap, dia = res, math.floor(p.fold.max_stopper_diameter / res + 1e-9) * res
            column = next((x.primitive.get("column", "real") for x in self.src.joints
                           if x.kind == "fold" and x.primitive is not None), "real")
            new = fold_primitive(p, gap, dia, column=column, printed=float(j.fold_printed), calibrated_only=False)
            old_length = float(j.printed_length)
        else:
            old_vox = round(pr["gap_mm"] / res)
            if dgap < 0 and old_vox + dgap < MARGIN_VOXELS:
                return None  # keep the printable margin (issue 9): no gap narrowed below MARGIN_VOXELS voxels
            gap = round(pr["gap_mm"] / res + dgap) * res
            dia = round(pr["stopper_diameter_mm"] / res + ddia) * res
            new = fold_primitive(p, gap, dia, column=pr.get("column", "real"), printed=float(j.fold_printed),
                                 calibrated_only=bool(pr.get("calibrated", True)),
                                 lever=float(pr.get("lever_mm", 0.0)), lever_offset=float(pr.get("lever_offset_mm", 0.0)))
            old_length = float(pr["length_mm"])
        if new is None:
            return None
        delta = new["length_mm"] - old_length
        sides = self._bar_sides(j)
        if delta and not sides:
            return None
        share = delta / max(len(sides), 1)
        if any(self.bodies[i].length - share < self.min_piece - 1e-9 for _, i, _ in sides):
            return None
        touched = {k}
        for side, body_i, at_origin in sides:
            touched |= self._shift(body_i, share, k, side) if at_origin else self._shorten(body_i, share, k, side)
        jj = self.joint(k)
        jj.primitive, jj.fold_realized = new, float(new["stop_fold_deg"])
        jj.printed_length, jj.calibrated = float(new["length_mm"]), bool(new["calibrated"])
        return touched

    def _bar_sides(self, j: Any) -> list[tuple[str, int, bool]]:
        """(side, body index, anchor at the body's origin) of the bar pieces beside joint ``j``."""
        out = []
        for side, bid, anchor in (("a", j.a, j.anchor_a), ("b", j.b, j.anchor_b)):
            i = self.src.body_index(bid)
            b = self.bodies[i]
            if b.kind != "bar":
                continue
            x = float(anchor[0, 3])
            if abs(x) < 1e-9:
                out.append((side, i, True))
            elif abs(x - b.length) < 1e-6:
                out.append((side, i, False))
        return out

    def _shift(self, i: int, s: float, moved: int, side: str) -> set[int]:
        """Move body ``i``'s frame by ``s`` mm along its axis (the joint ``moved`` grows into it)."""
        b = self.body(i)
        fwd = tx4(s)
        b.flat, b.target = b.flat @ fwd, b.target @ fwd
        b.length = float(b.length - s)
        if b.ideal_length is not None:
            b.ideal_length = float(b.ideal_length - s)
        back = tx4(-s)
        for k in self.by_body[i]:
            j = self.joint(k)
            for sd in ("a", "b"):
                if getattr(j, sd) != b.id:
                    continue
                real, ideal = getattr(j, f"anchor_{sd}"), getattr(j, f"anchor_{sd}_ideal")
                setattr(j, f"anchor_{sd}_ideal", back @ (real if ideal is None else ideal))
                if not (k == moved and sd == side):
                    setattr(j, f"anchor_{sd}", back @ real)
        self.shifts[i] = self.shifts.get(i, 0.0) + s
        return set(self.by_body[i])

    def _shorten(self, i: int, s: float, moved: int, side: str) -> set[int]:
        """Shorten body ``i`` by ``s`` mm at its far end, where joint ``moved`` is."""
        b = self.body(i)
        b.length = float(b.length - s)
        j = self.joint(moved)
        real, ideal = getattr(j, f"anchor_{side}"), getattr(j, f"anchor_{side}_ideal")
        setattr(j, f"anchor_{side}_ideal", real if ideal is None else ideal)
        setattr(j, f"anchor_{side}", tx4(-s) @ real)
        return {moved}


def apply_moves(layout: Any, moves: list[Move], skip_invalid: bool = False, materialize: bool = True,
                by_body: dict[int, list[int]] | None = None) -> MoveSet | None:
    """The layout after ``moves`` (a new object; ``layout`` is not changed), or None if any move leaves
    something unprintable; with ``skip_invalid`` such moves are left out instead (their ``touched`` entry
    is None).  ``materialize=False``: no new Layout (``MoveSet.layout`` is None), only the edited bodies and
    joints (what evaluating the touched elements needs; the layout's meta is not copied, and the edited
    joints share their ``meta`` with ``layout``'s: read only).  ``by_body``: :func:`joints_by_body` of
    ``layout``, when already known."""
    ed = _Editor(layout, own_meta=materialize, by_body=by_body)
    touched: list = []
    for m in moves:
        if m.kind == "plane":
            t = ed.plane(m.joint, m.step)
        elif m.kind == "enable":
            t = ed.fold_geometry(m.joint, 0.0, 0.0) if layout.joints[m.joint].primitive is None else None
        elif m.kind in ("gap", "diameter"):
            t = ed.fold_geometry(m.joint, m.step if m.kind == "gap" else 0.0, m.step if m.kind == "diameter" else 0.0)
        else:
            raise ValueError(f"unknown move kind {m.kind!r}; valid: {', '.join(KINDS)}")
        if t is None and not skip_invalid:
            return None
        touched.append(t)
    return MoveSet(ed.result() if materialize else None, ed.shifts, touched, ed.bodies, ed.joints)


def shifted_poses(poses: np.ndarray, shifts: dict[int, float]) -> np.ndarray:
    """Body poses (n, 4, 4) re-expressed in frames moved along their axes by ``shifts`` (mm)."""
    out = poses.copy()
    for i, s in shifts.items():
        out[i] = out[i] @ tx4(s)
    return out
