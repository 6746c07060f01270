"""Typed primitive parameters: what the quantizer chooses, a layout's JSON stores and the assembly builds.

One small frozen dataclass per kind.  ``to_dict()`` gives exactly the dict a layout JSON holds under a
joint's ``primitive`` (keys and units unchanged since layout version 1); ``from_dict()`` reads it back,
refusing a dict of another kind or one missing a key.  The primitives convert with
``to_params()`` / ``from_params()``.  Millimetres and degrees.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Union

from ..errors import DesignError

__all__ = ["FoldParams", "LinearParams", "RingParams", "PrimitiveParams", "params_from_dict"]


def _req(d: Mapping[str, Any], kind: str, key: str) -> Any:
    if key not in d:
        raise DesignError(f"{kind} primitive parameters lack {key!r} (have: {', '.join(map(str, d))})")
    return d[key]


def _check_kind(d: Mapping[str, Any], kind: str) -> None:
    if not isinstance(d, Mapping) or d.get("kind") != kind:
        got = d.get("kind") if isinstance(d, Mapping) else type(d).__name__
        raise DesignError(f"expected {kind} primitive parameters, got kind {got!r}")


@dataclass(frozen=True)
class FoldParams:
    """A quantized fold joint: stopper ``gap_mm`` and ``stopper_diameter_mm``, calibrated ``offset_mm``,
    ``gaps``, the stop (``stop_fold_deg``), Table 1 ``column``, ``length_mm`` and ``printed_fold_deg``; the
    stopper levers' tip height ``lever_mm`` above the bar axis (0: plain disks) and lean ``lever_offset_mm``
    (:mod:`evocad.primitives.lever`)."""

    gap_mm: float
    stopper_diameter_mm: float
    offset_mm: float
    gaps: int
    stop_fold_deg: float
    calibrated: bool
    column: str
    length_mm: float
    printed_fold_deg: float = 0.0
    lever_mm: float = 0.0
    lever_offset_mm: float = 0.0

    kind = "fold"

    @property
    def stop_angle_deg(self) -> float:
        return 180.0 - self.stop_fold_deg

    @property
    def contact_radius_mm(self) -> float:
        """Bending line to the stoppers' contact point: ``max(D/2, lever) - offset`` (mm)."""
        return max(self.stopper_diameter_mm / 2, self.lever_mm) - self.offset_mm

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "fold", "gap_mm": self.gap_mm, "stopper_diameter_mm": self.stopper_diameter_mm,
                "offset_mm": self.offset_mm, "gaps": self.gaps, "stop_fold_deg": self.stop_fold_deg,
                "stop_angle_deg": self.stop_angle_deg, "calibrated": self.calibrated, "column": self.column,
                "length_mm": self.length_mm, "printed_fold_deg": self.printed_fold_deg, "lever_mm": self.lever_mm,
                "lever_offset_mm": self.lever_offset_mm, "contact_radius_mm": self.contact_radius_mm}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "FoldParams":
        # layout v1 files written before 'kind' was checked always carried it; tolerate its absence
        if "kind" in d:
            _check_kind(d, "fold")
        g = lambda k: _req(d, "fold", k)  # noqa: E731
        return cls(float(g("gap_mm")), float(g("stopper_diameter_mm")), float(g("offset_mm")), int(g("gaps")),
                   float(g("stop_fold_deg")), bool(d.get("calibrated", True)), str(d.get("column", "real")),
                   float(g("length_mm")), float(d.get("printed_fold_deg", 0.0)), float(d.get("lever_mm", 0.0)),
                   float(d.get("lever_offset_mm", 0.0)))


@dataclass(frozen=True)
class LinearParams:
    """A quantized linear disk stack: ``layers`` expanding layers between rigid disks of
    ``rigid_thickness_mm``, ``diameter_mm``; with its predictions."""

    layers: int
    rigid_thickness_mm: float
    diameter_mm: float
    printed_length_mm: float
    extension_mm: float
    strain: float

    kind = "linear"

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "linear", "layers": self.layers, "rigid_thickness_mm": self.rigid_thickness_mm,
                "diameter_mm": self.diameter_mm, "printed_length_mm": self.printed_length_mm,
                "extension_mm": self.extension_mm, "strain": self.strain}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "LinearParams":
        _check_kind(d, "linear")
        g = lambda k: _req(d, "linear", k)  # noqa: E731
        return cls(int(g("layers")), float(g("rigid_thickness_mm")), float(g("diameter_mm")),
                   float(g("printed_length_mm")), float(g("extension_mm")), float(g("strain")))


@dataclass(frozen=True)
class RingParams:
    """A quantized bilayer ring: centre-line ``radius_mm``, layer thicknesses, ``height_mm``; with its
    predictions."""

    radius_mm: float
    t_expanding_mm: float
    t_rigid_mm: float
    height_mm: float
    printed_length_mm: float
    extension_mm: float
    opening_ratio: float
    partial: bool = False  # opens only partly (kappa R < 1, RingStretch.partial_for_extension)

    kind = "ring"

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "ring", "radius_mm": self.radius_mm, "t_expanding_mm": self.t_expanding_mm,
                "t_rigid_mm": self.t_rigid_mm, "height_mm": self.height_mm,
                "printed_length_mm": self.printed_length_mm, "extension_mm": self.extension_mm,
                "opening_ratio": self.opening_ratio, "partial": self.partial}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "RingParams":
        _check_kind(d, "ring")
        g = lambda k: _req(d, "ring", k)  # noqa: E731
        return cls(float(g("radius_mm")), float(g("t_expanding_mm")), float(g("t_rigid_mm")), float(g("height_mm")),
                   float(g("printed_length_mm")), float(g("extension_mm")), float(g("opening_ratio")),
                   bool(d.get("partial", False)))


PrimitiveParams = Union[FoldParams, LinearParams, RingParams]
_KINDS = {"fold": FoldParams, "linear": LinearParams, "ring": RingParams}


def params_from_dict(d: Mapping[str, Any]) -> PrimitiveParams:
    """The typed parameters of a layout joint's ``primitive`` dict, by its ``kind``."""
    kind = d.get("kind") if isinstance(d, Mapping) else None
    if kind not in _KINDS:
        raise DesignError(f"unknown primitive kind {kind!r}; valid: {', '.join(_KINDS)}")
    return _KINDS[kind].from_dict(d)
