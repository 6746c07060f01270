"""Frames and rotations (mm, degrees; angles in radians only where a name says ``_rad``).

4x4 homogeneous transforms act on column vectors: ``p_world = T @ p_local``.  Every function accepts
arrays and broadcasts over leading axes (``rx(np.array([10, 20]))`` is ``(2, 3, 3)``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["tx4", "rx4", "rz4", "pose4", "rx", "rz", "ry_neg", "rot_axis", "rodrigues", "rotation_vector", "hinge_rotation",
           "fold_and_plane", "homogeneous"]


def homogeneous(r: np.ndarray | None = None, t: np.ndarray | None = None, shape: tuple[int, ...] = ()) -> np.ndarray:
    """(..., 4, 4) transforms from rotations ``r`` (..., 3, 3) and translations ``t`` (..., 3) (mm)."""
    if r is not None:
        shape = np.shape(r)[:-2]
    elif t is not None:
        shape = np.shape(t)[:-1]
    out = np.broadcast_to(np.eye(4), tuple(shape) + (4, 4)).copy()
    if r is not None:
        out[..., :3, :3] = r
    if t is not None:
        out[..., :3, 3] = t
    return out


def tx4(x: "float | np.ndarray") -> np.ndarray:
    """4x4 translation by ``x`` mm along +X (``x`` may be an array: (..., 4, 4))."""
    if isinstance(x, (float, int)):  # the common scalar case without the broadcast (the correction's hot path)
        m = np.eye(4)
        m[0, 3] = x
        return m
    x = np.asarray(x, float)
    m = np.broadcast_to(np.eye(4), x.shape + (4, 4)).copy()
    m[..., 0, 3] = x
    return m


def rx4(deg: "float | np.ndarray") -> np.ndarray:
    """4x4 rotation about +X by ``deg``."""
    return homogeneous(rx(deg))


def rz4(deg: "float | np.ndarray") -> np.ndarray:
    """4x4 rotation about +Z by ``deg``."""
    return homogeneous(rz(deg))


def pose4(r: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4x4 pose from a rotation matrix and a translation (mm)."""
    return homogeneous(np.asarray(r, float), np.asarray(t, float))


def _about_axis(k: int, a: np.ndarray) -> np.ndarray:
    """Rotation matrices about the +``k`` coordinate axis (0 = X, 1 = Y, 2 = Z) by ``a`` radians."""
    c, s = np.cos(a), np.sin(a)
    i, j = (k + 1) % 3, (k + 2) % 3  # the rotation turns +i toward +j
    out = np.zeros(a.shape + (3, 3))
    out[..., k, k] = 1
    out[..., i, i] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    out[..., j, j] = c
    return out


def rx(deg: "float | np.ndarray") -> np.ndarray:
    """Rotation matrices about +X by ``deg``."""
    return _about_axis(0, np.radians(np.asarray(deg, float)))


def rz(deg: "float | np.ndarray") -> np.ndarray:
    """Rotation matrices about +Z by ``deg``."""
    return _about_axis(2, np.radians(np.asarray(deg, float)))


def ry_neg(theta_rad: "float | np.ndarray") -> np.ndarray:
    """Rotation matrices about -Y by ``theta_rad``: +X turns toward +Z (the arc hinge's bend)."""
    return _about_axis(1, -np.asarray(theta_rad, float))


def rot_axis(axis: np.ndarray, angle_rad: "float | np.ndarray") -> np.ndarray:
    """Rodrigues rotation matrices for unit axes (..., 3) and angles (...)."""
    k = np.asarray(axis, float)
    a = np.asarray(angle_rad, float)
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    c, s = np.cos(a), np.sin(a)
    v = 1 - c
    out = np.empty(np.broadcast(kx, a).shape + (3, 3))
    out[..., 0, 0] = c + kx * kx * v
    out[..., 0, 1] = kx * ky * v - kz * s
    out[..., 0, 2] = kx * kz * v + ky * s
    out[..., 1, 0] = ky * kx * v + kz * s
    out[..., 1, 1] = c + ky * ky * v
    out[..., 1, 2] = ky * kz * v - kx * s
    out[..., 2, 0] = kz * kx * v - ky * s
    out[..., 2, 1] = kz * ky * v + kx * s
    out[..., 2, 2] = c + kz * kz * v
    return out


def rodrigues(w: np.ndarray) -> np.ndarray:
    """Rotation matrices exp([w]x) for rotation vectors w (n, 3) (radians); first order below 1e-12 rad."""
    w = np.asarray(w, float)
    th = np.linalg.norm(w, axis=-1)
    small = th < 1e-12
    axis = np.where(small[..., None], np.array([1.0, 0.0, 0.0]), w / np.where(small, 1.0, th)[..., None])
    out = rot_axis(axis, np.where(small, 0.0, th))
    if np.any(small):
        ws = w[small]
        m = np.broadcast_to(np.eye(3), (len(ws), 3, 3)).copy()
        m[:, 0, 1], m[:, 0, 2], m[:, 1, 2] = -ws[:, 2], ws[:, 1], -ws[:, 0]
        m[:, 1, 0], m[:, 2, 0], m[:, 2, 1] = ws[:, 2], -ws[:, 1], ws[:, 0]
        out[small] = m
    return out


def hinge_rotation(fold_deg: np.ndarray, psi_deg: np.ndarray) -> np.ndarray:
    """Rotation of a joint folded by ``fold`` in plane ``psi``: +X turns toward (0, sin psi, cos psi)."""
    psi = np.radians(np.asarray(psi_deg, float))
    axis = np.stack([np.zeros_like(psi), -np.cos(psi), np.sin(psi)], -1)
    return rot_axis(axis, np.radians(np.asarray(fold_deg, float)))


def fold_and_plane(b_local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fold (deg) and plane rotation psi (deg) of the hinge taking +X to unit vectors ``b_local``."""
    b = np.asarray(b_local, float)
    fold = np.degrees(np.arctan2(np.hypot(b[..., 1], b[..., 2]), b[..., 0]))  # accurate near 0, unlike arccos
    psi = np.degrees(np.arctan2(b[..., 1], b[..., 2]))
    psi = np.where(np.hypot(b[..., 1], b[..., 2]) < 1e-15, 0.0, psi)
    return fold, psi


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """Rotation vectors of rotation matrices (..., 3, 3) (angles below pi)."""
    c = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1) / 2, -1.0, 1.0)
    th = np.arccos(c)
    v = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    s = np.sin(th)
    small = th < 1e-5
    fac = np.where(small, 0.5 + th**2 / 12, th / (2 * np.where(small, 1.0, s)))
    return v * fac[..., None]
