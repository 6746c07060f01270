"""Material/printer profiles: the calibrated physics every primitive is sized from.

A profile is a TOML data file (bundled ones live in the repository's ``primitives/`` folder and ship
inside the wheel).  :func:`load_profile` reads and validates one, converting the paper's inches to
millimetres.  Units everywhere: millimetres, degrees, minutes, MPa, g/cm^3.

Fold calibration (paper Table 1)
--------------------------------
The table maps the *distance between stopper disks* (the gap ``g``) to the angle between the bars after
activation, in two columns: ``expected`` (the designers' prediction) and ``real`` (measured).  evocad
interpolates each column with a monotone cubic (PCHIP) in ``g``: exact at the seven table points,
monotone between them.  Inversion (angle -> distance) solves the same interpolant, so the two directions
agree to round-off.

The joint's geometric model (see :mod:`evocad.primitives.fold`) is the arc hinge: a gap of width ``g``
whose bilayer bends with uniform curvature about a bending line stops when the stopper rims meet, at a
fold (turning) angle ``phi = K g / c`` for ``K`` gaps and contact radius ``c`` (bending line to rim).
With the calibration joint's nominal ``c = D/2`` this reproduces the ``expected`` column within 0.62
degree.  The calibration's *correction* is expressed as an effective shift ``delta(g)`` of the bending
line toward the stoppers: ``c_eff = D/2 - delta(g)`` with ``delta(g) = D0/2 - K0 g / phi_table(g)``,
so the model is exact wherever the table is.  Beyond the table (``extrapolate=True``) ``delta`` is held
at the value of the nearest table end and the arc-hinge model continues: the extension is continuous,
monotone and linear in ``g``.  Joints built there are *uncalibrated* and reports say so.

Kinetics (paper Table 2)
------------------------
A first-order swelling model ``f(t) = 1 - exp(-(t - t0) / tau)`` (``f = 0`` before ``t0``) is fitted by
least squares to the table's fold angles divided by the final fold of the hexagon joint.  ``f`` is the
*activation fraction* applied uniformly to every joint and stretch primitive (the paper's "uniformly
sampled" rest-length change).
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Any, Literal, Mapping

import numpy as np

from .errors import CalibrationRangeError, ParameterError, ProfileError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "Profile",
    "Material",
    "Printer",
    "BarSpec",
    "LinearSpec",
    "RingSpec",
    "FoldSpec",
    "Kinetics",
    "load_profile",
    "bundled_profiles",
    "profile_dirs",
    "INCH_MM",
    "DEFAULT_PROFILE",
]

INCH_MM = 25.4
DEFAULT_PROFILE = "connex-hydrogel"
Column = Literal["real", "expected"]
_COLUMNS = ("expected", "real")


# --------------------------------------------------------------------------------------------------
# Locating profiles
# --------------------------------------------------------------------------------------------------


def profile_dirs() -> list[Path]:
    """Folders searched for bundled profiles: the wheel's copy, then the source checkout's."""
    here = Path(__file__).resolve().parent
    dirs = [here / "_profiles", here.parents[1] / "primitives"]
    extra = os.environ.get("EVOCAD_PROFILE_PATH")
    if extra:
        dirs = [Path(p) for p in extra.split(os.pathsep) if p] + dirs
    return [d for d in dirs if d.is_dir()]


def bundled_profiles() -> list[str]:
    """Names of the profiles that :func:`load_profile` finds by name."""
    names: set[str] = set()
    for d in profile_dirs():
        names.update(p.stem for p in d.glob("*.toml"))
    return sorted(names)


def _resolve(name_or_path: str | os.PathLike[str] | None) -> Path:
    if name_or_path is None:
        name_or_path = DEFAULT_PROFILE
    text = os.fspath(name_or_path)
    p = Path(text)
    looks_like_path = (
        isinstance(name_or_path, os.PathLike) or os.sep in text or "/" in text or text.endswith(".toml")
    )
    if looks_like_path:
        if p.is_file():
            return p
        raise ProfileError(f"profile file not found: {text}")
    for d in profile_dirs():
        cand = d / f"{text}.toml"
        if cand.is_file():
            return cand
    known = ", ".join(bundled_profiles()) or "(none found)"
    raise ProfileError(f"unknown profile {text!r}; bundled profiles: {known}; or give a path to a .toml file")


def load_profile(name_or_path: "str | os.PathLike[str] | Profile | None" = None) -> "Profile":
    """Load and validate a profile by bundled name (default ``connex-hydrogel``) or by file path.

    Raises :class:`~evocad.errors.ProfileError` naming the key and the valid range on any bad value.
    """
    if isinstance(name_or_path, Profile):
        return name_or_path
    path = _resolve(name_or_path)
    return _load_cached(str(path.resolve()), path.stat().st_mtime_ns)


@lru_cache(maxsize=32)
def _load_cached(path: str, _mtime: int) -> "Profile":
    try:
        raw = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"not valid TOML: {exc}", source=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ProfileError(f"cannot read profile: {exc}", source=path) from None
    return Profile.from_dict(raw, source=path)


# --------------------------------------------------------------------------------------------------
# Validation helpers
# --------------------------------------------------------------------------------------------------


class _Reader:
    """Reads typed values out of the raw TOML dict, raising ProfileError with the dotted key."""

    def __init__(self, raw: Mapping[str, Any], source: str | None):
        self.raw = raw
        self.source = source

    def err(self, key: str, msg: str) -> ProfileError:
        return ProfileError(msg, key=key, source=self.source)

    def table(self, key: str) -> Mapping[str, Any]:
        node: Any = self.raw
        for part in key.split("."):
            if not isinstance(node, Mapping) or part not in node:
                raise self.err(key, "missing table")
            node = node[part]
        if not isinstance(node, Mapping):
            raise self.err(key, f"must be a table, got {type(node).__name__}")
        return node

    def get(self, key: str, default: Any = ...) -> Any:
        node: Any = self.raw
        for part in key.split("."):
            if not isinstance(node, Mapping) or part not in node:
                if default is ...:
                    raise self.err(key, "missing key")
                return default
            node = node[part]
        return node

    def number(
        self,
        key: str,
        lo: float | None = None,
        hi: float | None = None,
        *,
        lo_open: bool = True,
        default: Any = ...,
    ) -> float:
        v = self.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(key, f"must be a number, got {v!r}")
        v = float(v)
        rng = _range_text(lo, hi, lo_open)
        if not math.isfinite(v):
            raise self.err(key, f"must be finite, got {v}; valid: {rng}")
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise self.err(key, f"{v:g} is out of range; valid: {rng}")
        if hi is not None and v > hi:
            raise self.err(key, f"{v:g} is out of range; valid: {rng}")
        return v

    def integer(self, key: str, lo: int, hi: int, default: Any = ...) -> int:
        v = self.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(key, f"must be an integer, got {v!r}")
        if not lo <= v <= hi:
            raise self.err(key, f"{v} is out of range; valid: {lo}..{hi}")
        return v

    def string(self, key: str, choices: tuple[str, ...] | None = None, default: Any = ...) -> str:
        v = self.get(key, default)
        if not isinstance(v, str) or not v.strip():
            raise self.err(key, f"must be a non-empty string, got {v!r}")
        if choices is not None and v not in choices:
            raise self.err(key, f"{v!r} is not one of {', '.join(choices)}")
        return v

    def color(self, key: str) -> str:
        v = self.string(key)
        s = v.lstrip("#")
        if len(s) != 6 or any(c not in "0123456789abcdefABCDEF" for c in s):
            raise self.err(key, f"must be an sRGB hex colour like '#d0312d', got {v!r}")
        return "#" + s.lower()

    def rows(self, key: str, width: int, min_rows: int) -> np.ndarray:
        v = self.get(key)
        if not isinstance(v, list) or len(v) < min_rows:
            raise self.err(key, f"must be a list of at least {min_rows} rows of {width} numbers")
        out = np.empty((len(v), width))
        for i, row in enumerate(v):
            if not isinstance(row, list) or len(row) != width:
                raise self.err(f"{key}[{i}]", f"must be a row of {width} numbers, got {row!r}")
            for j, x in enumerate(row):
                if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                    raise self.err(f"{key}[{i}][{j}]", f"must be a finite number, got {x!r}")
                out[i, j] = float(x)
        return out


def _range_text(lo: float | None, hi: float | None, lo_open: bool) -> str:
    if lo is not None and hi is not None:
        return f"{'>' if lo_open else '>='} {lo:g} and <= {hi:g}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo:g}"
    if hi is not None:
        return f"<= {hi:g}"
    return "any finite number"


def _check_param(name: str, value: float, lo: float | None = None, hi: float | None = None) -> float:
    """Validate a finite float argument (used by the calibration functions)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ParameterError(name, value, "must be a number")
    v = float(value)
    if not math.isfinite(v):
        raise ParameterError(name, v, f"must be finite; valid {_range_text(lo, hi, True)}")
    if (lo is not None and v <= lo) or (hi is not None and v >= hi):
        lo_t = f"{lo:g} < " if lo is not None else ""
        hi_t = f" < {hi:g}" if hi is not None else ""
        raise ParameterError(name, v, f"valid range is {lo_t}{name}{hi_t}")
    return v


# --------------------------------------------------------------------------------------------------
# Profile sections
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Printer:
    """Printer resolution: features and distances snap to this grid (mm)."""

    name: str
    dpi: float
    xy_resolution: float  # mm
    z_resolution: float  # mm

    @property
    def resolution(self) -> float:
        """The coarser of the two resolutions (mm): the smallest feature printable in any orientation."""
        return max(self.xy_resolution, self.z_resolution)

    def snap(self, length_mm: float, mode: Literal["nearest", "up", "down"] = "nearest") -> float:
        """Snap a length to a whole number of XY voxels (mm)."""
        q = length_mm / self.xy_resolution
        if mode == "nearest":
            n = round(q)
        elif mode == "up":
            n = math.ceil(q - 1e-9)
        elif mode == "down":
            n = math.floor(q + 1e-9)
        else:
            raise ParameterError("mode", mode, "must be 'nearest', 'up' or 'down'")
        return n * self.xy_resolution

    def voxels(self, length_mm: float) -> int:
        """Number of XY voxels nearest to a length."""
        return int(round(length_mm / self.xy_resolution))


@dataclass(frozen=True)
class Material:
    """One printable material: the key bodies carry (``rigid``/``expanding``) and its properties."""

    key: str
    printer_material: str
    density: float  # g/cm^3
    color: str  # sRGB hex '#rrggbb'
    youngs_modulus: float  # MPa (dry)
    poisson_ratio: float
    youngs_modulus_swollen: float | None = None  # MPa, expanding materials only
    swelling_volume_ratio: float | None = None  # V_wet / V_dry, expanding materials only
    extruder: int = 1  # 1-based slicer extruder/tool for FFF previews (3MF slicer metadata); default: table order

    @property
    def rgb(self) -> tuple[float, float, float]:
        """Display colour as sRGB floats in 0..1."""
        s = self.color.lstrip("#")
        return tuple(int(s[i : i + 2], 16) / 255.0 for i in (0, 2, 4))  # type: ignore[return-value]

    @property
    def expands(self) -> bool:
        return self.swelling_volume_ratio is not None and self.swelling_volume_ratio > 1.0


@dataclass(frozen=True)
class BarSpec:
    diameter: float  # mm
    node_diameter: float  # mm


@dataclass(frozen=True)
class LinearSpec:
    """Linear disk stack (paper Fig. 1A): each expanding layer grows from ``dry`` to ``wet`` thickness."""

    layer_dry: float  # mm
    layer_wet: float  # mm
    max_strain: float  # fraction of the primitive's printed length
    diameter: float  # mm
    min_rigid_disk: float  # mm

    @property
    def step(self) -> float:
        """Extension per expanding layer (mm): 0.432 mm for the paper's material."""
        return self.layer_wet - self.layer_dry


@dataclass(frozen=True)
class RingSpec:
    rule: str
    min_layer: float  # mm
    max_layer: float  # mm
    expanding_modulus: str  # "swollen" | "dry"


@dataclass(frozen=True)
class FoldSpec:
    """Calibration joint geometry and Table 1 (distances already in mm)."""

    gaps: int
    stopper_diameter: float  # mm
    stopper_thickness: float  # mm
    min_stopper_diameter: float  # mm
    max_stopper_diameter: float  # mm
    strip_width: float  # mm
    strip_rigid: float  # mm
    strip_expanding: float  # mm
    distance: np.ndarray = field(repr=False)  # mm, ascending
    angle: Mapping[str, np.ndarray] = field(repr=False)  # column -> angle between bars (deg), matching distance
    table_inch: np.ndarray = field(repr=False)  # the raw table (inch, deg, deg) as written

    @property
    def nominal_contact_radius(self) -> float:
        """Bending line (rigid layer mid-plane, on the bar axis) to stopper rim, nominal (mm)."""
        return self.stopper_diameter / 2.0


@dataclass(frozen=True)
class Kinetics:
    """First-order swelling kinetics fitted to Table 2."""

    model: str
    final_fold: float  # deg
    times: np.ndarray = field(repr=False)  # min
    folds: np.ndarray = field(repr=False)  # deg
    tau: float = 0.0  # min, fitted
    t0: float = 0.0  # min, fitted
    rms: float = 0.0  # deg, RMS of the fit against Table 2

    def fraction(self, t_min: "float | np.ndarray") -> "float | np.ndarray":
        """Activation fraction in [0, 1) at time ``t_min`` minutes after immersion."""
        t = np.asarray(t_min, dtype=float)
        f = 1.0 - np.exp(-np.clip(t - self.t0, 0.0, None) / self.tau)
        return float(f) if f.ndim == 0 else f

    def time_at(self, fraction: float) -> float:
        """Minutes until the activation fraction reaches ``fraction`` (0 <= fraction < 1)."""
        fr = float(fraction)
        if not 0.0 <= fr < 1.0 or not math.isfinite(fr):
            raise ParameterError("fraction", fraction, "must satisfy 0 <= fraction < 1")
        return self.t0 - self.tau * math.log1p(-fr)

    def fold_at(self, t_min: "float | np.ndarray", final_fold_deg: float | None = None) -> "float | np.ndarray":
        """Fold angle (deg away from flat) at time ``t_min`` of a joint whose final fold is given."""
        ff = self.final_fold if final_fold_deg is None else final_fold_deg
        return ff * self.fraction(t_min)


# --------------------------------------------------------------------------------------------------
# The profile
# --------------------------------------------------------------------------------------------------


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

    # ---- construction -----------------------------------------------------------------------------

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any], source: str | None = None) -> "Profile":
        """Validate a raw profile mapping (as read from TOML)."""
        if not isinstance(raw, Mapping):
            raise ProfileError("a profile must be a TOML table", source=source)
        r = _Reader(raw, source)
        fmt = r.integer("format", 1, 1)
        del fmt
        name = r.string("name")
        description = r.string("description", default=name)

        printer = Printer(
            name=r.string("printer.name"),
            dpi=r.number("printer.dpi", 0.0, 10000.0),
            xy_resolution=r.number("printer.xy_resolution_mm", 0.0, 1.0),
            z_resolution=r.number("printer.z_resolution_mm", 0.0, 1.0),
        )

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

        fold = _read_fold(r)
        kin = _read_kinetics(r)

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
        )
        prof._check_resolution(r)
        return prof

    def _check_resolution(self, r: _Reader) -> None:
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
        """Free (unconstrained, isotropic) linear swelling strain of the expanding material."""
        return self.materials["expanding"].swelling_volume_ratio ** (1.0 / 3.0) - 1.0  # type: ignore[operator]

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

    def _column(self, column: str) -> str:
        if column not in _COLUMNS:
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
        from scipy.interpolate import PchipInterpolator

        return {c: PchipInterpolator(self.fold.distance, self.fold.angle[c]) for c in _COLUMNS}

    def _offset_at_ends(self, column: str) -> tuple[float, float]:
        d = self.fold.distance
        a = self.fold.angle[column]
        c0 = self.fold.nominal_contact_radius
        k = self.fold.gaps
        off = c0 - k * d / np.radians(180.0 - a)
        return float(off[0]), float(off[-1])

    def fold_angle(self, distance_mm: float, column: Column = "real", extrapolate: bool = False) -> float:
        """Angle between the bars (deg) after activation for a stopper distance (mm).

        Exact at Table 1's points, monotone between them (PCHIP).  Outside the table this raises
        :class:`CalibrationRangeError` unless ``extrapolate=True`` (arc-hinge model with the correction
        held at the nearest table end; see the module docs).
        """
        column = self._column(column)  # type: ignore[assignment]
        g = _check_param("distance_mm", distance_mm, 0.0, None)
        lo, hi = self.fold_distance_range()
        if lo - 1e-12 <= g <= hi + 1e-12:
            return float(self._pchip[column](min(max(g, lo), hi)))
        if not extrapolate:
            raise CalibrationRangeError(
                "distance_mm", g,
                f"calibrated range of profile {self.name!r} is {lo:.4f}..{hi:.4f} mm "
                f"({lo / INCH_MM:.3f}..{hi / INCH_MM:.3f} in)",
                "pass extrapolate=True to use the geometric model beyond the table",
            )
        off_lo, off_hi = self._offset_at_ends(column)
        off = off_lo if g < lo else off_hi
        fold = math.degrees(self.fold.gaps * g / (self.fold.nominal_contact_radius - off))
        if fold >= 180.0:
            raise ParameterError("distance_mm", g, "folds to 180 degrees or more; no joint can close that far")
        return 180.0 - fold

    def fold_distance(self, angle_deg: float, column: Column = "real", extrapolate: bool = False) -> float:
        """Stopper distance (mm) that makes the bars end at ``angle_deg`` between them (inverse of
        :meth:`fold_angle`)."""
        column = self._column(column)  # type: ignore[assignment]
        a = _check_param("angle_deg", angle_deg, 0.0, 180.0)
        amin, amax = self.fold_range(column)
        lo, hi = self.fold_distance_range()
        if amin - 1e-9 <= a <= amax + 1e-9:
            from scipy.optimize import brentq

            f = self._pchip[column]
            a_c = min(max(a, amin), amax)
            # angle decreases as distance grows: f(lo) = amax, f(hi) = amin
            if abs(a_c - amax) < 1e-12:
                return lo
            if abs(a_c - amin) < 1e-12:
                return hi
            return float(brentq(lambda g: float(f(g)) - a_c, lo, hi, xtol=1e-13, rtol=1e-14))
        if not extrapolate:
            raise CalibrationRangeError(
                "angle_deg", a,
                f"calibrated range of profile {self.name!r} ({column} column) is {amin:g}..{amax:g} degrees "
                "between the bars",
                "pass extrapolate=True to use the geometric model beyond the table",
            )
        off_lo, off_hi = self._offset_at_ends(column)
        off = off_lo if a > amax else off_hi  # gentler fold than the table -> small distance end
        return math.radians(180.0 - a) * (self.fold.nominal_contact_radius - off) / self.fold.gaps

    def fold_offset(self, distance_mm: float, column: Column = "real") -> float:
        """Calibrated bending-line shift ``delta`` (mm) toward the stoppers at a stopper distance.

        Inside the table: ``D0/2 - K0 g / phi(g)``; outside: held at the nearest table end.
        """
        column = self._column(column)  # type: ignore[assignment]
        g = _check_param("distance_mm", distance_mm, 0.0, None)
        lo, hi = self.fold_distance_range()
        if g < lo:
            return self._offset_at_ends(column)[0]
        if g > hi:
            return self._offset_at_ends(column)[1]
        phi = math.radians(180.0 - float(self._pchip[column](g)))
        return self.fold.nominal_contact_radius - self.fold.gaps * g / phi

    def is_calibrated_distance(self, distance_mm: float) -> bool:
        lo, hi = self.fold_distance_range()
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


def _read_fold(r: _Reader) -> FoldSpec:
    units = r.string("fold.table_units", ("inch", "mm"))
    raw = r.rows("fold.table", 3, 2)
    scale = INCH_MM if units == "inch" else 1.0
    if np.any(raw[:, 0] <= 0):
        raise r.err("fold.table", "distances must be > 0")
    if np.any((raw[:, 1:] <= 0) | (raw[:, 1:] >= 180)):
        raise r.err("fold.table", "angles between bars must lie strictly between 0 and 180 degrees")
    order = np.argsort(raw[:, 0])
    d = raw[order, 0] * scale
    if np.any(np.diff(d) <= 0):
        raise r.err("fold.table", "distances must be distinct")
    angle = {}
    for j, col in ((1, "expected"), (2, "real")):
        a = raw[order, j]
        if np.any(np.diff(a) >= 0):
            raise r.err(
                "fold.table",
                f"the {col} angle must strictly decrease as the distance between disks grows "
                "(wider gaps fold further)",
            )
        angle[col] = a
    spec = FoldSpec(
        gaps=r.integer("fold.gaps", 1, 20),
        stopper_diameter=r.number("fold.stopper_diameter_mm", 0.0, 1000.0),
        stopper_thickness=r.number("fold.stopper_thickness_mm", 0.0, 100.0),
        min_stopper_diameter=r.number("fold.min_stopper_diameter_mm", 0.0, 1000.0),
        max_stopper_diameter=r.number("fold.max_stopper_diameter_mm", 0.0, 1000.0),
        strip_width=r.number("fold.strip_width_mm", 0.0, 100.0),
        strip_rigid=r.number("fold.strip_rigid_mm", 0.0, 100.0),
        strip_expanding=r.number("fold.strip_expanding_mm", 0.0, 100.0),
        distance=d,
        angle=angle,
        table_inch=raw.copy(),
    )
    if not spec.min_stopper_diameter <= spec.stopper_diameter <= spec.max_stopper_diameter:
        raise r.err(
            "fold.stopper_diameter_mm",
            f"{spec.stopper_diameter:g} must lie within fold.min_stopper_diameter_mm..fold.max_stopper_diameter_mm "
            f"({spec.min_stopper_diameter:g}..{spec.max_stopper_diameter:g})",
        )
    # the calibrated bending-line shift must leave a positive contact radius
    c0 = spec.nominal_contact_radius
    for col in _COLUMNS:
        off = c0 - spec.gaps * d / np.radians(180.0 - angle[col])
        if np.any(c0 - off <= 0) or np.any(spec.min_stopper_diameter / 2 - off <= 0):
            raise r.err("fold.table", f"the {col} column implies a non-positive contact radius for these stoppers")
    return spec


def _read_kinetics(r: _Reader) -> Kinetics:
    from scipy.optimize import least_squares

    model = r.string("kinetics.model", ("first-order",))
    final = r.number("kinetics.final_fold_deg", 0.0, 180.0, lo_open=True)
    tab = r.rows("kinetics.table", 2, 3)
    t, a = tab[:, 0], tab[:, 1]
    if np.any(t < 0) or np.any(np.diff(t) <= 0):
        raise r.err("kinetics.table", "times must be >= 0 and strictly increasing")
    if np.any(a < 0) or np.any(a >= final):
        raise r.err("kinetics.table", f"fold angles must lie in 0 <= angle < kinetics.final_fold_deg ({final:g})")

    y = a / final

    def resid(p: np.ndarray) -> np.ndarray:
        tau, t0 = p
        return 1.0 - np.exp(-np.clip(t - t0, 0.0, None) / tau) - y

    # initial guess from the log-linear fit through the origin
    tau0 = float(np.mean(-t / np.log1p(-np.clip(y, 1e-9, 1 - 1e-9))))
    sol = least_squares(resid, x0=[max(tau0, 1e-3), 0.0], bounds=([1e-6, -np.inf], [np.inf, float(t[0])]))
    tau, t0 = (float(v) for v in sol.x)
    rms = float(np.sqrt(np.mean((resid(sol.x) * final) ** 2)))
    return Kinetics(model=model, final_fold=final, times=t, folds=a, tau=tau, t0=t0, rms=rms)
