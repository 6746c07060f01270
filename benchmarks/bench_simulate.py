"""Simulator benchmark: time to full activation for 10x10, 20x20 and 40x40 grids, and the growth exponent.

The grids are the same double-curvature shape at a fixed cell size (15 mm), so the number of elements
grows with the square of the cell count.  Prints one row per grid and the exponent of time ~ elements^p
fitted by least squares in log-log.  Run: ``make bench`` or ``.venv/bin/python benchmarks/bench_simulate.py``.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from evocad.design import load_design
from evocad import solve_layout
from evocad.simulation import simulate

CELL = 15.0
SURFACE = "0.14*W*exp(-(u*u+v*v)*7) - 0.04*W*exp(-((u-0.3)**2+(v+0.28)**2)*30)"


def design(n: int):
    return load_design({
        "name": f"dc{n}", "target": {"surface": SURFACE},
        "grid": {"size": [CELL * n, CELL * n], "cells": [n, n]}, "alignment": {"method": "sectional"},
    })


def main(sizes=(10, 20, 40), frames: int = 25) -> None:
    print(f"{'grid':>7s} {'bodies':>7s} {'joints':>7s} {'elements':>8s} {'layout s':>9s} {'simulate s':>11s} "
          f"{'steps':>6s} {'iters':>6s} {'conv':>5s} {'RMS %diag':>10s}")
    rows = []
    for n in sizes:
        d = design(n)
        t0 = time.perf_counter()
        L = solve_layout(d)
        t1 = time.perf_counter()
        tr = simulate(L, frames=frames, design=d)
        t2 = time.perf_counter()
        m = tr.metrics
        el = len(L.bodies) + len(L.joints)
        rows.append((el, t2 - t1))
        print(f"{n:>3d}x{n:<3d} {len(L.bodies):7d} {len(L.joints):7d} {el:8d} {t1 - t0:9.2f} {t2 - t1:11.2f} "
              f"{m['steps']:6d} {m['solver']['iterations']:6d} {str(m['converged']):>5s} {m['final']['rms_pct_diag']:10.3f}")
        sys.stdout.flush()
    if len(rows) >= 2:
        x = np.log([r[0] for r in rows])
        y = np.log([r[1] for r in rows])
        p = np.polyfit(x, y, 1)[0]
        print(f"growth exponent (time ~ elements^p): p = {p:.2f}  (target <= 1.3)")
        for (el, t), n in zip(rows, sizes):
            print(f"  {n}x{n}: {t:.2f} s  (targets: 10x10 < 5 s, 40x40 < 120 s)")


if __name__ == "__main__":
    main(tuple(int(a) for a in sys.argv[1:]) or (10, 20, 40))
