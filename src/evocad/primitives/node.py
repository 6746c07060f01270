"""The grid node: a rigid hub with round arms in the print plane (a cross for grids, an elbow for curves).

The hub is a vertical cylinder (axis +Z) of the profile's node diameter, as tall as a bar is thick, so the
node sits flat on the print bed with the bars.  Arms are bar-diameter cylinders from the hub centre along
their directions (degrees in the XY plane, measured from +X toward +Y) to ``arm_length`` mm.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

from ..errors import ParameterError
from ..geometry import check_solid, cylinder_between, fuse, z_cylinder
from ..model import Body
from ..profile import Profile
from ._base import Primitive, printable, resolve_profile

__all__ = ["CrossNode"]


class CrossNode(Primitive):
    """A rigid node with arms at ``arms`` degrees (default a four-arm cross)."""

    kind = "node"

    def __init__(
        self,
        arms: Sequence[float] = (0.0, 90.0, 180.0, 270.0),
        arm_length: float | None = None,
        hub_diameter: float | None = None,
        bar_diameter: float | None = None,
        profile: "Profile | str | None" = None,
    ):
        self.profile = resolve_profile(profile)
        p = self.profile
        self.bar_diameter = printable("bar_diameter", p.bar.diameter if bar_diameter is None else bar_diameter, p)
        self.hub_diameter = printable("hub_diameter", p.bar.node_diameter if hub_diameter is None else hub_diameter, p)
        if self.hub_diameter < self.bar_diameter:
            raise ParameterError("hub_diameter", self.hub_diameter, f"must be >= bar_diameter ({self.bar_diameter:g} mm)")
        al = (self.hub_diameter + self.bar_diameter) / 2 if arm_length is None else arm_length
        self.arm_length = printable("arm_length", al, p)
        if self.arm_length < self.hub_diameter / 2 + p.resolution - 1e-12:
            raise ParameterError(
                "arm_length", self.arm_length,
                f"must be >= hub radius + one voxel ({self.hub_diameter / 2 + p.resolution:.4g} mm) so the arm ends outside the hub",
            )
        if len(arms) == 0:
            raise ParameterError("arms", tuple(arms), "a node needs at least one arm")
        angles = []
        for i, a in enumerate(arms):
            try:
                v = float(a)
            except (TypeError, ValueError):
                raise ParameterError(f"arms[{i}]", a, "must be an angle in degrees") from None
            if not math.isfinite(v):
                raise ParameterError(f"arms[{i}]", a, "must be a finite angle in degrees")
            angles.append(round(v % 360.0, 9))
        srt = sorted(angles)
        # arms must be far enough apart that they do not merge into one another
        min_sep = math.degrees(2 * math.asin(min(1.0, self.bar_diameter / (2 * self.arm_length)))) if self.arm_length > 0 else 0
        for a, b in zip(srt, srt[1:] + [srt[0] + 360.0]):
            if len(srt) > 1 and (b - a) < min(min_sep, 359.0) - 1e-9:
                raise ParameterError("arms", tuple(arms), f"arms closer than {min_sep:.3g} degrees overlap")
        self.arms = tuple(angles)
        self._freeze()

    @property
    def name(self) -> str:
        return f"node_{len(self.arms)}arm"

    def arm_point(self, i: int) -> tuple[float, float, float]:
        """End point (mm) of arm ``i`` in the node's frame."""
        a = math.radians(self.arms[i])
        return (self.arm_length * math.cos(a), self.arm_length * math.sin(a), 0.0)

    def _key(self):
        return (self.arms, round(self.arm_length, 9), round(self.hub_diameter, 9), round(self.bar_diameter, 9))

    def _build(self) -> list[Body]:
        r = self.bar_diameter / 2
        pieces = [z_cylinder(self.hub_diameter / 2, -r, r)]
        for i in range(len(self.arms)):
            pieces.append(cylinder_between(r, (0.0, 0.0, 0.0), self.arm_point(i)))
        solid = check_solid(fuse(pieces), "node")
        return [Body("node", "rigid", solid)]

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, "arms_deg": list(self.arms), "arm_length_mm": self.arm_length,
                "hub_diameter_mm": self.hub_diameter}

    def __repr__(self) -> str:
        return f"CrossNode(arms={self.arms}, arm_length={self.arm_length:g})"
