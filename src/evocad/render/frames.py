"""Metrics and frame selection for the pictures (pure numpy): which trajectory frames to show, the final
state's error figures, and the registration of each frame onto the target."""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import ExportError

__all__ = ["final_metrics", "sample_frames", "frame_registrations"]

_GIF_MAX_FRAMES = 40
_GIF_FRAMES = 30
_METRIC_KEYS = ("rms_mm", "max_mm", "rms_pct_diag", "max_pct_diag")


def final_metrics(traj: Any) -> dict[str, float]:
    """RMS / max distance of the final state to the target, in mm and % of the target's bbox diagonal.

    Taken from ``traj.metrics`` when present, as the nested block ``traj.metrics["final"]`` with keys
    ``rms_mm``, ``max_mm``, ``rms_pct_diag`` and ``max_pct_diag`` (flat keys ``"final.rms_mm"`` etc. are
    read too); any missing value is computed with :func:`evocad.metrics.shape_error` from the final
    measured points mapped by ``traj.registration`` (no further registration), i.e. from exactly the
    distances the pictures are coloured by.
    """
    m = getattr(traj, "metrics", None) or {}
    block = m.get("final") if isinstance(m.get("final"), Mapping) else {}
    out: dict[str, float] = {}
    for k in _METRIC_KEYS:
        v = block.get(k, m.get(f"final.{k}"))
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(float(v)):
            out[k] = float(v)
    if len(out) < len(_METRIC_KEYS):
        from ..metrics import shape_error

        se = shape_error(_registered(traj, np.asarray(traj.positions)[-1]), np.asarray(traj.target), register=False)
        for k in _METRIC_KEYS:
            out.setdefault(k, float(se[k]))
    return out


def sample_frames(traj: Any, frames: "int | Sequence[int] | None" = None, limit: int = _GIF_MAX_FRAMES) -> list[int]:
    """Trajectory frame indices to show: ``frames`` as given (a sequence; negative indices allowed), or
    ``frames`` (int, default ``limit``) frames spread evenly in activation fraction (topped up evenly by
    index where the trajectory is sparse), always from the first frame (printed) to the last (final)."""
    F = int(len(traj.times))
    if F == 0:
        raise ExportError("the trajectory has no frames")
    if frames is not None and not isinstance(frames, (int, np.integer)):
        idx = [int(i) for i in frames]
        if not idx:
            raise ExportError("frames: give at least one frame index")
        bad = [i for i in idx if not -F <= i < F]
        if bad:
            raise ExportError(f"frames: index {bad[0]} is out of range for a trajectory of {F} frames")
        return [i % F for i in idx]
    n = limit if frames is None else int(frames)
    if n < 1:
        raise ExportError(f"frames={n} is invalid: need at least 1 frame")
    if n == 1:
        return [F - 1]
    if F <= n:
        return list(range(F))
    fr = np.asarray(traj.fractions, float).reshape(-1)
    chosen: set[int] = {0, F - 1}
    if len(fr) == F and np.all(np.isfinite(fr)) and np.ptp(fr) > 1e-12:
        for t in np.linspace(fr[0], fr[-1], n):
            chosen.add(int(np.argmin(np.abs(fr - t))))
    k = 2
    while len(chosen) < n and k <= 4 * F:
        for i in np.linspace(0, F - 1, k).round().astype(int):
            if len(chosen) >= n:
                break
            chosen.add(int(i))
        k *= 2
    out = sorted(chosen)
    if len(out) > n:
        out = [out[i] for i in np.linspace(0, len(out) - 1, n).round().astype(int)]
    return out


def _registered(traj: Any, pts: np.ndarray) -> np.ndarray:
    r = np.asarray(traj.registration, float)
    return np.asarray(pts, float) @ r[:3, :3].T + r[:3, 3]


def _transform(m: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return pts @ m[:3, :3].T + m[:3, 3]


def frame_registrations(traj: Any, frames: Sequence[int]) -> dict[int, np.ndarray]:
    """A registration (4x4, simulated frame -> target frame) for each of ``frames``, for the film.

    Each frame is best-fitted (Kabsch) onto the target, then corrected by the fixed rigid motion that
    makes the last frame's registration exactly ``traj.registration``: the film follows the shape rather
    than the arbitrary rigid drift of the simulated part, and ends exactly where :func:`render_final`
    shows it.  A frame whose points are (nearly) collinear - a straight printed curve, whose rotation about
    its own line is undetermined - takes the registration of the nearest well-defined frame.
    """
    from ..metrics import rigid_register

    pos = np.asarray(traj.positions, float)
    tgt = np.asarray(traj.target, float).reshape(-1, 3)
    final = np.asarray(traj.registration, float)
    F = len(pos)
    wanted = sorted({int(f) % F for f in frames} | {F - 1})
    if len(tgt) < 3:
        return {f: final for f in wanted}
    k: dict[int, np.ndarray] = {}
    for f in wanted:
        p = pos[f]
        sv = np.linalg.svd(p - p.mean(0), compute_uv=False)
        if len(sv) < 2 or sv[1] <= 1e-6 * max(sv[0], 1e-12):
            continue
        r, t = rigid_register(p, tgt)
        m = np.eye(4)
        m[:3, :3] = r
        m[:3, 3] = t
        k[f] = m
    if F - 1 not in k:
        return {f: final for f in wanted}
    good = sorted(k)
    for f in wanted:
        if f not in k:
            k[f] = k[min(good, key=lambda g: (abs(g - f), -g))]
    corr = final @ np.linalg.inv(k[F - 1])
    return {f: corr @ k[f] for f in wanted}
