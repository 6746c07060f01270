"""The lab loop (application layer): coupons for a design -> measurement sheets -> ``calibrate`` -> profile,
and ``measure``: a scanned or marker-tracked print against the target and evocad's prediction.

Nothing outside ``evocad.app`` / ``evocad.app.lab`` imports this package.  Units: mm, degrees, minutes.
"""

from __future__ import annotations


from ..._lazy import lazy_getattr

_LAZY = {
    "calibrate": ("evocad.app.lab.calibrate", "calibrate"),
    "CalibrationResult": ("evocad.app.lab.calibrate", "CalibrationResult"),
    "measure": ("evocad.app.lab.measure", "measure"),
    "ScanError": ("evocad.app.lab.measure", "ScanError"),
    "read_sheet": ("evocad.app.lab.sheets", "read_sheet"),
    "write_sheet": ("evocad.app.lab.sheets", "write_sheet"),
    "SheetError": ("evocad.app.lab.sheets", "SheetError"),
    "coupons_for_design": ("evocad.app.lab.coupons", "coupons_for_design"),
    "write_coupon": ("evocad.app.lab.coupons", "write_coupon"),
    "write_final_stl": ("evocad.app.lab.parts", "write_final_stl"),
    "write_markers_csv": ("evocad.app.lab.parts", "write_markers_csv"),
    "add_commands": ("evocad.app.lab.commands", "add_commands"),
}

__all__ = list(_LAZY)


__getattr__ = lazy_getattr('evocad.app.lab', _LAZY, globals())
