"""From a target curve to printable files: a straight printed strip that folds into a helix, and a
printed arc that closes into a tighter one.

A curve design gives the target polyline and the printed (flat) one; both are resampled into the same
number of equal chords and vertex k of the print becomes vertex k of the target.  Every interior vertex
gets a fold joint: straight-printed joints can fold in any plane (so 3D targets from straight prints are
exact), joints printed bent fold further in the print plane (never back).

    python examples/curve_to_print.py [OUTDIR]             # default out/examples/curve_to_print

Units: millimetres, degrees.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from evocad import build_assembly, export_3mf, export_step, load_design, solve_layout
from evocad.app.build import format_summary, report


def helix_design() -> dict:
    t = np.linspace(0.0, 3 * np.pi, 200)                        # one and a half turns
    radius, pitch = 12.0, 10.0
    helix = np.stack([radius * np.cos(t), radius * np.sin(t), pitch * t / (2 * np.pi)], axis=1)
    length = float(np.linalg.norm(np.diff(helix, axis=0), axis=1).sum())
    return {
        "name": "helix",
        "target": {"curve": helix.round(6).tolist(), "initial": [[0.0, 0.0], [length, 0.0]]},
        # 16 equal bars; "match-length" scales the target so that no bar has to shrink (the joints
        # themselves lengthen the chain a little when they fold)
        "alignment": {"bars": 16, "scale": "match-length"},
    }


def arc_design() -> dict:
    def arc(r: float, sweep_deg: float, n: int = 100) -> list[list[float]]:
        a = np.radians(np.linspace(0.0, sweep_deg, n))
        return np.stack([r * np.sin(a), r * (1 - np.cos(a))], axis=1).round(6).tolist()

    # printed as a gentle arc (R 60 mm, 90 deg) that closes to a tighter one of the same length
    length = 60.0 * np.pi / 2
    return {
        "name": "closing_arc",
        "target": {"curve": arc(length / np.radians(200.0), 200.0), "initial": arc(60.0, 90.0)},
        "alignment": {"bar_length": 8.0, "scale": "match-length"},
    }


def main(outdir: Path) -> None:
    outdir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for spec in (helix_design(), arc_design()):
        design = load_design(spec)
        layout = solve_layout(design)
        asm = build_assembly(layout)
        name = design.name
        written.append(export_step(asm, outdir / f"{name}.step"))
        written.append(export_3mf(asm, outdir / f"{name}.3mf"))
        lay_path = outdir / f"{name}.layout.json"
        lay_path.write_text(layout.to_json())
        written.append(lay_path)
        rep = report(layout, asm)
        rep_path = outdir / f"{name}.report.json"
        rep_path.write_text(json.dumps(rep, indent=2) + "\n")
        written.append(rep_path)

        print(format_summary(rep))
        folds = [j for j in layout.joints if j.kind == "fold"]
        printed = [j.fold_printed for j in folds]
        final = [j.fold_realized for j in folds]
        print(f"  {len(folds)} joints, printed at {min(printed):.2f}..{max(printed):.2f} deg, "
              f"folding to {min(final):.2f}..{max(final):.2f} deg; "
              f"target scaled by {layout.alignment.get('target_scale', 1.0):.4f}")
        for j in folds[:3]:
            print(f"    {j.id}: {180 - j.fold_realized:7.3f} deg between bars (wanted {180 - j.fold_required:7.3f}), "
                  f"plane {j.plane_rotation:7.2f} deg, gap {j.primitive['gap_mm']:.4f} mm, "
                  f"stoppers {j.primitive['stopper_diameter_mm']:.4f} mm")
        # the predicted activated polyline (forward kinematics of the printable joints from the first
        # bar's target pose) is in the layout; the RMS is taken after a best rigid fit onto the target
        pts = np.array(layout.predicted["points_mm"])
        print(f"  predicted polyline: {len(pts)} vertices, RMS error {layout.predicted['rms_mm']:.3f} mm "
              f"(unregistered {layout.predicted['unregistered_rms_mm']:.3f} mm)")

    for path in written:
        print(f"wrote {path}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out/examples/curve_to_print"))
