"""Shape metrics: rigid registration and distances, in mm and as % of the target's bounding-box diagonal."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["rigid_register", "shape_error", "bbox_diagonal"]


def bbox_diagonal(points: np.ndarray) -> float:
    p = np.asarray(points, float).reshape(-1, 3)
    return float(np.linalg.norm(p.max(0) - p.min(0)))


def rigid_register(moving: np.ndarray, fixed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R and translation t minimising sum |R m + t - f|^2 (Kabsch, proper rotations only)."""
    m = np.asarray(moving, float).reshape(-1, 3)
    f = np.asarray(fixed, float).reshape(-1, 3)
    cm, cf = m.mean(0), f.mean(0)
    h = (m - cm).T @ (f - cf)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return r, cf - r @ cm


def shape_error(predicted: np.ndarray, target: np.ndarray, register: bool = True) -> dict[str, Any]:
    """RMS and max point distance (mm and % of the target's bounding-box diagonal), after a rigid
    registration of ``predicted`` onto ``target`` when ``register``."""
    p = np.asarray(predicted, float).reshape(-1, 3)
    t = np.asarray(target, float).reshape(-1, 3)
    if register and len(p) >= 3:
        r, tr = rigid_register(p, t)
        p = p @ r.T + tr
    d = np.linalg.norm(p - t, axis=1)
    diag = bbox_diagonal(t)
    rms = float(np.sqrt(np.mean(d**2))) if len(d) else 0.0
    mx = float(d.max()) if len(d) else 0.0
    return {
        "rms_mm": rms,
        "max_mm": mx,
        "rms_pct_diag": 100.0 * rms / diag if diag > 0 else 0.0,
        "max_pct_diag": 100.0 * mx / diag if diag > 0 else 0.0,
        "diag_mm": diag,
        "registered": bool(register),
        "points": int(len(d)),
    }
