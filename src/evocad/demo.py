"""``make demo`` / ``evocad demo``: build a few primitives and the calibration coupons into a folder."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

__all__ = ["run_demo"]


def run_demo(outdir: str = "out", profile: Any = None) -> int:
    from .cli import write_outputs
    from .coupon import fold_strip_coupon, hexagon_coupon
    from .primitives import FoldJoint, LinearStretch, RingStretch
    from .profile import load_profile

    prof = load_profile(profile)
    root = Path(outdir)
    root.mkdir(parents=True, exist_ok=True)
    jobs = [
        ("fold_109deg", lambda: FoldJoint.for_angle(109, profile=prof)),
        ("fold_150deg_plane30", lambda: FoldJoint.for_angle(150, plane_rotation=30, profile=prof, extrapolate=True)),
        ("linear_2.6mm", lambda: LinearStretch.for_extension(2.6, prof)),
        ("ring_8mm", lambda: RingStretch.for_extension(8.0, prof)),
        ("hexagon_coupon", lambda: hexagon_coupon(prof)),
        ("fold_strip_coupon", lambda: fold_strip_coupon(profile=prof)),
    ]
    print(f"evocad demo: profile {prof.name}, writing into {root.resolve()}")
    for stem, make in jobs:
        t0 = time.perf_counter()
        obj = make()
        info = obj.describe() if hasattr(obj, "describe") else {"coupon": stem, "measurement_sheet": obj.measurement_sheet()}
        paths = write_outputs(obj, str(root / "primitives"), stem, info)
        print(f"  {stem:22s} {time.perf_counter() - t0:6.2f} s  -> {', '.join(p.name for p in paths)}")
    print(f"outputs: {(root / 'primitives').resolve()}")
    return 0
