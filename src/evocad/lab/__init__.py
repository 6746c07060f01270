"""The lab loop (application layer): coupons for a design -> measurement sheets -> ``calibrate`` -> profile,
and ``measure``: a scanned or marker-tracked print against the target and evocad's prediction.

Nothing outside ``evocad.app`` / ``evocad.lab`` imports this package.  Units: mm, degrees, minutes.
"""

from __future__ import annotations

from typing import Any

_LAZY = {
    "calibrate": ("evocad.lab.calibrate", "calibrate"),
    "CalibrationResult": ("evocad.lab.calibrate", "CalibrationResult"),
    "measure": ("evocad.lab.measure", "measure"),
    "ScanError": ("evocad.lab.measure", "ScanError"),
    "read_sheet": ("evocad.lab.sheets", "read_sheet"),
    "write_sheet": ("evocad.lab.sheets", "write_sheet"),
    "SheetError": ("evocad.lab.sheets", "SheetError"),
    "coupons_for_design": ("evocad.lab.coupons", "coupons_for_design"),
    "write_coupon": ("evocad.lab.coupons", "write_coupon"),
    "write_final_stl": ("evocad.lab.parts", "write_final_stl"),
    "write_markers_csv": ("evocad.lab.parts", "write_markers_csv"),
    "add_commands": ("evocad.lab.commands", "add_commands"),
}

__all__ = list(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        mod, attr = _LAZY[name]
        value = getattr(importlib.import_module(mod), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'evocad.lab' has no attribute {name!r}")
