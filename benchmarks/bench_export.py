"""Export benchmark: STEP and 3MF size and write time versus distinct prototypes and placements.

Cases (fold joints from ``FoldJoint.for_angle(angle, extrapolate=True, bar_length=0)``, each placed as
``grid Location * joint.placement`` of its shared ``joint.prototype()``):

  a. 10 distinct joints placed 100 times in total
  b. the same 10 joints placed 1,000 times
  c. 100 distinct joints placed 1,000 times

Because placements share prototypes, file size should follow the number of distinct solids plus a small
per-placement record: a placed body must cost its STEP file less than :data:`STEP_BYTES_PER_BODY` (its
``NEXT_ASSEMBLY_USAGE_OCCURRENCE`` with its transformation and two placements, and its share of the placed
part's own product, which cadquery's reader needs; measured 865 bytes, where one distinct joint's solids
cost about 11.5 KB).  (An earlier bound, (b)'s STEP under 3x (a)'s, asked for under 700 bytes a
placement of four bodies: no AP214 file with one product per placed part meets it; 47c7922's files do not
either.)  Run::

    .venv/bin/python benchmarks/bench_export.py [--out DIR] [--repeat N]

Prints a table (sizes in KiB, times in seconds) and the size ratios.  Each write is timed ``--repeat``
times and the best is reported; meshing is cached per solid, so the first 3MF write of a case (reported
separately as "3MF 1st") includes tessellation and the later ones do not.

Then, for each ``--grid`` size (default 10 and 30), the double-curvature grid of bench_layout.py (its
layout solved once, without the correction, and the mechanics equilibrium prediction replaced by the tree
prediction: neither is an export cost): assembly, STEP, 3MF and STL with a cold prototype cache (a fresh folder) and then
warm (same folder, in-process caches cleared), wall and CPU seconds; the old per-placement STL loop
against the streamed per-prototype writer in the same run (records compared); and two floors: raw OCCT
XDE (``STEPCAFControl_Writer`` on the same document: same instances and hierarchy, no material fixes, no
canonical order) and meshing alone (BRepMesh of every distinct solid).  ``--json PATH`` writes::

    {"bench": "export", "rows": [{"stage", "size": "NxN", "wall_s", "cpu_s", "bytes"?}],
     "floors": {name: {"wall_s"}}, "peak_rss_mb"}
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from build123d import Location  # noqa: E402

from evocad import Assembly, FoldJoint  # noqa: E402
from evocad.export import clear_mesh_cache, export_3mf, export_step  # noqa: E402
from evocad.primitives import clear_cache  # noqa: E402
from evocad.primitives.fold import clear_solid_cache  # noqa: E402

SPACING_MM = 12.0
#: the most STEP bytes a placed body may add (see the module docs)
STEP_BYTES_PER_BODY = 1024


def joints(n: int, lo: float = 60.0, hi: float = 170.0) -> list[FoldJoint]:
    """``n`` fold joints over evenly spaced angles; checks they are ``n`` distinct prototypes."""
    js = [FoldJoint.for_angle(float(a), extrapolate=True, bar_length=0) for a in np.linspace(lo, hi, n)]
    distinct = len({id(j.prototype()) for j in js})
    if distinct != n:
        raise SystemExit(f"expected {n} distinct prototypes, got {distinct}")
    return js


def grid_assembly(name: str, js: list[FoldJoint], placements: int) -> Assembly:
    """Place the joints round-robin on a square grid (mm), ``placements`` instances in total."""
    side = math.ceil(math.sqrt(placements))
    asm = Assembly(name)
    for i in range(placements):
        j = js[i % len(js)]
        loc = Location((SPACING_MM * (i % side), SPACING_MM * (i // side), 0.0))
        asm.add(j.prototype(), loc * j.placement, f"j{i}")
    return asm


def best_of(fn, repeat: int) -> float:
    best = math.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=None, help="directory for the files (default: a temp dir)")
    ap.add_argument("--repeat", type=int, default=3, help="timed repetitions per write (best reported)")
    ap.add_argument("--grid", type=int, nargs="*", default=[10, 30], help="grid sizes N (NxN cells) to build")
    ap.add_argument("--json", type=Path, default=None, help="write the figures as JSON to this path")
    ap.add_argument("--no-cases", action="store_true", help="skip the a/b/c prototype cases (grids only)")
    args = ap.parse_args(argv)
    status = 0 if args.no_cases else _cases(args)
    from _export_grid import grid_rows, peak_rss_mb  # noqa: E402 - beside this file

    rows, floors = grid_rows(args.grid)
    if args.json is not None:
        import json

        args.json.write_text(json.dumps({"bench": "export", "rows": rows, "floors": floors,
                                         "peak_rss_mb": peak_rss_mb()}, indent=1) + "\n")
        print(f"wrote {args.json}")
    return status


def _cases(args: argparse.Namespace) -> int:

    clear_cache()
    clear_solid_cache()
    clear_mesh_cache()
    tmp = None
    if args.out is None:
        tmp = tempfile.TemporaryDirectory(prefix="evocad-bench-")
        out = Path(tmp.name)
    else:
        out = args.out
        out.mkdir(parents=True, exist_ok=True)

    cases = [("a", 10, 100), ("b", 10, 1000), ("c", 100, 1000)]
    rows = []
    built: dict[int, list[FoldJoint]] = {}
    for label, n_distinct, n_place in cases:
        t0 = time.perf_counter()
        js = built.get(n_distinct) or joints(n_distinct)
        first_build = n_distinct not in built
        built[n_distinct] = js
        asm = grid_assembly(f"bench_{label}", js, n_place)
        t_build = time.perf_counter() - t0
        counts = asm.count()

        step = out / f"bench_{label}.step"
        threemf = out / f"bench_{label}.3mf"
        t_step = best_of(lambda: export_step(asm, step), args.repeat)
        t0 = time.perf_counter()
        export_3mf(asm, threemf)
        t_3mf_first = time.perf_counter() - t0
        t_3mf = best_of(lambda: export_3mf(asm, threemf), args.repeat)
        rows.append({
            "case": label, "distinct": n_distinct, "placements": n_place, "bodies": counts["bodies"],
            "solids": counts["distinct_solids"], "build": t_build, "built_joints": first_build,
            "step_kib": os.path.getsize(step) / 1024, "step_s": t_step,
            "3mf_kib": os.path.getsize(threemf) / 1024, "3mf_first_s": t_3mf_first, "3mf_s": t_3mf,
        })

    head = (f"{'case':4} {'joints':>6} {'placed':>6} {'bodies':>6} {'solids':>6} {'build s':>8} "
            f"{'STEP KiB':>9} {'STEP s':>7} {'3MF KiB':>8} {'3MF 1st s':>9} {'3MF s':>7}")
    print(head)
    print("-" * len(head))
    for r in rows:
        note = "" if r["built_joints"] else "*"
        print(f"{r['case']:4} {r['distinct']:6d} {r['placements']:6d} {r['bodies']:6d} {r['solids']:6d} "
              f"{r['build']:7.3f}{note:1} {r['step_kib']:9.1f} {r['step_s']:7.3f} {r['3mf_kib']:8.1f} "
              f"{r['3mf_first_s']:9.3f} {r['3mf_s']:7.3f}")
    print("* joints reused from the case above (build = assembly only)")
    a, b, c = rows
    print()
    print(f"STEP size (b)/(a) = {b['step_kib'] / a['step_kib']:.2f}  (10x the placements)")
    print(f"STEP size (c)/(b) = {c['step_kib'] / b['step_kib']:.2f}  (10x the distinct joints, same placements)")
    print(f"3MF  size (b)/(a) = {b['3mf_kib'] / a['3mf_kib']:.2f}")
    print(f"3MF  size (c)/(b) = {c['3mf_kib'] / b['3mf_kib']:.2f}")
    per_place = (b["step_kib"] - a["step_kib"]) * 1024 / (b["placements"] - a["placements"])
    per_body = (b["step_kib"] - a["step_kib"]) * 1024 / (b["bodies"] - a["bodies"])
    per_joint = (c["step_kib"] - b["step_kib"]) * 1024 / (c["distinct"] - b["distinct"])
    ok = per_body < STEP_BYTES_PER_BODY
    print(f"STEP bytes per extra placement: {per_place:.0f};  3MF: "
          f"{(b['3mf_kib'] - a['3mf_kib']) * 1024 / (b['placements'] - a['placements']):.0f}")
    print(f"STEP bytes per extra placed body: {per_body:.0f} (must be < {STEP_BYTES_PER_BODY}: its occurrence and "
          f"placement, its share of its part's product, no geometry)  {'OK' if ok else 'FAIL'};  "
          f"per extra distinct joint (its solids' B-rep): {per_joint:.0f}")
    if tmp is not None:
        tmp.cleanup()
    else:
        print(f"files in {out}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
