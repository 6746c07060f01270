"""Correction benchmark: the double-curvature grid of ``bench_layout.py`` at 10x10 and 30x30 cells.

For each size, in one process: the plain quantized layout (``solve_layout(correct=False)``, which
includes its equilibrium prediction), the correction alone (``correct_layout`` on that layout, its
equilibrium passed in), and the whole build with correction (``build_design``: layout, correction,
prediction, B-rep, STEP, 3MF, STL).  Wall and CPU seconds (``time.process_time``) for each stage, and
the simulated error before and after.  Targets: build with correction 10x10 < 20 s, 30x30 < 120 s.

``--against SRC`` instead times the correction alone, this tree against the ``src`` folder of another one
(e.g. ``/work/main/src``) in alternating fresh interpreters, ``--repeat`` times each, and checks that both
decide the same (benchmarks/_correct_compare.py).

Run: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_correct.py [SIZES...] [--json PATH]
[--against SRC [--repeat N]]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_layout import design  # noqa: E402  (the same 10x10 / 30x30 double-curvature design)

from evocad import solve_layout  # noqa: E402
from evocad.app.build import build_design  # noqa: E402
from evocad.simulation.correction import correct_layout  # noqa: E402
from evocad.simulation.mechanics import equilibrium  # noqa: E402


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def run(n: int) -> list[dict]:
    size = f"{n}x{n}"
    rows = []
    lay, w, c = _timed(lambda: solve_layout(design(n), correct=False))
    rows.append({"stage": "layout+predict (no correction)", "size": size, "wall_s": w, "cpu_s": c})
    eq, w, c = _timed(lambda: equilibrium(lay, 1.0))
    rows.append({"stage": "one equilibrium solve", "size": size, "wall_s": w, "cpu_s": c})
    res, w, c = _timed(lambda: correct_layout(lay, initial=eq))
    rec = res.record
    rows.append({"stage": "correction", "size": size, "wall_s": w, "cpu_s": c, "rounds": rec["rounds"],
                 "equilibrium_solves": rec["equilibrium_solves"], "sensitivity_solves": rec["sensitivity_solves"],
                 "before_rms_pct_diag": rec["before"]["rms_pct_diag"], "after_rms_pct_diag": rec["after"]["rms_pct_diag"],
                 "before_max_pct_diag": rec["before"]["max_pct_diag"], "after_max_pct_diag": rec["after"]["max_pct_diag"],
                 "stopped": rec["stopped"]})
    with tempfile.TemporaryDirectory() as td:
        _, w, c = _timed(lambda: build_design(design(n), Path(td) / "out", quiet=True))
    rows.append({"stage": "build with correction", "size": size, "wall_s": w, "cpu_s": c})
    return rows


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sizes", nargs="*", type=int, default=[10, 30])
    ap.add_argument("--json", type=Path, default=None, help="also write the rows as JSON here")
    ap.add_argument("--against", type=Path, default=None, help="another tree's src folder: correction alone, both trees")
    ap.add_argument("--repeat", type=int, default=2, help="with --against: runs per tree (alternating; best reported)")
    a = ap.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    if a.against is not None:
        from _correct_compare import compare

        _write(a.json, compare(a.sizes, a.against.resolve(), max(1, a.repeat)))
        return
    print(f"{'grid':>7s} {'stage':32s} {'wall s':>8s} {'cpu s':>8s}  notes")
    rows = []
    for n in a.sizes:
        for r in run(n):
            rows.append(r)
            note = ""
            if r["stage"] == "correction":
                note = (f"RMS {r['before_rms_pct_diag']:.3f} -> {r['after_rms_pct_diag']:.3f} % diag, max "
                        f"{r['before_max_pct_diag']:.3f} -> {r['after_max_pct_diag']:.3f} %, {r['rounds']} rounds, "
                        f"{r['equilibrium_solves']} solves, {r['sensitivity_solves']} sensitivity RHS ({r['stopped']})")
            print(f"{r['size']:>7s} {r['stage']:32s} {r['wall_s']:8.2f} {r['cpu_s']:8.2f}  {note}", flush=True)
    print("targets: build with correction 10x10 < 20 s, 30x30 < 120 s")
    _write(a.json, rows)


def _write(path: Path | None, rows: list[dict]) -> None:
    if path is not None:
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps({"bench": "correct", "rows": rows}, indent=1) + "\n")
        tmp.replace(path)


if __name__ == "__main__":
    main()
