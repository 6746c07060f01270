"""The disk-stopped folding primitive (paper Figs. 1C, 2B): a bilayer hinge between stopper disks.

Prototype frame (before the plane rotation): the joint lies on the +X axis from ``x = 0`` to
``x = length``.  Along it: ``K + 1`` rigid stopper disks (diameter ``D``, thickness ``d``) with ``K`` gaps
of width ``g`` between them; the first and last disks are the flanges the bars attach to.  In each gap a
bilayer strip (width ``w``) joins the disk faces: a rigid layer whose mid-plane contains the bar axis
(``|z| <= t_r/2``) and an expanding layer below it (``z < -t_r/2``).  Optional bar stubs of
``bar_length`` extend the joint to both sides for stand-alone use.

Activation: the expanding layer swells, so each gap's strip bends with its expanding side convex, i.e. the
joint folds toward +Z, until the stopper rims on the +Z side meet.  evocad models each gap as an arc
hinge: the strip bends with uniform curvature about a bending line at ``z = delta`` (``delta`` is the
calibrated shift, see :mod:`evocad.profile`; nominally 0), the disk faces stay plane and pass through the
centre of curvature, and the rims (at ``z = D/2``) touch when the bend radius equals the contact radius
``c = D/2 - delta``.  So, in closed form::

    fold per gap  theta = g / c        total fold  phi = K g / c        stop angle = 180 - phi (deg)

**Stopper levers** (``lever`` > 0, :mod:`evocad.primitives.lever`): every disk carries a rib on its contact
side whose tip face stands at ``H = lever`` above the bar axis (its centre leaned ``lever_offset`` across the
hinge); the ribs meet first, so ``c = H - delta``: a gentle fold gets a gap of several voxels and one voxel
of print error moves it by ``K v / c`` instead of ``K v / (D/2 - delta)``.  The kinematics are unchanged.

:meth:`FoldJoint.posed` moves the rigid pieces exactly by this kinematics (the strips are shown bent, as
solids of revolution): at ``stop_angle`` neighbouring stoppers touch and at any gentler fold they are
apart.

Fold plane and direction: the whole joint is rotated about the bar axis so that its inner (stopper
contact) side points along ``n = (0, sin psi, cos psi)``, ``psi = plane_rotation`` (degrees from the print
normal +Z toward +Y).  ``direction = -1`` swaps the material order (rigid layer below the expanding one),
which folds the other way: it equals ``psi + 180`` and is built as that rotation of the same prototype,
so both share geometry in exports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from .. import physics
from ..errors import ParameterError
from ..geometry import check_solid, fuse, revolve_face_y, x_box, x_cylinder
from ..model import Body, identity, location_from_matrix
from ..profile import Profile
from ._base import Primitive, integer, printable, resolve_profile
from . import fold_choice
from .fold_choice import MAX_FOLD_DEG
from .lever import MAX_LEAN_DEG, LeverGeometry
from .params import FoldParams

if TYPE_CHECKING:  # pragma: no cover
    from build123d import Location, Solid

__all__ = ["FoldJoint", "JointKinematics", "FoldParams"]

FOR_ANGLE_TOLERANCE_DEG = 1.5  # for_angle refuses rather than silently build a joint further off than this


@dataclass(frozen=True)
class JointKinematics:
    """Exact kinematics of a straight-printed arc-hinge joint (prototype frame, mm and degrees).

    ``gap`` g, stopper ``diameter`` D, calibrated bending-line ``offset`` delta, stopper ``thickness`` d,
    ``gaps`` K.  A scalar view of :mod:`evocad.physics.joints`, which holds the one implementation.
    """

    gap: float
    diameter: float
    offset: float
    thickness: float
    gaps: int
    lever: float = 0.0  # tip height of the stopper levers (mm from the axis); 0: plain disks

    @property
    def length(self) -> float:
        return float(physics.fold_length(self.gap, self.thickness, self.gaps))

    @property
    def contact_radius(self) -> float:
        """Bending line to the stoppers' contact point (mm): ``max(D/2, lever) - delta``."""
        return max(self.diameter / 2, self.lever) - self.offset

    @property
    def stop_fold(self) -> float:
        """Fold (deg) at which the stoppers touch: ``K g / c``."""
        return math.degrees(self.gaps * self.gap / self.contact_radius)

    def gap_start(self, j: int) -> float:
        return self.thickness + j * (self.gap + self.thickness)

    def segment_transforms(self, fold_deg: float) -> np.ndarray:
        """(K + 1, 4, 4) transforms of the rigid segments at a signed fold (deg)."""
        return physics.fold_segment_transforms(self.gap, self.offset, self.thickness, self.gaps, fold_deg)

    def end_transform(self, fold_deg: float) -> np.ndarray:
        return physics.fold_end_transform(self.gap, self.offset, self.thickness, self.gaps, fold_deg)

    def vertex_distance(self, fold_deg: float) -> float:
        return float(physics.fold_vertex_distance(self.gap, self.offset, self.thickness, self.gaps, fold_deg))

    def transform(self, fold_deg: float, psi_deg: float) -> np.ndarray:
        """Start face -> far face of the joint turned by ``psi_deg`` about its axis (4x4)."""
        return physics.fold_transform(self.gap, self.offset, self.thickness, self.gaps, fold_deg, psi_deg)


class FoldJoint(Primitive):
    """A folding joint.  Prefer :meth:`for_angle`, which picks printable parameters from the profile.

    Parameters (mm and degrees): ``gap`` between stopper disks, ``stopper_diameter``, ``gaps`` (K),
    ``plane_rotation`` (deg about the bar axis), ``direction`` (+1/-1: material order), ``printed_fold``
    (signed fold as printed, deg toward the stops; 0 = straight), ``bar_length`` (stand-alone bar stubs,
    0 for none), ``column`` of Table 1 that calibrates it, ``lever`` (tip height of stopper levers above the
    bar axis, mm; 0 = plain disks) and ``lever_offset`` (the levers' lean: tip centre across the hinge, mm).
    """

    kind = "fold"

    def __init__(
        self,
        gap: float,
        stopper_diameter: float | None = None,
        *,
        gaps: int | None = None,
        plane_rotation: float = 0.0,
        direction: int = 1,
        printed_fold: float = 0.0,
        bar_length: float | None = None,
        column: Literal["real", "expected"] = "real",
        stopper_thickness: float | None = None,
        strip_width: float | None = None,
        strip_rigid: float | None = None,
        strip_expanding: float | None = None,
        bar_diameter: float | None = None,
        lever: float = 0.0,
        lever_offset: float = 0.0,
        profile: "Profile | str | None" = None,
    ):
        self.profile = p = resolve_profile(profile)
        f = p.fold
        self.gap = printable("gap", gap, p)
        self.stopper_diameter = printable("stopper_diameter", f.stopper_diameter if stopper_diameter is None else stopper_diameter, p)
        self.gaps = integer("gaps", f.gaps if gaps is None else gaps, 1, 50)
        self.stopper_thickness = printable("stopper_thickness", f.stopper_thickness if stopper_thickness is None else stopper_thickness, p)
        self.strip_width = printable("strip_width", f.strip_width if strip_width is None else strip_width, p)
        self.strip_rigid = printable("strip_rigid", f.strip_rigid if strip_rigid is None else strip_rigid, p)
        self.strip_expanding = printable("strip_expanding", f.strip_expanding if strip_expanding is None else strip_expanding, p)
        self.bar_diameter = printable("bar_diameter", p.bar.diameter if bar_diameter is None else bar_diameter, p)
        bl = 4 * self.bar_diameter if bar_length is None else bar_length
        if isinstance(bl, bool) or not isinstance(bl, (int, float)) or not math.isfinite(bl) or bl < 0:
            raise ParameterError("bar_length", bl, "must be a finite length >= 0 mm (0: no bar stubs)")
        self.bar_length = float(bl) if bl == 0 else printable("bar_length", bl, p)
        if column not in ("real", "expected"):
            raise ParameterError("column", column, "must be 'real' or 'expected'")
        self.column = column
        self.plane_rotation = _angle("plane_rotation", plane_rotation)
        if direction not in (1, -1) or isinstance(direction, bool):
            raise ParameterError("direction", direction, "must be +1 or -1 (material order)")
        self.direction = int(direction)

        r = self.stopper_diameter / 2
        if r <= self.bar_diameter / 2 + p.resolution - 1e-12:
            raise ParameterError(
                "stopper_diameter", self.stopper_diameter,
                f"must exceed the bar diameter by two voxels (>= {self.bar_diameter + 2 * p.resolution:.4g} mm) so the stoppers meet first",
            )
        corner = math.hypot(self.strip_width / 2, self.strip_rigid / 2 + self.strip_expanding)
        if corner >= r:
            raise ParameterError(
                "stopper_diameter", self.stopper_diameter,
                f"the hinge strip ({self.strip_width:g} x {self.strip_rigid + self.strip_expanding:g} mm) must fit inside "
                f"the stoppers: diameter > {2 * corner:.4g} mm",
            )
        self.lever, self.lever_offset = _lever(lever, lever_offset, self.stopper_diameter, self.bar_diameter, p)
        self.offset = p.fold_offset(self.gap, column)
        if self.contact_radius <= p.resolution:
            raise ParameterError("stopper_diameter", self.stopper_diameter,
                                 f"calibrated contact radius {self.contact_radius:.4g} mm is too small")
        if self.stop_fold >= MAX_FOLD_DEG:
            raise ParameterError(
                "gap", self.gap,
                f"folds {self.stop_fold:.4g} degrees; at most {MAX_FOLD_DEG:g} (angle between bars >= {180 - MAX_FOLD_DEG:g}): "
                f"gap <= {math.radians(MAX_FOLD_DEG) * self.contact_radius / self.gaps:.4g} mm for these stoppers",
            )
        pf = _angle("printed_fold", printed_fold, wrap=False)
        if not -self.back_limit_fold < pf < self.stop_fold:
            raise ParameterError(
                "printed_fold", pf,
                f"must lie strictly between {-self.back_limit_fold:.4g} (back rims touch) and {self.stop_fold:.4g} "
                "(stop) degrees for this joint",
            )
        self.printed_fold = pf
        self._freeze()

    # ---- construction by function ------------------------------------------------------------------

    @classmethod
    def for_angle(
        cls,
        deg: float,
        plane_rotation: float = 0.0,
        direction: int = 1,
        profile: "Profile | str | None" = None,
        *,
        column: Literal["real", "expected"] = "real",
        extrapolate: bool = False,
        printed_fold: float = 0.0,
        bar_length: float | None = None,
        margins: bool = False,
    ) -> "FoldJoint":
        """The printable joint whose bars end at ``deg`` degrees between them.

        The stopper distance comes from the profile's calibration (``column``) and both it and the
        stopper diameter are chosen on the printer's grid so that the closed-form stop angle is as close
        to ``deg`` as the grid allows (typically within 0.1 degree).  Outside the calibrated range this
        raises :class:`CalibrationRangeError` unless ``extrapolate=True``; such joints report
        ``calibrated == False``.  ``margins=True`` lets an uncalibrated joint take stopper levers for a
        wider gap (:meth:`choose_variant`).
        """
        p = resolve_profile(profile)
        a, inside = fold_choice.check_angle(deg, p, column, extrapolate)
        plane = float(physics.effective_plane(plane_rotation, direction)) if margins else None
        gap, diameter, lever, lean = cls.choose_variant(a, p, plane=plane, column=column, calibrated_only=inside,
                                                        printed_fold=printed_fold)
        joint = cls(
            gap, diameter, plane_rotation=plane_rotation, direction=direction, printed_fold=printed_fold,
            bar_length=bar_length, column=column, lever=lever, lever_offset=lean, profile=p,
        )
        if abs(joint.stop_angle - a) > FOR_ANGLE_TOLERANCE_DEG:
            raise ParameterError(
                "angle", a, f"no printable stopper geometry of profile {p.name!r} stops within "
                f"{FOR_ANGLE_TOLERANCE_DEG:g} degree of it; the nearest stops at {joint.stop_angle:.4g} degrees")
        return joint

    @staticmethod
    def choose_geometry(angle: float, profile: Profile, *, column: str = "real", calibrated_only: bool = True,
                        printed_fold: float = 0.0) -> tuple[float, float]:
        """Grid-quantized (gap, stopper diameter) in mm of plain disks whose stop is nearest ``angle``
        (:func:`evocad.primitives.fold_choice.choose_geometry`)."""
        return fold_choice.choose_geometry(angle, profile, column=column, calibrated_only=calibrated_only,
                                           printed_fold=printed_fold)

    @staticmethod
    def choose_variant(angle: float, profile: Profile, *, plane: float | None = None, column: str = "real",
                       calibrated_only: bool = True, printed_fold: float = 0.0) -> tuple[float, float, float, float]:
        """(gap, stopper diameter, lever, lever offset) in mm for a stop at ``angle``: plain disks or
        stopper levers, whichever gives the widest gap (:func:`evocad.primitives.fold_choice.choose_variant`)."""
        return fold_choice.choose_variant(angle, profile, plane=plane, column=column, calibrated_only=calibrated_only,
                                          printed_fold=printed_fold)

    # ---- predictions ---------------------------------------------------------------------------------

    @property
    def contact_radius(self) -> float:
        """Bending line to stopper rim on the contact side (mm): ``D/2 - delta``."""
        return self.kinematics.contact_radius

    @property
    def stop_fold(self) -> float:
        """Fold (turning) angle at the stop, degrees away from straight: ``K g / c``."""
        return self.kinematics.stop_fold

    @property
    def stop_angle(self) -> float:
        """Predicted final angle between the bars after activation (degrees)."""
        return 180.0 - self.stop_fold

    @property
    def back_limit_fold(self) -> float:
        """Fold toward the other side (deg) at which the back rims would meet."""
        return math.degrees(self.gaps * self.gap / (self.stopper_diameter / 2 + self.offset))

    @property
    def printed_angle(self) -> float:
        """Angle between the bars as printed (deg; 180 = straight)."""
        return 180.0 - abs(self.printed_fold)

    @property
    def activation_fold(self) -> float:
        """How far the joint turns on activation (deg): from the printed fold to the stop."""
        return self.stop_fold - self.printed_fold

    @property
    def calibrated(self) -> bool:
        """True when the stopper distance lies inside the profile's Table 1, the gap count matches and the
        stoppers are plain disks (no joint with levers was measured)."""
        return self.profile.is_calibrated_distance(self.gap) and self.gaps == self.profile.fold.gaps and not self.lever

    @property
    def length(self) -> float:
        """Joint length along the axis, flange face to flange face, as if straight (mm)."""
        return (self.gaps + 1) * self.stopper_thickness + self.gaps * self.gap

    @property
    def fold_normal(self) -> tuple[float, float, float]:
        """Unit vector of the joint's inner (contact) side in its frame: the way the bars fold."""
        psi = math.radians(self._psi)
        return (0.0, math.sin(psi), math.cos(psi))

    @property
    def drive_curvature(self) -> float:
        """Free curvature (1/mm) the hinge bilayer would take on swelling (Timoshenko)."""
        return float(self.profile.timoshenko_curvature(self.strip_expanding, self.strip_rigid))

    @property
    def drive_margin(self) -> float:
        """``drive_curvature x c``: >= 1 if free bilayer bending alone could reach the stop.

        Informational: the fold is calibrated on real joints (Table 1), where the swelling material in
        the gap also drives the fold; a margin below 1 is reported, not refused.
        """
        return self.drive_curvature * self.contact_radius

    def fold_at(self, t_min: float) -> float:
        """Fold (deg from straight) after ``t_min`` minutes in water (profile kinetics)."""
        f = float(self.profile.fold_fraction(t_min))
        return self.printed_fold + (self.stop_fold - self.printed_fold) * f

    def angle_at(self, t_min: float) -> float:
        """Angle between the bars (deg) after ``t_min`` minutes in water."""
        return 180.0 - self.fold_at(t_min)

    # ---- kinematics ------------------------------------------------------------------------------------

    @property
    def kinematics(self) -> "JointKinematics":
        """The joint's exact arc-hinge kinematics (shared with the layout's ideal joints)."""
        return JointKinematics(self.gap, self.stopper_diameter, self.offset, self.stopper_thickness, self.gaps,
                               self.lever)

    def _gap_start(self, j: int) -> float:
        return self.kinematics.gap_start(j)

    def segment_transforms(self, fold_deg: float) -> np.ndarray:
        """(K+1, 4, 4) transforms (prototype frame, mm) of the K+1 rigid segments at a signed fold (deg)."""
        return self.kinematics.segment_transforms(fold_deg)

    def end_transform(self, fold_deg: float) -> np.ndarray:
        """Transform of the far flange (prototype frame) at a signed fold (deg)."""
        return self.kinematics.end_transform(fold_deg)

    def vertex_distance(self, fold_deg: float) -> float:
        """Distance (mm) from each flange face to the virtual vertex where the bar axes meet.

        Straight: half the joint length.  The joint is symmetric, so the value is the same at both ends.
        """
        return self.kinematics.vertex_distance(fold_deg)

    # ---- geometry --------------------------------------------------------------------------------------

    @property
    def effective_plane_rotation(self) -> float:
        """The prototype's rotation about the bar axis (deg in [0, 360)): the plane rotation, plus 180
        for ``direction = -1``."""
        return float(physics.effective_plane(self.plane_rotation, self.direction))

    _psi = effective_plane_rotation

    def transform(self, fold_deg: float) -> np.ndarray:
        """``X``: start face -> far face (joint frame, plane rotation included) at a signed fold (4x4)."""
        return self.kinematics.transform(fold_deg, self._psi)

    def to_params(self) -> "FoldParams":
        """The joint's printable parameters (what a layout's JSON stores)."""
        return FoldParams(gap_mm=self.gap, stopper_diameter_mm=self.stopper_diameter, offset_mm=self.offset,
                          gaps=self.gaps, stop_fold_deg=self.stop_fold, calibrated=self.calibrated, column=self.column,
                          length_mm=self.length, printed_fold_deg=self.printed_fold, lever_mm=self.lever,
                          lever_offset_mm=self.lever_offset)

    @classmethod
    def from_params(cls, params: "FoldParams", *, plane_rotation: float = 0.0, direction: int = 1,
                    bar_length: float | None = 0.0, profile: "Profile | str | None" = None) -> "FoldJoint":
        """The joint those parameters describe (plane rotation and direction are the layout joint's)."""
        return cls(params.gap_mm, params.stopper_diameter_mm, gaps=params.gaps, plane_rotation=plane_rotation,
                   direction=direction, printed_fold=params.printed_fold_deg, bar_length=bar_length,
                   column=params.column, lever=params.lever_mm, lever_offset=params.lever_offset_mm, profile=profile)

    @property
    def placement(self) -> Location:
        """Rotation about the bar axis that turns the prototype's +Z contact side to ``fold_normal``."""
        if self._psi == 0.0:
            return identity()
        from .._build123d import Location

        return Location((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), -self._psi)

    def _placement_key(self):
        return round(self._psi, 9)

    def _key(self):
        return (
            round(self.gap, 9), round(self.stopper_diameter, 9), self.gaps, round(self.stopper_thickness, 9),
            round(self.strip_width, 9), round(self.strip_rigid, 9), round(self.strip_expanding, 9),
            round(self.bar_diameter, 9), round(self.bar_length, 9), round(self.lever, 9), round(self.lever_offset, 9),
            round(self.printed_fold, 9), round(self.offset, 12), self.column,
        )

    @property
    def name(self) -> str:
        lever = f"_L{self.lever:.4f}" + (f"o{self.lever_offset:+.4f}" if self.lever_offset else "") if self.lever else ""
        return f"fold_g{self.gap:.4f}_D{self.stopper_diameter:.4f}{lever}"

    def _bodies_at(self, fold_deg: float) -> list[Body]:
        tr = self.segment_transforms(fold_deg)
        theta = math.radians(fold_deg) / self.gaps
        r = self.stopper_diameter / 2
        d = self.stopper_thickness
        from .._build123d import Location

        disk = self._stopper_solid()
        bodies: list[Body] = []
        if self.bar_length > 0:
            bar = _cached_solid(("bar", round(self.bar_diameter, 9), round(self.bar_length, 9)),
                                lambda: check_solid(x_cylinder(self.bar_diameter / 2, 0.0, self.bar_length), "bar"))
            bodies.append(Body("bar_a", "rigid", bar, Location((-self.bar_length, 0.0, 0.0))))
        z_r = (-self.strip_rigid / 2, self.strip_rigid / 2)
        z_e = (-self.strip_rigid / 2 - self.strip_expanding, -self.strip_rigid / 2)
        w = self.strip_width
        for k in range(self.gaps + 1):
            x0 = k * (self.gap + d)
            m = tr[k].copy()
            m[:3, 3] += m[:3, :3] @ np.array([x0, 0.0, 0.0])
            bodies.append(Body(f"stopper_{k}", "rigid", disk, location_from_matrix(m)))
            if k < self.gaps:
                m = tr[k].copy()
                m[:3, 3] += m[:3, :3] @ np.array([self._gap_start(k), 0.0, 0.0])
                for nm, mat, (z0, z1) in (("hinge_rigid", "rigid", z_r), ("hinge_expanding", "expanding", z_e)):
                    solid = self._strip_solid(z0, z1, w, theta, nm)
                    bodies.append(Body(f"{nm}_{k + 1}", mat, solid, location_from_matrix(m)))
        if self.bar_length > 0:
            m = tr[-1].copy()
            m[:3, 3] += m[:3, :3] @ np.array([self.length, 0.0, 0.0])
            bodies.append(Body("bar_b", "rigid", bar, location_from_matrix(m)))
        return bodies

    def _stopper_solid(self) -> Solid:
        """One stopper disk (x from 0 to its thickness), with its lever rib when the joint has levers."""
        r, d = self.stopper_diameter / 2, self.stopper_thickness
        key = ("disk", round(r, 9), round(d, 9), round(self.lever, 9), round(self.lever_offset, 9),
               round(self.bar_diameter, 9))

        def build() -> Solid:
            disk = x_cylinder(r, 0.0, d)
            if not self.lever:
                return check_solid(disk, "stopper")
            from .._build123d import Face, Solid, Vector, Wire

            rib = LeverGeometry(self.lever, self.lever_offset, self.bar_diameter)
            wire = Wire.make_polygon([Vector(0.0, y, z) for y, z in rib.outline()], close=True)
            prism = Solid.extrude(Face(wire), Vector(d, 0.0, 0.0))
            return check_solid(fuse([disk, prism]), "stopper with lever")

        return _cached_solid(key, build)

    def _strip_solid(self, z0: float, z1: float, w: float, theta: float, nm: str) -> Solid:
        """The strip of one gap, its start face at x = 0 (bent by ``theta`` rad about the bending line)."""
        s = 0.0
        key = ("strip", round(z0, 9), round(z1, 9), round(w, 9), round(self.gap, 9),
               round(theta, 12), round(self.offset, 12))

        def build() -> Solid:
            if abs(theta) < 1e-9:
                return check_solid(x_box(s, s + self.gap, -w / 2, w / 2, z0, z1), nm)
            from .._build123d import Face, Plane

            face = Face.make_rect(w, z1 - z0, Plane(origin=(s, 0.0, (z0 + z1) / 2), x_dir=(0, 1, 0), z_dir=(1, 0, 0)))
            rho = self.gap / theta
            center = (s, 0.0, self.offset + rho)
            return check_solid(revolve_face_y(face, center, theta), nm)

        return _cached_solid(key, build)

    def _build(self) -> list[Body]:
        return self._bodies_at(self.printed_fold)

    def posed(self, angle_deg: float) -> list[Body]:
        """The joint's bodies moved rigidly about the hinge to ``angle_deg`` between the bars.

        ``angle_deg`` runs from 180 (straight) down to :attr:`stop_angle` (stoppers touching).  The rigid
        pieces are moved exactly; the strips are the bent (revolved) solids of the arc-hinge model.
        """
        a = _angle("angle_deg", angle_deg, wrap=False)
        if not self.stop_angle - 1e-9 <= a <= 180.0:
            raise ParameterError("angle_deg", a, f"must lie in {self.stop_angle:.6g}..180 (stop..straight) for this joint")
        return self.posed_fold(180.0 - a)

    def posed_fold(self, fold_deg: float) -> list[Body]:
        """Bodies at a signed fold (deg toward the stops; negative folds the other way)."""
        u = _angle("fold_deg", fold_deg, wrap=False)
        if not -self.back_limit_fold - 1e-9 <= u <= self.stop_fold + 1e-9:
            raise ParameterError("fold_deg", u, f"must lie in {-self.back_limit_fold:.6g}..{self.stop_fold:.6g} degrees")
        loc = self.placement
        return [b.moved(loc) if loc is not identity() else b for b in self._bodies_at(u)]

    def describe(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "gap_mm": self.gap,
            "stopper_diameter_mm": self.stopper_diameter,
            "gaps": self.gaps,
            "plane_rotation_deg": self.plane_rotation,
            "direction": self.direction,
            "printed_fold_deg": self.printed_fold,
            "stop_fold_deg": self.stop_fold,
            "stop_angle_deg": self.stop_angle,
            "calibrated": self.calibrated,
            "column": self.column,
            "calibration_offset_mm": self.offset,
            "length_mm": self.length,
            "drive_margin": self.drive_margin,
            "lever_mm": self.lever,
            "lever_offset_mm": self.lever_offset,
            "contact_radius_mm": self.contact_radius,
        }

    def __repr__(self) -> str:
        cal = "" if self.calibrated else ", uncalibrated"
        return (f"FoldJoint(gap={self.gap:.4g}, stopper_diameter={self.stopper_diameter:.4g}, "
                f"stop_angle={self.stop_angle:.3f}, plane_rotation={self.plane_rotation:g}, direction={self.direction:+d}{cal})")


_SOLIDS: dict[Any, Solid] = {}


def clear_solid_cache() -> None:
    _SOLIDS.clear()


def _cached_solid(key: Any, build) -> Solid:
    s = _SOLIDS.get(key)
    if s is None:
        s = _SOLIDS.setdefault(key, build())
    return s


def _lever(lever: Any, offset: Any, diameter: float, bar_diameter: float, p: Profile) -> tuple[float, float]:
    """Validated (lever tip height, lean) in mm: (0, 0) for plain disks."""
    for name, v in (("lever", lever), ("lever_offset", offset)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
            raise ParameterError(name, v, "must be a finite length in mm")
    h, y = float(lever), float(offset)
    if h == 0.0:
        if y != 0.0:
            raise ParameterError("lever_offset", y, "must be 0 without a lever (lever = 0)")
        return 0.0, 0.0
    if h < diameter / 2 + p.resolution - 1e-9:
        raise ParameterError("lever", h, f"must be 0 (no lever) or stand a voxel above the stopper rim: "
                             f">= {diameter / 2 + p.resolution:.4g} mm from the bar axis")
    if bar_diameter / 2 >= diameter / 2:
        raise ParameterError("lever", h, "needs stoppers wider than the bar")
    lean = math.tan(math.radians(MAX_LEAN_DEG)) * h
    if abs(y) > lean + 1e-9:
        raise ParameterError("lever_offset", y, f"leans the lever more than {MAX_LEAN_DEG:g} degrees: |offset| <= {lean:.4g} mm")
    return h, y


def _angle(name: str, value: Any, wrap: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ParameterError(name, value, "must be an angle in degrees")
    v = float(value)
    if not math.isfinite(v):
        raise ParameterError(name, v, "must be a finite angle in degrees")
    if wrap:
        v = ((v + 180.0) % 360.0) - 180.0
    return v
