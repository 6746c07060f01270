"""The validated profile: :class:`Profile` (see :mod:`evocad.profile` for the physics it holds)."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Literal, Mapping

import numpy as np

from ..errors import ParameterError, ProfileError
from . import calibration
from .calibration import COLUMNS, INCH_MM, read_fold, read_kinetics
from .reader import Reader
from .specs import BarSpec, FoldSpec, Kinetics, LinearSpec, Material, MechanicsSpec, Printer, RingSpec
from .tolerance import ToleranceSpec, read_tolerance

__all__ = ["Profile", "Column", "DPI_TOLERANCE"]

Column = Literal["real", "expected"]
DPI_TOLERANCE = 0.02  # printer.dpi and xy_resolution_mm must name the same voxel within 2 %


@dataclass(frozen=True, eq=False)
class Profile:
    """A validated material/printer profile.  Build one with :func:`load_profile`."""

    name: str
    description: str
    source: str | None
    printer: Printer
    materials: Mapping[str, Material]
    bar: BarSpec
    linear: LinearSpec
    ring: RingSpec
    fold: FoldSpec
    kinetics: Kinetics
    #: settings of the mechanics model (``[mechanics]``)
    mechanics: MechanicsSpec = field(default_factory=MechanicsSpec)
    #: the record ``evocad calibrate`` writes (range, fit RMS, per-point residuals); informational, not checked
    calibration_record: Mapping[str, Any] = field(default_factory=dict)
    #: print and material spreads for tolerance runs (the optional ``[tolerance]`` table), None if absent
    tolerance: ToleranceSpec | None = None

    # ---- construction -----------------------------------------------------------------------------

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any], source: str | None = None) -> "Profile":
        """Validate a raw profile mapping (as read from TOML).

        Every key must be one the reader knows: an unknown key (a typo such as ``max_strian``) is refused
        naming it and the valid keys of its table, even when the misspelt key leaves a required one missing.
        """
        if not isinstance(raw, Mapping):
            raise ProfileError("a profile must be a TOML table", source=source)
        r = Reader(raw, source)
        try:
            return cls._read(r, source)
        except ProfileError as exc:
            typo = r.typo_for(r.missing) if r.missing else None
            if typo is None:
                raise
            first = exc
        # read once more with the suspect key under the missing name, to learn every valid key
        probe = Reader(_renamed(raw, typo, r.missing), source)  # type: ignore[arg-type]
        try:
            cls._read(probe, source)
        except ProfileError:
            pass
        if typo in probe.known:  # a valid key of its own, not a misspelling
            raise first
        raise r.unknown_key_error(typo, probe.known | r.known) from None

    @classmethod
    def _read(cls, r: Reader, source: str | None) -> "Profile":
        fmt = r.integer("format", 1, 1)
        del fmt
        name = r.string("name")
        description = r.string("description", default=name)

        printer = read_printer(r)
        materials = read_materials(r)

        bar = BarSpec(
            diameter=r.number("bar.diameter_mm", 0.0, 1000.0),
            node_diameter=r.number("bar.node_diameter_mm", 0.0, 1000.0),
        )
        if bar.node_diameter < bar.diameter:
            raise r.err("bar.node_diameter_mm", f"must be >= bar.diameter_mm ({bar.diameter:g})")

        linear = LinearSpec(
            layer_dry=r.number("linear.layer_thickness_dry_mm", 0.0, 100.0),
            layer_wet=r.number("linear.layer_thickness_wet_mm", 0.0, 100.0),
            max_strain=r.number("linear.max_strain", 0.0, 10.0),
            diameter=r.number("linear.diameter_mm", 0.0, 1000.0),
            min_rigid_disk=r.number("linear.min_rigid_disk_mm", 0.0, 100.0),
        )
        if linear.layer_wet <= linear.layer_dry:
            raise r.err(
                "linear.layer_thickness_wet_mm",
                f"must exceed linear.layer_thickness_dry_mm ({linear.layer_dry:g}): the material only swells",
            )

        ring = RingSpec(
            rule=r.string("ring.rule", ("half-circumference",)),
            min_layer=r.number("ring.min_layer_mm", 0.0, 100.0),
            max_layer=r.number("ring.max_layer_mm", 0.0, 100.0),
            expanding_modulus=r.string("ring.expanding_modulus", ("swollen", "dry"), default="swollen"),
        )
        if ring.max_layer < ring.min_layer:
            raise r.err("ring.max_layer_mm", f"must be >= ring.min_layer_mm ({ring.min_layer:g})")

        fold = read_fold(r)
        kin = read_kinetics(r)

        prof = cls(
            name=name,
            description=description,
            source=source,
            printer=printer,
            materials=materials,
            bar=bar,
            linear=linear,
            ring=ring,
            fold=fold,
            kinetics=kin,
            mechanics=MechanicsSpec(fold_overdrive=r.number("mechanics.fold_overdrive", 0.0, 10.0, lo_open=False,
                                                             default=MechanicsSpec.fold_overdrive)),
            calibration_record=dict(r.free_table("calibration")),
            tolerance=read_tolerance(r),
        )
        prof._check_resolution(r)
        r.refuse_unknown()
        return prof

    def _check_resolution(self, r: Reader) -> None:
        res = self.printer.resolution
        for key, v in (
            ("bar.diameter_mm", self.bar.diameter),
            ("linear.layer_thickness_dry_mm", self.linear.layer_dry),
            ("linear.min_rigid_disk_mm", self.linear.min_rigid_disk),
            ("ring.min_layer_mm", self.ring.min_layer),
            ("fold.stopper_thickness_mm", self.fold.stopper_thickness),
            ("fold.strip_rigid_mm", self.fold.strip_rigid),
            ("fold.strip_expanding_mm", self.fold.strip_expanding),
            ("fold.strip_width_mm", self.fold.strip_width),
        ):
            if v < res - 1e-12:
                raise r.err(key, f"{v:g} mm is below the printer resolution; valid: >= {res:g} mm")
        if self.fold.strip_width >= self.fold.min_stopper_diameter:
            raise r.err("fold.strip_width_mm", f"must be < fold.min_stopper_diameter_mm ({self.fold.min_stopper_diameter:g})")
        if self.fold.strip_rigid / 2 + self.fold.strip_expanding >= self.fold.min_stopper_diameter / 2:
            raise r.err("fold.strip_expanding_mm", "the hinge strip must fit inside the stopper disks")
        if self.bar.diameter >= self.fold.min_stopper_diameter:
            raise r.err(
                "fold.min_stopper_diameter_mm",
                f"must exceed bar.diameter_mm ({self.bar.diameter:g}) so the stoppers, not the bars, touch",
            )

    # ---- convenience ------------------------------------------------------------------------------

    @property
    def resolution(self) -> float:
        """Smallest printable feature in any orientation (mm)."""
        return self.printer.resolution

    def material(self, key: str) -> Material:
        try:
            return self.materials[key]
        except KeyError:
            raise ParameterError("material", key, f"must be one of {', '.join(self.materials)}") from None

    @cached_property
    def free_swelling_strain(self) -> float:
        """Free (unconstrained, isotropic) linear swelling strain of the expanding material at full activation.

        One swelling model for every primitive (:mod:`evocad.physics.swelling`): the volume ratio is the
        linear stack's layer ratio ``J = t_wet / t_dry`` (a layer bonded between rigid disks grows only in
        thickness; 1.531 for the paper's 0.813 -> 1.245 mm), so the free strain is ``J^(1/3) - 1`` (15.3 %);
        the paper's "up to 200 %" volume is an upper bound, not the working value.
        """
        return (self.linear.layer_wet / self.linear.layer_dry) ** (1.0 / 3.0) - 1.0

    def expanding_modulus(self, state: str | None = None) -> float:
        """Young's modulus of the expanding material (MPa) in ``state`` 'dry' or 'swollen'."""
        m = self.materials["expanding"]
        state = state or self.ring.expanding_modulus
        return m.youngs_modulus_swollen if state == "swollen" else m.youngs_modulus  # type: ignore[return-value]

    def timoshenko_curvature(self, t_expanding: "float | np.ndarray", t_rigid: "float | np.ndarray",
                             state: str | None = None) -> "float | np.ndarray":
        """Curvature (1/mm) a free bilayer takes when its expanding layer swells (Timoshenko 1925).

        ``k = 6 de (1+m)^2 / (h [3(1+m)^2 + (1+mn)(m^2 + 1/(mn))])`` with ``h = t1 + t2``,
        ``m = t1/t2``, ``n = E1/E2`` (1 = expanding, 2 = rigid) and ``de`` the free swelling strain.
        """
        t1 = np.asarray(t_expanding, dtype=float)
        t2 = np.asarray(t_rigid, dtype=float)
        de = self.free_swelling_strain
        n = self.expanding_modulus(state) / self.materials["rigid"].youngs_modulus
        h = t1 + t2
        m = t1 / t2
        k = 6.0 * de * (1 + m) ** 2 / (h * (3 * (1 + m) ** 2 + (1 + m * n) * (m**2 + 1.0 / (m * n))))
        return float(k) if k.ndim == 0 else k

    # ---- fold calibration ---------------------------------------------------------------------------
    # Scalars in, floats out; arrays in, arrays out (same shape).  The only way to Table 1 from outside.

    def _column(self, column: str) -> str:
        if column not in COLUMNS:
            raise ParameterError("column", column, "must be 'real' (measured) or 'expected'")
        return column

    def fold_range(self, column: Column = "real") -> tuple[float, float]:
        """Calibrated angles between bars (deg), ``(min, max)``, for a column of Table 1."""
        a = self.fold.angle[self._column(column)]
        return float(a.min()), float(a.max())

    def fold_distance_range(self) -> tuple[float, float]:
        """Calibrated distances between disks (mm), ``(min, max)``."""
        return float(self.fold.distance[0]), float(self.fold.distance[-1])

    @cached_property
    def _pchip(self) -> dict[str, Any]:
        return calibration.fold_pchip(self.fold)

    def fold_offset_limits(self, column: Column = "real") -> tuple[float, float]:
        """Calibrated bending-line shift (mm) at the table's smallest and largest stopper distance: the
        values :meth:`fold_offset` holds beyond the table."""
        return calibration.offset_limits(self.fold, self._column(column))

    def fold_angle(self, distance_mm: "float | np.ndarray", column: Column = "real",
                   extrapolate: bool = False) -> "float | np.ndarray":
        """Angle between the bars (deg) after activation for stopper distances (mm; scalar or array).

        Exact at Table 1's points, monotone between them (PCHIP).  Outside the table this raises
        :class:`CalibrationRangeError` unless ``extrapolate=True`` (arc-hinge model with the correction
        held at the nearest table end; see the module docs).
        """
        return calibration.fold_angle(self.fold, self._pchip, distance_mm, self._column(column), extrapolate, self.name)

    def fold_distance(self, angle_deg: "float | np.ndarray", column: Column = "real",
                      extrapolate: bool = False) -> "float | np.ndarray":
        """Stopper distance (mm) that makes the bars end at ``angle_deg`` between them (scalar or array;
        inverse of :meth:`fold_angle`)."""
        return calibration.fold_distance(self.fold, self._pchip, angle_deg, self._column(column), extrapolate,
                                         self.name)

    def ideal_fold_distance(self, fold_deg: "float | np.ndarray", column: Column = "real") -> "float | np.ndarray":
        """Stopper distance (mm, continuous) of the calibration joint whose stop is ``fold_deg`` degrees away
        from straight (scalar or array): :meth:`fold_distance` inside Table 1, the arc-hinge model beyond it
        for any fold (no range error: a layout reports infeasible folds itself), 0 for no fold."""
        return calibration.ideal_distance(self.fold, self._pchip, fold_deg, self._column(column))

    def fold_offset(self, distance_mm: "float | np.ndarray", column: Column = "real") -> "float | np.ndarray":
        """Calibrated bending-line shift ``delta`` (mm) toward the stoppers at stopper distances (scalar
        or array).  Inside the table: ``D0/2 - K0 g / phi(g)``; outside: held at the nearest table end.
        """
        return calibration.fold_offset(self.fold, self._pchip, distance_mm, self._column(column))

    def is_calibrated_distance(self, distance_mm: float) -> bool:
        lo, hi = self.fold_distance_range()
        return lo - 1e-9 <= distance_mm <= hi + 1e-9

        return lo - 1e-9 <= distance_mm <= hi + 1e-9

    # ---- kinetics ------------------------------------------------------------------------------------

    def fold_fraction(self, t_min: "float | np.ndarray") -> "float | np.ndarray":
        """Activation fraction (0..1) at ``t_min`` minutes in water (first-order fit to Table 2)."""
        return self.kinetics.fraction(t_min)

    # ---- reporting -----------------------------------------------------------------------------------

    def summary(self) -> dict[str, Any]:
        """A JSON-ready summary of the profile (what ``evocad profile show`` prints)."""
        amin, amax = self.fold_range("real")
        emin, emax = self.fold_range("expected")
        dlo, dhi = self.fold_distance_range()
        return {
            "name": self.name,
            "description": self.description,
            "source": self.source,
            "printer": {
                "name": self.printer.name,
                "dpi": self.printer.dpi,
                "xy_resolution_mm": self.printer.xy_resolution,
                "z_resolution_mm": self.printer.z_resolution,
            },
            "materials": {
                k: {
                    "printer_material": m.printer_material,
                    "density_g_cm3": m.density,
                    "color": m.color,
                    "youngs_modulus_mpa": m.youngs_modulus,
                    "youngs_modulus_swollen_mpa": m.youngs_modulus_swollen,
                    "poisson_ratio": m.poisson_ratio,
                    "swelling_volume_ratio": m.swelling_volume_ratio,
                }
                for k, m in self.materials.items()
            },
            "linear": {
                "extension_per_layer_mm": self.linear.step,
                "max_strain": self.linear.max_strain,
            },
            "ring": {"rule": self.ring.rule, "free_swelling_strain": self.free_swelling_strain},
            "fold": {
                "gaps": self.fold.gaps,
                "stopper_diameter_mm": self.fold.stopper_diameter,
                "distance_range_mm": [dlo, dhi],
                "real_angle_range_deg": [amin, amax],
                "expected_angle_range_deg": [emin, emax],
                "table_mm": [
                    [float(d), float(e), float(r)]
                    for d, e, r in zip(self.fold.distance, self.fold.angle["expected"], self.fold.angle["real"])
                ],
            },
            "kinetics": {
                "model": self.kinetics.model,
                "tau_min": self.kinetics.tau,
                "t0_min": self.kinetics.t0,
                "fit_rms_deg": self.kinetics.rms,
                "final_fold_deg": self.kinetics.final_fold,
                "time_to_99pct_min": self.kinetics.time_at(0.99),
            },
        }




def _renamed(raw: Mapping[str, Any], key: str, new_key: str) -> dict[str, Any]:
    """A copy of ``raw`` with the dotted ``key`` moved to ``new_key`` (same table)."""
    out: dict[str, Any] = dict(raw)
    parts, new_leaf = key.split("."), new_key.split(".")[-1]
    node = out
    for part in parts[:-1]:
        node[part] = dict(node[part])
        node = node[part]
    node[new_leaf] = node.pop(parts[-1])
    return out


def read_printer(r: Reader) -> Printer:
    """``[printer]``: name, dpi and resolutions; the dpi must name the XY voxel (within 2 %)."""
    printer = Printer(
        name=r.string("printer.name"),
        dpi=r.number("printer.dpi", 0.0, 10000.0),
        xy_resolution=r.number("printer.xy_resolution_mm", 0.0, 1.0),
        z_resolution=r.number("printer.z_resolution_mm", 0.0, 1.0),
    )
    voxel = INCH_MM / printer.dpi
    if abs(voxel - printer.xy_resolution) > DPI_TOLERANCE * printer.xy_resolution:
        raise r.err(
            "printer.dpi",
            f"{printer.dpi:g} DPI is a {voxel:.4g} mm voxel, but printer.xy_resolution_mm is "
            f"{printer.xy_resolution:g} mm (they must agree within {DPI_TOLERANCE:.0%}): "
            f"use dpi = {INCH_MM / printer.xy_resolution:.4g} or xy_resolution_mm = {voxel:.4g}",
        )
    return printer


def read_materials(r: Reader) -> dict[str, Material]:
    """``[materials.<key>]``: every material; ``rigid`` and ``expanding`` are required."""
    mats_raw = r.table("materials")
    for needed in ("rigid", "expanding"):
        if needed not in mats_raw:
            raise r.err(f"materials.{needed}", "missing table (profiles need 'rigid' and 'expanding')")
    materials: dict[str, Material] = {}
    for order, key in enumerate(mats_raw, start=1):
        p = f"materials.{key}"
        r.table(p)
        expanding = key == "expanding"
        materials[key] = Material(
            key=key,
            printer_material=r.string(f"{p}.printer_material"),
            density=r.number(f"{p}.density_g_cm3", 0.0, 30.0),
            color=r.color(f"{p}.color"),
            youngs_modulus=r.number(f"{p}.youngs_modulus_mpa", 0.0, 1e6),
            poisson_ratio=r.number(f"{p}.poisson_ratio", -1.0, 0.5),
            youngs_modulus_swollen=r.number(f"{p}.youngs_modulus_swollen_mpa", 0.0, 1e6) if expanding else None,
            swelling_volume_ratio=r.number(f"{p}.swelling_volume_ratio", 1.0, 100.0) if expanding else None,
            extruder=r.integer(f"{p}.extruder", 1, 64, default=order),
        )
    return materials
