"""Alignment: map the flat grid (or the printed curve) onto the target.

Surfaces (:func:`align_surface`): ``sectional`` (every grid line stays in one plane), ``conformal``
(LSCM through libigl: angle preserving) and ``length`` (bar chords kept at their flat lengths by sparse
least squares on the surface).  Curves (:func:`align_curve`): chord-length normalization.
All positions are millimetres; bars are straight, so every method works with chord lengths.
"""

from .grid import FlatGrid, SurfaceAlignment
from .curve import CurveAlignment, align_curve, resample_equal_chords
from .surface import METHODS, align_surface

__all__ = [
    "FlatGrid",
    "SurfaceAlignment",
    "CurveAlignment",
    "align_surface",
    "align_curve",
    "resample_equal_chords",
    "METHODS",
]
