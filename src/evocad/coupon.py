"""Calibration coupons: what a user prints to calibrate the fold joints of a new material.

* :func:`hexagon_coupon` - the planar hexagon of the paper's Fig. 2D: six bars and five identical fold
  joints, printed as a straight strip, that fold in the print plane and close into a hexagon.  Measuring
  its angles (and the closing gap) checks one row of Table 1; timing the fold gives Table 2.
* :func:`fold_strip_coupon` - a straight strip of joints at chosen stopper distances (default: the
  distances of the profile's Table 1; all snapped to the printer grid, repeated pairs dropped; optional
  stopper diameters and a repeat count), alternating direction so the strip zig-zags in the plane instead
  of curling onto itself; measuring each angle gives a new Table 1.
* :func:`linear_coupon` / :func:`ring_coupon` - bars joined by a few copies of one stretching primitive,
  for measuring the expanding layer's swelling and checking the ring rule.

They print flat and lie on the bed (joints fold in the print plane: ``plane_rotation = 90``).  Every coupon
has a measurement sheet (:meth:`Coupon.sheet_rows`, columns :attr:`Coupon.sheet_columns`; see
:mod:`evocad.app.lab.sheets`) whose measured column the user fills in for ``evocad calibrate``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from .chain import Chain
from .errors import ParameterError
from .model import Assembly
from .primitives import Bar, FoldJoint, LinearStretch, RingStretch
from .primitives._base import integer, positive, resolve_profile
from .profile import INCH_MM, Profile

__all__ = ["Coupon", "hexagon_coupon", "fold_strip_coupon", "linear_coupon", "ring_coupon"]

FOLD_SHEET = ("joint", "distance_mm", "stopper_diameter_mm", "predicted_angle_deg", "measured_angle_deg",
              "distance_inch", "direction", "calibrated")
LINEAR_SHEET = ("sample", "layers", "dry_thickness_mm", "predicted_wet_thickness_mm", "measured_wet_thickness_mm",
                "printed_length_mm", "predicted_length_mm")
RING_SHEET = ("sample", "radius_mm", "printed_length_mm", "predicted_length_mm", "measured_length_mm")


@dataclass
class Coupon:
    """A printable calibration coupon: a chain of bars and fold joints plus its measurement sheet."""

    name: str
    chain: Chain
    description: str
    profile: Profile
    meta: dict[str, Any] = field(default_factory=dict)
    kind: str = "fold"  # what the sheet measures: "fold", "linear" or "ring"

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

    @property
    def sheet_columns(self) -> tuple[str, ...]:
        """Columns of this coupon's measurement sheet (the measured one empty when written)."""
        return {"fold": FOLD_SHEET, "linear": LINEAR_SHEET, "ring": RING_SHEET}[self.kind]

    def sheet_rows(self) -> list[dict[str, Any]]:
        """One row per joint (fold) or stretching sample (linear, ring), mm and degrees."""
        if self.kind == "fold":
            return [{"joint": r["joint"], "distance_mm": r["gap_mm"], "stopper_diameter_mm": r["stopper_diameter_mm"],
                     "predicted_angle_deg": r["predicted_angle_deg"], "distance_inch": r["gap_inch"],
                     "direction": r["direction"], "calibrated": r["calibrated"]} for r in self.measurement_sheet()]
        elems = [e for e in self.chain.elements if isinstance(e, (LinearStretch, RingStretch))]
        lin = self.profile.linear
        if self.kind == "linear":
            return [{"sample": k + 1, "layers": e.layers, "dry_thickness_mm": lin.layer_dry,
                     "predicted_wet_thickness_mm": lin.layer_wet, "printed_length_mm": e.printed_length,
                     "predicted_length_mm": e.activated_length} for k, e in enumerate(elems)]
        return [{"sample": k + 1, "radius_mm": e.radius, "printed_length_mm": e.printed_length,
                 "predicted_length_mm": e.activated_length} for k, e in enumerate(elems)]

    def kinetics_rows(self, step_min: float = 0.5) -> list[dict[str, Any]]:
        """Kinetics sheet rows (fold coupons): times every ``step_min`` minutes until 99 % activation, with
        the angle between the bars of the first joint the profile predicts (the measured column empty)."""
        if self.kind != "fold" or not self.joints:
            return []
        j = self.joints[0]
        t_end = self.profile.kinetics.time_at(0.99)
        n = max(2, int(t_end / positive("step_min", step_min, "minutes")) + 1)
        return [{"time_min": k * step_min, "predicted_angle_deg": j.angle_at(k * step_min)} for k in range(n)]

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


def _between_bars(primitives: Sequence[Any], bar_length: float, profile: Profile) -> list:
    """``bar, primitive, bar, primitive, ..., bar``: each primitive between bars of ``bar_length`` mm."""
    elems: list = [Bar(bar_length, profile=profile)]
    for prim in primitives:
        elems += [prim, Bar(bar_length, profile=profile)]
    return elems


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
    *,
    diameters_mm: Sequence[float] | None = None,
    repeats: int = 1,
    name: str = "fold_strip_coupon",
) -> Coupon:
    """A strip of joints at the given stopper distances (mm; default: Table 1's, on the printer grid).

    ``diameters_mm`` (one per distance; default the profile's calibration stopper diameter) sets each
    joint's stoppers; every distinct (distance, diameter) pair is printed ``repeats`` times in a row.
    """
    p = resolve_profile(profile)
    bl = positive("bar_length", bar_length)
    reps = integer("repeats", repeats, 1, 20)
    lo, hi = p.fold_distance_range()
    if distances_mm is None:
        raw = [float(d) for d in p.fold.distance[::-1]]
    else:
        if len(distances_mm) == 0:
            raise ParameterError("distances_mm", list(distances_mm), "give at least one stopper distance")
        raw = [positive(f"distances_mm[{i}]", d) for i, d in enumerate(distances_mm)]
    if diameters_mm is None:
        dias = [p.fold.stopper_diameter] * len(raw)
    else:
        if len(diameters_mm) != len(raw):
            raise ParameterError("diameters_mm", list(diameters_mm), f"give one stopper diameter per distance ({len(raw)})")
        dias = [p.printer.snap(positive(f"diameters_mm[{i}]", d)) for i, d in enumerate(diameters_mm)]
    # on the printer grid (inside the table where the request was), without repeated pairs
    pairs: list[tuple[float, float]] = []
    for i, d in enumerate(raw):
        g = p.printer.snap(d)
        if lo <= d <= hi and g > hi + 1e-9:
            g = p.printer.snap(d, "down")
        if lo <= d <= hi and g < lo - 1e-9:
            g = p.printer.snap(d, "up")
        if g < p.resolution - 1e-12:
            raise ParameterError(f"distances_mm[{i}]", d, f"must be at least one voxel ({p.resolution:.4g} mm)")
        if all(abs(g - e) > 1e-9 or abs(dias[i] - f) > 1e-9 for e, f in pairs):
            pairs.append((g, dias[i]))
    joints: list = []
    for d, dia in pairs:
        for _ in range(reps):
            joints.append(FoldJoint(d, dia, plane_rotation=90.0, direction=1 if len(joints) % 2 == 0 else -1,
                                    bar_length=0.0, column=column, profile=p))  # type: ignore[arg-type]
    k = len(joints)
    elems = _between_bars(joints, bl, p)
    ds = [d for d, _ in pairs]
    return Coupon(
        name,
        Chain(elems, name="fold_strip"),
        f"fold calibration strip: {k} joints at stopper distances {', '.join(f'{d:.4f}' for d in ds)} mm"
        + (f", {reps} of each" if reps > 1 else ""),
        p,
        {"distances_mm": ds, "stopper_diameters_mm": [dia for _, dia in pairs], "repeats": reps, "bar_length_mm": bl},
    )


def linear_coupon(layers: int, profile: "Profile | str | None" = None, samples: int = 3,
                  bar_length: float = 8.0, rigid_thickness: float | None = None) -> Coupon:
    """``samples`` copies of a linear stack of ``layers`` expanding layers between bars (mm).

    Its sheet asks for the swollen thickness of one layer; ``evocad calibrate`` fits the profile's
    ``linear.layer_thickness_wet_mm`` from it.
    """
    p = resolve_profile(profile)
    n = integer("layers", layers, 1, 10_000)
    m = integer("samples", samples, 1, 20)
    bl = positive("bar_length", bar_length)
    t = LinearStretch.min_rigid_thickness(n, p) if rigid_thickness is None else rigid_thickness
    prim = LinearStretch(n, t, profile=p)
    return Coupon("linear_coupon", Chain(_between_bars([prim] * m, bl, p), name="linear"),
                  f"linear calibration coupon: {m} stacks of {n} layers ({prim.printed_length:.3f} -> "
                  f"{prim.activated_length:.3f} mm predicted)", p,
                  {"layers": n, "samples": m, "bar_length_mm": bl}, kind="linear")


def ring_coupon(radius: float, profile: "Profile | str | None" = None, samples: int = 3,
                bar_length: float = 8.0) -> Coupon:
    """``samples`` copies of a bilayer ring of centre-line ``radius`` mm between bars (a check of the
    half-circumference rule: its sheet asks for the span after activation)."""
    p = resolve_profile(profile)
    m = integer("samples", samples, 1, 20)
    bl = positive("bar_length", bar_length)
    prim = RingStretch(radius, profile=p)
    return Coupon("ring_coupon", Chain(_between_bars([prim] * m, bl, p), name="ring"),
                  f"ring coupon: {m} rings of radius {prim.radius:.4f} mm ({prim.printed_length:.3f} -> "
                  f"{prim.activated_length:.3f} mm predicted)", p,
                  {"radius_mm": prim.radius, "samples": m, "bar_length_mm": bl}, kind="ring")
