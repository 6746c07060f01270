"""``make demo`` / ``evocad demo``: the main job on a bundled model, plus primitives and coupons.

Writes into ``OUT`` (default ``out/``):

* ``OUT/sine_grid/`` - the paper's sinusoidal grid (Fig. 4A) from ``models/sine_grid.toml``: STEP, 3MF,
  STL per material, layout and report, then the simulated activation (``.sim.npz``, ``.sim.json``,
  ``.png``, ``.gif``);
* ``OUT/primitives/`` - a calibrated and an uncalibrated fold joint, a linear stack, a ring, and the two
  calibration coupons (hexagon and strip), each as STEP, 3MF, STL and a JSON description.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

__all__ = ["run_demo", "models_dir"]


def models_dir() -> Path:
    """The bundled models: the wheel's copy, else the source checkout's ``models/``."""
    pkg = Path(__file__).resolve().parents[1]  # src/evocad (or site-packages/evocad)
    for d in (pkg / "_models", pkg.parents[1] / "models"):
        if d.is_dir():
            return d
    raise FileNotFoundError("no bundled models found (expected evocad/_models or models/ beside src/)")


def run_demo(outdir: str = "out", profile: Any = None, model: str = "sine_grid") -> int:
    from ..coupon import fold_strip_coupon, hexagon_coupon
    from ..primitives import FoldJoint, LinearStretch, RingStretch
    from ..profile import load_profile
    from .build import build_design, format_summary
    from .outputs import write_outputs
    from .simulate_job import run_simulation_for

    prof = load_profile(profile)
    root = Path(outdir)
    root.mkdir(parents=True, exist_ok=True)
    design = models_dir() / f"{model}.toml"
    print(f"evocad demo: profile {prof.name}; main job: {design.name}; writing into {root.resolve()}")
    t0 = time.perf_counter()
    res = build_design(design, root / model)
    print(format_summary(res.report))
    run_simulation_for(res.layout, design, root / model, build_report=res.report, assembly=res.assembly)
    print(f"  main job done in {time.perf_counter() - t0:.1f} s")

    jobs = [
        ("fold_109deg", lambda: FoldJoint.for_angle(109, profile=prof)),
        ("fold_150deg_plane30", lambda: FoldJoint.for_angle(150, plane_rotation=30, profile=prof, extrapolate=True)),
        ("linear_2.6mm", lambda: LinearStretch.for_extension(2.6, prof)),
        ("ring_8mm", lambda: RingStretch.for_extension(8.0, prof)),
        ("hexagon_coupon", lambda: hexagon_coupon(prof)),
        ("fold_strip_coupon", lambda: fold_strip_coupon(profile=prof)),
    ]
    for stem, make in jobs:
        t = time.perf_counter()
        obj = make()
        info = obj.describe() if hasattr(obj, "describe") else {"coupon": stem, "measurement_sheet": obj.measurement_sheet()}
        paths = write_outputs(obj, str(root / "primitives"), stem, info)
        print(f"  {stem:22s} {time.perf_counter() - t:6.2f} s  -> {', '.join(p.name for p in paths)}")
    print("outputs:")
    print(f"  main job ({model}):  {(root / model).resolve()}")
    print(f"  primitives, coupons: {(root / 'primitives').resolve()}")
    return 0
