"""Tolerance analysis: how far one-voxel print errors and material spreads move a design's final shape.

* :func:`tolerance` - Monte-Carlo over print and material variation (every fold joint's stopper gap and
  every linear / ring expanding layer off by whole voxels, moduli and swelling off by relative amounts,
  all drawn from the profile's ``[tolerance]`` table), each sample simulated at full activation; on a
  local process pool or a Dask cluster (:mod:`.run`);
* :func:`fold_sensitivity` - each fold joint's stop-fold change for one voxel of stopper gap (deg/voxel);
* :func:`write_tolerance` - ``NAME.tolerance.json`` (format ``evocad-tolerance`` v1) and
  ``NAME.tolerance.png`` (the error band), written together (:mod:`.report`).

Units: mm, degrees, minutes.  The perturbation models are documented in :mod:`.perturb`.
"""

from __future__ import annotations

from .perturb import Element, Perturbation, elements, fold_sensitivity, fold_sensitivity_detail, perturbed_layout
from .report import tolerance_json, write_tolerance
from .run import SampleResult, ToleranceResult, tolerance
from .spec import ToleranceSpec, exact_spreads, spec_for

__all__ = [
    "tolerance",
    "ToleranceResult",
    "SampleResult",
    "ToleranceSpec",
    "spec_for",
    "exact_spreads",
    "fold_sensitivity",
    "fold_sensitivity_detail",
    "elements",
    "Element",
    "Perturbation",
    "perturbed_layout",
    "tolerance_json",
    "write_tolerance",
]
