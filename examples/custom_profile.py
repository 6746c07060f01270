"""Make your own material/printer profile: copy the bundled one, change values, load it, build with it.

A profile is a TOML data file (the bundled one: ``primitives/connex-hydrogel.toml``).  After calibrating a
new material (print ``evocad coupon strip`` and ``evocad coupon hexagon``, measure the angles and the
fold over time) you write your numbers into a copy and pass its path wherever evocad takes a profile:
``load_profile(path)``, ``profile=...`` of every primitive, ``profile = "my.toml"`` in a design file,
``--profile my.toml`` on the command line.  ``evocad profile show my.toml`` prints what evocad read.

    python examples/custom_profile.py [OUTDIR]             # default out/examples/custom_profile

Units in the profile: mm, degrees, minutes, MPa, g/cm^3; the fold table may be in inches (as the paper's).
"""

from __future__ import annotations

import re
import sys
import tempfile
from pathlib import Path

from evocad import FoldJoint, LinearStretch, ProfileError, export_3mf, export_step, load_profile

# "Measured" on our own strip coupon: distance between disks (mm), expected and real angle between bars.
MY_FOLD_TABLE = """\
table_units = "mm"
table = [
  [1.3552, 128.0, 122.5],
  [1.5246, 122.0, 117.0],
  [1.6940, 115.0, 110.0],
  [1.8634, 109.0, 104.5],
  [2.0328, 102.0,  98.0],
]"""


def main(outdir: Path) -> None:
    outdir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    # 1. Copy the bundled profile's text.
    base = load_profile()                       # "connex-hydrogel"
    text = Path(base.source).read_text(encoding="utf-8")

    # 2. Change values: a new name, a material that swells a little less, and our own fold table.
    text = text.replace('name = "connex-hydrogel"', 'name = "my-hydrogel"', 1)
    text = re.sub(r'(?m)^description = .*$', 'description = "my calibration of the hydrogel (example)"', text, count=1)
    text = re.sub(r'(?m)^layer_thickness_wet_mm = .*$', 'layer_thickness_wet_mm = 1.200   # my measurement',
                  text, count=1)
    # replace the [fold] section's table_units and table (the first 'table = [...]' after '[fold]')
    text = re.sub(r'(\[fold\].*?)table_units = "inch"\s*\n(?:#[^\n]*\n)*table = \[.*?\n\]',
                  lambda m: m.group(1) + MY_FOLD_TABLE, text, count=1, flags=re.S)
    mine = outdir / "my-hydrogel.toml"
    mine.write_text(text, encoding="utf-8")
    written.append(mine)

    # 3. Load it (validated: a bad value raises ProfileError naming the key and the valid range).
    prof = load_profile(mine)
    s = prof.summary()
    print(f"profile {s['name']} from {s['source']}")
    print(f"  linear: +{s['linear']['extension_per_layer_mm']:.3f} mm per layer (bundled: "
          f"+{base.linear.step:.3f})")
    print(f"  fold: calibrated {s['fold']['real_angle_range_deg'][0]:g}..{s['fold']['real_angle_range_deg'][1]:g} deg "
          f"(real), {s['fold']['distance_range_mm'][0]:.4f}..{s['fold']['distance_range_mm'][1]:.4f} mm")
    print(f"  kinetics: tau {s['kinetics']['tau_min']:.3f} min, t0 {s['kinetics']['t0_min']:.3f} min")
    print(f"  the same from the command line: python -m evocad profile show {mine}")

    # 4. Build with it, side by side with the bundled profile.
    for label, p in (("bundled", base), ("mine", prof)):
        j = FoldJoint.for_angle(110, profile=p)
        lin = LinearStretch.for_extension(2.0, profile=p)
        print(f"  {label:8s} 110 deg -> gap {j.gap:.4f} mm, stoppers {j.stopper_diameter:.4f} mm, "
              f"stop {j.stop_angle:.3f} deg; 2 mm stretch -> {lin.layers} layers ({lin.extension:.3f} mm)")
    joint = FoldJoint.for_angle(110, profile=prof)
    written.append(export_step(joint, outdir / "fold_110deg_my-hydrogel.step"))
    written.append(export_3mf(joint, outdir / "fold_110deg_my-hydrogel.3mf"))

    # 5. What a mistake looks like: real angles must fall as the distance grows.
    bad = text.replace("[1.6940, 115.0, 110.0]", "[1.6940, 115.0, 118.0]")
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "bad.toml").write_text(bad, encoding="utf-8")
        try:
            load_profile(Path(tmp) / "bad.toml")
        except ProfileError as exc:
            print(f"  a bad table is refused: {str(exc).replace(tmp, '<tmp>')}")

    for p in written:
        print(f"wrote {p}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out/examples/custom_profile"))
