"""evocad parts inside a cadquery assembly, next to your own cadquery geometry.

``evocad.as_assembly(obj).to_cadquery()`` turns any primitive, coupon, body list or built layout into a
``cadquery.Assembly`` (one entry per body, named ``<body>@<material>``, coloured by material).  You can
then add your own parts and save with cadquery.  cadquery's STEP writer keeps names and colours but not
the materials; to keep a material per body, wrap your cadquery solid in an ``evocad.Body`` and use
``evocad.export_step`` / ``export_3mf`` (step 4 below).

    python examples/cadquery_assembly.py [OUTDIR]          # default out/examples/cadquery_assembly

Units: millimetres, degrees.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cadquery as cq
from build123d import Solid

from evocad import Body, FoldJoint, as_assembly, export_3mf, export_step, hexagon_coupon


def main(outdir: Path) -> None:
    outdir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    # 1. An evocad fold joint (with its bar stubs) as a cadquery assembly.
    joint = FoldJoint.for_angle(115, plane_rotation=0)
    print(repr(joint))
    joint_cq = as_assembly(joint).to_cadquery()
    print(f"  cadquery assembly {joint_cq.name!r}: {len(joint_cq.children)} bodies: "
          f"{', '.join(c.name for c in joint_cq.children)}")

    # 2. Your own cadquery parts: two rigid paddles on the ends of the joint's bar stubs.  The stubs run
    #    along X from -bar_length to 0 and from length to length + bar_length (2 mm diameter).
    bar_r = joint.bar_diameter / 2
    left_end = -joint.bar_length
    right_end = joint.length + joint.bar_length
    paddle_left = cq.Workplane("YZ", origin=(left_end, 0, 0)).rect(6.0, 2 * bar_r).extrude(-4.0)
    paddle_right = cq.Workplane("YZ", origin=(right_end, 0, 0)).rect(6.0, 2 * bar_r).extrude(4.0)

    root = cq.Assembly(name="paddle_hinge")
    root.add(joint_cq, name="joint")
    root.add(paddle_left, name="paddle_left", color=cq.Color(0.2, 0.4, 0.8))
    root.add(paddle_right, name="paddle_right", color=cq.Color(0.2, 0.4, 0.8))

    # 3. Save with cadquery (names and colours; no materials).
    step_cq = outdir / "paddle_hinge_cadquery.step"
    root.export(str(step_cq))
    written.append(step_cq)

    # 4. The same model with a material per body: cadquery solids become evocad bodies.
    paddles = [Body(name, "rigid", Solid(wp.val().wrapped))
               for name, wp in (("paddle_left", paddle_left), ("paddle_right", paddle_right))]
    bodies = [*joint.bodies(), *paddles]
    written.append(export_step(bodies, outdir / "paddle_hinge.step"))
    written.append(export_3mf(bodies, outdir / "paddle_hinge.3mf"))

    # 5. Bigger evocad objects work the same way: the hexagon calibration coupon, and the joint posed at
    #    its stop (what it looks like after activation), both saved as glTF for a quick look in a browser.
    coupon_cq = as_assembly(hexagon_coupon()).to_cadquery()
    glb = outdir / "hexagon_coupon.glb"
    coupon_cq.export(str(glb))
    written.append(glb)
    activated = as_assembly(joint.posed(joint.stop_angle), name="activated").to_cadquery()
    step_act = outdir / "joint_activated_cadquery.step"
    activated.export(str(step_act))
    written.append(step_act)

    # 6. cadquery sees exact B-rep: e.g. the volume of every material.
    vol: dict[str, float] = {}
    for b in bodies:
        vol[b.material] = vol.get(b.material, 0.0) + b.volume
    print("  volume by material: " + ", ".join(f"{k} {v:.2f} mm^3" for k, v in vol.items()))

    for p in written:
        print(f"wrote {p}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out/examples/cadquery_assembly"))
