"""Design-to-files benchmark: the double-curvature grid at 10x10 and 30x30 cells.

For each size: the time from design file to STEP + 3MF + STL + layout + report (``build_design``), the
split between layout and exports, file sizes, placements and distinct solids, and STEP bytes per
distinct solid and per placement (STEP must grow with the number of distinct primitives, not with
placements).  The 30x30 grid is the 10x10 design's shape at the same cell size (the surface is written in
normalised coordinates).  Run: ``make bench`` or ``.venv/bin/python benchmarks/bench_layout.py``.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from evocad.app.build import build_design

CELL = 20.0
SURFACE = "0.25*W*exp(-(u*u+v*v)*7) - 0.07*W*exp(-((u-0.33)**2+(v+0.3)**2)*30)"


def design(n: int) -> dict:
    return {"name": f"double_curvature_{n}x{n}", "target": {"surface": SURFACE},
            "grid": {"size": [CELL * n, CELL * n], "cells": [n, n]}, "alignment": {"method": "sectional"}}


def main(sizes=(10, 30)) -> None:
    head = (f"{'grid':>7s} {'total s':>8s} {'layout':>7s} {'asm':>6s} {'step':>6s} {'3mf':>6s} {'stl':>6s} "
            f"{'STEP KiB':>9s} {'3MF KiB':>8s} {'placed':>7s} {'solids':>7s} {'B/solid':>8s} {'B/place':>8s} "
            f"{'fold':>5s} {'lin':>4s} {'ring':>4s} {'infeas':>6s}")
    print(head)
    for n in sizes:
        with tempfile.TemporaryDirectory() as td:
            t0 = time.perf_counter()
            res = build_design(design(n), Path(td) / "out", quiet=True)
            total = time.perf_counter() - t0
            rep = res.report
            files = rep["files"]
            step = files[f"double_curvature_{n}x{n}.step"]
            tmf = files[f"double_curvature_{n}x{n}.3mf"]
            cnt = res.assembly.count()
            tm = rep["timing_s"]
            c = rep["primitives"]
            print(f"{n:>3d}x{n:<3d} {total:8.2f} {tm['layout']:7.2f} {tm['assembly']:6.2f} {tm['step']:6.2f} "
                  f"{tm['3mf']:6.2f} {tm['stl']:6.2f} {step / 1024:9.1f} {tmf / 1024:8.1f} {cnt['bodies']:7d} "
                  f"{cnt['distinct_solids']:7d} {step / cnt['distinct_solids']:8.0f} {step / cnt['bodies']:8.0f} "
                  f"{c['fold']:5d} {c['linear']:4d} {c['ring']:4d} {len(rep['infeasible']):6d}")
            sys.stdout.flush()
    print("targets: 10x10 design-to-files < 20 s, 30x30 < 120 s; STEP grows with distinct primitives")


if __name__ == "__main__":
    main(tuple(int(a) for a in sys.argv[1:]) or (10, 30))
