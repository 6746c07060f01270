"""How a fold joint's printable geometry is chosen for a stop angle (mm, degrees).

:func:`choose_geometry` puts plain stopper disks on the printer grid (gap and diameter in whole XY voxels)
so that the closed-form stop ``K g / (D/2 - delta)`` is nearest the request, staying near the calibrated
stoppers.  :func:`choose_variant` adds the stopper-lever variant (:mod:`evocad.primitives.lever`) for
joints outside the calibrated range: the variant with the widest gap that still stops within tolerance.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import CalibrationRangeError, ParameterError
from ..profile import Profile
from .lever import LEVER_ANGLE_TOLERANCE_DEG, MARGIN_VOXELS, choose_lever

__all__ = ["check_angle", "choose_geometry", "choose_variant", "MAX_FOLD_DEG", "DIAMETER_WEIGHT_DEG_PER_MM"]

MAX_FOLD_DEG = 170.0  # beyond this the bars of a stand-alone joint would meet
DIAMETER_WEIGHT_DEG_PER_MM = 1.0  # for_angle: 1 mm of stopper diameter away from the calibrated one costs 1 deg


def check_angle(deg: object, profile: Profile, column: str = "real", extrapolate: bool = False) -> tuple[float, bool]:
    """``(angle, inside)``: ``deg`` (degrees between the bars after activation) as a float, and whether it
    lies in the profile's calibrated range (``column`` of Table 1).  Raises :class:`ParameterError` for an
    angle no joint can make and :class:`CalibrationRangeError` outside the calibrated range unless
    ``extrapolate``.  Needs no CAD kernel, so a command line checks an angle before loading it."""
    try:
        a = float(deg)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ParameterError("angle", deg, "must be a number") from None
    if not math.isfinite(a):
        raise ParameterError("angle", a, "must be a finite number")
    if a <= 0:
        raise ParameterError("angle", a, "must be > 0 degrees")
    if not a < 180:
        raise ParameterError("angle", a, "must be between 0 and 180 degrees between the bars (180 is straight: no fold)")
    if 180.0 - a >= MAX_FOLD_DEG:
        raise ParameterError("angle", a, f"needs a fold of {180 - a:.4g} degrees; a joint folds less than "
                             f"{MAX_FOLD_DEG:g} (angle between the bars > {180 - MAX_FOLD_DEG:g} degrees)")
    amin, amax = profile.fold_range(column)
    inside = amin - 1e-6 <= a <= amax + 1e-6  # tolerate round-off at the table ends
    if not inside and not extrapolate:
        raise CalibrationRangeError(
            "angle", a,
            f"calibrated range of profile {profile.name!r} ({column} column) is {amin:g}..{amax:g} degrees between the bars",
            "pass extrapolate=True to build an uncalibrated joint from the geometric model",
        )
    return a, inside


def choose_geometry(
    angle: float,
    profile: Profile,
    *,
    column: str = "real",
    calibrated_only: bool = True,
    printed_fold: float = 0.0,
) -> tuple[float, float]:
    """Grid-quantized (gap, stopper diameter) in mm whose stop angle is nearest ``angle``.

    Gaps and diameters are whole XY voxels, diameters within the profile's stopper range, gaps inside
    Table 1 when ``calibrated_only``.  The choice minimises the angle error plus
    ``DIAMETER_WEIGHT_DEG_PER_MM`` (1 degree per mm; a fifth of it beyond the table, where there is
    no measured geometry to stay near) times the distance from the calibrated stopper diameter: the
    joint stays near the measured geometry unless leaving it buys accuracy.
    """
    p = profile
    f = p.fold
    res = p.printer.xy_resolution
    target = math.radians(180.0 - angle)
    n_d = np.arange(math.ceil(f.min_stopper_diameter / res - 1e-9), math.floor(f.max_stopper_diameter / res + 1e-9) + 1)
    diam = n_d * res
    # gap candidates: every voxel count that can reach the target for some diameter
    c_hi = diam.max() / 2 - min(p.fold_offset_limits(column)) + 1.0  # type: ignore[arg-type]
    n_g_max = max(2, math.ceil(target * c_hi / f.gaps / res) + 2)
    n_g = np.arange(1, n_g_max + 1)
    gap = n_g * res
    if calibrated_only:
        lo, hi = p.fold_distance_range()
        keep = (gap >= lo - 1e-9) & (gap <= hi + 1e-9)
        if keep.any():
            gap = gap[keep]
    off = np.asarray(p.fold_offset(gap, column), float)  # type: ignore[arg-type]
    c = diam[None, :] / 2 - off[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = np.where(c > 0, f.gaps * gap[:, None] / c, np.inf)
    ok = np.isfinite(phi) & (np.degrees(phi) < MAX_FOLD_DEG)
    # the hinge strip must fit in the stoppers and the stoppers clear the bars
    corner = math.hypot(f.strip_width / 2, f.strip_rigid / 2 + f.strip_expanding)
    ok &= (diam[None, :] / 2 > corner) & (diam[None, :] / 2 > p.bar.diameter / 2 + res)
    ok &= np.degrees(phi) > printed_fold + 1e-6
    if printed_fold < 0:
        back = f.gaps * gap[:, None] / (diam[None, :] / 2 + off[:, None])
        ok &= np.degrees(back) > -printed_fold + 1e-6
    if not ok.any():
        raise ParameterError("angle", angle, f"no printable stopper geometry reaches it with profile {p.name!r}")
    err = np.where(ok, np.abs(phi - target), np.inf)
    # cost: angle error (deg) plus DIAMETER_WEIGHT deg per mm away from the calibrated stoppers, so
    # the joint stays near the geometry Table 1 was measured on unless that costs real accuracy
    weight = DIAMETER_WEIGHT_DEG_PER_MM if calibrated_only else DIAMETER_WEIGHT_DEG_PER_MM / 5
    cost = np.degrees(err) + weight * np.abs(diam[None, :] - f.stopper_diameter)
    i, j = np.unravel_index(int(np.argmin(cost)), cost.shape)
    return float(gap[i]), float(diam[j])


def choose_variant(
    angle: float,
    profile: Profile,
    *,
    plane: float | None = None,
    column: str = "real",
    calibrated_only: bool = True,
    printed_fold: float = 0.0,
) -> tuple[float, float, float, float]:
    """(gap, stopper diameter, lever, lever offset) in mm for a stop at ``angle`` between the bars.

    The plain disk choice (:func:`choose_geometry`) unless the joint is outside the calibrated range
    (``calibrated_only`` False), its effective plane rotation ``plane`` (deg) is known and its plain gap
    is narrower than ``MARGIN_VOXELS``: then the stopper-lever variant that stops within
    ``LEVER_ANGLE_TOLERANCE_DEG`` more than the plain one's error with a gap of at least ``MARGIN_VOXELS``
    (the fewest voxels that do, else the most; :func:`~evocad.primitives.lever.choose_lever`), if its gap
    is wider than the plain one's.
    """
    p = profile
    gap, dia = choose_geometry(angle, p, column=column, calibrated_only=calibrated_only, printed_fold=printed_fold)
    res = p.printer.xy_resolution
    if calibrated_only or plane is None or round(gap / res) >= MARGIN_VOXELS or p.is_calibrated_distance(gap):
        return gap, dia, 0.0, 0.0
    target = 180.0 - angle
    plain = math.degrees(p.fold.gaps * gap / (dia / 2 - float(p.fold_offset(gap, column))))  # type: ignore[arg-type]
    tol = abs(plain - target) + LEVER_ANGLE_TOLERANCE_DEG
    lev = choose_lever(target, p, plane, column=column, tolerance_deg=tol, printed_fold=printed_fold,
                       max_fold_deg=MAX_FOLD_DEG)
    if lev is None or round(lev.gap / res) <= round(gap / res):
        return gap, dia, 0.0, 0.0
    return lev.gap, p.fold.stopper_diameter, lev.height, lev.offset
