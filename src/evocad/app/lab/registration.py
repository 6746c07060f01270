"""Rigid registration for measurements: robust (IRLS Huber) Kabsch on matched points, PCA global
alignment with its sign ambiguities, and trimmed / Huber point-to-plane ICP against a sampled surface.

All in millimetres; transforms are (R, t) with ``x -> R x + t``, proper rotations only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["weighted_kabsch", "robust_kabsch", "SurfaceSamples", "icp", "global_align", "Registration"]

FINE_POINTS = 8000  # points the final ICP uses (the distances are then taken for every point)
HUBER_K = 1.345  # Huber's constant (95 % efficiency under Gaussian noise), in robust sigmas


@dataclass(frozen=True)
class Registration:
    rotation: np.ndarray
    translation: np.ndarray
    rms: float  # mm, over the inliers (weights > 0.5 / trimmed set)
    inlier_fraction: float
    iterations: int

    def apply(self, p: np.ndarray) -> np.ndarray:
        return np.asarray(p, float) @ self.rotation.T + self.translation

    @property
    def matrix(self) -> np.ndarray:
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.translation
        return m


def weighted_kabsch(moving: np.ndarray, fixed: np.ndarray, w: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """R, t minimising sum w |R m + t - f|^2 (proper rotation)."""
    m = np.asarray(moving, float)
    f = np.asarray(fixed, float)
    w = np.ones(len(m)) if w is None else np.asarray(w, float)
    ws = w / w.sum()
    cm, cf = ws @ m, ws @ f
    h = (m - cm).T @ ((f - cf) * ws[:, None])
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return r, cf - r @ cm


def _robust_scale(r: np.ndarray, floor: float) -> float:
    return max(1.4826 * float(np.median(np.abs(r))), floor)


def robust_kabsch(moving: np.ndarray, fixed: np.ndarray, floor: float = 1e-3, iterations: int = 50) -> Registration:
    """Kabsch by iteratively reweighted least squares with Huber weights (matched points, mm)."""
    w = np.ones(len(moving))
    r, t = weighted_kabsch(moving, fixed, w)
    for it in range(iterations):
        res = np.linalg.norm(np.asarray(moving) @ r.T + t - fixed, axis=1)
        s = _robust_scale(res, floor)
        w_new = np.minimum(1.0, HUBER_K * s / np.maximum(res, 1e-12))
        r_new, t_new = weighted_kabsch(moving, fixed, w_new)
        done = np.abs(r_new - r).max() < 1e-12 and np.abs(t_new - t).max() < 1e-10
        r, t, w = r_new, t_new, w_new
        if done:
            break
    res = np.linalg.norm(np.asarray(moving) @ r.T + t - fixed, axis=1)
    inl = w > 0.999
    return Registration(r, t, float(np.sqrt(np.mean(res[inl] ** 2))) if inl.any() else float(np.sqrt(np.mean(res**2))),
                        float(inl.mean()), it + 1)


class SurfaceSamples:
    """A triangle mesh for distance queries (exact point-to-triangle, libigl's AABB tree) plus
    area-uniform sample points on it (for the global alignment)."""

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray, count: int = 60000, seed: int = 0):
        v = np.asarray(vertices, float)
        t = np.asarray(triangles, np.int64)
        c = v[t]
        n = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
        area = 0.5 * np.linalg.norm(n, axis=1)
        keep = area > 1e-14
        t, c, n, area = t[keep], c[keep], n[keep], area[keep]
        rng = np.random.default_rng(seed)
        face = rng.choice(len(area), size=count, p=area / area.sum())
        u, w = rng.random(count), rng.random(count)
        flip = u + w > 1
        u[flip], w[flip] = 1 - u[flip], 1 - w[flip]
        cc = c[face]
        self.points = cc[:, 0] + u[:, None] * (cc[:, 1] - cc[:, 0]) + w[:, None] * (cc[:, 2] - cc[:, 0])
        self.vertices = np.ascontiguousarray(v)
        self.triangles = np.ascontiguousarray(t)
        self.face_normals = n / np.linalg.norm(n, axis=1, keepdims=True)
        import igl

        self._tree = igl.AABB()
        self._tree.init(self.vertices, self.triangles)

    def closest(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(closest surface points, normals of their triangles, distances) for query points (mm)."""
        sq, face, pts = self._tree.squared_distance(self.vertices, self.triangles, np.ascontiguousarray(q, dtype=float))
        return np.asarray(pts), self.face_normals[np.asarray(face, np.int64)], np.sqrt(np.maximum(np.asarray(sq), 0.0))

    def distance(self, q: np.ndarray) -> np.ndarray:
        """Exact distance (mm) from each query point to the surface."""
        return self.closest(q)[2]

    def diagonal(self) -> float:
        return float(np.linalg.norm(self.vertices.max(0) - self.vertices.min(0)))


def _point_to_plane_step(p: np.ndarray, q: np.ndarray, n: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Linearised point-to-plane update (small rotation) minimising sum w ((R p + t - q) . n)^2."""
    from scipy.spatial.transform import Rotation

    a = np.hstack([np.cross(p, n), n])
    b = -np.einsum("ij,ij->i", p - q, n)
    aw = a * w[:, None]
    x = np.linalg.lstsq(aw.T @ a + 1e-12 * np.eye(6), aw.T @ b, rcond=None)[0]
    return Rotation.from_rotvec(x[:3]).as_matrix(), x[3:]


def icp(points: np.ndarray, surface: SurfaceSamples, r0: np.ndarray, t0: np.ndarray, *, iterations: int = 60,
        trim: float = 0.9, point_to_plane: bool = True, floor: float = 1e-3) -> Registration:
    """Robust ICP of ``points`` onto ``surface`` from (r0, t0): trimmed to the ``trim`` closest fraction,
    Huber-weighted, point-to-plane (or point-to-point)."""
    r, t = np.asarray(r0, float), np.asarray(t0, float)
    p = np.asarray(points, float)
    for it in range(iterations):
        x = p @ r.T + t
        cp, cn, dist = surface.closest(x)
        cut = np.quantile(dist, trim)
        s = _robust_scale(dist[dist <= cut], floor)
        w = np.where(dist <= cut, np.minimum(1.0, HUBER_K * s / np.maximum(dist, 1e-12)), 0.0)
        if point_to_plane:
            dr, dt = _point_to_plane_step(x, cp, cn, w)
        else:
            dr, dt = weighted_kabsch(x[w > 0], cp[w > 0], w[w > 0])
        r, t = dr @ r, dr @ t + dt
        ang = np.arccos(np.clip((np.trace(dr) - 1) / 2, -1, 1))
        if ang < 1e-8 and np.linalg.norm(dt) < 1e-6:
            break
    dist = surface.distance(p @ r.T + t)
    cut = np.quantile(dist, trim)
    inl = dist <= cut
    return Registration(r, t, float(np.sqrt(np.mean(dist[inl] ** 2))), float(inl.mean()), it + 1)


def _frames(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    c = p.mean(0)
    evals, evecs = np.linalg.eigh(np.cov((p - c).T))
    order = np.argsort(evals)[::-1]
    e = evecs[:, order]
    if np.linalg.det(e) < 0:  # a right-handed frame: starts are proper rotations only (no mirror images)
        e[:, 2] = -e[:, 2]
    return c, e, evals[order]


def global_align(points: np.ndarray, surface: SurfaceSamples, reference: np.ndarray) -> Registration:
    """PCA alignment of ``points`` to ``reference`` (points of the surface) over the proper sign choices
    (and the swap of the two largest axes when they are nearly equal), each start refined by a coarse
    trimmed point-to-point ICP; then the best is refined by robust point-to-plane ICP."""
    cp, ep, lp = _frames(points)
    cr, er, lr = _frames(reference)
    starts = []
    perms = [(0, 1, 2)]
    if lr[1] > 0.8 * lr[0] or lp[1] > 0.8 * lp[0]:
        perms.append((1, 0, 2))
    for perm in perms:
        for sx in (1, -1):
            for sy in (1, -1):
                a = ep[:, list(perm)] * np.array([sx, sy, 1.0])
                a[:, 2] = np.cross(a[:, 0], a[:, 1])
                r = er @ a.T
                starts.append((r, cr - r @ cp))
    rng = np.random.default_rng(1)
    sub = points[rng.choice(len(points), size=min(len(points), 800), replace=False)]
    coarse = [icp(sub, surface, r, t, iterations=15, trim=0.8, point_to_plane=False) for r, t in starts]
    best = min(coarse, key=lambda g: g.rms)
    fine = points[rng.choice(len(points), size=min(len(points), FINE_POINTS), replace=False)]
    return icp(fine, surface, best.rotation, best.translation, iterations=80, trim=0.9, point_to_plane=True)
