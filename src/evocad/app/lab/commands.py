"""Command-line commands of the lab loop, for the application's parser.

:func:`add_commands` registers ``calibrate`` and ``measure`` on an ``argparse`` sub-parser set and adds
``--for DESIGN.toml`` (and ``--repeats``) to the ``coupon`` command (creating ``coupon`` if the set has
none), whose handler then writes every coupon with its measurement sheet.  :func:`add_profile_option` and
:func:`design_with_profile` give ``build`` / ``simulate`` their ``--profile PATH`` override.
Handlers raise :class:`~evocad.errors.EvocadError` on bad input; :func:`run` maps that to one line on
stderr and exit status 2, as the application's ``main`` does.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any, Sequence

from ...errors import EvocadError

__all__ = ["add_commands", "add_coupon_options", "add_profile_option", "design_with_profile", "run",
           "cmd_calibrate", "cmd_measure", "cmd_coupon"]


class UsageError(EvocadError):
    """A bad combination of command-line options."""


def _inputs(*paths: Any) -> list[str]:
    return [str(p) for p in paths if p and os.path.isfile(str(p))]


# --------------------------------------------------------------------------------------------------
# handlers
# --------------------------------------------------------------------------------------------------


def cmd_calibrate(args: argparse.Namespace) -> int:
    from .calibrate import calibrate

    res = calibrate(args.sheets, args.base, args.output, name=args.name)
    rep = res.report
    print(f"calibrated profile {res.profile.name} from {len(args.sheets)} sheet(s) (base {res.report['base_profile']})")
    if "fold" in rep:
        f = rep["fold"]
        lo, hi = f["distance_range_mm"]
        print(f"  fold       {f['points']} joints, {f['outliers']} outlier(s), RMS {f['rms_deg']:.2f} deg; calibrated "
              f"{lo:.4f}..{hi:.4f} mm = {f['angle_range_deg'][0]:.1f}..{f['angle_range_deg'][1]:.1f} deg between the bars")
    if "kinetics" in rep:
        k = res.profile.kinetics
        print(f"  kinetics   tau {k.tau:.3f} min, t0 {k.t0:.3f} min, final fold {k.final_fold:.1f} deg, RMS {k.rms:.2f} deg")
    if "linear" in rep:
        lin = rep["linear"]
        print(f"  linear     {lin['dry_mm']:.3f} -> {lin['wet_mm']:.3f} mm per layer (+{lin['step_mm']:.3f} mm)")
    if "ring" in rep:
        print(f"  ring       half-circumference rule residual RMS {rep['ring']['residual_rms_mm']:.3f} mm (checked)")
    print(f"wrote:\n  {res.path}\n  {res.plot}")
    return 0


def cmd_measure(args: argparse.Namespace) -> int:
    from .measure import measure

    s = measure(args.layout, args.scan, args.output, units=args.units)
    for key in ("vs_prediction", "vs_target"):
        e = s[key]
        print(f"  {key:14s} RMS {e['rms_mm']:.3f} mm ({e['rms_pct_diag']:.2f} % of diagonal), "
              f"max {e['max_mm']:.3f} mm ({e['max_pct_diag']:.2f} %)")
    r = s["registration"]
    print(f"  registration   {r['method']}: residual {r['residual_rms_mm']:.3f} mm")
    print("wrote:")
    for p in s["files"]:
        print(f"  {p}")
    return 0


def cmd_coupon(args: argparse.Namespace) -> int:
    from ...profile import load_profile

    design_file = getattr(args, "for_design", None)
    if design_file:
        if args.kind != "strip":
            raise UsageError("--for DESIGN.toml makes a strip: use 'coupon strip --for DESIGN.toml'")
        design = design_with_profile(design_file, args.profile)  # refused before the CAD kernel loads
        from .coupons import coupons_for_design, write_coupon

        coupons = coupons_for_design(design, repeats=args.repeats, bar_length=args.bar_length)
    else:
        prof = load_profile(args.profile)  # a bad profile is refused before the CAD kernel loads
        from ...coupon import fold_strip_coupon, hexagon_coupon
        from .coupons import write_coupon

        if args.kind == "hexagon":
            coupons = [hexagon_coupon(prof, side=args.side, angle=args.angle)]
        else:
            coupons = [fold_strip_coupon(args.distances, prof, bar_length=args.bar_length, repeats=args.repeats)]
    paths = write_coupon(coupons, args.output, protect=_inputs(args.profile, design_file))
    for c in coupons:
        print(c.description)
        for row in c.sheet_rows():
            if c.kind == "fold":
                cal = "" if row["calibrated"] else "  (uncalibrated)"
                print(f"  joint {row['joint']}: distance {row['distance_mm']:.4f} mm, stoppers {row['stopper_diameter_mm']:.4f} mm, "
                      f"predicted {row['predicted_angle_deg']:.2f} deg{cal}")
    print(f"wrote {len(paths)} files (fill in the measured column of each .sheet.csv, then run evocad calibrate):")
    for p in paths:
        print(f"  {p}")
    return 0


# --------------------------------------------------------------------------------------------------
# --profile for build / simulate / coupon
# --------------------------------------------------------------------------------------------------


def design_with_profile(design_path: "str | os.PathLike[str]", profile: "str | os.PathLike[str] | None") -> Any:
    """The design file with its ``profile`` replaced by ``profile`` (a bundled name, or a .toml path
    relative to the current folder), every value re-validated against it; ``profile=None``: as written."""
    from ...design import load_design
    from ...errors import DesignError

    base = load_design(design_path)
    if profile is None:
        return base
    text = os.fspath(profile)
    ref = str(Path(text).resolve()) if (text.endswith(".toml") or "/" in text or os.sep in text) else text
    raw = {k: v for k, v in base.raw.items() if k != "source"}
    raw["profile"] = ref
    try:
        d = load_design(raw, base_dir=Path(design_path).resolve().parent)
    except DesignError as exc:
        raise DesignError(f"with --profile {text}: {exc}", source=str(design_path)) from None
    from dataclasses import replace

    return replace(d, source=base.source, raw={**d.raw, "source": base.source})


def add_profile_option(parser: argparse.ArgumentParser) -> None:
    """``--profile PATH``: a bundled profile name or .toml path overriding the design file's profile."""
    parser.add_argument("--profile", default=None, metavar="PROFILE",
                        help="bundled profile name or .toml path (e.g. from evocad calibrate); overrides the design's")


# --------------------------------------------------------------------------------------------------
# registering
# --------------------------------------------------------------------------------------------------


def add_coupon_options(parser: argparse.ArgumentParser) -> None:
    """Add ``--for DESIGN.toml`` and ``--repeats`` to an existing ``coupon`` parser and route it to
    :func:`cmd_coupon` (which also writes the measurement sheets)."""
    parser.add_argument("--for", dest="for_design", default=None, metavar="DESIGN.toml",
                        help="strip: the stopper distances and diameters this design uses (plus linear/ring coupons)")
    parser.add_argument("--repeats", type=int, default=None,
                        help="joints per distance on the strip (default 3 with --for, else 1)")
    parser.set_defaults(func=_coupon_entry)


def _coupon_entry(args: argparse.Namespace) -> int:
    if args.repeats is None:
        args.repeats = 3 if getattr(args, "for_design", None) else 1
    if args.repeats < 1:
        raise UsageError(f"--repeats {args.repeats} is invalid: must be >= 1")
    return cmd_coupon(args)


def _new_coupon_parser(subparsers: Any) -> argparse.ArgumentParser:
    pc = subparsers.add_parser("coupon", help="build a calibration coupon and its measurement sheet")
    pc.add_argument("kind", nargs="?", choices=("hexagon", "strip"), default="hexagon")
    pc.add_argument("-o", "--output", required=True, help="output folder")
    add_profile_option(pc)
    pc.add_argument("--side", type=float, default=20.0, help="hexagon side (mm)")
    pc.add_argument("--angle", type=float, default=120.0, help="hexagon joint angle between bars (deg)")
    pc.add_argument("--distances", type=float, nargs="+", default=None, help="strip: stopper distances (mm)")
    pc.add_argument("--bar-length", type=float, default=12.0, help="strip: bar length between joints (mm)")
    return pc


def add_commands(subparsers: Any) -> None:
    """Register ``calibrate`` and ``measure``, and extend (or create) ``coupon``."""
    from .measure import UNITS_MM

    pc = subparsers.add_parser("calibrate", help="measurement sheets -> calibrated profile (.toml) and plot")
    pc.add_argument("sheets", nargs="+", metavar="SHEET.csv", help="fold / kinetics / linear / ring sheets")
    pc.add_argument("--base", default=None, help="profile to start from (default connex-hydrogel)")
    pc.add_argument("-o", "--output", required=True, help="the calibrated profile to write (.toml)")
    pc.add_argument("--name", default=None, help="profile name (default: the output file's stem)")
    pc.set_defaults(func=cmd_calibrate)

    pm = subparsers.add_parser("measure", help="an activated print (markers CSV or scan) vs target and prediction")
    pm.add_argument("layout", metavar="LAYOUT.json", help="the layout written by evocad build")
    pm.add_argument("scan", metavar="SCAN", help="markers .csv (id,x,y,z) or scan .stl/.ply/.obj/.xyz")
    pm.add_argument("-o", "--output", required=True, help="output folder")
    pm.add_argument("--units", choices=tuple(UNITS_MM), default="mm", help="the scan's length unit (default mm)")
    pm.set_defaults(func=cmd_measure)

    coupon = subparsers.choices.get("coupon") if hasattr(subparsers, "choices") else None
    add_coupon_options(coupon if coupon is not None else _new_coupon_parser(subparsers))


def run(parser: argparse.ArgumentParser, argv: Sequence[str]) -> int:
    """Parse and run like the application's ``main``: EvocadError -> one stderr line, exit status 2."""
    args = parser.parse_args(list(argv))
    try:
        return int(args.func(args) or 0)
    except EvocadError as exc:
        print(f"evocad: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
