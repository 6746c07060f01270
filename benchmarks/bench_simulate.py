"""Simulator benchmark: time to full activation for 10x10, 20x20 and 40x40 grids, and the growth exponent.

The grids are the same double-curvature shape at a fixed cell size (15 mm), so the number of elements
grows with the square of the cell count.  Prints one row per grid (wall and CPU seconds,
``time.process_time``; Gauss-Newton iterations and Hessian factorizations over the 25 frames) and the exponent of CPU
time ~ elements^p fitted by least squares in log-log.
Run: ``make bench`` or ``.venv/bin/python benchmarks/bench_simulate.py [--json PATH] [sizes...]``.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from typing import Any, Callable

import numpy as np

from evocad.design import load_design
from evocad import solve_layout

CELL = 15.0
SURFACE = "0.14*W*exp(-(u*u+v*v)*7) - 0.04*W*exp(-((u-0.3)**2+(v+0.28)**2)*30)"


def design(n: int):
    return load_design({
        "name": f"dc{n}", "target": {"surface": SURFACE},
        "grid": {"size": [CELL * n, CELL * n], "cells": [n, n]}, "alignment": {"method": "sectional"},
    })


def timed(fn: Callable[[], Any]) -> tuple[Any, float, float]:
    """``fn()``, its wall and CPU seconds."""
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def exponent(rows: list[tuple[int, float]]) -> float:
    """p of time ~ elements^p, least squares in log-log over (elements, seconds) rows."""
    return float(np.polyfit(np.log([r[0] for r in rows]), np.log([r[1] for r in rows]), 1)[0])


def write_json(path: str, doc: dict[str, Any]) -> None:
    """Write ``doc`` to ``path`` atomically (temporary file in the same folder, then rename)."""
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".bench.", suffix=".json", dir=folder)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        json.dump(doc, fh, indent=1)
    os.replace(tmp, path)


def main(sizes=(10, 20, 40), frames: int = 25, json_path: str | None = None) -> None:
    from evocad.simulation import simulate

    print(f"{'grid':>7s} {'bodies':>7s} {'joints':>7s} {'elements':>8s} {'layout s':>9s} {'simulate s':>11s} "
          f"{'cpu s':>8s} {'steps':>6s} {'iters':>6s} {'factor':>6s} {'conv':>5s} {'RMS %diag':>10s}")
    rows = []
    for n in sizes:
        d = design(n)
        L, lw, lc = timed(lambda: solve_layout(d))
        tr, sw, sc = timed(lambda: simulate(L, frames=frames, design=d))
        m = tr.metrics
        el = len(L.bodies) + len(L.joints)
        fact = int(sum(e.get("factorizations", 0) for e in m["log"]))
        rows.append({"stage": "layout", "size": f"{n}x{n}", "wall_s": lw, "cpu_s": lc, "elements": el})
        rows.append({"stage": "simulate", "size": f"{n}x{n}", "wall_s": sw, "cpu_s": sc, "elements": el,
                     "iterations": int(m["solver"]["iterations"]), "factorizations": fact,
                     "preview_frames_by_step_rule": int(sum(e.get("criterion") == "step" for e in m["log"])),
                     "converged": bool(m["converged"]),
                     "rms_pct_diag": float(m["final"]["rms_pct_diag"])})
        print(f"{n:>3d}x{n:<3d} {len(L.bodies):7d} {len(L.joints):7d} {el:8d} {lw:9.2f} {sw:11.2f} {sc:8.2f} "
              f"{m['steps']:6d} {m['solver']['iterations']:6d} {fact:6d} {str(m['converged']):>5s} {m['final']['rms_pct_diag']:10.3f}")
        sys.stdout.flush()
    sims = [(r["elements"], r["cpu_s"]) for r in rows if r["stage"] == "simulate"]
    exps = {}
    if len(sims) >= 2:
        exps["simulate"] = exponent(sims)
        print(f"growth exponent (cpu ~ elements^p): p = {exps['simulate']:.2f}  (goal <= 1.27, issue 8)")
        print("  targets (CPU, issue 8): 10x10 < 5 s; 40x40 < 60 s")
    if json_path:
        write_json(json_path, {"bench": "simulate", "rows": rows, "exponents": exps, "floors": {}})


if __name__ == "__main__":
    args = sys.argv[1:]
    out = None
    if "--json" in args:
        i = args.index("--json")
        out = args[i + 1]
        del args[i:i + 2]
    main(tuple(int(a) for a in args) or (10, 20, 40), json_path=out)
