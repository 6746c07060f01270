"""``evocad calibrate``: measurement sheets -> a complete, validated material/printer profile.

:func:`calibrate` reads every measured row of the given sheets (:mod:`evocad.app.lab.sheets`), fits

* the **fold** calibration (:mod:`evocad.app.lab.foldfit`: arc hinge with a fitted bending-line shift, all
  stopper diameters at once; Table 1 written as rows whose PCHIP reproduces the fit),
* the **kinetics** (first-order ``fold(t) = F (1 - exp(-(t - t0) / tau))``; ``F`` from the data when the
  data reach the plateau, else the base profile's final fold),
* the **linear** layer's swollen thickness (mean of the measured samples),

checks ring sheets against the half-circumference rule, and writes the base profile with those sections
replaced plus a ``[calibration]`` table (calibrated range, residual RMS, per-point residuals with
outliers flagged) to ``output_path``, and a plot ``STEM.calibration.png`` beside it.  Both files appear
together or not at all; the profile is read back with :func:`evocad.load_profile` before it is kept, and
neither the base profile nor a sheet is ever overwritten.  Units: mm, degrees, minutes.
"""

from __future__ import annotations

import os
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ...errors import ProfileError
from ...profile import Profile, load_profile
from . import _toml
from .foldfit import OUTLIER_SIGMAS, FoldFit, fit_fold, table_rows
from .sheets import (FoldMeasurements, KineticsMeasurements, LinearMeasurements, RingMeasurements, SheetError,
                     read_sheet)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["calibrate", "CalibrationResult", "plot_path_for"]

PLATEAU_FRACTION = 0.8  # the kinetics data must reach this fraction of F for F to be fitted


@dataclass
class CalibrationResult:
    """What :func:`calibrate` wrote: the loaded profile, its path, the plot, the fits and the report."""

    profile: Profile
    path: Path
    plot: Path
    fold: FoldFit | None
    report: dict[str, Any] = field(default_factory=dict)


def plot_path_for(output_path: "str | os.PathLike[str]") -> Path:
    """``my.toml`` -> ``my.calibration.png`` (same folder)."""
    p = Path(output_path)
    return p.with_name(f"{p.stem}.calibration.png")


# --------------------------------------------------------------------------------------------------
# the fits
# --------------------------------------------------------------------------------------------------


def _fold_section(sheets: list[FoldMeasurements], base: Profile, raw: dict[str, Any]) -> tuple[FoldFit, dict[str, Any]]:
    d = np.concatenate([s.distance for s in sheets])
    dia = np.concatenate([s.diameter for s in sheets])
    a = np.concatenate([s.angle for s in sheets])
    names = ", ".join(s.source for s in sheets)
    if len(np.unique(np.round(d, 9))) < 2:
        raise SheetError(f"every measured joint has the same distance ({d[0]:g} mm): a fold calibration needs at "
                         "least two distinct distance_mm values", source=names)
    fit = fit_fold(d, dia, a, base.fold.gaps)
    keep = ~fit.outlier
    d0 = float(Counter(np.round(dia[keep], 9).tolist()).most_common(1)[0][0])
    lo, hi = fit.distance_range
    if not fit.monotone(lo, hi, d0):
        raise SheetError("the measured angles do not decrease as the distance grows (wider gaps must fold further); "
                         "check the distance_mm and measured_angle_deg columns", source=names)
    fold = dict(raw["fold"])
    fold["stopper_diameter_mm"] = d0
    fold["min_stopper_diameter_mm"] = min(float(fold["min_stopper_diameter_mm"]), float(dia.min()))
    fold["max_stopper_diameter_mm"] = max(float(fold["max_stopper_diameter_mm"]), float(dia.max()))
    fold["table_units"] = "mm"
    fold["table"] = table_rows(fit, d0, lo, hi)
    raw["fold"] = fold
    rows = []
    for s in sheets:
        rows += [(s.source, int(r)) for r in s.rows]
    points = [{"sheet": src, "row": row, "distance_mm": float(d[i]), "stopper_diameter_mm": float(dia[i]),
               "measured_angle_deg": float(a[i]), "fitted_angle_deg": float(fit.fitted[i]),
               "residual_deg": float(fit.residual[i]), "outlier": bool(fit.outlier[i])}
              for i, (src, row) in enumerate(rows)]
    rep = {
        "model": "arc hinge: angle = 180 - K g / (D/2 - delta(g)), delta(g) = a0 + a1 (g - g_ref)",
        "gaps": fit.gaps, "a0_mm": fit.a0, "a1": fit.a1, "g_ref_mm": fit.g_ref,
        "distance_range_mm": [lo, hi], "angle_range_deg": [float(fit.angle(hi, d0)), float(fit.angle(lo, d0))],
        "stopper_diameters_mm": sorted({float(x) for x in np.round(dia, 9)}), "calibration_diameter_mm": d0,
        "points": int(len(d)), "outliers": int(fit.outlier.sum()), "rms_deg": fit.rms,
        "rms_all_deg": float(np.sqrt(np.mean(fit.residual**2))), "robust_sigma_deg": fit.robust_sigma,
        "outlier_rule": f"|residual - median| > {OUTLIER_SIGMAS:g} robust sigma (1.4826 MAD)",
        "residuals": points,
    }
    return fit, rep


def _kinetics_section(sheets: list[KineticsMeasurements], base: Profile, raw: dict[str, Any]) -> dict[str, Any]:
    from scipy.optimize import least_squares

    t_all = np.concatenate([s.time for s in sheets])
    fold_all = 180.0 - np.concatenate([s.angle for s in sheets])
    times = np.unique(t_all)
    folds = np.array([fold_all[t_all == t].mean() for t in times])
    names = ", ".join(s.source for s in sheets)
    if len(times) < 3 or folds.max() <= 0:
        raise SheetError("a kinetics calibration needs at least three distinct times with the joint folding "
                         "(measured_angle_deg below 180)", source=names)
    fmax = float(folds.max())

    def resid(p: np.ndarray) -> np.ndarray:
        f, tau, t0 = p
        return f * (1.0 - np.exp(-np.clip(times - t0, 0.0, None) / tau)) - folds

    x0 = [min(fmax * 1.2, 179.0), max(float(times.max()) / 2, 1e-2), 0.0]
    sol = least_squares(resid, x0=x0, bounds=([0.5 * fmax, 1e-4, -np.inf], [179.9, np.inf, float(times[-1])]))
    f_fit, tau, t0 = (float(v) for v in sol.x)
    reached = 1.0 - np.exp(-max(float(times.max()) - t0, 0.0) / tau)
    source = "fitted"
    final = f_fit
    if reached < PLATEAU_FRACTION:
        final, source = float(base.kinetics.final_fold), "base profile (the data stop before the plateau)"
        if final <= fmax:
            final, source = f_fit, "fitted (the base profile's final fold is below the data)"
    # the profile refits (tau, t0) with t0 <= its first time: rows before the fitted onset (fold 0 in the
    # model) are left out so that bound does not bind
    after = times > t0
    if after.sum() < 3:
        after = np.ones(len(times), bool)
    # the profile needs every tabulated fold below the final one: noise above the plateau is clipped
    cap = final * (1 - 1e-4)
    clipped = int((folds[after] > cap).sum())
    raw["kinetics"] = {"model": "first-order", "final_fold_deg": round(final, 6),
                       "table": [[float(t), float(min(f, cap))] for t, f in zip(times[after], folds[after])]}
    return {"final_fold_deg": final, "final_fold_source": source, "activation_reached": float(reached),
            "clipped_at_final": clipped,
            "points": int(len(t_all)), "sheets": [s.source for s in sheets]}


def _linear_section(sheets: list[LinearMeasurements], raw: dict[str, Any]) -> dict[str, Any]:
    for s in sheets:
        bad = np.flatnonzero(s.wet <= s.dry)
        if len(bad):
            k = int(bad[0])
            raise SheetError(f"{s.wet[k]:g} mm is not above the dry thickness {s.dry[k]:g} mm: the material only swells",
                             key=f"row {s.rows[k]}, column measured_wet_thickness_mm", source=s.source)
    dry = np.concatenate([s.dry for s in sheets])
    wet = np.concatenate([s.wet for s in sheets])
    lin = dict(raw["linear"])
    lin["layer_thickness_dry_mm"] = round(float(dry.mean()), 6)
    lin["layer_thickness_wet_mm"] = round(float(wet.mean()), 6)
    raw["linear"] = lin
    return {"dry_mm": float(dry.mean()), "wet_mm": float(wet.mean()), "step_mm": float(wet.mean() - dry.mean()),
            "wet_std_mm": float(wet.std(ddof=1)) if len(wet) > 1 else 0.0, "samples": int(len(wet)),
            "linear_swelling": float(wet.mean() / dry.mean() - 1.0)}


def _ring_section(sheets: list[RingMeasurements]) -> dict[str, Any]:
    r = np.concatenate([s.radius for s in sheets])
    printed = np.concatenate([s.printed for s in sheets])
    meas = np.concatenate([s.measured for s in sheets])
    predicted = printed + (np.pi - 2.0) * r  # half-circumference rule: pi R + h from 2R + h
    res = meas - predicted
    return {"rule": "half-circumference", "samples": int(len(r)), "residual_rms_mm": float(np.sqrt(np.mean(res**2))),
            "residual_mean_mm": float(res.mean()), "note": "checked, not fitted: the ring rule has no free parameter"}


# --------------------------------------------------------------------------------------------------
# the job
# --------------------------------------------------------------------------------------------------


def _base_raw(base: Profile) -> dict[str, Any]:
    if not base.source:
        raise ProfileError("the base profile has no file to start from; pass a bundled name or a .toml path")
    try:
        return tomllib.loads(Path(base.source).read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ProfileError(f"cannot read the base profile: {exc}", source=base.source) from None


def _check_outputs(out: Path, plot: Path, inputs: Sequence[str]) -> None:
    if out.suffix != ".toml":
        raise ProfileError(f"the calibrated profile must be a .toml file, got {out.name!r}", source=str(out))
    protected = {Path(p).resolve() for p in inputs}
    for p in (out, plot):
        if p.resolve() in protected:
            raise ProfileError("refusing to overwrite an input (the base profile or a sheet)", source=str(p))


def calibrate(sheets: Sequence["str | os.PathLike[str]"], base_profile: "Profile | str | os.PathLike[str] | None" = None,
              output_path: "str | os.PathLike[str]" = "my.toml", *, name: str | None = None) -> CalibrationResult:
    """Fit a profile to measurement sheets and write it (see the module docs).  Raises
    :class:`~evocad.app.lab.sheets.SheetError` (file, row, column) or :class:`~evocad.errors.ProfileError`;
    nothing is written then."""
    from ...export._atomic import atomic_outputs
    from .plots import plot_calibration

    if not sheets:
        raise SheetError("give at least one measurement sheet")
    base = load_profile(base_profile)
    raw = _base_raw(base)
    out = Path(output_path)
    plot = plot_path_for(out)
    _check_outputs(out, plot, [base.source or "", *map(str, sheets)])
    data = [read_sheet(s) for s in sheets]
    by = {k: [m for m in data if isinstance(m, t)] for k, t in (
        ("fold", FoldMeasurements), ("kinetics", KineticsMeasurements), ("linear", LinearMeasurements),
        ("ring", RingMeasurements))}
    if not (by["fold"] or by["kinetics"] or by["linear"]):
        raise SheetError("nothing to fit: give a fold, kinetics or linear sheet", source=", ".join(map(str, sheets)))
    report: dict[str, Any] = {"base_profile": base.source, "sheets": [str(s) for s in sheets]}
    fit = None
    if by["fold"]:
        fit, report["fold"] = _fold_section(by["fold"], base, raw)
    if by["kinetics"]:
        report["kinetics"] = _kinetics_section(by["kinetics"], base, raw)
    if by["linear"]:
        report["linear"] = _linear_section(by["linear"], raw)
    if by["ring"]:
        report["ring"] = _ring_section(by["ring"])
    raw["name"] = name or out.stem
    fitted = ", ".join(k for k in ("fold", "kinetics", "linear") if by[k])
    raw["description"] = f"{base.name} calibrated ({fitted}) from {len(sheets)} sheet(s)"
    raw["calibration"] = report
    text = _toml.dumps(raw, f"evocad calibrated profile: {raw['description']}\nbase: {base.source}\n"
                       "lengths mm, angles deg (between the bars), times min; written by evocad calibrate")
    with atomic_outputs([out, plot]) as (tmp_toml, tmp_png):
        tmp_toml.write_text(text, encoding="utf-8")
        try:
            prof = Profile.from_dict(tomllib.loads(text), source=str(out))
        except ProfileError as exc:
            raise ProfileError(f"the fitted profile does not validate: {exc}", source=str(out)) from None
        if fit is not None:
            plot_calibration(tmp_png, fit, prof, base, report["fold"])
        else:
            plot_calibration(tmp_png, None, prof, base, report)
    prof = load_profile(out)
    if fit is not None:
        report["fold"]["table_check_deg"] = _table_check(prof, fit)
    return CalibrationResult(prof, out, plot, fit, report)


def _table_check(prof: Profile, fit: FoldFit) -> float:
    """Max |profile fold_angle - fitted model| over the calibrated range (deg): the Table-1 rows reproduce the fit."""
    lo, hi = prof.fold_distance_range()
    g = np.linspace(lo, hi, 301)
    a = np.array([prof.fold_angle(float(x)) for x in g])
    return float(np.max(np.abs(a - fit.angle(g, prof.fold.stopper_diameter))))
