"""Tolerance benchmark (issue 9, item 4).

1. ``evocad tolerance models/sine_grid.toml -o TMP --samples 16 --workers 2`` as a user runs it (a fresh
   process: import, layout, nominal, 16 samples on 2 worker processes, JSON + PNG); goal < 2 minutes.
2. The 95th-percentile RMS error against the nominal one on ``models/double_curvature.toml`` under the
   profile's +-1 voxel and material spreads; goal p95 < 2x nominal.

Prints the machine's load average before and after (the figures depend on what else runs).  Run:
``.venv/bin/python benchmarks/bench_tolerance.py [--samples-dc N] [--workers N]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} / {five:.2f} / {fifteen:.2f} on {os.cpu_count()} CPUs"


def bench_cli(samples: int, workers: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "evocad", "tolerance", str(ROOT / "models" / "sine_grid.toml"), "-o", tmp,
               "--samples", str(samples), "--workers", str(workers), "--seed", "0", "--quiet"]
        t0 = time.perf_counter()
        r = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            raise SystemExit(f"evocad tolerance failed ({r.returncode}): {r.stderr.strip()}")
        doc = json.loads((Path(tmp) / "sine_grid.tolerance.json").read_text())
    return {"wall_s": wall, "doc": doc, "stdout": r.stdout}


def bench_double_curvature(samples: int, workers: int, seed: int = 0) -> dict:
    from evocad import load_design, solve_layout
    from evocad.app.tolerance import fold_sensitivity, tolerance

    layout = solve_layout(load_design(ROOT / "models" / "double_curvature.toml"))
    t0 = time.perf_counter()
    res = tolerance(layout, samples=samples, seed=seed, workers=workers)
    sens = fold_sensitivity(layout)
    return {"res": res, "seconds": time.perf_counter() - t0, "sens": sens}


def d_floor(res) -> float:
    from evocad.app.tolerance.analysis import noise_floor, varying_elements

    return noise_floor(len(res.samples), int(varying_elements(res.draws).sum()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=16, help="sine grid samples (default 16)")
    ap.add_argument("--samples-dc", type=int, default=32, help="double-curvature samples (default 32)")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    print(f"before: {_load()}")
    b = bench_cli(args.samples, args.workers)
    d = b["doc"]
    p = d["percentiles"]["rms_mm"]
    print(f"evocad tolerance sine_grid --samples {args.samples} --workers {args.workers}: {b['wall_s']:.1f} s wall "
          f"(goal < 120 s; {d['timing_s']:.1f} s inside the run)")
    print(f"  sine grid: nominal RMS {d['nominal']['rms_mm']:.4f} mm, p50 {p['p50']:.4f}, p95 {p['p95']:.4f}, "
          f"max {p['max']:.4f} mm; p95/nominal {d['p95_rms_over_nominal_rms']:.1f}")
    print(f"after sine grid: {_load()}")
    r = bench_double_curvature(args.samples_dc, args.workers)
    res = r["res"]
    pct = res.percentiles()
    nom = res.nominal
    ratio = pct["rms_mm"]["p95"] / nom["rms_mm"]
    print(f"double_curvature, {args.samples_dc} samples on {args.workers} workers in {r['seconds']:.1f} s:")
    print(f"  nominal RMS {nom['rms_mm']:.3f} mm ({nom['rms_pct_diag']:.2f} % diag); samples p50 {pct['rms_mm']['p50']:.3f}, "
          f"p95 {pct['rms_mm']['p95']:.3f} ({pct['rms_pct_diag']['p95']:.2f} %), max {pct['rms_mm']['max']:.3f} mm")
    print(f"  p95 / nominal = {ratio:.2f}  (goal < 2: {'met' if ratio < 2 else 'NOT met'})")
    print(f"  dominating (checked one at a time; screening noise floor |r| {d_floor(res):.2f}):")
    for t in res.dominating[:5]:
        print(f"    {t['element']:>18s} {t['kind']:<12s} {t['one_at_a_time_mm_per_unit']:+.3f} mm/{t['unit']}  "
              f"contribution {t['contribution_mm']:.3f} mm  (screening r {t['correlation']:+.2f})")
    s = sorted(r["sens"].values())
    print(f"  fold sensitivity: median {s[len(s) // 2]:.2f} deg/voxel, max {s[-1]:.2f} deg/voxel over {len(s)} joints")
    print(f"after: {_load()}")


if __name__ == "__main__":
    main()
