"""The profile's data classes: printer, materials, bars, the three primitives' specs and kinetics.

Units: millimetres, degrees, minutes, MPa, g/cm^3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Mapping

import numpy as np

from ..errors import ParameterError

__all__ = ["Printer", "Material", "BarSpec", "LinearSpec", "RingSpec", "FoldSpec", "Kinetics"]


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


@dataclass(frozen=True)
class MechanicsSpec:
    """Settings of the mechanics model (``[mechanics]``; see :mod:`evocad.physics.swelling`)."""

    #: how far past its stop a calibrated fold joint's natural (stop-free) fold lies, as a fraction of its
    #: activation fold (an assumption: Table 1 shows only that the stops engage)
    fold_overdrive: float = 0.10
