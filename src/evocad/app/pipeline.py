"""The design-to-layout pipeline: load, align, solve the layout, predict, check feasibility.

:func:`solve_layout` aligns the design, solves the grid or curve layout (ideal and quantized), measures
the predicted (as-quantized) shape against the target and, in strict mode, refuses infeasible designs.
For length-preserving surface alignments it feeds the solved bar extensions back into
:func:`evocad.align.surface.length_preserving` (at most six passes); for curves scaled to ``match-length``
it scales the target up until no bar has to shrink (:func:`_no_shrink_scale`).
"""

from __future__ import annotations

import time
from typing import Any, Callable

from ..errors import InfeasibleDesignError
from ..layout import Issue, Layout, predict

__all__ = ["solve_layout", "predict_equilibrium"]

#: keys of the tree prediction kept in the report as a labelled diagnostic (not the prediction)
_TREE_KEYS = ("rms_mm", "max_mm", "rms_pct_diag", "max_pct_diag", "loop_mismatch_max_mm", "surface_distance_max_mm")


def predict_equilibrium(layout: Layout, design: Any = None, eq: Any = None) -> dict[str, Any]:
    """The predicted activated shape: the elastic equilibrium of the quantized part at full activation
    (:func:`evocad.simulation.mechanics.equilibrium`), measured against the target, with the elastic energy
    per element kind and how many stops engaged.  ``simulate`` ends in the same state.  The spanning-tree
    forward kinematics (:func:`evocad.layout.predict`) is kept under ``tree_diagnostic``: it ignores
    stiffness and where the loops of a grid disagree it depends on the tree chosen."""
    import numpy as np

    from ..metrics import rigid_register, shape_error
    from ..simulation.mechanics import equilibrium

    tree = predict(layout, design)
    eq = equilibrium(layout, 1.0) if eq is None else eq  # ``eq``: this layout's, already solved
    pts = layout.points({b.id: eq.poses[i] for i, b in enumerate(layout.bodies)})
    target = layout.target_points
    out: dict[str, Any] = {
        **shape_error(pts, target, register=True),
        "model": "mechanics: elastic equilibrium at full activation",
        "unregistered_rms_mm": shape_error(pts, target, register=False)["rms_mm"],
        "unregistered_max_mm": shape_error(pts, target, register=False)["max_mm"],
        **{k: v for k, v in eq.summary().items() if k in ("energy_by_kind", "stops_engaged", "stops_total",
                                                          "contact_force_max_N", "converged", "iterations")},
        **{k: tree[k] for k in tree if k.startswith(("fold_residual", "stretch_residual", "ideal_max"))},
        "tree_diagnostic": {k: tree[k] for k in _TREE_KEYS if k in tree},
        "points_mm": pts.round(6).tolist(),
    }
    out["branch_check"] = branch_check(layout, eq, pts)
    if design is not None and getattr(design, "kind", None) == "surface" and len(target):
        r, t = rigid_register(pts, target)
        _, dist = design.target.closest(pts @ r.T + t)
        out["surface_distance_max_mm"] = float(np.max(dist))
    return out


#: two equilibria whose registered shapes differ by more than this many voxels at some point are two branches
BRANCH_VOXELS = 2.0
#: the second solve runs at the activation preview's tolerances (gradient 1e-4 of the largest element load,
#: contacts 1e-4 rad: what ``simulate`` uses for its frames); a state more than BRANCH_REFINE voxels from
#: the prediction is refined to the solver's defaults before it is reported
BRANCH_PREVIEW = {"tol_rel": 1e-4, "tol_contact": 1e-4}
BRANCH_REFINE = 0.5


def _apart(layout: Layout, other: Any, pts: "Any") -> float:
    """Largest distance (mm) between the points of equilibrium ``other`` and ``pts`` after rigid registration."""
    import numpy as np

    from ..metrics import rigid_register

    q = layout.points({b.id: other.poses[i] for i, b in enumerate(layout.bodies)})
    if not len(pts):
        return 0.0
    r, t = rigid_register(q, pts)
    return float(np.linalg.norm(q @ r.T + t - pts, axis=1).max())


def branch_check(layout: Layout, eq: Any, pts: "Any") -> dict[str, Any]:
    """Look for a second equilibrium near the designed shape: solve again starting from the design
    configuration (every body at its target pose, moved rigidly so the root keeps its printed pose) and
    compare with the prediction ``eq`` (points ``pts``, mm), at the preview tolerances of
    :data:`BRANCH_PREVIEW`, refined to full tolerance (``tolerance``: ``full``) where it lands more than
    :data:`BRANCH_REFINE` voxels away or does not converge.  A grid whose loops are curved can have more
    than one stable state (it can snap through); if the two solves land on different shapes (more than
    :data:`BRANCH_VOXELS` voxels apart somewhere after rigid registration) the part is ``multistable`` and the
    report gives both: which one the activation path follows is for ``evocad simulate`` to show, and in
    water it can depend on how the part is held.  Returns the second state's error, energy and distance."""
    import numpy as np

    from ..metrics import shape_error
    from ..simulation.mechanics import equilibrium

    P = np.array([b.target for b in layout.bodies], float)
    root = layout.body_index(layout.meta.get("root") or layout.bodies[0].id)
    P = (layout.bodies[root].flat @ np.linalg.inv(P[root])) @ P
    voxel = float(layout.profile.printer.xy_resolution)
    # the question is "same state or not" at BRANCH_VOXELS voxels: a preview-tolerance solve answers it;
    # only a distinct state (or one near the threshold) is refined to the solver's defaults
    other = equilibrium(layout, 1.0, initial=P, **BRANCH_PREVIEW)
    apart = _apart(layout, other, pts)
    tolerance = "preview"
    if apart > BRANCH_REFINE * voxel or not other.converged:
        other = equilibrium(layout, 1.0, initial=other if other.converged else P)
        apart, tolerance = _apart(layout, other, pts), "full"
    q = layout.points({b.id: other.poses[i] for i, b in enumerate(layout.bodies)})
    e0, e1 = float(eq.energy_by_kind["total"]), float(other.energy_by_kind["total"])
    err = shape_error(q, layout.target_points, register=True)
    if tolerance == "preview":  # the same state, solved less tightly: its energy is the prediction's to the tolerance
        lower = "same state"
    else:
        lower = "other" if e1 < e0 - 1e-9 * max(1.0, abs(e0)) else "prediction"
    return {"multistable": bool(apart > BRANCH_VOXELS * voxel and other.converged),
            "start": "design configuration", "max_apart_mm": apart, "converged": bool(other.converged),
            "tolerance": tolerance, "energy_Nmm": e1, "prediction_energy_Nmm": e0, "lower_energy": lower,
            "rms_mm": err["rms_mm"], "rms_pct_diag": err["rms_pct_diag"], "max_pct_diag": err["max_pct_diag"]}


def solve_layout(design: Any, progress: Callable[[str], None] | None = None, *, correct: bool = True) -> Layout:
    """Solve a :class:`~evocad.design.Design` (or a design file path / dict) into a :class:`Layout`.

    ``correct``: run the quantization-aware correction (:func:`evocad.simulation.correction.correct_layout`)
    on the quantized layout; its record goes into ``layout.meta["optimizer"]["correction"]``.  With
    ``correct=False`` the layout is the plain quantized one."""
    from ..design import Design, load_design

    if not isinstance(design, Design):
        design = load_design(design)
    say = progress or (lambda _msg: None)
    t0 = time.perf_counter()
    solve = _solve_surface if design.kind == "surface" else _solve_curve
    layout, t1 = solve(design, say)
    layout.design = design.raw
    t2 = time.perf_counter()
    eq = None
    if correct:
        from ..simulation.correction import correct_layout

        say("correcting the quantized layout against the mechanics")
        res = correct_layout(layout, progress=say)
        layout, eq = res.layout, res.equilibrium
        layout.meta.setdefault("optimizer", {})["correction"] = res.record
    t3 = time.perf_counter()
    say("predicting the shape (elastic equilibrium)")
    layout.predicted = predict_equilibrium(layout, design, eq)
    layout.meta["timing_s"] = {"align": t1 - t0, "layout": t2 - t1, "correct": t3 - t2,
                               "predict": time.perf_counter() - t3}
    if design.layout.strict and layout.infeasible:
        raise InfeasibleDesignError(layout.infeasible)
    return layout


def _shrink_tolerance(design: Any) -> float:
    """The design's shrink tolerance (mm); default half the profile's linear stretch step."""
    o = design.layout
    return o.shrink_tolerance if o.shrink_tolerance is not None else design.profile.linear.step / 2


def _solve_surface(design: Any, say: Callable[[str], None]) -> tuple[Layout, float]:
    """Align a surface design and solve its grid layout; returns the layout and the time alignment ended."""
    from ..align import align_surface
    from ..layout.grid import solve_grid

    o = design.layout
    say("aligning")
    al = align_surface(design.target, design.grid, design.method, regularization=design.regularization)
    t1 = time.perf_counter()
    say("solving layout")
    tol = _shrink_tolerance(design)

    def grid(al: Any) -> Layout:
        return solve_grid(al, design.profile, node_arm=o.node_arm, stretch=o.stretch, shrink_tolerance=tol,
                          column=o.column, twist_warning=o.twist_warning, name=design.name)

    layout = grid(al)
    if design.method == "length":
        layout = _preserve_built_lengths(design, al, layout, grid)
    return layout, t1


def _preserve_built_lengths(design: Any, al: Any, layout: Layout, grid: Callable[[Any], Layout]) -> Layout:
    """Length-preserving alignment, fed back: the bars run between the joints' virtual vertices on the node
    arms, not between node centres, so re-solve the node chords until no bar needs to stretch (at most six
    passes; the count goes into ``layout.alignment["bar_length_iterations"]``)."""
    import numpy as np

    from ..align.surface import length_preserving

    target = design.grid.flat_lengths().copy()
    for passes in range(6):
        ext = np.array([b["extension_ideal_mm"] for b in layout.meta["bars"]])
        if np.abs(ext).max() < 1e-6:
            break
        target = target - ext
        al = length_preserving(design.target, design.grid, regularization=design.regularization,
                               chord_lengths=target, start=al)
        layout = grid(al)
    layout.alignment["bar_length_iterations"] = passes + 1
    return layout


def _solve_curve(design: Any, say: Callable[[str], None]) -> tuple[Layout, float]:
    """Align a curve design and solve its chain layout; returns the layout and the time alignment ended."""
    from ..align import align_curve
    from ..align.curve import CurveAlignment
    from ..layout.curve import solve_curve

    o = design.layout
    say("aligning")
    if design.curve_resample:
        al = align_curve(design.target, design.curve_bars, design.curve_scale)
    else:
        al = CurveAlignment(design.target.initial.copy(), design.target.target.copy(), "given")
    t1 = time.perf_counter()
    say("solving layout")
    tol = _shrink_tolerance(design)
    layout = solve_curve(al, design.profile, stretch=o.stretch, shrink_tolerance=tol, column=o.column, name=design.name)
    if design.curve_scale != "match-length":
        return layout, t1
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
    return layout, t1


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
