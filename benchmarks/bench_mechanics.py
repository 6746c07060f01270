"""Mechanics benchmark: equilibrium and activation-path times for 10x10 and 40x40 grids, growth exponent.

The grids are the simulator benchmark's double-curvature shape at a fixed cell size (15 mm).  Prints one
row per grid (bodies, elements, one static equilibrium at full activation, a ``frames``-frame
simulation) and the exponent of time ~ elements^p; and the machine load, which other jobs share.
Run: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_mechanics.py [sizes...]``.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from evocad.design import load_design
from evocad.layout import solve_layout
from evocad.mechanics import equilibrium, simulate_mechanics

CELL = 15.0
SURFACE = "0.14*W*exp(-(u*u+v*v)*7) - 0.04*W*exp(-((u-0.3)**2+(v+0.28)**2)*30)"


def design(n: int):
    return load_design({
        "name": f"dc{n}", "target": {"surface": SURFACE},
        "grid": {"size": [CELL * n, CELL * n], "cells": [n, n]}, "alignment": {"method": "sectional"},
    })


def main(sizes=(10, 40), frames: int = 25) -> None:
    print(f"load average before: {os.getloadavg()[0]:.2f} (cores: {os.cpu_count()})")
    print(f"{'grid':>7s} {'bodies':>7s} {'elements':>8s} {'equil s':>8s} {'iters':>6s} {'conv':>5s} {'simulate s':>11s} "
          f"{'iters':>6s} {'conv':>5s} {'RMS %diag':>10s} {'stops':>9s}")
    rows = []
    for n in sizes:
        d = design(n)
        L = solve_layout(d)
        t0 = time.perf_counter()
        eq = equilibrium(L, 1.0)
        t1 = time.perf_counter()
        tr = simulate_mechanics(L, frames=frames, design=d)
        t2 = time.perf_counter()
        m = tr.metrics
        el = len(L.joints)
        rows.append((el, t1 - t0, t2 - t1))
        print(f"{n:>3d}x{n:<3d} {len(L.bodies):7d} {el:8d} {t1 - t0:8.2f} {eq.info.iterations:6d} {str(eq.converged):>5s} "
              f"{t2 - t1:11.2f} {m['solver']['iterations']:6d} {str(m['converged']):>5s} {m['final']['rms_pct_diag']:10.3f} "
              f"{m['stops_engaged']:4d}/{m['final']['stops_total']:<4d}")
        sys.stdout.flush()
    if len(rows) >= 2:
        x = np.log([r[0] for r in rows])
        for col, label in ((1, "equilibrium"), (2, "simulation")):
            p = np.polyfit(x, np.log([r[col] for r in rows]), 1)[0]
            print(f"growth exponent, {label} (time ~ elements^p): p = {p:.2f}  (goal <= 1.27)")
    print(f"load average after: {os.getloadavg()[0]:.2f}; goals: 10x10 < 5 s, 40x40 < 60 s")


if __name__ == "__main__":
    main(tuple(int(a) for a in sys.argv[1:]) or (10, 40))
