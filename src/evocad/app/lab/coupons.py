"""Coupons for a design (``evocad coupon strip --for DESIGN.toml``) and writing any coupon with its sheet.

:func:`coupons_for_design` solves the design's layout, collects the realized fold primitives'
``(stopper distance, stopper diameter)`` pairs and picks a covering subset (see
:func:`covering_pairs`), printed
``repeats`` times each on one strip; plus a linear coupon (the design's largest layer count) and a ring
coupon (its median ring radius) when the design uses them.  :func:`write_coupon` writes a coupon's STEP,
3MF, STL per material, ``NAME.json`` and ``NAME.sheet.csv`` (fold coupons also ``NAME.kinetics.csv``)
into a folder, all together or nothing.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ...coupon import Coupon, fold_strip_coupon, linear_coupon, ring_coupon
from .sheets import KINETICS_COLUMNS, sheet_text

__all__ = ["coupons_for_design", "design_fold_geometry", "covering_pairs", "write_coupon", "MAX_DISTANCES"]

MAX_DISTANCES = 6


def design_fold_geometry(layout: Any) -> list[tuple[float, float]]:
    """Every realized fold primitive's ``(gap_mm, stopper_diameter_mm)`` in a solved layout."""
    return [(float(j.primitive["gap_mm"]), float(j.primitive["stopper_diameter_mm"]))
            for j in layout.joints if j.kind == "fold" and j.primitive is not None]


def covering_pairs(pairs: Sequence[tuple[float, float]], max_distances: int = MAX_DISTANCES) -> list[tuple[float, float]]:
    """A covering subset of (gap, diameter) pairs (mm).

    Every distinct gap (or ``max_distances`` evenly spaced ones including the extremes), each with the
    stopper diameter the design uses most at that gap; plus the smallest and largest diameter the design
    uses, each at its most used gap, so the fit sees how the diameter moves the angle.
    """
    if not pairs:
        return []
    g = np.round(np.array([x for x, _ in pairs], float), 9)
    d = np.round(np.array([y for _, y in pairs], float), 9)
    gaps = np.unique(g)
    if len(gaps) > max_distances:
        gaps = gaps[np.unique(np.round(np.linspace(0, len(gaps) - 1, max_distances)).astype(int))]
    out = {(float(x), float(Counter(d[g == x].tolist()).most_common(1)[0][0])) for x in gaps}
    for dia in (d.min(), d.max()):
        out.add((float(Counter(g[d == dia].tolist()).most_common(1)[0][0]), float(dia)))
    return sorted(out)


def coupons_for_design(design: Any, *, repeats: int = 3, bar_length: float = 12.0) -> list[Coupon]:
    """The coupons that calibrate what ``design`` (a :class:`~evocad.design.Design` or a design file) uses."""
    from ...design import Design, load_design
    from ...errors import DesignError
    from ..pipeline import solve_layout

    d = design if isinstance(design, Design) else load_design(design)
    layout = solve_layout(d)
    p = layout.profile
    coupons = []
    pairs = covering_pairs(design_fold_geometry(layout))
    if pairs:
        coupons.append(fold_strip_coupon([g for g, _ in pairs], p, bar_length, diameters_mm=[x for _, x in pairs],
                                         repeats=repeats, name=f"{d.name}_fold_coupon"))
    stretch = [j.primitive for j in layout.joints if j.kind == "stretch" and j.primitive is not None]
    lin = [s for s in stretch if s["kind"] == "linear"]
    if lin:
        c = linear_coupon(max(int(s["layers"]) for s in lin), p, samples=repeats)
        c.name = f"{d.name}_linear_coupon"
        coupons.append(c)
    rings = [float(s["radius_mm"]) for s in stretch if s["kind"] == "ring"]
    if rings:
        c = ring_coupon(float(np.median(rings)), p, samples=repeats)
        c.name = f"{d.name}_ring_coupon"
        coupons.append(c)
    if not coupons:
        raise DesignError("the design uses no fold or stretching primitive: nothing to calibrate", source=d.source)
    return coupons


def coupon_info(c: Coupon) -> dict[str, Any]:
    return {"coupon": c.name, "kind": c.kind, "description": c.description, "profile": c.profile.name,
            "measurement_sheet": c.sheet_rows(), **c.meta}


def write_coupon(coupons: "Coupon | Sequence[Coupon]", outdir: "str | os.PathLike[str]", *,
                 protect: Sequence[str] = (), formats: Sequence[str] = ("step", "3mf", "stl")) -> list[Path]:
    """Write each coupon's STEP / 3MF / STL per material / JSON / sheet(s) into ``outdir`` (all or nothing)."""
    from ...export import export_3mf, export_step, export_stl_per_material
    from ..outputs import staged_outputs

    items = [coupons] if isinstance(coupons, Coupon) else list(coupons)
    with staged_outputs(outdir, protect=tuple(protect)) as out:
        for c in items:
            asm = c.assembly()
            if "step" in formats:
                export_step(asm, out.path(f"{c.name}.step"))
            if "3mf" in formats:
                export_3mf(asm, out.path(f"{c.name}.3mf"))
            if "stl" in formats:
                export_stl_per_material(asm, out.staging, stem=c.name)
            out.path(f"{c.name}.json").write_text(json.dumps(coupon_info(c), indent=2) + "\n")
            out.path(f"{c.name}.sheet.csv").write_text(sheet_text(c.sheet_columns, c.sheet_rows()))
            kin = c.kinetics_rows()
            if kin:
                cols = (KINETICS_COLUMNS[0], "predicted_angle_deg", KINETICS_COLUMNS[1])
                out.path(f"{c.name}.kinetics.csv").write_text(sheet_text(cols, kin))
    return out.committed
