"""Each evocad primitive sized for a requirement, a fold joint posed part-way, exports, and the viewer.

For build123d users: every primitive is a small immutable parameter object.  ``.bodies()`` gives its
solids (build123d shapes, one material each), ``.describe()`` its printable parameters and predictions,
and the exporters write STEP (names, colours, a material per body) and 3MF (one material group).

    python examples/primitives_build123d.py [OUTDIR]       # default out/examples/primitives_build123d

Units: millimetres, degrees, minutes.
"""

from __future__ import annotations

import sys
from pathlib import Path

from build123d import Box, Location

from evocad import (Bar, Body, CrossNode, FoldJoint, LinearStretch, RingStretch, export_3mf, export_step,
                    export_stl_per_material, load_profile, show)


def main(outdir: Path) -> None:
    outdir.mkdir(parents=True, exist_ok=True)
    profile = load_profile()  # the bundled "connex-hydrogel" profile (the paper's material and printer)
    written: list[Path] = []

    # 1. One primitive per requirement.  The class methods pick printable parameters from the profile.
    fold = FoldJoint.for_angle(109, plane_rotation=30)        # 109 deg between the bars, fold plane 30 deg
    linear = LinearStretch.for_extension(2.6)                  # lengthen by 2.6 mm (disk stack, <= 30 % strain)
    ring = RingStretch.for_extension(8.0)                      # lengthen by 8 mm (bilayer ring opens into a bar)
    bar = Bar(20.0)                                            # a rigid round bar, 20 mm
    node = CrossNode()                                         # the grid's four-arm cross node
    for prim in (fold, linear, ring, bar, node):
        print(repr(prim))
    print(f"  fold: gap {fold.gap:.4f} mm, stoppers {fold.stopper_diameter:.4f} mm, stops at "
          f"{fold.stop_angle:.3f} deg ({'calibrated' if fold.calibrated else 'uncalibrated'})")
    print(f"  linear: {linear.layers} layers, {linear.printed_length:.3f} -> {linear.activated_length:.3f} mm "
          f"(strain {linear.strain:.1%})")
    print(f"  ring: R {ring.radius:.4f} mm, layers {ring.t_expanding:.4f} / {ring.t_rigid:.4f} mm, "
          f"{ring.printed_length:.3f} -> {ring.activated_length:.3f} mm")

    # 2. The bodies are build123d solids tagged with a material key of the profile.
    for b in fold.bodies():
        print(f"  {b.name:18s} {b.material:9s} {b.volume:8.3f} mm^3")

    # 3. Export each primitive: STEP + 3MF (+ one STL per material for print preps that want that).
    for stem, prim in (("fold_109deg", fold), ("linear_2.6mm", linear), ("ring_8mm", ring)):
        written.append(export_step(prim, outdir / f"{stem}.step"))
        written.append(export_3mf(prim, outdir / f"{stem}.3mf"))
    written.extend(export_stl_per_material(fold, outdir, stem="fold_109deg").values())

    # 4. The fold over time: the kinetics (paper Table 2) say where the joint is after t minutes in water;
    #    posed() moves the rigid pieces exactly by the arc-hinge kinematics (the strips are shown bent).
    t = 5.0
    angle = fold.angle_at(t)
    print(f"  after {t:g} min in water the fold joint is at {angle:.2f} deg between its bars "
          f"(final {fold.stop_angle:.2f} deg)")
    posed = fold.posed(angle)
    written.append(export_step(posed, outdir / "fold_109deg_at_5min.step"))
    written.append(export_step(fold.posed(fold.stop_angle), outdir / "fold_109deg_activated.step"))

    # 5. Mixing in your own build123d geometry: a Body is (name, material key, shape[, location]).
    #    Here a rigid foot plate under the joint's first bar stub; bodies must touch, never overlap.
    r = profile.bar.diameter / 2
    plate = Body("foot_plate", "rigid", Box(7.5, 6.0, 1.0), Location((-4.25, 0.0, -r - 0.5)))  # x -8..-0.5, top at z = -r
    written.append(export_3mf([*fold.bodies(), plate], outdir / "fold_on_plate.3mf"))

    # 6. The same in the VS Code OCP CAD Viewer (returns False and says why if no viewer listens).
    shown = show(fold)
    print(f"  shown in the OCP CAD Viewer: {shown}")

    for p in written:
        print(f"wrote {p}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out/examples/primitives_build123d"))
