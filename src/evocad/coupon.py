"""Calibration coupons: what a user prints to calibrate the fold joints of a new material.

* :func:`hexagon_coupon` - the planar hexagon of the paper's Fig. 2D: six bars and five identical fold
  joints, printed as a straight strip, that fold in the print plane and close into a hexagon.  Measuring
  its angles (and the closing gap) checks one row of Table 1; timing the fold gives Table 2.
* :func:`fold_strip_coupon` - a straight strip of joints at chosen stopper distances (default: the
  distances of the profile's Table 1; all snapped to the printer grid, repeats dropped), alternating direction so the strip zig-zags in the plane instead
  of curling onto itself; measuring each angle gives a new Table 1.

Both print flat and lie on the bed (joints fold in the print plane: ``plane_rotation = 90``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from .chain import Chain
from .errors import ParameterError
from .model import Assembly
from .primitives import Bar, FoldJoint
from .primitives._base import positive, resolve_profile
from .profile import INCH_MM, Profile

__all__ = ["Coupon", "hexagon_coupon", "fold_strip_coupon"]


@dataclass
class Coupon:
    """A printable calibration coupon: a chain of bars and fold joints plus its measurement sheet."""

    name: str
    chain: Chain
    description: str
    profile: Profile
    meta: dict[str, Any] = field(default_factory=dict)

    def assembly(self, fraction: float = 0.0) -> Assembly:
        """The coupon as printed (``fraction=0``) or activated (``fraction=1``)."""
        a = self.chain.assembly(self.name if fraction == 0 else f"{self.name}_activated", fraction)
        a.meta.update(self.meta)
        return a

    @property
    def joints(self) -> list[FoldJoint]:
        return [j for _, j in self.chain.joints()]

    def vertices(self, fraction: float = 1.0) -> np.ndarray:
        """The coupon's polyline (mm) at an activation fraction (joint virtual vertices and ends)."""
        return self.chain.vertices(fraction)

    def closing_gap(self, fraction: float = 1.0) -> float:
        """Exact distance (mm) between the first and last bodies of the chain at ``fraction``."""
        from .geometry import min_distance

        bodies = self.chain.bodies(fraction)
        return min_distance(bodies[0].shape, bodies[-1].shape)

    def measurement_sheet(self) -> list[dict[str, Any]]:
        """One row per joint: what was printed and what the profile predicts (mm, inch, degrees)."""
        rows = []
        for k, j in enumerate(self.joints):
            row = {
                "joint": k + 1,
                "gap_mm": j.gap,
                "gap_inch": j.gap / INCH_MM,
                "stopper_diameter_mm": j.stopper_diameter,
                "direction": j.direction,
                "predicted_angle_deg": j.stop_angle,
                "calibrated": j.calibrated,
            }
            if self.profile.is_calibrated_distance(j.gap):
                row["table_real_deg"] = self.profile.fold_angle(j.gap, "real")
                row["table_expected_deg"] = self.profile.fold_angle(j.gap, "expected")
            rows.append(row)
        return rows


def hexagon_coupon(
    profile: "Profile | str | None" = None,
    side: float = 20.0,
    angle: float = 120.0,
    column: str = "real",
) -> Coupon:
    """The paper's hexagon (Fig. 2D): five joints at ``angle`` between bars close six bars of ``side`` mm.

    The last side is three quarters long, so the free end stops short of the first corner whatever the
    real angles come out as; the closing gap (:meth:`Coupon.closing_gap`) is one of the measurements.
    """
    p = resolve_profile(profile)
    s = positive("side", side)
    a = positive("angle", angle, "degrees")
    if not 0 < a < 180:
        raise ParameterError("angle", a, "must be between 0 and 180 degrees between the bars")
    # a calibration coupon prints the calibration joint itself: the profile's stopper diameter, and the
    # table's stopper distance for the angle snapped to the printer grid
    amin, amax = p.fold_range(column)  # type: ignore[arg-type]
    g = p.fold_distance(a, column, extrapolate=not (amin <= a <= amax))  # type: ignore[arg-type]
    lo, hi = p.fold_distance_range()
    gq = p.printer.snap(g)
    if lo <= g <= hi and not lo - 1e-9 <= gq <= hi + 1e-9:
        gq = p.printer.snap(g, "up" if gq < lo else "down")
    joint = FoldJoint(gq, p.fold.stopper_diameter, plane_rotation=90.0, profile=p, column=column, bar_length=0.0)  # type: ignore[arg-type]
    t = joint.vertex_distance(joint.stop_fold)
    inner = s - 2 * t
    first = s - t
    last = 0.75 * s - t  # the last side is 3/4 long: the free end stops short of the first corner
    if min(inner, last) < 2 * p.bar.diameter:
        raise ParameterError("side", s, f"must be >= {(2 * p.bar.diameter + t) / 0.75:.4g} mm for these joints")
    elems: list = [Bar(first, profile=p)]
    for k in range(5):
        elems.append(joint)
        elems.append(Bar(last if k == 4 else inner, profile=p))
    chain = Chain(elems, name="hexagon")
    return Coupon(
        "hexagon_coupon",
        chain,
        f"planar hexagon calibration coupon: 5 joints at {joint.stop_angle:.2f} deg, sides {s:g} mm",
        p,
        {"side_mm": s, "joint_angle_deg": joint.stop_angle, "last_side_mm": 0.75 * s},
    )


def fold_strip_coupon(
    distances_mm: Sequence[float] | None = None,
    profile: "Profile | str | None" = None,
    bar_length: float = 12.0,
    column: str = "real",
) -> Coupon:
    """A strip of joints at the given stopper distances (mm; default: Table 1's, on the printer grid)."""
    p = resolve_profile(profile)
    bl = positive("bar_length", bar_length)
    lo, hi = p.fold_distance_range()
    if distances_mm is None:
        raw = [float(d) for d in p.fold.distance[::-1]]
    else:
        if len(distances_mm) == 0:
            raise ParameterError("distances_mm", list(distances_mm), "give at least one stopper distance")
        raw = [positive(f"distances_mm[{i}]", d) for i, d in enumerate(distances_mm)]
    # on the printer grid (inside the table where the request was), without repeats
    ds: list[float] = []
    for i, d in enumerate(raw):
        g = p.printer.snap(d)
        if lo <= d <= hi and g > hi + 1e-9:
            g = p.printer.snap(d, "down")
        if lo <= d <= hi and g < lo - 1e-9:
            g = p.printer.snap(d, "up")
        if g < p.resolution - 1e-12:
            raise ParameterError(f"distances_mm[{i}]", d, f"must be at least one voxel ({p.resolution:.4g} mm)")
        if all(abs(g - e) > 1e-9 for e in ds):
            ds.append(g)
    elems: list = [Bar(bl, profile=p)]
    for k, d in enumerate(ds):
        elems.append(FoldJoint(d, p.fold.stopper_diameter, plane_rotation=90.0, direction=1 if k % 2 == 0 else -1,
                               bar_length=0.0, column=column, profile=p))  # type: ignore[arg-type]
        elems.append(Bar(bl, profile=p))
    return Coupon(
        "fold_strip_coupon",
        Chain(elems, name="fold_strip"),
        f"fold calibration strip: {len(ds)} joints at stopper distances {', '.join(f'{d:.4f}' for d in ds)} mm",
        p,
        {"distances_mm": ds, "bar_length_mm": bl},
    )
