"""Stopper levers: fold-joint stoppers whose contact reaches past the disk rim (printable margins).

**Why.**  A disk-stopped joint stops at ``phi = K g / c`` (``c`` the contact radius: bending line to the
point where the facing stoppers meet, :mod:`evocad.primitives.fold`).  So a fold ``phi`` needs a gap of
``g = phi c / K``, i.e. ``phi c / (K v)`` XY voxels ``v``, and one voxel of print error in the gap moves the
stop by ``K v / c`` rad.  Both depend on the joint only through ``c``: a *longer* lever arm gives a larger
gap for the same angle and a smaller error per voxel (a shorter one does the opposite).  With the
calibration stoppers (D0 = 3 mm, ``c = D0/2 - delta = 1.29`` mm, ``delta`` the calibrated bending-line
shift) a 5 degree fold is 1.3 voxels and every joint moves 3.8 deg per voxel.  More gaps in series do not
help: each of ``K`` gaps then carries ``phi c / K`` and a systematic voxel error moves the fold ``K`` times.

**The lever.**  Each stopper disk carries a flat rib on its contact side whose tip face, normal to the
contact direction ``n``, stands at height ``H`` above the bar axis (``H > D/2``).  The facing ribs of a gap
meet there first, so the contact radius is ``c = H - delta`` and, in closed form::

    stop fold  phi = K g / (H - delta)        gap  g = phi (H - delta) / K        sensitivity  K v / (H - delta)

The rib's faces are the disk's (same thickness ``d``, flush), so the arc-hinge kinematics (hinge strip,
bending line, ``X(q)``) are exactly those of a plain joint with the same gap: only the stop moves.

**Where it may reach.**  The rib must not collide with the rest of a flat-printed grid.  In the print
plane (the joint frame's Y) nothing may reach farther from the bar axis than the largest stopper disk the
layout already leaves room for (``fold.max_stopper_diameter_mm / 2``); out of the plane (Z) nothing else is
printed, and the rib may reach ``MAX_LEVER_REACH_BAR_DIAMETERS`` bar diameters.  The joint is turned by
``psi`` about its axis (prototype +Z -> ``n = (0, sin psi, cos psi)``), so a rib along ``n`` would reach into
the plane by ``H |sin psi|``; the rib therefore *leans*: its tip centre sits at ``y_t`` across the hinge
(prototype frame, whole XY voxels), a parallelogram whose tip edge stays normal to ``n``.  The largest tip height is

    H_max(psi) = (A - w/2 |cos psi|) |sin psi| + (Z - w/2 |sin psi|) |cos psi|

(``A`` the in-plane, ``Z`` the out-of-plane reach, ``w`` the rib width), with the lean limited to
``MAX_LEAN_DEG``.  At ``psi = 0`` (folds about the print normal) ``H_max = Z``; at ``psi = 90`` it is ``A``,
no better than the largest disk.

**Stiffness.**  A rib is a cantilever of rigid material, length ``L_r = sqrt(H^2 + y_t^2)``, section
``w x d``, loaded at its tip by the contact force ``F = lambda / c`` (``lambda`` the stop's contact moment).
Its tip yields ``F L_r^3 / (3 E w d^3 / 12)`` along the axis; two ribs per contact give a stop error of
``2 F L_r^3 / (3 E I c)``: for the 6 mm rib, E = 2 GPa, w = 1.2 mm, d = 0.6 mm and a contact force of
0.05 N that is 0.016 deg (docs/physics.md), far below the voxel steps it removes, so the mechanics
keeps the stop rigid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..profile import Profile

__all__ = ["LeverGeometry", "MARGIN_VOXELS", "MAX_LEVER_REACH_BAR_DIAMETERS", "MAX_LEAN_DEG",
           "LEVER_ANGLE_TOLERANCE_DEG", "lever_reach", "max_lever_height", "lever_tip_offset",
           "lever_in_plane_extent", "LeverChoice", "choose_lever"]

#: the gap (voxels) a joint should have at least; below it the quantizer looks for a lever
MARGIN_VOXELS = 4
#: how far (in bar diameters, from the bar axis) a lever may reach out of the print plane
MAX_LEVER_REACH_BAR_DIAMETERS = 3.0
#: steepest lean of a lever rib away from its contact direction (deg); keeps the rib a stout cantilever
MAX_LEAN_DEG = 60.0
#: a lever variant may miss the requested stop by this much more than the plain disk choice does (deg)
LEVER_ANGLE_TOLERANCE_DEG = 0.1


@dataclass(frozen=True)
class LeverGeometry:
    """A stopper rib (prototype frame, mm): tip height ``height`` along +Z (the contact side), tip centre
    ``offset`` along Y (the lean), ``width`` across (Y), as thick along X as the disk it sits on."""

    height: float
    offset: float
    width: float

    def outline(self) -> list[tuple[float, float]]:
        """The rib's (y, z) outline: base on the bar axis, tip edge at ``z = height``."""
        w2 = self.width / 2
        return [(-w2, 0.0), (w2, 0.0), (self.offset + w2, self.height), (self.offset - w2, self.height)]

    @property
    def length(self) -> float:
        """Rib length from the bar axis to the tip centre (mm)."""
        return math.hypot(self.height, self.offset)


def lever_reach(profile: Profile) -> tuple[float, float, float]:
    """(in-plane, out-of-plane reach, rib width) in mm for a profile: the largest stopper radius,
    ``MAX_LEVER_REACH_BAR_DIAMETERS`` bar diameters, one bar diameter."""
    f = profile.fold
    d = profile.bar.diameter
    return f.max_stopper_diameter / 2, MAX_LEVER_REACH_BAR_DIAMETERS * d, d


def _basis(psi_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Print-frame (Y, Z) images of the prototype's +Y and +Z (the contact direction n) for plane ``psi``."""
    s, c = math.sin(math.radians(psi_deg)), math.cos(math.radians(psi_deg))
    return np.array([c, -s]), np.array([s, c])


def lever_in_plane_extent(lever: LeverGeometry, psi_deg: float) -> tuple[float, float]:
    """(max |Y|, max |Z|) of the rib's outline in the print frame (mm) with the joint turned by ``psi``."""
    e, n = _basis(psi_deg)
    pts = np.array([y * e + z * n for y, z in lever.outline()])
    return float(np.abs(pts[:, 0]).max()), float(np.abs(pts[:, 1]).max())


def lever_tip_offset(height: float, psi_deg: float, profile: Profile) -> float | None:
    """The lean ``y_t`` (mm, a whole number of XY voxels, nearest 0) that keeps a rib of tip ``height``
    inside the reach limits at plane ``psi``; None when none does.  On the printer's grid because the
    printer cannot place the rib finer, and so that joints at nearby planes share one prototype (a
    continuous lean made every lever joint of a 30x30 grid its own solid)."""
    a_lim, z_lim, w = lever_reach(profile)
    e, n = _basis(psi_deg)
    lo, hi = -height * math.tan(math.radians(MAX_LEAN_DEG)), height * math.tan(math.radians(MAX_LEAN_DEG))
    for k, lim in ((0, a_lim), (1, z_lim)):
        for sgn in (-1.0, 1.0):  # the two tip corners: (y_t + sgn w/2) e + height n, component k in [-lim, lim]
            base = sgn * w / 2 * e[k] + height * n[k]
            if abs(e[k]) < 1e-12:
                if abs(base) > lim + 1e-9:
                    return None
                continue
            a, b = (-lim - base) / e[k], (lim - base) / e[k]
            lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
    if lo > hi + 1e-12:
        return None
    res = profile.printer.xy_resolution
    if lo > 0:
        y = math.ceil(lo / res - 1e-9) * res
    elif hi < 0:
        y = math.floor(hi / res + 1e-9) * res
    else:
        y = 0.0
    if not lo - 1e-9 <= y <= hi + 1e-9:  # no grid point in the allowed interval
        return None
    return float(y)


def max_lever_height(psi_deg: float, profile: Profile) -> float:
    """Largest printable tip height (mm, on the XY grid) of a lever at plane ``psi`` (see the module docs)."""
    a_lim, z_lim, w = lever_reach(profile)
    s, c = abs(math.sin(math.radians(psi_deg))), abs(math.cos(math.radians(psi_deg)))
    h = max(a_lim - w / 2 * c, 0.0) * s + max(z_lim - w / 2 * s, 0.0) * c
    res = profile.printer.xy_resolution
    h = math.floor(h / res + 1e-9) * res
    while h > 0 and lever_tip_offset(h, psi_deg, profile) is None:  # the lean limit binds
        h -= res
    return max(h, 0.0)


@dataclass(frozen=True)
class LeverChoice:
    """A lever variant for a stop: ``gap`` (mm), ``height`` and ``offset`` of the rib (mm), its stop fold (deg)."""

    gap: float
    height: float
    offset: float
    stop_fold: float


def choose_lever(fold_deg: float, profile: Profile, psi_deg: float, *, column: str = "real",
                 tolerance_deg: float = LEVER_ANGLE_TOLERANCE_DEG, printed_fold: float = 0.0,
                 max_fold_deg: float = 170.0, target_voxels: int | None = MARGIN_VOXELS) -> LeverChoice | None:
    """The lever variant stopping within ``tolerance_deg`` of ``fold_deg`` with a gap of (at least)
    ``target_voxels`` voxels.

    Gaps are whole XY voxels, tip heights on the XY grid from one voxel above the calibration disk's rim
    to :func:`max_lever_height` at plane ``psi``.  Among the variants within the tolerance: the fewest gap
    voxels that reach ``target_voxels`` (the joint stays as close to its plain length as the margin allows:
    the layout's bar lengths were solved for that), else the most voxels there are (``target_voxels=None``:
    always the most); then the smaller stop error, then the shorter rib.  None when no lever fits.
    """
    p = profile
    f = p.fold
    res = p.printer.xy_resolution
    r_disk = f.stopper_diameter / 2
    h_max = max_lever_height(psi_deg, p)
    h_min = (math.floor(r_disk / res + 1e-9) + 1) * res
    if h_max < h_min - 1e-12 or fold_deg <= 0:
        return None
    heights = np.arange(round(h_min / res), round(h_max / res) + 1) * res
    phi = math.radians(fold_deg)
    n_max = max(1, math.ceil((phi + math.radians(tolerance_deg)) * h_max / (f.gaps * res)) + 1)
    gaps = np.arange(1, n_max + 1) * res
    off = np.asarray(p.fold_offset(gaps, column), float)  # type: ignore[arg-type]
    c = heights[None, :] - off[:, None]
    stop = np.degrees(f.gaps * gaps[:, None] / c)
    err = np.abs(stop - fold_deg)
    ok = (c > res) & (err <= tolerance_deg + 1e-9) & (stop < max_fold_deg) & (stop > printed_fold + 1e-6)
    if printed_fold < 0:
        ok &= np.degrees(f.gaps * gaps[:, None] / (r_disk + off[:, None])) > -printed_fold + 1e-6
    if not ok.any():
        return None
    rows = np.flatnonzero(ok.any(axis=1))  # gap voxel counts (minus one) that can stop within tolerance
    enough = rows[rows + 1 >= target_voxels] if target_voxels is not None else rows[:0]
    i = int(enough.min()) if enough.size else int(rows.max())
    cost = np.where(ok[i], err[i] + 1e-6 * heights, np.inf)
    j = int(np.argmin(cost))
    offset = lever_tip_offset(float(heights[j]), psi_deg, p)
    if offset is None:  # cannot happen below max_lever_height; guard anyway
        return None
    return LeverChoice(float(gaps[i]), float(heights[j]), offset, float(stop[i, j]))
