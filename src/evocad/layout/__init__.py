"""The layout solver: from a design's alignment to every bar's and joint's printable primitive.

This package holds the layout data model (:class:`Layout`), the grid and curve solvers
(:mod:`.grid`, :mod:`.curve`) and :func:`predict`, the as-quantized shape against the target.  The
pipeline that aligns a design and runs them (``solve_layout``) is the application's:
:func:`evocad.app.pipeline.solve_layout` (also ``evocad.solve_layout``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..metrics import shape_error
from .model import FORMAT, VERSION, Issue, Joint, Layout, LayoutBody

__all__ = ["predict", "Layout", "LayoutBody", "Joint", "Issue", "FORMAT", "VERSION"]


def predict(layout: Layout, design: Any = None) -> dict[str, Any]:
    """Predicted shape of the as-quantized layout against the target (and the ideal model's check)."""
    target = layout.target_points
    ideal = layout.pose(1.0, "ideal")
    ideal_pts = layout.points(ideal, "ideal")
    real = layout.pose(1.0, "realized")
    pts = layout.points(real)
    err = shape_error(pts, target, register=True)
    raw = shape_error(pts, target, register=False)
    out: dict[str, Any] = {
        **err,
        "unregistered_rms_mm": raw["rms_mm"],
        "unregistered_max_mm": raw["max_mm"],
        "ideal_max_deviation_mm": float(np.abs(ideal_pts - target).max()) if len(target) else 0.0,
        "points_mm": pts.round(6).tolist(),
    }
    folds = [j for j in layout.joints if j.kind == "fold"]
    if folds:
        res = np.array([j.fold_realized - j.fold_required for j in folds])
        out["fold_residual_max_deg"] = float(np.abs(res).max())
        out["fold_residual_rms_deg"] = float(np.sqrt(np.mean(res**2)))
    st = [b for b in layout.meta.get("bars", [])]
    if st:
        r = np.array([b["extension_realized_mm"] - b["extension_required_mm"] for b in st])
        out["stretch_residual_max_mm"] = float(np.abs(r).max())
    if layout.kind == "grid":
        # a second spanning tree (rows first) shows how much the loops of the quantized grid disagree
        alt = _rows_first(layout)
        p2 = layout.points(layout.pose(1.0, "realized", order=alt))
        out["loop_mismatch_max_mm"] = float(np.linalg.norm(p2 - pts, axis=1).max())
        if design is not None and getattr(design, "kind", None) == "surface":
            out["surface_distance_max_mm"] = _surface_distance(design, pts, target)
    return out


def _rows_first(layout: Layout) -> list[str]:
    nx, ny = layout.meta["grid"]["cells"]
    chain: dict[str, list[str]] = {}
    for j in layout.joints:
        chain.setdefault(j.id[1:].rstrip("ab"), []).append(j.id)
    ic, jc = nx // 2, ny // 2
    order: list[str] = []
    for i in range(ic, nx):
        order += chain[str(jc * nx + i)]
    for i in range(ic - 1, -1, -1):
        order += list(reversed(chain[str(jc * nx + i)]))
    for i in range(nx + 1):
        for j in range(jc, ny):
            order += chain[str((ny + 1) * nx + j * (nx + 1) + i)]
        for j in range(jc - 1, -1, -1):
            order += list(reversed(chain[str((ny + 1) * nx + j * (nx + 1) + i)]))
    return order


def _surface_distance(design: Any, pts: np.ndarray, target: np.ndarray) -> float:
    """Largest distance (mm) of the registered predicted nodes to the target surface."""
    from ..metrics import rigid_register

    r, t = rigid_register(pts, target)
    reg = pts @ r.T + t
    _, dist = design.target.closest(reg)
    return float(np.max(dist))
