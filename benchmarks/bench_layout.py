"""Design-to-files benchmark: the double-curvature grid at 10x10, 20x20 and 30x30 cells (issue 13).

Each size is built in a fresh interpreter (``build_design``, all files), so each row's peak memory is its
own (``ru_maxrss`` of the child) and the prototype caches start cold.  Printed per size: the time of each
stage (alignment, layout solve, quantization-aware correction, equilibrium prediction with the branch check, B-rep assembly, STEP, 3MF, per-material STL,
layout JSON, the rest: report and HTML page), wall and CPU of the whole build (after the imports, which
are timed apart: start-up is bench_startup.py's), file sizes, placements and
distinct solids, and the growth exponent of time ~ bodies^p.  ``--warm`` builds each size a second
time with the same cache folder (``XDG_CACHE_HOME``; a warm on-disk prototype cache where the tree has
one).  The 30x30 grid is the 10x10 design's shape at the same cell size (the surface is in normalised
coordinates).  ``--json PATH`` writes the rows for benchmarks/run_all.py.  The code measured is the
``evocad`` on ``PYTHONPATH``.

Run: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_layout.py [--warm] [--json PATH] [sizes...]``.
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

CELL = 20.0
SURFACE = "0.25*W*exp(-(u*u+v*v)*7) - 0.07*W*exp(-((u-0.33)**2+(v+0.3)**2)*30)"
#: stage -> where its time is in the build report (``timing_s``) or the layout's meta (``meta``)
STAGES = ("align", "solve", "correct", "predict", "assembly", "step", "3mf", "stl", "json", "other")


def design(n: int) -> dict:
    return {"name": f"double_curvature_{n}x{n}", "target": {"surface": SURFACE},
            "grid": {"size": [CELL * n, CELL * n], "cells": [n, n]}, "alignment": {"method": "sectional"}}


def build_one(n: int) -> dict:
    """Build the NxN grid in this process; returns its stage times (s), file sizes (bytes) and counts."""
    t = time.perf_counter()
    # the build's own modules before the clock starts; the CAD kernel loads where a user's build loads it,
    # after the layout (so the peak memory is the one a user sees), and its time is counted with the imports
    import evocad.app.pipeline  # noqa: F401
    from evocad.app.build import build_design

    if "OCP" in sys.modules:  # an older tree (--compare), whose layout path loads the kernel: as it did then,
        import evocad.assembly  # noqa: F401  (the exporters too, before the clock)
        import evocad.export  # noqa: F401

    imports = time.perf_counter() - t
    cpu_marks = _count_stage_cpu()
    with tempfile.TemporaryDirectory() as td:
        w, c = time.perf_counter(), time.process_time()
        res = build_design(design(n), Path(td) / "out", quiet=True)
        wall, cpu = time.perf_counter() - w, time.process_time() - c
    rep = res.report
    tm = dict(rep.get("timing_s", {}))
    kernel = tm.pop("kernel_import", 0.0)  # build123d and OCP, loaded after the layout: start-up, not a stage
    imports += kernel
    wall -= kernel
    lay = res.layout.meta.get("timing_s", {})
    st: dict[str, float] = {}
    total_layout = tm.get("layout", 0.0)
    if {"align", "predict"} <= set(lay):  # the layout stage split into its parts (solve: the rest of it)
        corr = lay.get("correct", 0.0)  # the quantization-aware correction, where the tree has one
        st.update(align=lay["align"], solve=max(0.0, total_layout - lay["align"] - lay["predict"] - corr),
                  predict=lay["predict"], **({"correct": corr} if "correct" in lay else {}))
    else:
        st["solve"] = total_layout
    for k in ("assembly", "step", "3mf", "stl", "json"):
        if k in tm:
            st[k] = tm[k]
    st["other"] = max(0.0, wall - sum(st.values()))  # report, HTML page (and the layout JSON where untimed)
    stage_cpu = {}
    for (label, t0), (_, t1) in zip(cpu_marks, cpu_marks[1:]):
        key = next((k for prefix, k in _CPU_STAGES if label.startswith(prefix)), None)
        if key is not None:
            stage_cpu[key] = stage_cpu.get(key, 0.0) + t1 - t0
    name = f"double_curvature_{n}x{n}"
    files = rep.get("files", {})
    kinds = {"step": [f"{name}.step"], "3mf": [f"{name}.3mf"], "json": [f"{name}.layout.json"],
             "stl": [f for f in files if f.endswith(".stl")]}
    sizes = {k: sum(files.get(f, 0) for f in fs) for k, fs in kinds.items()}
    cnt = res.assembly.count()
    kernel_cpu = stage_cpu.pop("kernel_import", 0.0)
    cpu -= kernel_cpu
    return {"n": n, "wall_s": wall, "cpu_s": cpu, "import_s": imports, "stages": st, "stage_cpu": stage_cpu, "bytes": sizes, "bodies": cnt["bodies"],
            "distinct_solids": cnt["distinct_solids"], "primitives": rep["primitives"],
            "infeasible": len(rep["infeasible"])}


#: build_design's progress stage labels -> the stage whose CPU time they start (the layout: align+solve+predict)
_CPU_STAGES = (("aligning", "layout"), ("kernel", "kernel_import"), ("building B-rep", "assembly"), ("writing STEP", "step"), ("writing 3MF", "3mf"),
               ("writing STL", "stl"), ("writing layout", "json"), ("writing report", "other"))


def _count_stage_cpu() -> list[tuple[str, float]]:
    """Record ``time.process_time()`` at each progress stage of ``build_design`` (the CPU time of each
    stage, which a loaded machine's wall clock blurs); returns the list the marks are appended to."""
    import evocad.app.build as build

    marks: list[tuple[str, float]] = []

    class Timed(build.Progress):  # type: ignore[name-defined]
        def stage(self, name: str) -> None:
            marks.append((name, time.process_time()))
            super().stage(name)

        def done(self, *a, **k):  # type: ignore[no-untyped-def]
            marks.append(("done", time.process_time()))
            return super().done(*a, **k)

    build.Progress = Timed
    import evocad.app.pipeline as pipeline

    solve = pipeline.solve_layout

    def solve_layout(*a, **k):  # type: ignore[no-untyped-def]
        try:
            return solve(*a, **k)
        finally:  # from here to the assembly's stage: the CAD kernel's import (start-up, not a stage)
            marks.append(("kernel", time.process_time()))

    pipeline.solve_layout = solve_layout
    return marks


def run_child(n: int, env: dict[str, str]) -> dict:
    """:func:`build_one` in a fresh interpreter; adds its peak RSS (MiB) and child CPU time."""
    with tempfile.TemporaryDirectory() as td:
        out = Path(td) / "one.json"
        p = subprocess.Popen([sys.executable, __file__, "--one", str(n), "--json", str(out)], env=env)
        _, status, ru = os.wait4(p.pid, 0)
        if os.waitstatus_to_exitcode(status) != 0:
            raise SystemExit(f"bench_layout: the {n}x{n} build failed (exit {os.waitstatus_to_exitcode(status)})")
        r = json.loads(out.read_text())
    r["peak_rss_mb"] = ru.ru_maxrss / 1024.0
    r["child_cpu_s"] = ru.ru_utime + ru.ru_stime
    return r


def exponent(xs: list[float], ys: list[float]) -> float | None:
    import numpy as np

    if len(xs) < 2 or min(ys) <= 0:
        return None
    return float(np.polyfit(np.log(xs), np.log(ys), 1)[0])


def rows_of(results: list[dict], variant: str | None) -> list[dict]:
    rows = []
    for r in results:
        size = f"{r['n']}x{r['n']}"
        base = {"size": size, **({"variant": variant} if variant else {})}
        cpu = r.get("stage_cpu", {})
        for k in STAGES:
            if k in r["stages"]:
                t = r["stages"][k]
                rows.append({"stage": k, **base, "wall_s": t, "cpu_s": cpu.get(k), "share": t / r["wall_s"],
                             **({"bytes": r["bytes"][k]} if k in r["bytes"] else {})})
        if "layout" in cpu:
            lay = sum(r["stages"].get(k, 0.0) for k in ("align", "solve", "correct", "predict"))
            rows.append({"stage": "layout (align+solve+correct+predict)", **base, "wall_s": lay, "cpu_s": cpu["layout"],
                         "share": lay / r["wall_s"]})
        rows.append({"stage": "imports (not in total)", **base, "wall_s": r["import_s"], "cpu_s": None})
        rows.append({"stage": "total", **base, "wall_s": r["wall_s"], "cpu_s": r["cpu_s"], "share": 1.0,
                     "bytes": sum(r["bytes"].values()), "peak_rss_mb": r["peak_rss_mb"]})
    return rows


def print_table(results: list[dict], label: str) -> None:
    head = (f"{'grid':>7s} {'import':>7s} {'wall s':>7s} {'CPU s':>7s} " + " ".join(f"{k:>7s}" for k in STAGES)
            + f" {'MiB RSS':>8s} {'STEP KiB':>9s} {'3MF KiB':>8s} {'STL MiB':>8s} {'JSON KiB':>9s} {'placed':>7s} {'solids':>7s} {'infeas':>6s}")
    print(f"-- {label}")
    print(head)
    for r in results:
        b = r["bytes"]
        st = " ".join(f"{r['stages'][k]:7.2f}" if k in r["stages"] else f"{'-':>7s}" for k in STAGES)
        print(f"{r['n']:>3d}x{r['n']:<3d} {r['import_s']:7.2f} {r['wall_s']:7.2f} {r['cpu_s']:7.2f} {st} {r['peak_rss_mb']:8.0f} "
              f"{b['step'] / 1024:9.1f} {b['3mf'] / 1024:8.1f} {b['stl'] / 2**20:8.1f} {b['json'] / 1024:9.1f} "
              f"{r['bodies']:7d} {r['distinct_solids']:7d} {r['infeasible']:6d}")
        sys.stdout.flush()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sizes", nargs="*", type=int, default=[10, 20, 30], help="grid sizes N (NxN cells; default 10 20 30)")
    ap.add_argument("--warm", action="store_true", help="also build each size again with the same (warm) cache folder")
    ap.add_argument("--json", type=Path, default=None, help="write the rows as JSON (benchmarks/run_all.py)")
    ap.add_argument("--one", type=int, default=None, help=argparse.SUPPRESS)  # internal: one build, this process
    args = ap.parse_args(argv)
    if args.one is not None:
        r = build_one(args.one)
        if args.json:
            args.json.write_text(json.dumps(r))
        return 0
    env = dict(os.environ)
    with tempfile.TemporaryDirectory() as cache:
        env["XDG_CACHE_HOME"] = cache  # cold: an empty cache folder; --warm reuses it
        cold = [run_child(n, env) for n in args.sizes]
        print_table(cold, "cold (empty cache folder)")
        warm = [run_child(n, env) for n in args.sizes] if args.warm else []
        if warm:
            print_table(warm, "warm (second build, same cache folder)")
    exps = {}
    for variant, res in (("cold", cold), ("warm", warm)):
        p = exponent([r["bodies"] for r in res], [r["wall_s"] for r in res])
        if p is not None:
            exps[f"build {variant} (time ~ bodies^p)"] = p
            print(f"growth exponent, {variant} build: p = {p:.2f} (time ~ bodies^p)")
    print("goals (issue 13): 30x30 3x faster than today's main warm, 2x cold; 10x10 <= 2 s; 30x30 peak <= 0.6 GB")
    if args.json:
        rows = rows_of(cold, None) + rows_of(warm, "warm")
        args.json.write_text(json.dumps({"bench": "build", "rows": rows, "exponents": exps, "floors": {},
                                         "peak_rss_mb": max(r["peak_rss_mb"] for r in cold + warm)}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
