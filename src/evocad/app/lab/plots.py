"""Pictures of the lab loop (matplotlib, headless): the calibration fit and a measured scan.

Both write PNG to the path given (any name: the callers write temporary files and rename them).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from ...errors import ExportError

__all__ = ["plot_calibration", "plot_measure"]


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg", force=True)
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ExportError(f"plots need matplotlib ({exc}); pip install matplotlib") from None
    return plt


def _base_curve(base: Any, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The base profile's real angle over ``g``: inside its table, and extrapolated outside."""
    inside = np.array([base.is_calibrated_distance(float(x)) for x in g])
    a = np.array([base.fold_angle(float(x), extrapolate=True) for x in g])
    return a, inside


def plot_calibration(path: "str | os.PathLike[str]", fit: Any, prof: Any, base: Any, report: dict[str, Any]) -> None:
    """Measured angles, the fit (per stopper diameter) and the base profile, vs stopper distance."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 5.0), dpi=110)
    try:
        if fit is not None:
            lo, hi = fit.distance_range
            span = hi - lo
            g = np.linspace(max(lo - 0.15 * span, 1e-3), hi + 0.15 * span, 300)
            a_base, inside = _base_curve(base, g)
            ax.plot(g, np.where(inside, a_base, np.nan), color="0.4", lw=1.5, label=f"base {base.name} (Table 1)")
            ax.plot(g, np.where(inside, np.nan, a_base), color="0.6", lw=1.0, ls=":", label="base, extrapolated")
            for k, dia in enumerate(sorted(set(np.round(fit.diameter, 9)))):
                sel = np.isclose(fit.diameter, dia)
                col = f"C{k}"
                gd = np.linspace(lo, hi, 200)
                ax.plot(gd, fit.angle(gd, dia), color=col, lw=2, label=f"fit, stoppers {dia:g} mm")
                ok = sel & ~fit.outlier
                ax.plot(fit.distance[ok], fit.measured[ok], "o", color=col, ms=4, alpha=0.8)
                bad = sel & fit.outlier
                if bad.any():
                    ax.plot(fit.distance[bad], fit.measured[bad], "x", color="red", ms=8, mew=2,
                            label="outlier" if k == 0 else None)
            tab = np.array(prof.fold.distance), np.array(prof.fold.angle["real"])
            ax.plot(*tab, "s", mfc="none", color="k", ms=5, label="written Table 1 rows")
            ax.set_title(f"{prof.name}: fold calibration, RMS {report['rms_deg']:.2f} deg, "
                         f"{report['outliers']} outlier(s) of {report['points']}")
            ax.set_xlabel("distance between stopper disks (mm)")
            ax.set_ylabel("angle between the bars after activation (deg)")
            ax.legend(fontsize=8)
        else:
            k = prof.kinetics
            t = np.linspace(0, k.time_at(0.99), 200)
            ax.plot(k.times, k.folds, "o", label="measured")
            ax.plot(t, k.fold_at(t), label=f"first-order fit, tau {k.tau:.2f} min")
            ax.set_xlabel("time in water (min)")
            ax.set_ylabel("fold (deg from flat)")
            ax.set_title(f"{prof.name}: calibration")
            ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(path, format="png")
    finally:
        plt.close(fig)


def plot_measure(path: "str | os.PathLike[str]", points: np.ndarray, distance: np.ndarray, title: str,
                 reference: np.ndarray | None = None) -> None:
    """Scan (or marker) points coloured by their distance to the prediction (mm), two views."""
    plt = _pyplot()
    p = np.asarray(points, float)
    d = np.asarray(distance, float)
    if len(p) > 20000:  # enough points for a picture
        sel = np.random.default_rng(0).choice(len(p), 20000, replace=False)
        p, d = p[sel], d[sel]
    fig = plt.figure(figsize=(10, 4.8), dpi=110)
    try:
        vmax = float(np.percentile(d, 99.5)) if len(d) else 1.0
        sc = None
        for k, (elev, azim) in enumerate(((90, -90), (25, -60))):
            ax = fig.add_subplot(1, 2, k + 1, projection="3d")
            if reference is not None and len(reference):
                r = np.asarray(reference, float)
                ax.scatter(r[:, 0], r[:, 1], r[:, 2], s=2, c="0.8", alpha=0.3, depthshade=False)
            sc = ax.scatter(p[:, 0], p[:, 1], p[:, 2], c=d, cmap="viridis", vmin=0.0, vmax=max(vmax, 1e-6),
                            s=4 if len(p) > 200 else 30, depthshade=False)
            ax.view_init(elev=elev, azim=azim)
            if k == 0:
                ax.set_zticks([])  # seen from above
            ax.set_box_aspect(np.ptp(p, axis=0) + 1e-9)
            ax.set_xlabel("x (mm)")
            ax.set_ylabel("y (mm)")
        fig.colorbar(sc, ax=fig.axes, shrink=0.7, label="distance to prediction (mm)")
        fig.suptitle(title, fontsize=10)
        fig.savefig(path, format="png")
    finally:
        plt.close(fig)
