"""The compatibility stage (node frames by sparse least squares) on double-curvature grids of 10x10 and
30x30 cells: wall and CPU seconds of the stage, iterations, bar twist before/after, and the whole layout
solve with and without it.  Run: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_compat.py``."""

from __future__ import annotations

import os
import time

from evocad.align import align_surface
from evocad.design import load_design
from evocad.layout.grid import solve_grid

SURFACE = "15*(1 - (x**2 + y**2)/900)*exp(-(x**2 + y**2)/1800)"


def _design(cells: int):
    return load_design({"name": f"dc{cells}", "target": {"surface": SURFACE},
                        "grid": {"size": [15.0 * cells, 15.0 * cells], "cells": [cells, cells]},
                        "alignment": {"method": "sectional"}, "layout": {"stretch": "auto"}})


def main() -> None:
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    print(f"{'cells':>6s} {'stage wall s':>12s} {'stage cpu s':>11s} {'iter':>5s} {'twist max before/after deg':>27s} "
          f"{'layout s (on)':>13s} {'layout s (off)':>14s}")
    for cells in (10, 30):
        d = _design(cells)
        al = align_surface(d.target, d.grid, d.method, regularization=d.regularization)
        times = {}
        for on in (True, False):
            t0 = time.perf_counter()
            lay = solve_grid(al, d.profile, compatibility=on)
            times[on] = time.perf_counter() - t0
            if on:
                rec = lay.meta["optimizer"]["compatibility"]
        print(f"{cells:>3d}x{cells:<2d} {rec['seconds']:12.2f} {rec['cpu_seconds']:11.2f} {rec['iterations']:5d} "
              f"{rec['twist_before_deg']['max']:13.2f} / {rec['twist_after_deg']['max']:.4f} "
              f"{times[True]:13.2f} {times[False]:14.2f}")


if __name__ == "__main__":
    main()
