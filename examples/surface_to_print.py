"""From a target surface to printable files, step by step (what ``evocad build`` does in one call).

The design is a Python dict with exactly the keys of a design file (docs/design-files.md):
``load_design`` validates it, ``solve_layout`` aligns the flat grid onto the surface and chooses every
joint and stretch primitive, ``build_assembly`` makes the exact B-rep of the flat part, and the exporters
write STEP, 3MF and one STL per material.  The layout and the report are JSON (docs/layout-format.md).

    python examples/surface_to_print.py [OUTDIR]           # default out/examples/surface_to_print

Units: millimetres, degrees.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from evocad import build_assembly, export_3mf, export_step, export_stl_per_material, load_design, solve_layout
from evocad.app.build import format_summary, report

# A dome: positive Gaussian curvature, so a grid of rigid bars cannot fold onto it without stretching.
# Sectional mapping keeps each grid line in a plane and lets the bars stretch (never shrink); the layout
# puts a linear or ring stretching primitive into every bar that needs one.
DESIGN = {
    "name": "dome",
    "description": "60 x 60 mm grid, 6 x 6 cells, onto a dome; folds and stretches",
    "target": {"surface": "12*exp(-(x**2 + y**2)/900)"},    # z = f(x, y), mm; x, y centred on the grid
    "grid": {"size": [60.0, 60.0], "cells": [6, 6]},
    "alignment": {"method": "sectional"},                   # or "conformal", "length"
    "layout": {"stretch": "auto"},                          # linear or ring, whichever fits
}


def main(outdir: Path) -> None:
    outdir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    design = load_design(DESIGN)              # raises DesignError naming the key if anything is wrong
    layout = solve_layout(design)
    asm = build_assembly(layout)
    name = design.name

    written.append(export_step(asm, outdir / f"{name}.step"))
    written.append(export_3mf(asm, outdir / f"{name}.3mf"))
    written.extend(export_stl_per_material(asm, outdir, stem=name).values())
    lay_path = outdir / f"{name}.layout.json"
    lay_path.write_text(layout.to_json())
    written.append(lay_path)
    rep = report(layout, asm)                 # the same report `evocad build` writes
    rep_path = outdir / f"{name}.report.json"
    rep_path.write_text(json.dumps(rep, indent=2) + "\n")
    written.append(rep_path)

    # The numbers a designer looks at.
    print(format_summary(rep))
    c, a, p = rep["primitives"], rep["alignment"], rep["predicted"]
    print(f"  alignment    {a['method']}: bar stretch {a['stretch_min']:.4f}..{a['stretch_max']:.4f}, "
          f"max shear {a['shear_max_deg']:.2f} deg")
    print(f"  folds        residual max {p['fold_residual_max_deg']:.3f} deg (printer grid; folds under ~1.2 deg "
          f"are printed as rigid connections: {c['rigid_connection']})")
    print(f"  stretch      {c['linear']} linear + {c['ring']} ring primitives; residual max "
          f"{p['stretch_residual_max_mm']:.3f} mm")
    print(f"  twist        max {rep['twist_max_deg']:.2f} deg implied at the rigid nodes "
          f"({len(rep['warnings'])} warnings)")
    print(f"  shape        RMS {p['rms_mm']:.3f} mm, max {p['max_mm']:.3f} mm, "
          f"max distance to the surface {p['surface_distance_max_mm']:.3f} mm")
    print(f"  assembly     {rep['assembly']['instances']} instances of {rep['assembly']['distinct_solids']} distinct solids")
    worst = max(layout.meta["bars"], key=lambda b: b["extension_required_mm"])
    print(f"  longest stretch: bar {worst['bar']} needs {worst['extension_required_mm']:.3f} mm, "
          f"gets {worst['extension_realized_mm']:.3f} mm")

    for path in written:
        print(f"wrote {path}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out/examples/surface_to_print"))
