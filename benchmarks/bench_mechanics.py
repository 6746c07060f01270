"""Mechanics benchmark: equilibrium and activation-path times for 10x10 and 40x40 grids, growth exponent.

The grids are the simulator benchmark's double-curvature shape at a fixed cell size (15 mm).  Prints one
row per grid (bodies, elements, one static equilibrium at full activation, a ``frames``-frame
simulation) and the exponent of time ~ elements^p; and the machine load, which other jobs share.
Run: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_mechanics.py [--frames N] [sizes...]``
(``--frames 0``: equilibrium only).
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from evocad.design import load_design
from evocad import solve_layout
from evocad.simulation.mechanics import equilibrium, simulate_mechanics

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
        el = len(L.joints)
        if frames:
            tr = simulate_mechanics(L, frames=frames, design=d)
            m = tr.metrics
            sim = f"{time.perf_counter() - t1:11.2f} {m['solver']['iterations']:6d} {str(m['converged']):>5s}"
        else:
            sim = f"{'-':>11s} {'-':>6s} {'-':>5s}"
        t2 = time.perf_counter()
        rows.append((el, t1 - t0, t2 - t1))
        from evocad.metrics import shape_error

        rms = shape_error(L.points({b.id: eq.poses[i] for i, b in enumerate(L.bodies)}), L.target_points)["rms_pct_diag"]
        print(f"{n:>3d}x{n:<3d} {len(L.bodies):7d} {el:8d} {t1 - t0:8.2f} {eq.info.iterations:6d} {str(eq.converged):>5s} "
              f"{sim} {rms:10.3f} {eq.stops_engaged:4d}/{eq.stops_total:<4d}")
        sys.stdout.flush()
    if len(rows) >= 2:
        x = np.log([r[0] for r in rows])
        for col, label in ((1, "equilibrium"), (2, "simulation"))[: 2 if frames else 1]:
            p = np.polyfit(x, np.log([r[col] for r in rows]), 1)[0]
            print(f"growth exponent, {label} (time ~ elements^p): p = {p:.2f}  (goal <= 1.27)")
    print(f"load average after: {os.getloadavg()[0]:.2f}; goals: 10x10 < 5 s, 40x40 < 60 s")


if __name__ == "__main__":
    args = sys.argv[1:]
    frames = 25
    if "--frames" in args:
        i = args.index("--frames")
        frames = int(args[i + 1])
        del args[i:i + 2]
    main(tuple(int(a) for a in args) or (10, 40), frames)
