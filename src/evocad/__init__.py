"""evocad: parametric CAD for 4D-printed, water-activated self-evolving structures.

Implements Raviv et al., "Active Printed Materials for Complex Self-Evolving Deformations": exact B-rep
primitives (rigid bar, grid node, linear disk stack, bilayer ring, disk-stopped fold joint) sized from a
calibrated material/printer profile, exported as STEP and 3MF with a material per body.

Units: millimetres and degrees throughout (the paper's Table 1 is read in inches); times in minutes.
"""

from __future__ import annotations


from ._lazy import lazy_getattr

from . import errors as _errors
from .errors import (
    CalibrationRangeError,
    DesignError,
    EvocadError,
    ExportError,
    GeometryError,
    InfeasibleDesignError,
    ParameterError,
    ProfileError,
    ResolutionError,
    RingCannotOpenError,
    StretchLimitError,
)

__version__ = "0.1.0"

# Everything but the errors loads on first use: ``python -m evocad`` must be able to refuse a bad
# command line before it spends seconds importing OCP, scipy or pyvista (docs/reliability.md).
_LAZY = {
    "Assembly": ("evocad.model", "Assembly"),
    "Body": ("evocad.model", "Body"),
    "Instance": ("evocad.model", "Instance"),
    "Part": ("evocad.model", "Part"),
    "as_assembly": ("evocad.model", "as_assembly"),
    "Bar": ("evocad.primitives", "Bar"),
    "CrossNode": ("evocad.primitives", "CrossNode"),
    "FoldJoint": ("evocad.primitives", "FoldJoint"),
    "LinearStretch": ("evocad.primitives", "LinearStretch"),
    "RingStretch": ("evocad.primitives", "RingStretch"),
    "Profile": ("evocad.profile", "Profile"),
    "bundled_profiles": ("evocad.profile", "bundled_profiles"),
    "load_profile": ("evocad.profile", "load_profile"),
    "export_step": ("evocad.export", "export_step"),
    "export_3mf": ("evocad.export", "export_3mf"),
    "export_stl_per_material": ("evocad.export", "export_stl_per_material"),
    "export_gltf": ("evocad.export", "export_gltf"),
    "write_report_html": ("evocad.export", "write_report_html"),
    "show": ("evocad.viewer", "show"),
    "hexagon_coupon": ("evocad.coupon", "hexagon_coupon"),
    "fold_strip_coupon": ("evocad.coupon", "fold_strip_coupon"),
    "load_design": ("evocad.design", "load_design"),
    "Design": ("evocad.design", "Design"),
    "solve_layout": ("evocad.app.pipeline", "solve_layout"),
    "Layout": ("evocad.layout", "Layout"),
    "build_assembly": ("evocad.assembly", "build_assembly"),
    "build_design": ("evocad.app.build", "build_design"),
    "simulate": ("evocad.simulation", "simulate"),
    "Trajectory": ("evocad.simulation", "Trajectory"),
    "render_final": ("evocad.render", "render_final"),
    "render_gif": ("evocad.render", "render_gif"),
    "animate_in_viewer": ("evocad.render", "animate_in_viewer"),
    "tolerance": ("evocad.app.tolerance", "tolerance"),
    "fold_sensitivity": ("evocad.app.tolerance", "fold_sensitivity"),
}

__all__ = [
    "load_profile",
    "bundled_profiles",
    "Profile",
    "Bar",
    "CrossNode",
    "LinearStretch",
    "RingStretch",
    "FoldJoint",
    "Body",
    "Part",
    "Instance",
    "Assembly",
    "as_assembly",
]
__all__ += list(_LAZY)
__all__ += _errors.__all__  # every error class, listed once in evocad.errors
__all__ += ["__version__"]


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__getattr__ = lazy_getattr('evocad', _LAZY, globals())
