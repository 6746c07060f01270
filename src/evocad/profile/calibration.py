"""Fold calibration (paper Table 1) and kinetics fitting (Table 2): reading, lookup and inverse.

Every function here accepts scalars or numpy arrays (vectorized) and returns the same shape; the
:class:`~evocad.profile.Profile` methods ``fold_angle``, ``fold_distance``, ``fold_offset`` and
``fold_offset_limits`` are thin wrappers, and they are the only way other modules reach the table.

Lookup (distance -> angle) is a monotone cubic (PCHIP) in the stopper distance; the inverse solves the
same interpolant by safeguarded Newton iterations (vectorized), so both directions agree to round-off.
Beyond the table the arc-hinge model continues with the bending-line shift held at the nearest table end.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from ..errors import CalibrationRangeError, ParameterError
from .reader import Reader
from .specs import FoldSpec, Kinetics

__all__ = ["INCH_MM", "COLUMNS", "fold_pchip", "offset_limits", "fold_angle", "fold_distance", "fold_offset",
           "ideal_distance", "read_fold", "read_kinetics"]

INCH_MM = 25.4
COLUMNS = ("expected", "real")
MAX_INCH_DISTANCE = 1.0  # a stopper distance above one inch in an ``inch`` table is surely millimetres


def fold_pchip(spec: FoldSpec) -> dict[str, Any]:
    """PCHIP interpolants angle(distance) of both columns."""
    from scipy.interpolate import PchipInterpolator

    return {c: PchipInterpolator(spec.distance, spec.angle[c]) for c in COLUMNS}


def offset_limits(spec: FoldSpec, column: str) -> tuple[float, float]:
    """Calibrated bending-line shift (mm) at the table's smallest and largest distance."""
    d = spec.distance
    a = spec.angle[column]
    off = spec.nominal_contact_radius - spec.gaps * d / np.radians(180.0 - a)
    return float(off[0]), float(off[-1])


def _values(name: str, value: Any, lo: float, hi: float | None) -> np.ndarray:
    """Finite floats strictly inside (lo, hi), as an array (scalars become 0-d)."""
    if isinstance(value, bool):
        raise ParameterError(name, value, "must be a number")
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(name, value, "must be a number or an array of numbers") from None
    bad = ~np.isfinite(v) | (v <= lo) | ((v >= hi) if hi is not None else False)
    if np.any(bad):
        x = float(v[bad].flat[0]) if v.ndim else float(v)
        hi_t = f" < {hi:g}" if hi is not None else ""
        raise ParameterError(name, x, f"must be finite; valid range is {lo:g} < {name}{hi_t}")
    return v


def _refuse_outside(name: str, v: np.ndarray, inside: np.ndarray, valid: str) -> None:
    """CalibrationRangeError naming the first value of ``v`` outside the table."""
    if not np.all(inside):
        x = float(v[~inside].flat[0]) if v.ndim else float(v)
        raise CalibrationRangeError(name, x, valid, "pass extrapolate=True to use the geometric model beyond the table")


def _out(v: np.ndarray) -> "float | np.ndarray":
    return float(v) if v.ndim == 0 else v


def fold_angle(spec: FoldSpec, pchip: Mapping[str, Any], distance_mm: Any, column: str, extrapolate: bool,
               profile_name: str) -> "float | np.ndarray":
    """Angle between the bars (deg) after activation for stopper distances (mm); see Profile.fold_angle."""
    g = _values("distance_mm", distance_mm, 0.0, None)
    lo, hi = float(spec.distance[0]), float(spec.distance[-1])
    inside = (g >= lo - 1e-12) & (g <= hi + 1e-12)
    if not extrapolate:
        _refuse_outside("distance_mm", g, inside, f"calibrated range of profile {profile_name!r} is "
                        f"{lo:.4f}..{hi:.4f} mm ({lo / INCH_MM:.3f}..{hi / INCH_MM:.3f} in)")
    off_lo, off_hi = offset_limits(spec, column)
    off = np.where(g < lo, off_lo, off_hi)
    fold = np.degrees(spec.gaps * g / (spec.nominal_contact_radius - off))
    if np.any(~inside & (fold >= 180.0)):
        x = float(g[~inside & (fold >= 180.0)].flat[0]) if g.ndim else float(g)
        raise ParameterError("distance_mm", x, "folds to 180 degrees or more; no joint can close that far")
    out = np.where(inside, pchip[column](np.clip(g, lo, hi)), 180.0 - fold)
    return _out(np.asarray(out, float))


def fold_distance(spec: FoldSpec, pchip: Mapping[str, Any], angle_deg: Any, column: str, extrapolate: bool,
                  profile_name: str) -> "float | np.ndarray":
    """Stopper distance (mm) whose bars end at ``angle_deg`` (inverse of :func:`fold_angle`)."""
    a = _values("angle_deg", angle_deg, 0.0, 180.0)
    amin, amax = float(spec.angle[column].min()), float(spec.angle[column].max())
    inside = (a >= amin - 1e-9) & (a <= amax + 1e-9)
    if not extrapolate:
        _refuse_outside("angle_deg", a, inside, f"calibrated range of profile {profile_name!r} ({column} column) "
                        f"is {amin:g}..{amax:g} degrees between the bars")
    return _out(_distance(spec, pchip, a, column))


def ideal_distance(spec: FoldSpec, pchip: Mapping[str, Any], fold_deg: Any, column: str) -> "float | np.ndarray":
    """Stopper distance (mm, continuous) for folds of any size (deg away from straight): the calibrated
    inverse inside Table 1, the arc-hinge model beyond it (even past 180 degrees), 0 for no fold."""
    phi = np.asarray(fold_deg, float)
    if not np.all(np.isfinite(phi)):
        raise ParameterError("fold_deg", fold_deg, "must be finite")
    return _out(np.where(phi > 0, _distance(spec, pchip, 180.0 - phi, column), 0.0))


def _distance(spec: FoldSpec, pchip: Mapping[str, Any], a: np.ndarray, column: str) -> np.ndarray:
    amin, amax = float(spec.angle[column].min()), float(spec.angle[column].max())
    inside = (a >= amin - 1e-9) & (a <= amax + 1e-9)
    off_lo, off_hi = offset_limits(spec, column)
    c0, k = spec.nominal_contact_radius, spec.gaps
    # gentler fold than the table -> the small-distance end
    g = np.where(a > amax, np.radians(180.0 - a) * (c0 - off_lo) / k, np.radians(180.0 - a) * (c0 - off_hi) / k)
    if np.any(inside):
        g = np.array(g, float, ndmin=1)
        ins = np.array(inside, ndmin=1)
        g[ins] = _invert_pchip(spec, pchip[column], np.clip(np.array(a, ndmin=1)[ins], amin, amax), column)
        g = g.reshape(a.shape)
    return np.asarray(g, float)


def _invert_pchip(spec: FoldSpec, f: Any, target: np.ndarray, column: str) -> np.ndarray:
    """Distances x with f(x) = target (angles inside the table), Newton from linear interpolation with a
    bracketed root finder for any element Newton leaves unconverged."""
    d = spec.distance
    a = spec.angle[column]
    lo, hi = float(d[0]), float(d[-1])
    df = f.derivative()
    x = np.interp(target, a[::-1], d[::-1])
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(30):
            step = (f(x) - target) / df(x)
            x = np.clip(x - step, lo, hi)
            if np.all(np.abs(step) < 1e-15):
                break
    bad = ~np.isfinite(x) | (np.abs(f(np.nan_to_num(x, nan=lo)) - target) > 1e-9)
    if np.any(bad):
        from scipy.optimize import brentq

        for i in np.flatnonzero(bad):
            t = float(target[i])
            x[i] = lo if f(lo) <= t else hi if f(hi) >= t else brentq(lambda g: float(f(g)) - t, lo, hi,
                                                                       xtol=1e-13, rtol=1e-14)
    return x


def fold_offset(spec: FoldSpec, pchip: Mapping[str, Any], distance_mm: Any, column: str) -> "float | np.ndarray":
    """Calibrated bending-line shift (mm) at stopper distances: ``D0/2 - K0 g / phi(g)`` inside the
    table, held at the nearest table end outside."""
    g = _values("distance_mm", distance_mm, 0.0, None)
    lo, hi = float(spec.distance[0]), float(spec.distance[-1])
    off_lo, off_hi = offset_limits(spec, column)
    out = np.where(g < lo, off_lo, off_hi).astype(float)
    inside = (g >= lo) & (g <= hi)
    if np.any(inside):
        out = np.array(out, ndmin=1)
        gi = np.array(g, ndmin=1)[np.array(inside, ndmin=1)]
        phi = np.radians(180.0 - pchip[column](gi))
        out[np.array(inside, ndmin=1)] = spec.nominal_contact_radius - spec.gaps * gi / phi
        out = out.reshape(g.shape)
    return _out(out)


def read_fold(r: Reader) -> FoldSpec:
    units = r.string("fold.table_units", ("inch", "mm"))
    raw = r.rows("fold.table", 3, 2)
    scale = INCH_MM if units == "inch" else 1.0
    if np.any(raw[:, 0] <= 0):
        raise r.err("fold.table", "distances must be > 0")
    if units == "inch" and raw[:, 0].max() > MAX_INCH_DISTANCE:
        raise r.err(
            "fold.table",
            f"distances up to {raw[:, 0].max():g} inch ({raw[:, 0].max() * INCH_MM:g} mm) between stopper disks are "
            f"implausible for a joint; they look like millimetres: set fold.table_units = \"mm\" "
            f"(or give the distances in inch, <= {MAX_INCH_DISTANCE:g})",
        )
    if np.any((raw[:, 1:] <= 0) | (raw[:, 1:] >= 180)):
        raise r.err("fold.table", "angles between bars must lie strictly between 0 and 180 degrees")
    order = np.argsort(raw[:, 0])
    d = raw[order, 0] * scale
    if np.any(np.diff(d) <= 0):
        raise r.err("fold.table", "distances must be distinct")
    angle = {}
    for j, col in ((1, "expected"), (2, "real")):
        a = raw[order, j]
        if np.any(np.diff(a) >= 0):
            raise r.err(
                "fold.table",
                f"the {col} angle must strictly decrease as the distance between disks grows "
                "(wider gaps fold further)",
            )
        angle[col] = a
    spec = FoldSpec(
        gaps=r.integer("fold.gaps", 1, 20),
        stopper_diameter=r.number("fold.stopper_diameter_mm", 0.0, 1000.0),
        stopper_thickness=r.number("fold.stopper_thickness_mm", 0.0, 100.0),
        min_stopper_diameter=r.number("fold.min_stopper_diameter_mm", 0.0, 1000.0),
        max_stopper_diameter=r.number("fold.max_stopper_diameter_mm", 0.0, 1000.0),
        strip_width=r.number("fold.strip_width_mm", 0.0, 100.0),
        strip_rigid=r.number("fold.strip_rigid_mm", 0.0, 100.0),
        strip_expanding=r.number("fold.strip_expanding_mm", 0.0, 100.0),
        distance=d,
        angle=angle,
        table_inch=raw.copy(),
    )
    if not spec.min_stopper_diameter <= spec.stopper_diameter <= spec.max_stopper_diameter:
        raise r.err(
            "fold.stopper_diameter_mm",
            f"{spec.stopper_diameter:g} must lie within fold.min_stopper_diameter_mm..fold.max_stopper_diameter_mm "
            f"({spec.min_stopper_diameter:g}..{spec.max_stopper_diameter:g})",
        )
    # the calibrated bending-line shift must leave a positive contact radius
    c0 = spec.nominal_contact_radius
    for col in COLUMNS:
        off = c0 - spec.gaps * d / np.radians(180.0 - angle[col])
        if np.any(c0 - off <= 0) or np.any(spec.min_stopper_diameter / 2 - off <= 0):
            raise r.err("fold.table", f"the {col} column implies a non-positive contact radius for these stoppers")
    return spec


def read_kinetics(r: Reader) -> Kinetics:
    from scipy.optimize import least_squares

    model = r.string("kinetics.model", ("first-order",))
    final = r.number("kinetics.final_fold_deg", 0.0, 180.0, lo_open=True)
    tab = r.rows("kinetics.table", 2, 3)
    t, a = tab[:, 0], tab[:, 1]
    if np.any(t < 0) or np.any(np.diff(t) <= 0):
        raise r.err("kinetics.table", "times must be >= 0 and strictly increasing")
    if np.any(a < 0) or np.any(a >= final):
        raise r.err("kinetics.table", f"fold angles must lie in 0 <= angle < kinetics.final_fold_deg ({final:g})")

    y = a / final

    def resid(p: np.ndarray) -> np.ndarray:
        tau, t0 = p
        return 1.0 - np.exp(-np.clip(t - t0, 0.0, None) / tau) - y

    # initial guess from the log-linear fit through the origin
    tau0 = float(np.mean(-t / np.log1p(-np.clip(y, 1e-9, 1 - 1e-9))))
    sol = least_squares(resid, x0=[max(tau0, 1e-3), 0.0], bounds=([1e-6, -np.inf], [np.inf, float(t[0])]))
    tau, t0 = (float(v) for v in sol.x)
    rms = float(np.sqrt(np.mean((resid(sol.x) * final) ** 2)))
    return Kinetics(model=model, final_fold=final, times=t, folds=a, tau=tau, t0=t0, rms=rms)
