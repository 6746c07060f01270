"""The layout solver: from a design's alignment to every bar's and joint's printable primitive.

:func:`solve_layout` aligns the design, solves the grid or curve layout (ideal and quantized), measures
the predicted (as-quantized) shape against the target and, in strict mode, refuses infeasible designs.
"""

from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np

from ..errors import InfeasibleDesignError
from ..metrics import shape_error
from .model import FORMAT, VERSION, Issue, Joint, Layout, LayoutBody

__all__ = ["solve_layout", "predict", "Layout", "LayoutBody", "Joint", "Issue", "FORMAT", "VERSION"]


def solve_layout(design: Any, progress: Callable[[str], None] | None = None) -> Layout:
    """Solve a :class:`~evocad.design.Design` (or a design file path / dict) into a :class:`Layout`."""
    from ..align import align_curve, align_surface
    from ..design import Design, load_design
    from .curve import solve_curve
    from .grid import solve_grid

    if not isinstance(design, Design):
        design = load_design(design)
    say = progress or (lambda _msg: None)
    t0 = time.perf_counter()
    o = design.layout
    if design.kind == "surface":
        say("aligning")
        al = align_surface(design.target, design.grid, design.method, regularization=design.regularization)
        t1 = time.perf_counter()
        say("solving layout")
        tol = o.shrink_tolerance if o.shrink_tolerance is not None else design.profile.linear.step / 2
        layout = solve_grid(al, design.profile, node_arm=o.node_arm, stretch=o.stretch, shrink_tolerance=tol,
                            column=o.column, twist_warning=o.twist_warning, name=design.name)
        if design.method == "length":
            # the bars run between the joints' virtual vertices on the node arms, not between node centres:
            # preserve what is built by re-solving the node chords until no bar needs to stretch
            import numpy as np

            from ..align.surface import length_preserving

            base = design.grid.flat_lengths()
            target = base.copy()
            for _ in range(6):
                ext = np.array([b["extension_ideal_mm"] for b in layout.meta["bars"]])
                if np.abs(ext).max() < 1e-6:
                    break
                target = target - ext
                al = length_preserving(design.target, design.grid, regularization=design.regularization,
                                       chord_lengths=target, start=al)
                layout = solve_grid(al, design.profile, node_arm=o.node_arm, stretch=o.stretch, shrink_tolerance=tol,
                                    column=o.column, twist_warning=o.twist_warning, name=design.name)
            layout.alignment["bar_length_iterations"] = _ + 1
    else:
        say("aligning")
        if design.curve_resample:
            al = align_curve(design.target, design.curve_bars, design.curve_scale)
        else:
            from ..align.curve import CurveAlignment

            al = CurveAlignment(design.target.initial.copy(), design.target.target.copy(), "given")
        t1 = time.perf_counter()
        say("solving layout")
        tol = o.shrink_tolerance if o.shrink_tolerance is not None else design.profile.linear.step / 2
        layout = solve_curve(al, design.profile, stretch=o.stretch, shrink_tolerance=tol, column=o.column, name=design.name)
        if design.curve_scale == "match-length":
            # folded joints lengthen the chain a little: scale the target up until no bar must shrink
            k = _no_shrink_scale(layout)
            if k > 1.0 + 1e-12:
                c = al.points.mean(axis=0)
                al.points = c + (al.points - c) * k
                al.info["target_scale"] = al.info.get("target_scale", 1.0) * k
                al.info["joint_elongation_scale"] = k
                layout = solve_curve(al, design.profile, stretch=o.stretch, shrink_tolerance=tol, column=o.column,
                                     name=design.name)
                if k > 1.05:
                    layout.issues.append(Issue(
                        "warning", "alignment", "scale",
                        f"the target was scaled up by {k:.3f} so no bar has to shrink: folded joints lengthen "
                        "the chain; longer bars (fewer vertices) or gentler folds need less", float(k)))
    layout.design = design.raw
    t2 = time.perf_counter()
    say("predicting the shape")
    layout.predicted = predict(layout, design)
    layout.meta["timing_s"] = {"align": t1 - t0, "layout": t2 - t1, "predict": time.perf_counter() - t2}
    if o.strict and layout.infeasible:
        raise InfeasibleDesignError(layout.infeasible)
    return layout


def _no_shrink_scale(layout: Layout) -> float:
    """Smallest uniform target scale at which every bar's required extension is >= 0 (curves)."""
    import numpy as np

    P = layout.target_points
    chord = np.linalg.norm(np.diff(P, axis=0), axis=1)
    k = 1.0
    for b, c in zip(layout.meta["bars"], chord):
        need = b["extension_required_mm"]
        if need < 0:
            # required = k * chord - (printed length + joint vertex distances): grows with k at rate chord
            k = max(k, 1.0 + (-need) / c)
    return k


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
