"""Mechanics benchmark: equilibrium and activation-path times for 10x10, 20x20 and 40x40 grids, old vs new.

The grids are the simulator benchmark's double-curvature shape at a fixed cell size (15 mm).  For every
grid and solver path (``old``: Gauss-Newton only, ``newton=False``, the previous algorithm's iterates;
``plain``: secant tail, one factorization per iteration, secant restarts at every stop toggle;
``new``: the default, secant pairs kept across toggles of <= 2 stops) it prints one
static equilibrium at full activation and a ``frames``-frame simulation: wall and CPU seconds
(``time.process_time``), Gauss-Newton iterations, and how far the new final shape lies from the old one
(mm).  Then the growth exponents (time ~ elements^p, least squares in log-log), and the floor: one sparse
factorization and one solve of the final Hessian, alone, per backend installed (bench_simulate's).
Run: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_mechanics.py [--frames N] [--sim-max N]
[--paths old,new] [--json PATH] [sizes...]`` (``--frames 0``: equilibrium only; ``--sim-max N``: simulate
only grids up to NxN).  BLAS runs single-threaded (threadpoolctl): more threads burn CPU for no wall time.
"""

from __future__ import annotations

import os
import sys
from typing import Any

import numpy as np

from evocad import solve_layout
from evocad.simulation.mechanics import equilibrium, simulate_mechanics

from bench_simulate import design, exponent, factorization_floor, floor_text, timed, write_json  # the same grids

PATHS = {"old": {"newton": False}, "plain": {"refactor_every": 1, "secant_keep": 0}, "new": {}}


def _points(layout, poses):
    return layout.points({b.id: poses[i] for i, b in enumerate(layout.bodies)})


def main(sizes=(10, 20, 40), frames: int = 25, sim_max: int | None = None, paths=("old", "plain", "new"),
         json_path: str | None = None) -> None:
    print(f"load average before: {os.getloadavg()[0]:.2f} (cores: {os.cpu_count()})")
    print(f"{'grid':>7s} {'path':>4s} {'elements':>8s} {'stage':>11s} {'wall s':>8s} {'cpu s':>8s} {'iters':>6s} "
          f"{'conv':>5s} {'vs old mm':>10s} {'stops':>9s} {'load':>5s}")
    rows: list[dict[str, Any]] = []
    floors: dict[str, dict[str, dict[str, float]]] = {}
    for n in sizes:
        d = design(n)
        L = solve_layout(d)
        el = len(L.joints)
        finals: dict[str, dict[str, np.ndarray]] = {}
        for name in paths:
            opts = PATHS[name]
            stages = [("equilibrium", lambda: equilibrium(L, 1.0, **opts))]
            if frames and (sim_max is None or n <= sim_max):
                stages.append(("simulate", lambda: simulate_mechanics(L, frames=frames, design=d, **opts)))
            for stage, run in stages:
                out, wall, cpu = timed(run)
                if stage == "equilibrium":
                    poses, its, conv = out.poses, out.info.iterations, out.converged
                    stops = f"{out.stops_engaged}/{out.stops_total}"
                    if name == paths[-1]:
                        floors[f"{n}x{n}"] = factorization_floor(
                            L, out.poses, {c["joint"]: c["moment_Nmm"] for c in out.contacts})
                else:
                    poses, its, conv = out.poses[-1], out.metrics["solver"]["iterations"], out.metrics["converged"]
                    stops = f"{out.metrics['stops_engaged']}/{out.metrics['final']['stops_total']}"
                pts = _points(L, poses)
                finals.setdefault(stage, {})[name] = pts
                ref = finals[stage].get("old")
                diff = float(np.abs(pts - ref).max()) if ref is not None else 0.0
                rows.append({"stage": f"{stage}/{name}", "size": f"{n}x{n}", "wall_s": wall, "cpu_s": cpu,
                             "elements": el, "bodies": len(L.bodies), "iterations": int(its), "converged": bool(conv),
                             "max_diff_vs_old_mm": diff, "stops": stops})
                print(f"{n:>3d}x{n:<3d} {name:>4s} {el:8d} {stage:>11s} {wall:8.2f} {cpu:8.2f} {its:6d} {str(conv):>5s} "
                      f"{diff:10.2e} {stops:>9s} {os.getloadavg()[0]:5.2f}")
                sys.stdout.flush()
        fl = floors.get(f"{n}x{n}", {})
        print(f"{'':7s} floor, one factorization / solve of the final Hessian (CPU ms): {floor_text(fl)}")
    exps = {}
    for r0 in {r["stage"] for r in rows}:
        pts = [(r["elements"], r["cpu_s"]) for r in rows if r["stage"] == r0]
        if len(pts) >= 2:
            exps[r0] = exponent(pts)
            print(f"growth exponent, {r0} (cpu ~ elements^p): p = {exps[r0]:.2f}  (goal <= 1.15)")
    print(f"load average after: {os.getloadavg()[0]:.2f}; goals (CPU): 10x10 simulation < 5 s, 40x40 < 48 s")
    if json_path:
        write_json(json_path, {"bench": "mechanics", "rows": rows, "exponents": exps,
                               "floors": {f"{size} {k}": v for size, fl in floors.items() for k, v in fl.items()}})


if __name__ == "__main__":
    from threadpoolctl import threadpool_limits

    args = sys.argv[1:]
    opts: dict[str, Any] = {"--frames": "25", "--sim-max": None, "--paths": "old,plain,new", "--json": None}
    for key in list(opts):
        if key in args:
            i = args.index(key)
            opts[key] = args[i + 1]
            del args[i:i + 2]
    with threadpool_limits(1):
        main(tuple(int(a) for a in args) or (10, 20, 40), int(opts["--frames"]),
             None if opts["--sim-max"] is None else int(opts["--sim-max"]), tuple(opts["--paths"].split(",")),
             opts["--json"])
