"""Measurement sheets: the CSV files a user fills in at the bench (millimetres, degrees, minutes).

Four kinds, told apart by their columns (extra columns are kept as written and ignored on reading):

* **fold sheet** ``NAME.sheet.csv``: ``joint,distance_mm,stopper_diameter_mm,predicted_angle_deg,
  measured_angle_deg``: one row per printed fold joint; ``measured_angle_deg`` is the angle between the
  bars after activation (as in the paper's Table 1; 180 = straight), left empty when written.
* **kinetics sheet** ``NAME.kinetics.csv``: ``time_min,measured_angle_deg``: the angle between the bars of
  one joint at times after immersion (the paper's Table 2 lists the fold away from flat, ``180 - angle``).
* **linear sheet** ``NAME.sheet.csv`` of a linear coupon: ``sample,layers,dry_thickness_mm,
  predicted_wet_thickness_mm,measured_wet_thickness_mm``: the thickness of one expanding layer as printed
  and after swelling (measure the stack's lengthening, divide by ``layers``, add the dry thickness).
* **ring sheet** ``NAME.sheet.csv`` of a ring coupon: ``sample,radius_mm,printed_length_mm,
  predicted_length_mm,measured_length_mm`` (span after activation; a check of the half-circumference rule).

Reading skips blank rows and rows whose measured column is empty, allows repeats, and raises
:class:`SheetError` naming the file, the row (1 = the header line) and the column on anything else.
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ...errors import _LocatedError
from ..outputs import atomic_write_text

__all__ = [
    "SheetError",
    "FOLD_COLUMNS",
    "KINETICS_COLUMNS",
    "LINEAR_COLUMNS",
    "RING_COLUMNS",
    "FoldMeasurements",
    "KineticsMeasurements",
    "LinearMeasurements",
    "RingMeasurements",
    "sheet_text",
    "write_sheet",
    "read_sheet",
    "sheet_kind",
]

FOLD_COLUMNS = ("joint", "distance_mm", "stopper_diameter_mm", "predicted_angle_deg", "measured_angle_deg")
KINETICS_COLUMNS = ("time_min", "measured_angle_deg")
LINEAR_COLUMNS = ("sample", "layers", "dry_thickness_mm", "predicted_wet_thickness_mm", "measured_wet_thickness_mm")
RING_COLUMNS = ("sample", "radius_mm", "printed_length_mm", "predicted_length_mm", "measured_length_mm")

# the columns a reader needs (the rest of each writer's columns are informative)
_NEEDED = {
    "fold": ("distance_mm", "stopper_diameter_mm", "measured_angle_deg"),
    "kinetics": ("time_min", "measured_angle_deg"),
    "linear": ("layers", "dry_thickness_mm", "measured_wet_thickness_mm"),
    "ring": ("radius_mm", "printed_length_mm", "measured_length_mm"),
}
_MEASURED = {"fold": "measured_angle_deg", "kinetics": "measured_angle_deg",
             "linear": "measured_wet_thickness_mm", "ring": "measured_length_mm"}


class SheetError(_LocatedError):
    """A measurement sheet is unreadable, incomplete or holds an invalid value (file, row, column)."""


@dataclass(frozen=True)
class FoldMeasurements:
    """Measured fold joints: arrays of equal length (mm, mm, deg between the bars), ``rows`` = sheet rows."""

    source: str
    distance: np.ndarray
    diameter: np.ndarray
    angle: np.ndarray
    rows: np.ndarray


@dataclass(frozen=True)
class KineticsMeasurements:
    """Angle between the bars (deg) of one joint at times (min) after immersion."""

    source: str
    time: np.ndarray
    angle: np.ndarray
    rows: np.ndarray


@dataclass(frozen=True)
class LinearMeasurements:
    """Expanding-layer thickness (mm) as printed and swollen, per sample."""

    source: str
    layers: np.ndarray
    dry: np.ndarray
    wet: np.ndarray
    rows: np.ndarray


@dataclass(frozen=True)
class RingMeasurements:
    """Ring coupons: radius, printed span, measured activated span (mm)."""

    source: str
    radius: np.ndarray
    printed: np.ndarray
    measured: np.ndarray
    rows: np.ndarray


# --------------------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------------------


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.6f}".rstrip("0").rstrip(".") if math.isfinite(v) else ""
    return str(v)


def sheet_text(columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> str:
    """CSV text with ``columns`` (in order) and one line per row (missing values empty)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in columns])
    return buf.getvalue()


def write_sheet(path: "str | os.PathLike[str]", columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> Path:
    """Write a sheet atomically (temporary file, then rename)."""
    return atomic_write_text(path, sheet_text(columns, rows))


# --------------------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------------------


def sheet_kind(header: Sequence[str]) -> str | None:
    """``fold`` / ``kinetics`` / ``linear`` / ``ring`` from a header, or None if it is none of them."""
    h = set(header)
    if "time_min" in h:
        return "kinetics"
    if "measured_wet_thickness_mm" in h or "dry_thickness_mm" in h:
        return "linear"
    if "measured_length_mm" in h or "radius_mm" in h:
        return "ring"
    if "distance_mm" in h or "stopper_diameter_mm" in h or "measured_angle_deg" in h:
        return "fold"
    return None


def _number(text: str, src: str, row: int, col: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise SheetError(f"{text!r} is not a number", key=f"row {row}, column {col}", source=src) from None
    if not math.isfinite(v):
        raise SheetError(f"{text!r} is not a finite number", key=f"row {row}, column {col}", source=src)
    return v


def _read_rows(path: "str | os.PathLike[str]") -> tuple[str, str, list[tuple[int, dict[str, str]]]]:
    src = str(path)
    p = Path(path)
    if not p.is_file():
        raise SheetError("sheet file not found", source=src)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise SheetError(f"cannot read sheet: {exc}", source=src) from None
    lines = list(csv.reader(io.StringIO(text)))
    first = next((i for i, r in enumerate(lines) if any(c.strip() for c in r)), None)
    if first is None:
        raise SheetError("empty sheet: no header line", source=src)
    header = [c.strip() for c in lines[first]]
    kind = sheet_kind(header)
    if kind is None:
        raise SheetError(
            f"unknown sheet: columns {', '.join(header)}; a fold sheet needs {', '.join(_NEEDED['fold'])}, "
            f"a kinetics sheet {', '.join(_NEEDED['kinetics'])}, a linear sheet {', '.join(_NEEDED['linear'])}",
            source=src)
    missing = [c for c in _NEEDED[kind] if c not in header]
    if missing:
        raise SheetError(f"missing column(s) {', '.join(missing)} for a {kind} sheet "
                         f"(needs {', '.join(_NEEDED[kind])})", key=f"row {first + 1}", source=src)
    rows = []
    for i, r in enumerate(lines[first + 1:], start=first + 2):
        if not any(c.strip() for c in r):
            continue  # blank row
        rows.append((i, {h: (r[k].strip() if k < len(r) else "") for k, h in enumerate(header)}))
    return src, kind, rows


def _columns(src: str, kind: str, rows: list[tuple[int, dict[str, str]]]) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Numeric arrays of the needed columns over the rows with a measurement."""
    meas = _MEASURED[kind]
    out: dict[str, list[float]] = {c: [] for c in _NEEDED[kind]}
    used = []
    for i, r in rows:
        if not r.get(meas, ""):
            continue  # not measured (yet)
        for c in _NEEDED[kind]:
            if not r.get(c, ""):
                raise SheetError("empty cell in a measured row", key=f"row {i}, column {c}", source=src)
            out[c].append(_number(r[c], src, i, c))
        used.append(i)
    if not used:
        raise SheetError(f"no measured rows: fill in column {meas}", source=src)
    return {c: np.array(v) for c, v in out.items()}, np.array(used)


def _check(src: str, rows: np.ndarray, values: np.ndarray, col: str, ok: np.ndarray, valid: str) -> None:
    bad = np.flatnonzero(~ok)
    if len(bad):
        k = int(bad[0])
        raise SheetError(f"{values[k]:g} is out of range; valid: {valid}", key=f"row {rows[k]}, column {col}", source=src)


def read_sheet(path: "str | os.PathLike[str]") -> "FoldMeasurements | KineticsMeasurements | LinearMeasurements | RingMeasurements":
    """Read one sheet (kind from its columns); only rows with a measurement are returned."""
    src, kind, rows = _read_rows(path)
    v, used = _columns(src, kind, rows)
    if kind == "fold":
        d, dia, a = v["distance_mm"], v["stopper_diameter_mm"], v["measured_angle_deg"]
        _check(src, used, d, "distance_mm", d > 0, "> 0 mm")
        _check(src, used, dia, "stopper_diameter_mm", dia > 0, "> 0 mm")
        _check(src, used, a, "measured_angle_deg", (a > 0) & (a < 180), "between 0 and 180 degrees between the bars")
        return FoldMeasurements(src, d, dia, a, used)
    if kind == "kinetics":
        t, a = v["time_min"], v["measured_angle_deg"]
        _check(src, used, t, "time_min", t >= 0, ">= 0 minutes")
        _check(src, used, a, "measured_angle_deg", (a > 0) & (a <= 180), "0 < angle <= 180 degrees between the bars")
        return KineticsMeasurements(src, t, a, used)
    if kind == "linear":
        n, dry, wet = v["layers"], v["dry_thickness_mm"], v["measured_wet_thickness_mm"]
        _check(src, used, n, "layers", (n >= 1) & (n == np.round(n)), "a whole number >= 1")
        _check(src, used, dry, "dry_thickness_mm", dry > 0, "> 0 mm")
        _check(src, used, wet, "measured_wet_thickness_mm", wet > 0, "> 0 mm")
        return LinearMeasurements(src, n, dry, wet, used)
    r, pl, m = v["radius_mm"], v["printed_length_mm"], v["measured_length_mm"]
    _check(src, used, r, "radius_mm", r > 0, "> 0 mm")
    _check(src, used, m, "measured_length_mm", m > 0, "> 0 mm")
    return RingMeasurements(src, r, pl, m, used)
