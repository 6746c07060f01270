"""Mechanics benchmark: equilibrium and activation-path times for 10x10, 20x20 and 40x40 grids, growth exponent.

The grids are the simulator benchmark's double-curvature shape at a fixed cell size (15 mm).  Prints one
row per grid: bodies, elements, one static equilibrium at full activation (seconds, Gauss-Newton
iterations), a ``frames``-frame simulation (seconds, iterations in all, iterations per state), the final
shape error and the engaged stops; then the exponent of time ~ elements^p (least squares over the
grids) and the machine load before and after (other jobs share the machine: read the times against it).
Run: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_mechanics.py [--frames N] [--sim-max N] [sizes...]``
(``--frames 0``: equilibrium only; ``--sim-max N``: simulate only grids up to NxN, default all).
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from evocad import solve_layout
from evocad.design import load_design
from evocad.metrics import shape_error
from evocad.simulation.mechanics import equilibrium, simulate_mechanics

from bench_simulate import design  # the same double-curvature grids at a fixed cell size


def _exponent(rows: list[tuple[int, float]]) -> float:
    return float(np.polyfit(np.log([r[0] for r in rows]), np.log([r[1] for r in rows]), 1)[0])


def main(sizes=(10, 20, 40), frames: int = 25, sim_max: int | None = None) -> None:
    print(f"load average before: {os.getloadavg()[0]:.2f} (cores: {os.cpu_count()})")
    print(f"{'grid':>7s} {'bodies':>7s} {'elements':>8s} {'equil s':>8s} {'iters':>6s} {'conv':>5s} {'simulate s':>11s} "
          f"{'iters':>6s} {'it/state':>8s} {'conv':>5s} {'RMS %diag':>10s} {'stops':>9s} {'load':>5s}")
    eq_rows, sim_rows = [], []
    for n in sizes:
        d = design(n)
        L = solve_layout(d)
        el = len(L.joints)
        t0 = time.perf_counter()
        eq = equilibrium(L, 1.0)
        t1 = time.perf_counter()
        eq_rows.append((el, t1 - t0))
        sim = f"{'-':>11s} {'-':>6s} {'-':>8s} {'-':>5s}"
        if frames and (sim_max is None or n <= sim_max):
            tr = simulate_mechanics(L, frames=frames, design=d)
            t2 = time.perf_counter()
            sim_rows.append((el, t2 - t1))
            s = tr.metrics["solver"]["iterations"]
            sim = f"{t2 - t1:11.2f} {s:6d} {s / frames:8.1f} {str(tr.metrics['converged']):>5s}"
        rms = shape_error(L.points({b.id: eq.poses[i] for i, b in enumerate(L.bodies)}), L.target_points)["rms_pct_diag"]
        print(f"{n:>3d}x{n:<3d} {len(L.bodies):7d} {el:8d} {t1 - t0:8.2f} {eq.info.iterations:6d} {str(eq.converged):>5s} "
              f"{sim} {rms:10.3f} {eq.stops_engaged:4d}/{eq.stops_total:<4d} {os.getloadavg()[0]:5.2f}")
        sys.stdout.flush()
    for rows, label in ((eq_rows, "equilibrium"), (sim_rows, "simulation")):
        if len(rows) >= 2:
            print(f"growth exponent, {label} (time ~ elements^p): p = {_exponent(rows):.2f}  (goal <= 1.27)")
    print(f"load average after: {os.getloadavg()[0]:.2f}; goals: 10x10 simulation < 5 s, 40x40 < 60 s")


if __name__ == "__main__":
    args = sys.argv[1:]
    opts = {"--frames": 25, "--sim-max": None}
    for key in list(opts):
        if key in args:
            i = args.index(key)
            opts[key] = int(args[i + 1])
            del args[i:i + 2]
    main(tuple(int(a) for a in args) or (10, 20, 40), opts["--frames"], opts["--sim-max"])
