"""Serial chains of primitives (bar, joint, bar, ...): placement as printed and forward kinematics.

Every element lies along its own +X axis from its start face to its end face.  A chain places element
``i + 1`` at the end frame of element ``i``.  At activation fraction ``f`` (0 = as printed, 1 = fully
swollen, see :meth:`evocad.profile.Kinetics.fraction`) a fold joint turns from its printed fold to its
stop, and stretch primitives lengthen by ``f`` times their extension.  Frames are 4x4 matrices in mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence, Union

import numpy as np
from build123d import Location

from .errors import ParameterError
from .model import IDENTITY, Assembly, Body, Part, location_from_matrix, location_matrix
from .primitives import Bar, CrossNode, FoldJoint, LinearStretch, RingStretch
from .layout.kinematics import rx4 as rot_x, rz4 as rot_z, tx4 as _tx
from .primitives.fold import JointKinematics

__all__ = ["Chain", "Elbow", "IdealJoint", "element_transform", "rot_x", "rot_z"]



class Elbow:
    """A rigid node used as a chain element: in-arm, a turn of ``turn`` degrees about the element's +Z
    (the print normal), out-arm.  Its start face is the in-arm end, its end face the out-arm end."""

    kind = "elbow"

    def __init__(self, turn: float, arm_length: float | None = None, profile=None):
        from .primitives._base import resolve_profile

        self.profile = resolve_profile(profile)
        if not math.isfinite(turn) or abs(turn) >= 180:
            raise ParameterError("turn", turn, "must be a finite turn strictly between -180 and 180 degrees")
        self.turn = float(turn)
        p = self.profile
        a = (p.bar.node_diameter / 2 + 2 * p.resolution) if arm_length is None else arm_length
        self.node = CrossNode(arms=(180.0, self.turn % 360.0), arm_length=a, profile=p)
        self.arm_length = self.node.arm_length
        self.placement = IDENTITY

    @property
    def name(self) -> str:
        return f"elbow_{self.turn:.3f}"

    def transform(self) -> np.ndarray:
        return _tx(self.arm_length) @ rot_z(self.turn) @ _tx(self.arm_length)

    def prototype(self) -> Part:
        proto = self.node.prototype()
        return Part(self.name, tuple(b.moved(Location((self.arm_length, 0.0, 0.0))) for b in proto.bodies),
                    ("elbow", proto.key, round(self.arm_length, 9)))

    def bodies(self) -> list[Body]:
        return list(self.prototype().bodies)


class IdealJoint:
    """A kinematic-only fold joint with continuous (unquantized) parameters, for the ideal layout.

    It has no solids: it reproduces the geometry a perfect printer would make of the profile's
    calibration joint folded by exactly ``stop_fold`` degrees in plane ``plane_rotation``.
    """

    kind = "fold"

    def __init__(self, fold: float, plane_rotation: float, profile, direction: int = 1):
        self.profile = profile
        f = profile.fold
        self.stop_fold = float(fold)
        self.printed_fold = 0.0
        self.plane_rotation = float(plane_rotation)
        self.direction = int(direction)
        if fold > 1e-12:
            gap = profile.fold_distance(180.0 - fold, extrapolate=True)
        else:
            gap = 0.0
        off = profile.fold_offset(gap, "real") if gap > 0 else profile.fold_offset(1e-6, "real")
        self.kinematics = JointKinematics(gap, f.stopper_diameter, off, f.stopper_thickness, f.gaps)
        psi = (self.plane_rotation + (180.0 if self.direction < 0 else 0.0)) % 360.0
        self.placement = Location((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), -psi) if psi else IDENTITY

    @property
    def length(self) -> float:
        return self.kinematics.length

    @property
    def gap(self) -> float:
        return self.kinematics.gap

    def end_transform(self, fold_deg: float) -> np.ndarray:
        return self.kinematics.end_transform(fold_deg)

    def vertex_distance(self, fold_deg: float) -> float:
        return self.kinematics.vertex_distance(fold_deg)


Element = Union[Bar, FoldJoint, LinearStretch, RingStretch, Elbow, IdealJoint]




@dataclass(frozen=True)
class StretchSpec:
    """A kinematic-only straight segment that lengthens by ``extension`` on activation (ideal layouts)."""

    printed_length: float
    extension: float
    kind: str = "stretch"


def joint_fold_at(j: FoldJoint, fraction: float) -> float:
    """Signed fold (deg) of a joint at activation fraction ``fraction``."""
    return j.printed_fold + (j.stop_fold - j.printed_fold) * fraction


def element_transform(e: Element, fraction: float = 0.0) -> np.ndarray:
    """Start-face frame -> end-face frame of one element at activation ``fraction`` (4x4, mm)."""
    if isinstance(e, (FoldJoint, IdealJoint)):
        rx = location_matrix(e.placement)
        t_end = e.end_transform(joint_fold_at(e, fraction))
        return rx @ t_end @ np.linalg.inv(rx) @ _tx(e.length)
    if isinstance(e, Bar):
        return _tx(e.length)
    if isinstance(e, (LinearStretch, RingStretch)):
        return _tx(e.printed_length + fraction * e.extension)
    if isinstance(e, Elbow):
        return e.transform()
    if isinstance(e, StretchSpec):
        return _tx(e.printed_length + fraction * e.extension)
    raise ParameterError("element", type(e).__name__, "chains hold Bar, FoldJoint, LinearStretch or RingStretch")


@dataclass
class Chain:
    """A serial chain of elements starting at ``origin`` (4x4 frame; identity = along +X from 0)."""

    elements: Sequence[Element]
    origin: np.ndarray | None = None
    name: str = "chain"

    def __post_init__(self) -> None:
        if not self.elements:
            raise ParameterError("elements", [], "a chain needs at least one element")
        for i, e in enumerate(self.elements):
            if not isinstance(e, (Bar, FoldJoint, LinearStretch, RingStretch, Elbow, IdealJoint, StretchSpec)):
                raise ParameterError(f"elements[{i}]", type(e).__name__,
                                     "must be Bar, FoldJoint, LinearStretch, RingStretch or Elbow")
        if self.origin is None:
            self.origin = np.eye(4)

    def frames(self, fraction: float = 0.0) -> list[np.ndarray]:
        """Start frame of every element, plus the chain's end frame (len = n + 1)."""
        out = [np.asarray(self.origin, float)]
        for e in self.elements:
            out.append(out[-1] @ element_transform(e, fraction))
        return out

    def joints(self) -> list[tuple[int, FoldJoint]]:
        return [(i, e) for i, e in enumerate(self.elements) if isinstance(e, (FoldJoint, IdealJoint))]

    def vertices(self, fraction: float = 0.0) -> np.ndarray:
        """The chain as a polyline (mm): its start, each joint's virtual vertex, its end."""
        fr = self.frames(fraction)
        pts = [fr[0][:3, 3]]
        for i, j in self.joints():
            t = j.vertex_distance(joint_fold_at(j, fraction))
            pts.append((fr[i] @ np.array([t, 0.0, 0.0, 1.0]))[:3])
        pts.append(fr[-1][:3, 3])
        return np.array(pts)

    def bodies(self, fraction: float = 0.0) -> list[Body]:
        """Every body placed at activation ``fraction`` (joints posed; stretch primitives shown as printed)."""
        fr = self.frames(fraction)
        out: list[Body] = []
        for i, e in enumerate(self.elements):
            loc = location_from_matrix(fr[i])
            if isinstance(e, FoldJoint) and fraction != 0.0:
                bs = e.posed_fold(joint_fold_at(e, fraction))
            else:
                bs = e.bodies()
            out.extend(Body(f"{self.name}_{i}_{b.name}", b.material, b.solid, loc * b.location) for b in bs)
        return out

    def assembly(self, name: str | None = None, fraction: float = 0.0) -> Assembly:
        """The chain as an assembly; as printed (``fraction=0``) every element places its prototype."""
        prof = self.elements[0].profile
        a = Assembly(name or self.name, dict(prof.materials))
        fr = self.frames(fraction)
        for i, e in enumerate(self.elements):
            if fraction != 0.0 and isinstance(e, FoldJoint):
                part = Part(f"{e.name}_posed", tuple(e.posed_fold(joint_fold_at(e, fraction))))
                a.add(part, location_from_matrix(fr[i]), f"{i:03d}_{e.kind}")
            else:
                a.add(e.prototype(), location_from_matrix(fr[i]) * e.placement, f"{i:03d}_{e.kind}")
        return a
