"""Coupons for a design (``evocad coupon strip --for DESIGN.toml``) and writing any coupon with its sheet.

:func:`coupons_for_design` solves the design's layout, collects the realized fold primitives'
``(stopper distance, stopper diameter)`` pairs and picks a covering subset (per diameter: the smallest
and largest distance and evenly spaced ones between, at most :data:`MAX_DISTANCES_PER_DIAMETER`), printed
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

from ..coupon import Coupon, fold_strip_coupon, linear_coupon, ring_coupon
from .sheets import KINETICS_COLUMNS, sheet_text

__all__ = ["coupons_for_design", "design_fold_geometry", "covering_pairs", "write_coupon", "MAX_DISTANCES_PER_DIAMETER"]

MAX_DISTANCES_PER_DIAMETER = 6


def design_fold_geometry(layout: Any) -> list[tuple[float, float]]:
    """Every realized fold primitive's ``(gap_mm, stopper_diameter_mm)`` in a solved layout."""
    return [(float(j.primitive["gap_mm"]), float(j.primitive["stopper_diameter_mm"]))
            for j in layout.joints if j.kind == "fold" and j.primitive is not None]


def covering_pairs(pairs: Sequence[tuple[float, float]], per_diameter: int = MAX_DISTANCES_PER_DIAMETER,
                   max_diameters: int = 3) -> list[tuple[float, float]]:
    """A covering subset of (gap, diameter) pairs: for each of the most used diameters (at most
    ``max_diameters``), its extreme gaps and evenly spaced ones between (``per_diameter`` at most)."""
    by_d: dict[float, list[float]] = {}
    for g, d in pairs:
        by_d.setdefault(round(d, 9), []).append(round(g, 9))
    used = Counter({d: len(gs) for d, gs in by_d.items()})
    out: list[tuple[float, float]] = []
    for d, _ in used.most_common(max_diameters):
        gs = np.unique(by_d[d])
        if len(gs) > per_diameter:
            idx = np.unique(np.round(np.linspace(0, len(gs) - 1, per_diameter)).astype(int))
            gs = gs[idx]
        out += [(float(g), float(d)) for g in gs]
    return sorted(out)


def coupons_for_design(design: Any, *, repeats: int = 3, bar_length: float = 12.0) -> list[Coupon]:
    """The coupons that calibrate what ``design`` (a :class:`~evocad.design.Design` or a design file) uses."""
    from ..design import Design, load_design
    from ..errors import DesignError
    from ..layout import solve_layout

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
    from ..export import export_3mf, export_step, export_stl_per_material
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
