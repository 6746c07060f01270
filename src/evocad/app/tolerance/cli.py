"""``evocad tolerance DESIGN.toml -o DIR [--samples N] [--workers N] [--seed S] [--scheduler ADDRESS]``.

Solves the design's layout, runs :func:`evocad.app.tolerance.tolerance` with a progress bar of samples done,
and writes ``NAME.tolerance.json`` and ``NAME.tolerance.png`` into ``DIR`` (both or neither).  Bad
arguments (counts, seed, scheduler address) are refused by the parser (one line, exit 2) before the
design is read.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

__all__ = ["add_command", "run_command", "format_result"]

DEFAULT_SAMPLES = 64


def _int_at_least(lo: int, what: str):
    def parse(text: str) -> int:
        try:
            v = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer; valid: {what}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"{v} is too small; valid: {what}")
        return v

    return parse


def _address(text: str) -> str:
    from .address import check_scheduler_address

    try:
        return check_scheduler_address(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_command(subparsers: Any) -> None:
    """Add the ``tolerance`` sub-command to an ``argparse`` sub-parser set."""
    p = subparsers.add_parser(
        "tolerance", help="Monte-Carlo tolerance analysis under print and material variation: "
                          "NAME.tolerance.json, NAME.tolerance.png")
    p.add_argument("design", help="design file (.toml)")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.add_argument("--samples", type=_int_at_least(1, "an integer >= 1"), default=DEFAULT_SAMPLES,
                   help=f"perturbed samples to simulate (default {DEFAULT_SAMPLES})")
    p.add_argument("--workers", type=_int_at_least(1, "an integer >= 1"), default=None,
                   help="local worker processes (default: the number of CPUs; 1 runs in this process)")
    p.add_argument("--seed", type=_int_at_least(0, "an integer >= 0"), default=0,
                   help="random seed; the same seed gives the same numbers on any workers or cluster (default 0)")
    p.add_argument("--scheduler", type=_address, default=None,
                   help="run on the Dask distributed cluster whose scheduler listens at ADDRESS (tcp://HOST:PORT)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(func=run_command)


def format_result(res: Any) -> str:
    """A few lines summarizing a tolerance result (what the command prints)."""
    nom = res.nominal
    pct = res.percentiles()
    st = res.settings
    where = f"Dask cluster {st['scheduler']}" if st["scheduler"] else f"{st['workers']} worker(s)"
    ratio = pct["rms_mm"]["p95"] / nom["rms_mm"] if nom["rms_mm"] > 0 else float("inf")
    lines = [
        f"{res.name}: {len(res.samples)} samples (seed {st['seed']}, {where}) in {res.seconds:.1f} s",
        f"  nominal      RMS {nom['rms_mm']:.3f} mm ({nom['rms_pct_diag']:.2f} % of diagonal), max {nom['max_mm']:.3f} mm",
        f"  samples      RMS p50 {pct['rms_mm']['p50']:.3f} mm, p95 {pct['rms_mm']['p95']:.3f} mm "
        f"({pct['rms_pct_diag']['p95']:.2f} %), max {pct['rms_mm']['max']:.3f} mm; p95 / nominal {ratio:.2f}",
    ]
    if res.dominating:
        real = [d for d in res.dominating if d["above_noise_floor"]]
        note = "" if real else " (none above the noise floor of the screening: more samples would tell)"
        top = ", ".join(f"{d['element']} ({d['kind'].replace('_', ' ')}, {d['one_at_a_time_mm_per_unit']:+.3f} mm/"
                        f"{'voxel' if d['unit'] == 'voxel' else 'unit'})" for d in res.dominating[:3])
        lines.append(f"  dominating   {top}{note}")
    fused = sum(1 for s in res.samples if s.fused)
    if fused:
        lines.append(f"  fused        {fused} of {len(res.samples)} samples print a fold joint's gap at zero voxels")
    return "\n".join(lines)


def run_command(args: argparse.Namespace) -> int:
    """Run the job for parsed ``args`` (raises :class:`~evocad.errors.EvocadError` on bad input)."""
    from evocad import load_design, solve_layout

    from . import tolerance, write_tolerance
    from evocad.app.progress import Progress

    design = load_design(args.design)
    prog = Progress(f"evocad tolerance {design.name}", 3, enabled=not args.quiet)
    prog.stage("solving layout")
    layout = solve_layout(design)
    prog.stage(f"simulating {args.samples} samples")
    res = tolerance(layout, samples=args.samples, seed=args.seed, workers=args.workers, scheduler=args.scheduler,
                    progress=prog.update)
    prog.stage("writing outputs")
    protect = (design.source,) if design.source else ()
    files = write_tolerance(res, layout, args.output, protect=protect)
    prog.done(f"wrote {len(files)} files")
    print(format_result(res))
    print(f"wrote {len(files)} files into {Path(args.output).resolve()}:")
    for f in files:
        print(f"  {f}")
    return 0
