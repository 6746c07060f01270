"""Quantization: from required folds and stretches to printable primitives (profile grid, caches).

Folds: :meth:`Quantizer.fold` takes the plain stopper disks nearest the requested stop; given the joint's
effective plane rotation (``plane``) a joint outside the calibrated range may instead take stopper levers
(:mod:`evocad.primitives.lever`), whichever stops within tolerance with the most gap voxels, so gentle folds
are not printed at the one-voxel floor.  The choice depends only on (fold, printed fold, plane), so it is
deterministic and cached.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any


from ..errors import EvocadError, ParameterError
from ..physics import fold_length
from ..primitives import FoldJoint, FoldParams, LinearStretch, RingStretch
from ..primitives.fold import MAX_FOLD_DEG
from ..primitives.lever import LEVER_ANGLE_TOLERANCE_DEG, MARGIN_VOXELS
from ..profile import Profile

__all__ = ["Quantizer", "StretchChoice", "FoldChoice"]


@dataclass(frozen=True)
class FoldChoice:
    primitive: dict[str, Any] | None  # FoldParams.to_dict(); None: a rigid connection (fold too small to print)
    fold: float  # realized fold (deg)
    calibrated: bool
    problem: str | None = None


@dataclass(frozen=True)
class StretchChoice:
    primitive: dict[str, Any] | None  # LinearParams / RingParams .to_dict()
    extension: float  # realized (mm)
    printed_length: float  # mm along the bar
    problem: str | None = None


class Quantizer:
    """Chooses printable fold joints and stretch primitives for a profile; results are cached.

    ``margins`` (default True) lets uncalibrated fold joints with a known plane take stopper levers; False
    keeps plain disks everywhere (the choice before printable margins)."""

    def __init__(self, profile: Profile, column: str = "real", stretch: str = "auto", margins: bool = True):
        if not isinstance(margins, bool):
            raise ParameterError("margins", margins, "must be True or False")
        self.margins = margins
        self.profile = profile
        self.column = column
        if stretch not in ("auto", "linear", "ring", "none"):
            raise ParameterError("stretch", stretch, "must be 'auto', 'linear', 'ring' or 'none'")
        self.stretch_mode = stretch
        f = profile.fold
        res = profile.printer.xy_resolution
        dmax = math.floor(f.max_stopper_diameter / res + 1e-9) * res
        self.min_fold = math.degrees(f.gaps * res / (dmax / 2 - profile.fold_offset(res, column)))  # type: ignore[arg-type]
        self._fold_cache: dict[float, FoldChoice] = {}
        self.ring_min_extension = (math.pi - 2) * RingStretch.min_radius(profile)
        self.linear_step = profile.linear.step

    # ---- folds ---------------------------------------------------------------------------------------

    def fold(self, fold_deg: float, printed: float = 0.0, plane: float | None = None) -> FoldChoice:
        """Printable joint stopping nearest ``fold_deg``; ``printed`` is the signed fold as printed (deg);
        ``plane`` the joint's effective plane rotation (deg, :func:`evocad.physics.effective_plane`), which
        lets an uncalibrated joint take stopper levers (None: plain disks only)."""
        pl = None if plane is None or not self.margins else round(float(plane) % 360.0, 7)
        key = (round(float(fold_deg), 7), round(float(printed), 7), pl)
        hit = self._fold_cache.get(key)  # type: ignore[arg-type]
        if hit is None:
            hit = self._fold_cache[key] = self._fold(*key)  # type: ignore[index]
        return hit

    def _fold(self, phi: float, printed: float = 0.0, plane: float | None = None) -> FoldChoice:
        p = self.profile
        if printed == 0.0 and phi < self.min_fold / 2:
            return FoldChoice(None, 0.0, True)
        if printed != 0.0:
            phi = max(phi, printed + 0.2, self.min_fold)
        problem = None
        if phi > MAX_FOLD_DEG - 0.5:
            problem = f"needs a fold of {phi:.2f} deg; joints fold at most {MAX_FOLD_DEG - 0.5:g} deg"
            phi = MAX_FOLD_DEG - 0.5
        angle = 180.0 - max(phi, self.min_fold)
        amin, amax = p.fold_range(self.column)  # type: ignore[arg-type]
        inside = amin - 1e-6 <= angle <= amax + 1e-6  # round-off from coordinates must not decalibrate
        try:
            gap, dia = FoldJoint.choose_geometry(angle, p, column=self.column, calibrated_only=inside, printed_fold=printed)
            lever = lean = 0.0
            # a calibrated plain joint (its stopper distance measured) is never traded for an unmeasured lever
            if (plane is not None and not inside and round(gap / p.printer.xy_resolution) < MARGIN_VOXELS
                    and not p.is_calibrated_distance(gap)):
                # the lever variant may hit folds below the plain joints' one-voxel floor: ask for phi itself
                want = 180.0 - phi if printed == 0.0 else angle
                gap_l, dia_l, lever, lean = FoldJoint.choose_variant(want, p, plane=plane, column=self.column,
                                                                     calibrated_only=False, printed_fold=printed)
                if lever and self._better_than_plain(gap_l, dia_l, lever, gap, dia, 180.0 - want):
                    gap, dia = gap_l, dia_l
                else:
                    lever = lean = 0.0
        except EvocadError as exc:
            return FoldChoice(None, printed, False, f"no printable joint printed at {printed:.2f} deg stops at "
                              f"{phi:.2f} deg ({exc})")
        off = p.fold_offset(gap, self.column)  # type: ignore[arg-type]
        stop = math.degrees(p.fold.gaps * gap / (max(dia / 2, lever) - off))
        calibrated = p.is_calibrated_distance(gap) and not lever
        prim = FoldParams(gap_mm=gap, stopper_diameter_mm=dia, offset_mm=off, gaps=p.fold.gaps, stop_fold_deg=stop,
                          calibrated=calibrated, column=self.column,
                          length_mm=float(fold_length(gap, p.fold.stopper_thickness, p.fold.gaps)),
                          printed_fold_deg=printed, lever_mm=lever, lever_offset_mm=lean)
        return FoldChoice(prim.to_dict(), stop, calibrated, problem)

    def _better_than_plain(self, gap_l: float, dia_l: float, lever: float, gap: float, dia: float, phi: float) -> bool:
        """A lever variant replaces the plain joint when its gap has more voxels and its stop is no more
        than ``LEVER_ANGLE_TOLERANCE_DEG`` further from ``phi`` (deg) than the plain joint's."""
        p, res = self.profile, self.profile.printer.xy_resolution

        def stop(g: float, d: float, h: float) -> float:
            return math.degrees(p.fold.gaps * g / (max(d / 2, h) - float(p.fold_offset(g, self.column))))  # type: ignore[arg-type]

        more = round(gap_l / res) > round(gap / res)
        return more and abs(stop(gap_l, dia_l, lever) - phi) <= abs(stop(gap, dia, 0.0) - phi) + LEVER_ANGLE_TOLERANCE_DEG + 1e-9

    def _partial_ring(self, ext: float, available: float, limit: float, candidates: list[StretchChoice]) -> None:
        """Add the partial ring (RingStretch.partial_for_extension) that fits, if any: it fills the stretch
        between the largest linear stack of the section and the smallest full ring."""
        try:
            ring = RingStretch.partial_for_extension(ext, self.profile, max_length=available, max_outer_radius=limit)
        except EvocadError:
            return
        candidates.append(StretchChoice(_partial_ring_dict(ring), ring.extension, ring.printed_length))

    # ---- stretch ---------------------------------------------------------------------------------------

    def stretch(self, ext: float, available: float, ring_radius_limit: float) -> StretchChoice:
        """Primitive for a required extension ``ext`` (mm) in a bar section of ``available`` mm whose
        ring may have an outer radius of at most ``ring_radius_limit`` mm."""
        p = self.profile
        half = self.linear_step / 2
        if ext < half:
            return StretchChoice(None, 0.0, 0.0)
        candidates: list[StretchChoice] = []
        notes = []
        if self.stretch_mode in ("auto", "linear"):
            try:
                lin = LinearStretch.for_extension(ext, p, max_length=available)
                candidates.append(StretchChoice(_linear_dict(lin), lin.extension, lin.printed_length))
            except EvocadError as exc:
                notes.append(str(exc).split(" (")[0])
                # the largest linear stack that fits
                n = int(available * p.linear.max_strain / self.linear_step + 1e-9)
                while n >= 1:
                    try:
                        lin = LinearStretch.for_extension(n * self.linear_step, p, max_length=available)
                        candidates.append(StretchChoice(_linear_dict(lin), lin.extension, lin.printed_length,
                                                        "partial"))
                        break
                    except EvocadError:
                        n -= 1
        if self.stretch_mode in ("auto", "ring"):
            try:
                ring = RingStretch.for_extension(max(ext, self.ring_min_extension), p)
                if ring.printed_length <= available + 1e-9 and ring.radius + ring.thickness / 2 <= ring_radius_limit + 1e-9:
                    candidates.append(StretchChoice(_ring_dict(ring), ring.extension, ring.printed_length,
                                                    None if ext >= self.ring_min_extension else "partial"))
                else:
                    notes.append(f"a ring for {ext:.3g} mm needs {ring.printed_length:.3g} mm of bar and "
                                 f"{ring.radius + ring.thickness / 2:.3g} mm of clearance, "
                                 f"only {available:.3g} / {ring_radius_limit:.3g} mm here")
                    # largest ring that fits
                    r_fit = min(available / 2 - ring.thickness / 2, ring_radius_limit - ring.thickness / 2)
                    if r_fit > RingStretch.min_radius(p):
                        try:
                            ring2 = RingStretch(p.printer.snap(2 * r_fit, "down") / 2, profile=p)
                            if ring2.printed_length <= available and ring2.radius + ring2.thickness / 2 <= ring_radius_limit:
                                candidates.append(StretchChoice(_ring_dict(ring2), ring2.extension, ring2.printed_length,
                                                                "partial"))
                        except EvocadError:
                            pass
            except EvocadError as exc:
                notes.append(str(exc).split(" (")[0])
            if not any(abs(c.extension - ext) <= half + 1e-9 for c in candidates):
                self._partial_ring(ext, available, ring_radius_limit, candidates)
        if not candidates:
            why = "; ".join(notes) or f"stretch mode {self.stretch_mode!r} allows no primitive"
            return StretchChoice(None, 0.0, 0.0, f"needs {ext:.3f} mm of stretch, which no primitive gives here ({why})")
        best = min(candidates, key=lambda c: abs(c.extension - ext))
        if abs(best.extension - ext) > half + 1e-9:
            why = "; ".join(notes)
            return StretchChoice(best.primitive, best.extension, best.printed_length,
                                 f"needs {ext:.3f} mm of stretch; the nearest printable primitive gives {best.extension:.3f} mm"
                                 + (f" ({why})" if why else ""))
        return StretchChoice(best.primitive, best.extension, best.printed_length)


def _partial_ring_dict(r: RingStretch) -> dict[str, Any]:
    return r.to_params().to_dict()


def _linear_dict(s: LinearStretch) -> dict[str, Any]:
    return s.to_params().to_dict()


def _ring_dict(r: RingStretch) -> dict[str, Any]:
    return r.to_params().to_dict()
