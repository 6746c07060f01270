"""The bundled models' predicted shape (the closing-note and README table).

For every design in models/: the build report's prediction (the elastic equilibrium at full activation),
the simulated activation's final state (3 frames; the last is solved fully), the spanning-tree diagnostic,
stops engaged, infeasible elements and times.  Run: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_models.py``.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from evocad import load_design, solve_layout
from evocad.simulation import simulate

MODELS = Path(__file__).resolve().parents[1] / "models"


def main() -> None:
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    print(f"{'model':18s} {'predicted RMS/max %':>20s} {'simulated RMS/max %':>20s} {'tree RMS/max %':>16s} "
          f"{'stops':>9s} {'infeas':>6s} {'build s':>8s} {'sim s':>6s}")
    for name in ("hexagon", "mit_sal", "sine_grid", "hyperbolic_grid", "double_curvature"):
        t0 = time.perf_counter()
        d = load_design(MODELS / f"{name}.toml")
        lay = solve_layout(d)
        t1 = time.perf_counter()
        f = simulate(lay, frames=3, design=d).metrics["final"]
        t2 = time.perf_counter()
        p, tree = lay.predicted, lay.predicted["tree_diagnostic"]
        print(f"{name:18s} {p['rms_pct_diag']:9.3f} / {p['max_pct_diag']:7.3f} {f['rms_pct_diag']:9.3f} / "
              f"{f['max_pct_diag']:7.3f} {tree['rms_pct_diag']:7.3f} / {tree['max_pct_diag']:6.3f} "
              f"{p['stops_engaged']:>4d}/{p['stops_total']:<4d} {len(lay.infeasible):6d} {t1 - t0:8.2f} {t2 - t1:6.2f}")


if __name__ == "__main__":
    main()
