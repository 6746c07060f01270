"""The fold calibration fit: the arc-hinge model with a calibrated bending-line shift, by least squares.

Model (see :mod:`evocad.primitives.fold`): a joint of ``K`` gaps of width ``g`` between stoppers of
diameter ``D`` stops at a fold ``phi = K g / (D/2 - delta(g))`` (radians; the angle between the bars is
``180 - phi`` degrees), where ``delta`` is the shift of the bending line toward the stoppers.  The fit
takes ``delta(g) = a0 + a1 (g - g_ref)`` (``g_ref`` = the mean measured gap): two parameters with a
physical meaning, fitted to every measured joint at once (all stopper diameters together: the diameter
enters through the model, not through separate curves), in degrees of angle between the bars.

Outliers: residuals beyond 3 robust sigma (1.4826 x the median absolute deviation, at least
:data:`SIGMA_FLOOR_DEG`) are flagged and the model is refitted without them.

The profile's Table 1 is a PCHIP through rows; :func:`table_rows` samples the fitted model at the
calibration stopper diameter densely enough that the interpolant reproduces the fit (checked).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FoldFit", "fit_fold", "table_rows", "robust_sigma", "SIGMA_FLOOR_DEG", "OUTLIER_SIGMAS"]

SIGMA_FLOOR_DEG = 0.3  # robust sigma is at least this: an angle read off a print is no finer
OUTLIER_SIGMAS = 3.0
TABLE_TOLERANCE_DEG = 0.005  # PCHIP through the written rows vs the fitted model


@dataclass(frozen=True)
class FoldFit:
    """A fitted fold calibration (mm, degrees).  Arrays are per measured point, in sheet order."""

    gaps: int
    a0: float  # mm, bending-line shift at g_ref
    a1: float  # mm per mm
    g_ref: float  # mm
    distance: np.ndarray
    diameter: np.ndarray
    measured: np.ndarray
    fitted: np.ndarray
    outlier: np.ndarray  # bool
    robust_sigma: float  # deg

    def offset(self, g: "float | np.ndarray") -> "float | np.ndarray":
        """Bending-line shift delta (mm) at gap ``g`` (mm)."""
        return self.a0 + self.a1 * (np.asarray(g, float) - self.g_ref)

    def angle(self, g: "float | np.ndarray", diameter: "float | np.ndarray") -> np.ndarray:
        """Angle between the bars (deg) the fit predicts at gap ``g`` with stoppers of ``diameter`` mm."""
        return _angle(np.asarray(g, float), np.asarray(diameter, float), self.gaps, self.a0, self.a1, self.g_ref)

    @property
    def residual(self) -> np.ndarray:
        """Fitted minus measured (deg)."""
        return self.fitted - self.measured

    @property
    def rms(self) -> float:
        """Residual RMS over the points the fit used (outliers excluded), degrees."""
        r = self.residual[~self.outlier]
        return float(np.sqrt(np.mean(r**2)))

    @property
    def distance_range(self) -> tuple[float, float]:
        d = self.distance[~self.outlier]
        return float(d.min()), float(d.max())

    def monotone(self, lo: float, hi: float, diameter: float) -> bool:
        """True when the fitted angle strictly decreases with the gap over ``lo..hi`` at ``diameter``."""
        g = np.linspace(lo, hi, 200)
        a = self.angle(g, diameter)
        c = diameter / 2 - self.offset(g)
        return bool(np.all(c > 0) and np.all(np.diff(a) < 0))


def _angle(g: np.ndarray, dia: np.ndarray, k: int, a0: float, a1: float, g_ref: float) -> np.ndarray:
    c = dia / 2 - (a0 + a1 * (g - g_ref))
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = np.where(c > 1e-6, k * g / c, np.inf)
    return 180.0 - np.degrees(phi)


def _solve(g: np.ndarray, dia: np.ndarray, a: np.ndarray, k: int, g_ref: float) -> tuple[float, float]:
    from scipy.optimize import least_squares

    phi = np.radians(180.0 - a)
    delta0 = dia / 2 - k * g / phi  # each point's own bending-line shift
    x0 = np.polyfit(g - g_ref, delta0, 1)[::-1] if len(np.unique(g)) > 1 else np.array([np.mean(delta0), 0.0])

    def resid(p: np.ndarray) -> np.ndarray:
        r = _angle(g, dia, k, p[0], p[1], g_ref) - a
        return np.where(np.isfinite(r), r, 1e3)

    sol = least_squares(resid, x0=x0, x_scale=[0.1, 0.1], xtol=1e-14, ftol=1e-14, gtol=1e-14)
    return float(sol.x[0]), float(sol.x[1])


def fit_fold(distance: np.ndarray, diameter: np.ndarray, measured: np.ndarray, gaps: int) -> FoldFit:
    """Fit the arc-hinge model to measured joints (at least two distinct distances; checked by the caller)."""
    g = np.asarray(distance, float)
    dia = np.asarray(diameter, float)
    a = np.asarray(measured, float)
    out = np.zeros(len(g), bool)
    for _ in range(2):  # fit, flag outliers, refit without them
        keep = ~out
        g_ref = float(np.mean(g[keep]))
        a0, a1 = _solve(g[keep], dia[keep], a[keep], gaps, g_ref)
        r = _angle(g, dia, gaps, a0, a1, g_ref) - a
        rk = r[keep]
        sigma = robust_sigma(rk)
        new = np.abs(r - np.median(rk)) > OUTLIER_SIGMAS * sigma
        if len(np.unique(g[~new])) < 2 or np.array_equal(new, out):
            break
        out = new
    fitted = _angle(g, dia, gaps, a0, a1, g_ref)
    return FoldFit(gaps, a0, a1, g_ref, g, dia, a, fitted, out, sigma)


def table_rows(fit: FoldFit, diameter: float, lo: float, hi: float) -> list[list[float]]:
    """Table-1 rows ``[distance_mm, expected_deg, real_deg]`` over ``lo..hi`` at stopper ``diameter``.

    ``real`` is the fit; ``expected`` the nominal arc hinge (bending line on the bar axis, ``delta = 0``),
    the designers' prediction the paper's "expected" column follows.  Rows are added until the profile's
    PCHIP through them matches the fit within :data:`TABLE_TOLERANCE_DEG` everywhere in between.
    """
    from scipy.interpolate import PchipInterpolator

    dense = np.linspace(lo, hi, 1001)
    truth = fit.angle(dense, diameter)
    for n in (6, 8, 12, 16, 24, 32, 48, 64):
        d = np.linspace(lo, hi, n)
        real = fit.angle(d, diameter)
        if float(np.max(np.abs(PchipInterpolator(d, real)(dense) - truth))) <= TABLE_TOLERANCE_DEG:
            break
    expected = 180.0 - np.degrees(fit.gaps * d / (diameter / 2))
    return [[round(float(x), 9), round(float(e), 9), round(float(r), 9)] for x, e, r in zip(d, expected, real)]


def robust_sigma(r: np.ndarray) -> float:
    """1.4826 x median absolute deviation (deg), at least :data:`SIGMA_FLOOR_DEG`."""
    r = np.asarray(r, float)
    return max(1.4826 * float(np.median(np.abs(r - np.median(r)))), SIGMA_FLOOR_DEG)

