"""Tolerance analysis: how far one-voxel print errors and material spreads move a design's final shape.

* :func:`tolerance` - Monte-Carlo over print and material variation (every fold joint's stopper gap and
  every linear / ring expanding layer off by whole voxels, moduli and swelling off by relative amounts,
  all drawn from the profile's ``[tolerance]`` table), each sample simulated to full activation; on a
  local process pool or a Dask cluster (:mod:`.run`);
* :func:`fold_sensitivity` - each fold joint's stop-fold change for one voxel of stopper gap (deg/voxel);
* :func:`write_tolerance` - ``NAME.tolerance.json`` (format ``evocad-tolerance`` v1) and
  ``NAME.tolerance.png`` (the error band), written together (:mod:`.report`);
* :mod:`.cli` - ``evocad tolerance DESIGN.toml -o DIR``.

Units: mm, degrees, minutes.  The perturbation models are documented in :mod:`.perturb`.  The names
below load on first use, so the command line can parse its arguments before the CAD kernel is imported.
"""

from __future__ import annotations

from typing import Any

_LAZY = {
    "tolerance": "run", "ToleranceResult": "run", "SampleResult": "run", "activation_times": "run",
    "ToleranceSpec": "spec", "spec_for": "spec", "exact_spreads": "spec",
    "fold_sensitivity": "perturb", "fold_sensitivity_detail": "perturb", "elements": "perturb", "Element": "perturb",
    "Perturbation": "perturb", "perturbed_layout": "perturb", "draw": "perturb",
    "tolerance_json": "report", "write_tolerance": "report", "render_tolerance": "report",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
