"""The ``--against`` part of bench_correct.py: the correction alone, this tree against another one, in
alternating fresh interpreters (the machine's load drifts: alternate and take each tree's minimum).

Each child solves the bench grid's plain quantized layout and its equilibrium (untimed), then times
``correct_layout(layout, initial=eq)`` (CPU ``time.process_time`` and wall) and reports its peak RSS
(``ru_maxrss``, MiB; the child's whole life: imports, layout, correction), the record (rounds, moves per
round, RMS) and each joint's printable choices.  The parent prints, per size, each tree's best CPU and
wall, their ratio, and whether the two trees decided the same: the same moves in every round, the
largest difference of a fold-plane rotation (deg) and of the corrected RMS (mm).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["compare"]


def _child(n: int, out: Path) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_layout import design

    from evocad import solve_layout
    from evocad.simulation.correction import correct_layout
    from evocad.simulation.mechanics import equilibrium

    lay = solve_layout(design(n), correct=False)
    eq = equilibrium(lay, 1.0)
    w, c = time.perf_counter(), time.process_time()
    res = correct_layout(lay, initial=eq)
    w, c = time.perf_counter() - w, time.process_time() - c
    rec = res.record
    joints = [[float(j.plane_rotation), None if j.primitive is None else
               [j.primitive.get("gap_mm"), j.primitive.get("stopper_diameter_mm")]] for j in res.layout.joints]
    out.write_text(json.dumps({"cpu_s": c, "wall_s": w, "rounds": rec["rounds"], "rms_mm": rec["after"]["rms_mm"],
                               "moves": [h.get("moves") for h in rec["history"]], "stopped": rec["stopped"],
                               "joints": joints}))


def _run(src: Path, n: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(src)}
    with tempfile.TemporaryDirectory() as td:
        out = Path(td) / "one.json"
        p = subprocess.Popen([sys.executable, __file__, "--child", str(n), str(out)], env=env)
        _, status, ru = os.wait4(p.pid, 0)
        if os.waitstatus_to_exitcode(status) != 0:
            raise SystemExit(f"bench_correct: the {n}x{n} correction with {src} failed")
        r = json.loads(out.read_text())
    r["peak_rss_mb"] = ru.ru_maxrss / 1024.0
    return r


def _agreement(a: dict, b: dict) -> dict:
    plane = max((abs(x[0] - y[0]) for x, y in zip(a["joints"], b["joints"])), default=0.0)
    choices = sum(x[1] != y[1] for x, y in zip(a["joints"], b["joints"])) + abs(len(a["joints"]) - len(b["joints"]))
    return {"same_moves": a["moves"] == b["moves"] and a["stopped"] == b["stopped"], "choices_differ": choices,
            "plane_max_diff_deg": plane, "rms_diff_mm": abs(a["rms_mm"] - b["rms_mm"])}


def compare(sizes: list[int], other: Path, repeat: int) -> list[dict]:
    """Rows per size: both trees' best CPU / wall (s), peak RSS (MiB), the ratio and the agreement."""
    here = Path(__file__).resolve().parents[1] / "src"
    rows = []
    print(f"{'grid':>7s} {'tree':>6s} {'cpu s':>8s} {'wall s':>8s} {'MiB RSS':>8s}  (best of {repeat}, alternating)")
    for n in sizes:
        runs: dict[str, list[dict]] = {"other": [], "this": []}
        for _ in range(repeat):
            runs["other"].append(_run(other, n))
            runs["this"].append(_run(here, n))
        best = {k: {"cpu_s": min(r["cpu_s"] for r in v), "wall_s": min(r["wall_s"] for r in v),
                    "peak_rss_mb": min(r["peak_rss_mb"] for r in v)} for k, v in runs.items()}
        for k in ("other", "this"):
            b = best[k]
            print(f"{n:>3d}x{n:<3d} {k:>6s} {b['cpu_s']:8.2f} {b['wall_s']:8.2f} {b['peak_rss_mb']:8.0f}")
        agree = _agreement(runs["other"][0], runs["this"][0])
        ratio = best["other"]["cpu_s"] / max(best["this"]["cpu_s"], 1e-9)
        print(f"{'':>7s} other/this CPU {ratio:.2f}x; same moves every round: {agree['same_moves']}, printable choices "
              f"differing: {agree['choices_differ']}, plane rotation max diff {agree['plane_max_diff_deg']:.2g} deg, "
              f"RMS diff {agree['rms_diff_mm']:.2g} mm", flush=True)
        rows.append({"size": f"{n}x{n}", "other": str(other), **{f"{k}_{m}": best[k][m] for k in best for m in best[k]},
                     "cpu_ratio": ratio, **agree})
    return rows


if __name__ == "__main__" and len(sys.argv) == 4 and sys.argv[1] == "--child":
    _child(int(sys.argv[2]), Path(sys.argv[3]))
