"""Curves: chord-length normalization of the printed curve and the target curve.

Both polylines are resampled into the same number of bars of equal chord length (each curve its own
chord), so vertex ``k`` of the printed curve becomes vertex ``k`` of the target.  With
``scale = "match-length"`` the target is first scaled about its centroid so the two chords agree: the part
then only folds.  With ``scale = "as-given"`` every bar stretches by the chord difference (a shorter
target would need the bars to shrink, which the layout flags: the material only swells).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import DesignError
from ..target import CurveTarget

__all__ = ["CurveAlignment", "align_curve", "resample_equal_chords"]


def _arc(p: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])


def _march(p: np.ndarray, s: np.ndarray, chord: float, n: int) -> tuple[np.ndarray, float]:
    """Walk ``n`` chords of length ``chord`` along polyline ``p``; return the points and the arc overshoot
    of the last one past the end (negative: short of the end)."""
    pts = [p[0]]
    seg = 0
    cur = p[0]
    t_cur = 0.0  # parameter within segment seg (0..1)
    for _ in range(n):
        found = False
        k = seg
        t0 = t_cur
        while k < len(p) - 1:
            a, b = p[k], p[k + 1]
            d = b - a
            # solve |a + t d - cur| = chord for t in [t0, 1]
            f = a - cur
            A = float(d @ d)
            B = 2.0 * float(f @ d)
            C = float(f @ f) - chord * chord
            disc = B * B - 4 * A * C
            if disc >= 0:
                r = math.sqrt(disc)
                for t in sorted(((-B - r) / (2 * A), (-B + r) / (2 * A))):
                    if t0 - 1e-12 <= t <= 1.0 + 1e-12 and t >= t0:
                        cur = a + t * d
                        seg, t_cur = k, t
                        found = True
                        break
            if found:
                break
            k += 1
            t0 = 0.0
        if not found:
            # ran off the end: measure the overshoot along the extension of the last segment
            return np.array(pts), float("inf")
        pts.append(cur)
    end_s = s[-1]
    cur_s = s[seg] + t_cur * (s[seg + 1] - s[seg]) if seg < len(s) - 1 else s[-1]
    return np.array(pts), float(cur_s - end_s)


def resample_equal_chords(points: np.ndarray, n: int) -> tuple[np.ndarray, float]:
    """``n + 1`` points along the polyline, first and last at its ends, with ``n`` equal chords.

    Returns the points and the chord length.  Found by bisection on the chord length.
    """
    p = np.asarray(points, float)
    s = _arc(p)
    total = s[-1]
    lo, hi = 0.0, total / n
    best = None
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        pts, over = _march(p, s, mid, n)
        if over == float("inf") or over > 0:
            hi = mid
        else:
            lo = mid
            best = pts
        if hi - lo < 1e-13 * max(total, 1.0):
            break
    chord = lo
    pts, over = _march(p, s, chord, n)
    if over == float("inf") or len(pts) != n + 1:
        pts = best if best is not None else pts
    if pts is None or len(pts) != n + 1:
        raise DesignError(f"cannot resample the curve into {n} equal chords", key="curve.bars")
    pts = np.array(pts)
    gap = float(np.linalg.norm(pts[-1] - p[-1]))
    pts[-1] = p[-1]
    return pts, chord if gap < 1e-6 * max(total, 1.0) else float(np.mean(np.linalg.norm(np.diff(pts, axis=0), axis=1)))


@dataclass
class CurveAlignment:
    """Printed (flat) and target vertices of a curve chain, (n + 1, 3) mm each."""

    flat: np.ndarray
    points: np.ndarray
    method: str = "chord-length"
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def bars(self) -> int:
        return len(self.flat) - 1

    def flat_chords(self) -> np.ndarray:
        return np.linalg.norm(np.diff(self.flat, axis=0), axis=1)

    def chords(self) -> np.ndarray:
        return np.linalg.norm(np.diff(self.points, axis=0), axis=1)

    def stretch(self) -> np.ndarray:
        return self.chords() / self.flat_chords()

    def summary(self) -> dict[str, Any]:
        s = self.stretch()
        return {"method": self.method, "bars": self.bars, "stretch_min": float(s.min()), "stretch_max": float(s.max()),
                **{k: v for k, v in self.info.items() if isinstance(v, (int, float, str, bool))}}


def align_curve(curve: CurveTarget, bars: int, scale: str = "as-given") -> CurveAlignment:
    """Resample the printed and the target curve into ``bars`` equal chords each and pair their vertices."""
    if scale not in ("as-given", "match-length"):
        raise DesignError(f"unknown scale {scale!r}; use 'as-given' or 'match-length'", key="alignment.scale")
    if not isinstance(bars, int) or bars < 1:
        raise DesignError(f"must be a positive integer, got {bars!r}", key="curve.bars")
    flat, c0 = resample_equal_chords(curve.initial, bars)
    target = np.asarray(curve.target, float)
    info: dict[str, Any] = {"initial_chord_mm": c0}
    if scale == "match-length":
        _, c1 = resample_equal_chords(target, bars)
        k = c0 / c1
        centre = target.mean(axis=0)
        target = centre + (target - centre) * k
        info["target_scale"] = k
    pts, c1 = resample_equal_chords(target, bars)
    info["target_chord_mm"] = c1
    return CurveAlignment(flat, pts, "chord-length", info)
