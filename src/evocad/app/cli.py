"""The ``evocad`` command line (also ``python -m evocad``): a thin layer over the Python API.

Bad input prints one line on stderr and exits with status 2, writing nothing.  Outputs are staged and
moved into the output folder only when the whole job succeeded.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any, Sequence

from ..errors import EvocadError
from .folder import check_output_path
from .outputs import forget_commits, last_commit, output_job, write_outputs
from .preflight import BUILD_FORMATS, check_formats
from .tolerance.cli import add_command as add_tolerance

__all__ = ["main", "build_parser"]


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _finite(text: str) -> float:
    """argparse type: a finite number (NaN and infinities are refused before any primitive is built)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid float value: {text!r}") from None
    if v != v or v in (float("inf"), float("-inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return v


def _positive(text: str) -> float:
    """argparse type: a finite number > 0 (mm)."""
    v = _finite(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0 mm, got {text!r}")
    return v


def _formats(text: str) -> tuple[str, ...]:
    """argparse type: ``--formats step,3mf,...`` (see :data:`evocad.app.preflight.BUILD_FORMATS`)."""
    try:
        return check_formats(text)
    except EvocadError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _print_paths(paths: Sequence[Path]) -> None:
    for p in paths:
        print(f"  {p}")


# --------------------------------------------------------------------------------------------------
# commands
# --------------------------------------------------------------------------------------------------


def _cmd_primitive(args: argparse.Namespace) -> int:
    from ..profile import load_profile

    prof = load_profile(args.profile)  # a bad profile or fold angle is refused before the CAD kernel is imported
    if args.kind == "fold":
        from ..primitives.fold_choice import check_angle

        check_angle(args.angle, prof, args.column, args.extrapolate)
    from ..primitives import FoldJoint, LinearStretch, RingStretch

    if args.kind == "linear":
        prim = LinearStretch.for_extension(args.extension, prof, strain=args.strain, max_length=args.max_length)
        stem = args.name or f"linear_{prim.extension:.3f}mm"
    elif args.kind == "ring":
        prim = RingStretch.for_extension(args.extension, prof)
        stem = args.name or f"ring_{prim.extension:.3f}mm"
    else:
        prim = FoldJoint.for_angle(
            args.angle, plane_rotation=args.plane_rotation, direction=args.direction, profile=prof,
            column=args.column, extrapolate=args.extrapolate, bar_length=args.bar_length,
        )
        stem = args.name or f"fold_{prim.stop_angle:.2f}deg"
    info = {"primitive": prim.describe(), "profile": prof.name}
    paths = write_outputs(prim, args.output, stem, info, protect=_inputs(args))
    print(f"{prim!r}")
    _describe_lines(prim.describe())
    print(f"wrote {len(paths)} files:")
    _print_paths(paths)
    return 0


def _describe_lines(d: dict[str, Any]) -> None:
    for k, v in d.items():
        if k == "kind":
            continue
        print(f"  {k:24s} {v:.6g}" if isinstance(v, float) else f"  {k:24s} {v}")


def _cmd_coupon(args: argparse.Namespace) -> int:
    from ..coupon import fold_strip_coupon, hexagon_coupon
    from ..profile import load_profile

    prof = load_profile(args.profile)
    if args.kind == "hexagon":
        c = hexagon_coupon(prof, side=args.side, angle=args.angle)
    else:
        c = fold_strip_coupon(args.distances, prof, bar_length=args.bar_length)
    info = {"coupon": c.name, "description": c.description, "profile": prof.name,
            "measurement_sheet": c.measurement_sheet(), **c.meta}
    paths = write_outputs(c, args.output, c.name, info, protect=_inputs(args))
    print(c.description)
    for row in c.measurement_sheet():
        cal = "" if row["calibrated"] else "  (uncalibrated)"
        print(f"  joint {row['joint']}: gap {row['gap_mm']:.4f} mm ({row['gap_inch']:.4f} in), "
              f"predicted {row['predicted_angle_deg']:.2f} deg{cal}")
    print(f"wrote {len(paths)} files:")
    _print_paths(paths)
    return 0


def _cmd_profile(args: argparse.Namespace) -> int:
    from ..profile import bundled_profiles, load_profile

    if args.action == "list":
        for n in bundled_profiles():
            print(n)
        return 0
    prof = load_profile(args.path)
    s = prof.summary()
    if args.json:
        print(json.dumps(s, indent=2))
        return 0
    print(f"profile {s['name']}: {s['description']}")
    print(f"  source            {s['source']}")
    pr = s["printer"]
    print(f"  printer           {pr['name']}, {pr['xy_resolution_mm'] * 1000:.1f} um XY, {pr['z_resolution_mm'] * 1000:.1f} um Z")
    for k, m in s["materials"].items():
        print(f"  material {k:9s} {m['printer_material']} ({m['color']}, {m['density_g_cm3']} g/cm3, E {m['youngs_modulus_mpa']} MPa)")
    print(f"  linear            +{s['linear']['extension_per_layer_mm']:.3f} mm per layer, max strain {s['linear']['max_strain']:.0%}")
    f = s["fold"]
    print(f"  fold              {f['gaps']} gap(s), stoppers {f['stopper_diameter_mm']} mm; calibrated "
          f"{f['real_angle_range_deg'][0]:g}..{f['real_angle_range_deg'][1]:g} deg (real), "
          f"{f['distance_range_mm'][0]:.4f}..{f['distance_range_mm'][1]:.4f} mm")
    print("    distance (mm)   expected (deg)   real (deg)")
    for d, e, r in f["table_mm"]:
        print(f"    {d:12.4f}   {e:14.1f}   {r:10.1f}")
    k = s["kinetics"]
    print(f"  kinetics          {k['model']}: tau {k['tau_min']:.3f} min, t0 {k['t0_min']:.3f} min, "
          f"fit RMS {k['fit_rms_deg']:.2f} deg, 99 % at {k['time_to_99pct_min']:.1f} min")
    return 0


def _cmd_build(args: argparse.Namespace) -> int:
    if args.method == "all" and args.formats:
        from .preflight import PreflightError

        raise PreflightError("--formats chooses the build files; --method all writes only layouts and reports")
    design = _checked_design(args, simulate=bool(args.simulate), methods=METHODS_ALL if args.method == "all" else ())
    from .build import build_design, compare_methods, format_summary, methods_table

    with output_job(args.output, design.inputs) as job:
        if args.method == "all":
            results = compare_methods(design, args.output, quiet=args.quiet)
            print(methods_table(results))
            job.on_commit.append(lambda files: print(f"wrote layouts, reports and the comparison into {args.output}"))
            return 0
        res = build_design(design, args.output, method=args.method, strict=True if args.strict else None, quiet=args.quiet,
                           formats=args.formats or tuple(BUILD_FORMATS), correct=not args.no_correct)
        print(format_summary(res.report))
        if args.simulate:
            from .simulate_job import run_simulation_for

            run_simulation_for(res.layout, design, args.output, frames=args.frames, quiet=args.quiet, show=args.show,
                               build_report=res.report, assembly=res.assembly)
        job.on_commit.append(_say_written)
    return 0


def _say_written(files: list[Path]) -> None:
    print(f"wrote {len(files)} files into {files[0].parent if files else '?'}:")
    _print_paths(files)


def _cmd_simulate(args: argparse.Namespace) -> int:
    design = _checked_design(args, simulate=True, build=False)
    from .simulate_job import run_simulation

    with output_job(args.output, design.inputs):
        run_simulation(design, args.output, frames=args.frames, quiet=args.quiet, show=args.show)
    return 0


METHODS_ALL = ("sectional", "conformal", "length")


def _checked_design(args: argparse.Namespace, *, simulate: bool, build: bool = True, methods: tuple[str, ...] = ()) -> Any:
    """Load the design (numpy only, no B-rep), estimate the job and refuse it up front when it is too big
    or when its outputs would replace one of its inputs."""
    from ..design import load_design
    from .preflight import check_estimate, check_inputs_spared, estimate_design, output_names

    design = load_design(args.design, force=args.force)
    if getattr(args, "profile", None):  # --profile overrides the design file's profile
        from dataclasses import replace

        from .lab.commands import design_with_profile

        over = design_with_profile(args.design, args.profile)
        design = replace(over, inputs=tuple(dict.fromkeys(design.inputs + over.inputs)))
    check_estimate(estimate_design(design, args.frames, simulate), force=args.force)
    names = output_names(design.name, tuple(design.profile.materials), build=build and not methods,
                         simulate=simulate, methods=methods, formats=getattr(args, "formats", None) or tuple(BUILD_FORMATS))
    check_inputs_spared(check_output_path(args.output), names, design.inputs)
    return design


def _cmd_demo(args: argparse.Namespace) -> int:
    from .demo import run_demo

    return run_demo(args.output, profile=args.profile)


def _inputs(args: argparse.Namespace) -> list[str]:
    out = []
    for key in ("profile", "design"):
        v = getattr(args, key, None)
        if v and os.path.isfile(str(v)):
            out.append(str(v))
    return out


# --------------------------------------------------------------------------------------------------
# parser
# --------------------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    from .. import __version__

    ap = _Parser(prog="evocad", description="Design 4D-printed self-evolving structures (mm, degrees).")
    ap.add_argument("--version", action="version", version=f"evocad {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)

    pp = sub.add_parser("primitive", help="build one primitive and export it")
    psub = pp.add_subparsers(dest="kind", required=True, parser_class=_Parser)
    for kind, helptext in (("linear", "linear disk stack"), ("ring", "bilayer ring"), ("fold", "disk-stopped fold joint")):
        q = psub.add_parser(kind, help=helptext)
        q.add_argument("-o", "--output", required=True, help="output folder")
        q.add_argument("--profile", default=None, help="bundled profile name or .toml path")
        q.add_argument("--name", default=None, help="file name stem")
        if kind in ("linear", "ring"):
            q.add_argument("--extension", type=_positive, required=True, help="lengthening on activation (mm)")
        if kind == "linear":
            q.add_argument("--strain", type=_finite, default=None, help="design strain (default: the profile's limit)")
            q.add_argument("--max-length", type=_positive, default=None, help="printed length available (mm)")
        if kind == "fold":
            q.add_argument("--angle", type=_finite, required=True, help="angle between the bars after activation (deg)")
            q.add_argument("--plane-rotation", type=_finite, default=0.0, help="fold plane rotation about the bar axis (deg)")
            q.add_argument("--direction", type=int, choices=(1, -1), default=1, help="material order: +1 or -1")
            q.add_argument("--column", choices=("real", "expected"), default="real", help="Table 1 column")
            q.add_argument("--extrapolate", action="store_true", help="allow angles outside the calibrated range")
            q.add_argument("--bar-length", type=_finite, default=None, help="bar stubs each side (mm; 0 for none)")
        q.set_defaults(func=_cmd_primitive)

    pc = sub.add_parser("coupon", help="build a calibration coupon")
    pc.add_argument("kind", nargs="?", choices=("hexagon", "strip"), default="hexagon")
    pc.add_argument("-o", "--output", required=True, help="output folder")
    pc.add_argument("--profile", default=None)
    pc.add_argument("--side", type=_positive, default=20.0, help="hexagon side (mm)")
    pc.add_argument("--angle", type=_finite, default=120.0, help="hexagon joint angle between bars (deg)")
    pc.add_argument("--distances", type=_positive, nargs="+", default=None, help="strip: stopper distances (mm)")
    pc.add_argument("--bar-length", type=_positive, default=12.0, help="strip: bar length between joints (mm)")
    pc.set_defaults(func=_cmd_coupon)

    pr = sub.add_parser("profile", help="inspect material/printer profiles")
    pr.add_argument("action", choices=("show", "list"))
    pr.add_argument("path", nargs="?", default=None, help="profile name or .toml path (default connex-hydrogel)")
    pr.add_argument("--json", action="store_true", help="print the summary as JSON")
    pr.set_defaults(func=_cmd_profile)

    pb = sub.add_parser("build", help="design file -> STEP, 3MF, STL per material, layout and report")
    pb.add_argument("design", help="design file (.toml)")
    pb.add_argument("-o", "--output", required=True, help="output folder")
    pb.add_argument("--method", choices=("sectional", "conformal", "length", "all"), default=None,
                    help="override the design's alignment method; 'all' compares the three")
    pb.add_argument("--strict", action="store_true", help="fail (exit 2, nothing written) on any infeasible element")
    pb.add_argument("--simulate", action="store_true", help="also simulate the activation (see evocad simulate)")
    pb.add_argument("--quiet", action="store_true", help="no progress display")
    pb.add_argument("--frames", type=int, default=None, help="with --simulate: trajectory frames")
    pb.add_argument("--show", action="store_true", help="with --simulate: animate in the OCP CAD Viewer if one is open")
    pb.add_argument("--force", action="store_true", help="build even beyond the size limits of docs/reliability.md")
    pb.add_argument("--formats", type=_formats, default=None, metavar="LIST",
                    help=f"comma-separated files to write, of {','.join(BUILD_FORMATS)} (default: all; "
                         "NAME.report.json, with each file's size, is always written)")
    pb.add_argument("--no-correct", action="store_true",
                    help="skip the correction of the quantized layout against the mechanics (plain quantized layout)")
    pb.set_defaults(func=_cmd_build)

    ps = sub.add_parser("simulate", help="simulate the activation: NAME.sim.npz, NAME.sim.json, NAME.png, NAME.gif")
    ps.add_argument("design", help="design file (.toml)")
    ps.add_argument("-o", "--output", required=True, help="output folder")
    ps.add_argument("--frames", type=int, default=None, help="trajectory frames (>= 2; default: the design's, else 25)")
    ps.add_argument("--quiet", action="store_true", help="no progress display")
    ps.add_argument("--show", action="store_true", help="animate in the OCP CAD Viewer if one is open")
    ps.add_argument("--force", action="store_true", help="simulate even beyond the size limits of docs/reliability.md")
    ps.set_defaults(func=_cmd_simulate)

    from .lab.commands import add_commands, add_profile_option

    add_profile_option(pb)
    add_profile_option(ps)
    add_commands(sub)  # calibrate, measure, and coupon --for / sheets (the lab loop)

    pd = sub.add_parser("demo", help="build the bundled demo outputs")
    pd.add_argument("-o", "--output", default="out", help="output folder (default out)")
    pd.add_argument("--profile", default=None)
    pd.set_defaults(func=_cmd_demo)

    add_tolerance(sub)
    return ap


#: the commands that write an output folder as one locked, all-or-nothing job (docs/reliability.md)
_JOB_COMMANDS = ("primitive", "coupon", "build", "simulate")


def _preflight(args: argparse.Namespace) -> None:
    """Everything that can be checked with the standard library alone, before any heavy import."""
    from .preflight import check_frames, check_input_file

    if args.command not in _JOB_COMMANDS:  # the lab and tolerance commands check their own arguments
        return
    if getattr(args, "output", None) is not None:
        check_output_path(args.output)
    if getattr(args, "design", None) is not None:
        check_input_file(args.design, "design file")
    check_frames(getattr(args, "frames", None))
    prof = getattr(args, "profile", None)
    if isinstance(prof, str) and any(c in prof for c in "/." + os.sep):
        check_input_file(prof, "profile")
    if getattr(args, "name", None) is not None:
        from ..design import check_name

        check_name(args.name, "--name")


#: the signal that interrupted this run, if any: a signal that lands inside a C extension's import turns
#: into an ImportError ("initialization failed"), which must still be reported as the interruption it is
_SIGNALLED: list[int] = []


def _on_sigterm(signum: int, _frame: Any) -> None:
    _SIGNALLED.append(signum)
    raise SystemExit(128 + signum)  # unwinds like an error: staging removed, nothing half-written


def _on_sigint(signum: int, _frame: Any) -> None:
    _SIGNALLED.append(signum)
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (2: refused, nothing written)."""
    import signal

    forget_commits()
    _SIGNALLED.clear()
    previous = signal.signal(signal.SIGTERM, _on_sigterm) if hasattr(signal, "SIGTERM") else None
    previous_int = signal.signal(signal.SIGINT, _on_sigint) if signal.getsignal(signal.SIGINT) is signal.default_int_handler else None
    try:
        return _run(argv)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        if previous_int is not None:
            signal.signal(signal.SIGINT, previous_int)


def _run(argv: Sequence[str] | None) -> int:
    try:
        ap = build_parser()
        args = ap.parse_args(argv)
    except KeyboardInterrupt:
        print("evocad: interrupted; nothing written", file=sys.stderr)
        return 130
    try:
        _preflight(args)
        if args.command in _JOB_COMMANDS:
            # lock the folder and create the staging folder first: a second job or an unwritable place
            # is refused before any design is loaded
            with output_job(args.output, _inputs(args)):
                return int(args.func(args) or 0)
        return int(args.func(args) or 0)
    except EvocadError as exc:
        msg = " ".join(str(exc).split())
        if last_commit():  # the outputs were written before this failed: not a refused input
            print(f"evocad: error after writing the outputs: {msg}", file=sys.stderr)
            return 1
        print(f"evocad: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        done = "after writing the outputs" if last_commit() else "nothing written"
        print(f"evocad: interrupted; {done}", file=sys.stderr)
        return 130
    except SystemExit as exc:
        if isinstance(exc.code, int) and exc.code > 128:
            done = "after writing the outputs" if last_commit() else "nothing written"
            print(f"evocad: terminated; {done}", file=sys.stderr)
        raise
    except BrokenPipeError:
        # the reader of our output went away (e.g. '| head'): not an error of ours
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 0
    except Exception as exc:  # a bug: say so in one line, full traceback with EVOCAD_DEBUG=1
        if _SIGNALLED:  # e.g. an ImportError from a C extension whose initialization the signal cut short
            done = "after writing the outputs" if last_commit() else "nothing written"
            print(f"evocad: {'interrupted' if _SIGNALLED[0] == 2 else 'terminated'}; {done}", file=sys.stderr)
            return 128 + _SIGNALLED[0]
        if os.environ.get("EVOCAD_DEBUG"):
            raise
        text = " ".join(str(exc).split())[:300]
        print(f"evocad: internal error: {type(exc).__name__}: {text} (set EVOCAD_DEBUG=1 for a traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
