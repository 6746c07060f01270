"""Serial chains of primitives (bar, joint, bar, ...): placement as printed and forward kinematics.

Every element lies along its own +X axis from its start face to its end face.  A chain places element
``i + 1`` at the end frame of element ``i``.  At activation fraction ``f`` (0 = as printed, 1 = fully
swollen, see :meth:`evocad.profile.Kinetics.fraction`) a fold joint turns from its printed fold to its
stop, and stretch primitives lengthen by ``f`` times their extension.  Frames are 4x4 matrices in mm.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence, Union

import numpy as np

from .errors import ParameterError
from .model import Assembly, Body, Part, location_from_matrix
from .primitives import Bar, FoldJoint, LinearStretch, RingStretch
from .physics import fold_at, rx4 as rot_x, rz4 as rot_z, tx4 as _tx

__all__ = ["Chain", "element_transform", "rot_x", "rot_z"]



Element = Union[Bar, FoldJoint, LinearStretch, RingStretch]




def joint_fold_at(j: FoldJoint, fraction: float) -> float:
    """Signed fold (deg) of a joint at activation fraction ``fraction``."""
    return float(fold_at(j.printed_fold, j.stop_fold, fraction))


def element_transform(e: Element, fraction: float = 0.0) -> np.ndarray:
    """Start-face frame -> end-face frame of one element at activation ``fraction`` (4x4, mm)."""
    if isinstance(e, FoldJoint):
        return e.transform(joint_fold_at(e, fraction))
    if isinstance(e, Bar):
        return _tx(e.length)
    if isinstance(e, (LinearStretch, RingStretch)):
        return e.transform(fraction)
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
            if not isinstance(e, (Bar, FoldJoint, LinearStretch, RingStretch)):
                raise ParameterError(f"elements[{i}]", type(e).__name__, "must be Bar, FoldJoint, LinearStretch or RingStretch")
        if self.origin is None:
            self.origin = np.eye(4)

    def frames(self, fraction: float = 0.0) -> list[np.ndarray]:
        """Start frame of every element, plus the chain's end frame (len = n + 1)."""
        out = [np.asarray(self.origin, float)]
        for e in self.elements:
            out.append(out[-1] @ element_transform(e, fraction))
        return out

    def joints(self) -> list[tuple[int, FoldJoint]]:
        return [(i, e) for i, e in enumerate(self.elements) if isinstance(e, FoldJoint)]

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
