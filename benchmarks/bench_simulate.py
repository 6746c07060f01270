"""Simulator benchmark: time to full activation for 10x10, 20x20 and 40x40 grids, and the growth exponent.

The grids are the same double-curvature shape at a fixed cell size (15 mm), so the number of elements
grows with the square of the cell count.  Prints one row per grid (wall and CPU seconds,
``time.process_time``; Gauss-Newton iterations and Hessian factorizations over the 25 frames) and the exponent of CPU
time ~ elements^p fitted by least squares in log-log.
Run: ``make bench`` or ``.venv/bin/python benchmarks/bench_simulate.py [--json PATH] [--render] [--repeat K] [--layouts DIR] [--amplitudes A,B,..] [sizes...]``.

``--render``: also time the simulate job's pictures of the main variant (its GIF and final PNG, CPU s;
rows ``render_gif`` and ``render_png``).

``--repeat K`` (default 1): simulate every grid K times (the same layout, a deterministic path: the
iteration counts must agree), the grids in turn (10, 20, 40, 10, 20, 40, ...) so that a slow spell of
the machine does not fall on one size only, and count the least CPU and wall time of the K; the
exponent is fitted to those.  On this shared machine one path's CPU time moved 5.4 -> 8.2 s between
identical runs (the same 318 iterations), and a 10x10 run measured in a busy spell took 1.74 s against
0.9-1.0 s: either alone moves the exponent by 0.1-0.2.

``--layouts DIR``: simulate saved layouts.  A grid whose layout file is in DIR (``dc<n>_<amplitude>.layout.json``)
is read from it; otherwise its layout is solved and saved there first, and the simulation reads the saved
file in both cases.  Two trees then simulate one and the same input: the layout solve's correction uses
the solver, so each tree's own layouts differ by round-off, and one path's iteration count moves by ~10 %
with that (``run_all.py --only simulate --compare REV --args "simulate=10 20 40 --repeat 3 --layouts DIR"``:
REV solves and saves, this tree reads).  The row ``layout`` then says ``"source": "saved"`` or ``"read"``.

``--amplitudes``: also run variants of the surface with other bump heights (default only 0.14, as a
fraction of the grid width) and print, per size, the spread of CPU time and iterations over them.  The
iteration count of one path is not a smooth function of its input (round-off-level changes of the
layout move it by ~10 %), so compare solver changes over several variants, not one grid.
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


def design(n: int, amplitude: float = 0.14):
    """The n x n benchmark design; ``amplitude``: the main bump's height as a fraction of the width W."""
    return load_design({
        "name": f"dc{n}", "target": {"surface": SURFACE.replace("0.14*W", f"{amplitude!r}*W", 1)},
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


def write_text(path: str, text: str) -> None:
    """Write ``text`` to ``path`` atomically (temporary file in the same folder, then rename)."""
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".bench.", suffix=".tmp", dir=folder)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(text)
    os.replace(tmp, path)


def write_json(path: str, doc: dict[str, Any]) -> None:
    """Write ``doc`` to ``path`` atomically (:func:`write_text`)."""
    write_text(path, json.dumps(doc, indent=1))


def _render(tr: Any, d: Any, n: int, rows: list[dict[str, Any]]) -> None:
    """Time the simulate job's pictures of ``tr`` (its GIF and final PNG, as ``evocad simulate`` writes them)
    and append their rows (stages ``render_gif``, ``render_png``)."""
    from evocad.render import render_final, render_gif

    with tempfile.TemporaryDirectory() as td:
        (_g, gw, gc) = timed(lambda: render_gif(tr, os.path.join(td, "a.gif"), design=d))
        (_p, pw, pc) = timed(lambda: render_final(tr, os.path.join(td, "a.png"), design=d))
        sizes = (os.path.getsize(os.path.join(td, "a.gif")), os.path.getsize(os.path.join(td, "a.png")))
    rows += [{"stage": "render_gif", "size": f"{n}x{n}", "wall_s": gw, "cpu_s": gc, "bytes": sizes[0]},
             {"stage": "render_png", "size": f"{n}x{n}", "wall_s": pw, "cpu_s": pc, "bytes": sizes[1]}]
    print(f"  {n}x{n} pictures (CPU s): GIF {gc:.2f} (wall {gw:.2f}), final PNG {pc:.2f} (wall {pw:.2f})")


def _layout(n: int, amp: float, d: Any, folder: str | None) -> tuple[Any, str]:
    """The n x n grid's layout: solved (``folder`` None), or read from ``folder`` (solved and saved there
    first when its file is missing; written to a temporary file, then renamed).  Returns the layout and
    ``"solved"``, ``"saved"`` or ``"read"``."""
    if folder is None:
        return solve_layout(d), "solved"
    from evocad.layout.model import Layout

    path = os.path.join(folder, f"dc{n}_{amp:g}.layout.json")
    source = "read"
    if not os.path.exists(path):
        os.makedirs(folder, exist_ok=True)
        write_text(path, solve_layout(d).to_json())
        source = "saved"
    with open(path, encoding="utf-8") as fh:
        return Layout.from_json(fh.read()), source


def _run(n: int, amp: float, frames: int, simulate: Callable[..., Any], rows: list[dict[str, Any]],
         main_row: bool, render: bool = False, layouts: str | None = None) -> tuple[dict[str, Any], Any, Any]:
    """Solve (or read, see :func:`_layout`) and simulate the n x n grid of bump height ``amp``; append its
    rows (stages ``layout`` and ``simulate`` for the main variant, ``simulate_variant`` for the others),
    print its line, return the simulation row, the layout and the design (for :func:`_repeat`)."""
    d = design(n, amp)
    (L, source), lw, lc = timed(lambda: _layout(n, amp, d, layouts))
    tr, sw, sc = timed(lambda: simulate(L, frames=frames, design=d))
    m = tr.metrics
    el = len(L.bodies) + len(L.joints)
    fact = int(sum(e.get("factorizations", 0) for e in m["log"]))
    sim = {"stage": "simulate" if main_row else "simulate_variant", "size": f"{n}x{n}", "amplitude": amp,
           "wall_s": sw, "cpu_s": sc, "elements": el, "iterations": int(m["solver"]["iterations"]),
           "factorizations": fact,
           "preview_frames_by_step_rule": int(sum(e.get("criterion") == "step" for e in m["log"])),
           "converged": bool(m["converged"]), "rms_pct_diag": float(m["final"]["rms_pct_diag"]),
           "cpu_s_runs": [sc], "wall_s_runs": [sw]}
    if main_row:
        rows.append({"stage": "layout", "size": f"{n}x{n}", "wall_s": lw, "cpu_s": lc, "elements": el,
                     "source": source})
    rows.append(sim)
    tag = ("" if main_row else f"  (amplitude {amp:g})") + ("" if source == "solved" else f"  (layout {source})")
    print(f"{n:>3d}x{n:<3d} {len(L.bodies):7d} {len(L.joints):7d} {el:8d} {lw:9.2f} {sw:11.2f} {sc:8.2f} "
          f"{m['steps']:6d} {m['solver']['iterations']:6d} {fact:6d} {str(m['converged']):>5s} "
          f"{m['final']['rms_pct_diag']:10.3f}{tag}")
    sim["factorization"] = _backend()
    if main_row:  # (the floor is the grid's, printed once per size)
        sim["floor"] = factorization_floor(L, tr.poses[-1], {c["joint"]: c["moment_Nmm"] for c in m.get("contacts", [])})
        if render:
            _render(tr, d, n, rows)
    return sim, L, d


def _repeat(cases: list[tuple[dict[str, Any], Any, Any]], frames: int, simulate: Callable[..., Any],
            repeat: int) -> None:
    """Simulate every case (simulation row, layout, design) ``repeat - 1`` more times, the cases in turn;
    each row's ``cpu_s`` and ``wall_s`` become the least of its runs (all kept in ``cpu_s_runs`` and
    ``wall_s_runs``).  Raises RuntimeError if a run takes other iterations than the first (the path is
    deterministic: a run that differs is not the same work)."""
    for _ in range(repeat - 1):
        for sim, L, d in cases:
            tr, w, c = timed(lambda: simulate(L, frames=frames, design=d))
            if int(tr.metrics["solver"]["iterations"]) != sim["iterations"]:
                raise RuntimeError(f"{sim['size']} (amplitude {sim['amplitude']}): a repeated simulation took "
                                   f"{tr.metrics['solver']['iterations']} iterations, the first {sim['iterations']}")
            sim["cpu_s_runs"].append(c)
            sim["wall_s_runs"].append(w)
            sim["cpu_s"], sim["wall_s"] = min(sim["cpu_s_runs"]), min(sim["wall_s_runs"])
            sys.stdout.flush()
    for sim, _L, _d in cases:
        print(f"  {sim['size']} (amplitude {sim['amplitude']:g}): least of {repeat} runs, CPU {sim['cpu_s']:.2f} s, "
              f"wall {sim['wall_s']:.2f} s (CPU of the runs: {', '.join(f'{x:.2f}' for x in sim['cpu_s_runs'])})")


def _backend() -> str:
    """The solver's sparse factorization (a tree measured by ``run_all.py --compare`` may predate the choice)."""
    try:
        from evocad.simulation.mechanics.solver import factorization_backend
    except ImportError:
        return "the tree's own (it has no factorization_backend)"
    return factorization_backend()


def factorization_floor(layout: Any, poses: np.ndarray, moments: dict[str, float],
                        fraction: float = 1.0) -> dict[str, dict[str, float]]:
    """CPU ms of one numeric factorization and one solve of the Gauss-Newton Hessian at ``poses`` with the
    stops' contact ``moments`` (joint id -> N mm; the state the simulation ended in), per sparse backend
    installed (best of 5; the symbolic analysis done before).  The solver factorizes once per iteration,
    so this is the floor of its per-iteration cost."""
    from evocad.errors import ParameterError
    from evocad.simulation.mechanics import solver as S
    from evocad.simulation.mechanics.model import MechanicsModel

    if not hasattr(S, "FACTORIZATIONS"):  # an older tree (run_all.py --compare): no backends to compare
        return {}
    m = MechanicsModel(layout)
    st = m.state(fraction)
    lam = np.array([moments.get(layout.joints[k].id, 0.0) for k in m.fold_ids])
    out: dict[str, dict[str, float]] = {}
    saved = os.environ.get("EVOCAD_FACTORIZATION")
    try:
        for name in S.FACTORIZATIONS:
            os.environ["EVOCAD_FACTORIZATION"] = name
            try:
                asm = S._Assembler(m)
            except ParameterError:  # the backend is not installed here
                continue
            ev = S.evaluate(m, st, poses[:, :3, :3], poses[:, :3, 3], lam, 1e4 * st.k_hinge, derivatives=True)
            H = asm.hessian(ev.hess_blocks)
            H.data[asm.diag_pos] *= 1 + 1e-10
            g = asm.gradient(ev.grad_blocks)
            S._factorize(asm, H)  # the analysis, once
            best = [np.inf, np.inf]
            for _ in range(5):
                c0 = time.process_time()
                f = S._factorize(asm, H)
                c1 = time.process_time()
                f.solve(g, refine=False)
                best = [min(best[0], c1 - c0), min(best[1], time.process_time() - c1)]
            out[name] = {"factor_ms": 1e3 * best[0], "solve_ms": 1e3 * best[1]}
    finally:
        if saved is None:
            os.environ.pop("EVOCAD_FACTORIZATION", None)
        else:
            os.environ["EVOCAD_FACTORIZATION"] = saved
    return out


def floor_text(floor: dict[str, dict[str, float]]) -> str:
    """:func:`factorization_floor`'s result as ``backend factor_ms / solve_ms; ...`` (``-`` when empty)."""
    return "; ".join(f"{k} {v['factor_ms']:.1f} / {v['solve_ms']:.2f}" for k, v in floor.items()) or "-"


def main(sizes=(10, 20, 40), frames: int = 25, json_path: str | None = None,
         amplitudes: tuple[float, ...] = (0.14,), render: bool = False, repeat: int = 1,
         layouts: str | None = None) -> None:
    from evocad.simulation import simulate

    print(f"{'grid':>7s} {'bodies':>7s} {'joints':>7s} {'elements':>8s} {'layout s':>9s} {'simulate s':>11s} "
          f"{'cpu s':>8s} {'steps':>6s} {'iters':>6s} {'factor':>6s} {'conv':>5s} {'RMS %diag':>10s}")
    rows = []
    print(f"sparse factorization: {_backend()} (EVOCAD_FACTORIZATION chooses; floors below per backend)")
    cases, by_size = [], []
    for n in sizes:
        variants = []
        for k, amp in enumerate(amplitudes):
            row, L, d = _run(n, amp, frames, simulate, rows, main_row=k == 0, render=render, layouts=layouts)
            variants.append(row)
            cases.append((row, L, d))
        fl = variants[0]["floor"]
        if fl:
            print(f"  {n}x{n} floor, one factorization / solve (CPU ms): {floor_text(fl)}")
        by_size.append((n, variants))
        sys.stdout.flush()
    if repeat > 1:
        _repeat(cases, frames, simulate, repeat)
    del cases
    for n, variants in by_size:
        if len(variants) > 1:
            cpu = sorted(r["cpu_s"] for r in variants)
            its = sorted(r["iterations"] for r in variants)
            print(f"  {n}x{n} over {len(variants)} amplitudes {list(amplitudes)}: CPU s min {cpu[0]:.2f} "
                  f"median {float(np.median(cpu)):.2f} max {cpu[-1]:.2f} (sum {sum(cpu):.2f}); iterations "
                  f"min {its[0]} median {float(np.median(its)):.0f} max {its[-1]}")
    sims = [r for r in rows if r["stage"] == "simulate"]
    exps = {}
    if len(sims) >= 2:
        exps["simulate"] = exponent([(r["elements"], r["cpu_s"]) for r in sims])
        print(f"growth exponent (cpu ~ elements^p): p = {exps['simulate']:.2f}  (goals: <= 1.27, issue 8; <= 1.15, issue 13)")
        per_it = [r["cpu_s"] / max(r["iterations"], 1) for r in sims]
        exps["iterations"] = exponent([(r["elements"], r["iterations"]) for r in sims])
        exps["cpu_per_iteration"] = exponent([(r["elements"], c) for r, c in zip(sims, per_it)])
        per = ", ".join(f"{r['size']} {1e6 * c / r['elements']:.2f}" for r, c in zip(sims, per_it))
        print(f"  of which iterations ~ elements^{exps['iterations']:.2f} and CPU per iteration ~ "
              f"elements^{exps['cpu_per_iteration']:.2f} (us per element and iteration: {per})")
        print("  targets (CPU, issue 8): 10x10 < 5 s; 40x40 < 60 s")
    if json_path:
        floors = {f"{r['size']} {k}": v for r in rows if "floor" in r for k, v in r["floor"].items()}
        write_json(json_path, {"bench": "simulate", "rows": [{k: v for k, v in r.items() if k != "floor"} for r in rows],
                               "exponents": exps, "floors": floors})


def _amplitudes(text: str) -> tuple[float, ...]:
    """``--amplitudes`` "0.14,0.10,0.18": bump heights, fractions of the width in (0, 0.5]."""
    try:
        amps = tuple(float(a) for a in text.split(","))
    except ValueError:
        raise SystemExit(f"--amplitudes {text!r}: must be comma-separated numbers, e.g. 0.14,0.10,0.18") from None
    if not amps or not all(0.0 < a <= 0.5 for a in amps):
        raise SystemExit(f"--amplitudes {text!r}: each must be in (0, 0.5] (a fraction of the grid width)")
    return amps


def _pop(args: list[str], flag: str, needs: str) -> str | None:
    """The value after ``flag`` in ``args`` (both removed), None when ``flag`` is absent; a flag without a
    value exits naming what it ``needs``."""
    if flag not in args:
        return None
    i = args.index(flag)
    if i + 1 >= len(args) or args[i + 1].startswith("--"):
        raise SystemExit(f"{flag}: needs {needs}")
    value = args[i + 1]
    del args[i:i + 2]
    return value


def _repeat_count(text: str) -> int:
    """``--repeat`` K: a whole number >= 1."""
    try:
        k = int(text)
    except ValueError:
        k = 0
    if k < 1:
        raise SystemExit(f"--repeat {text!r}: must be a whole number >= 1 (simulations per grid)")
    return k


if __name__ == "__main__":
    args = sys.argv[1:]
    out = _pop(args, "--json", "a file path")
    text = _pop(args, "--amplitudes", "comma-separated bump heights")
    amps = (0.14,) if text is None else _amplitudes(text)
    text = _pop(args, "--repeat", "a whole number >= 1 (simulations per grid)")
    repeat = 1 if text is None else _repeat_count(text)
    layouts = _pop(args, "--layouts", "a folder (the saved layouts are read from it, or written to it)")
    if layouts is not None and os.path.exists(layouts) and not os.path.isdir(layouts):
        raise SystemExit(f"--layouts {layouts!r}: is a file; must be a folder (created if missing)")
    render = "--render" in args
    args = [a for a in args if a != "--render"]
    main(tuple(int(a) for a in args) or (10, 20, 40), json_path=out, amplitudes=amps, render=render, repeat=repeat,
         layouts=layouts)
