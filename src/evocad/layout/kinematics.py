"""Vectorized kinematics of fold joints, and small rotation helpers (mm, degrees).

A joint's local frame: origin on its attachment face, +X along the joint away from the attachment, +Z the
reference normal (the print normal as printed).  A joint folded by ``phi`` in plane ``psi`` maps its start
frame to its far flange frame by ``Rx(-psi) T_end(phi) Rx(psi) Trans(l)`` (see
:mod:`evocad.primitives.fold`), whose rotation is a hinge about ``Rx(-psi)(-Y)``: +X turns toward
``n(psi) = (0, sin psi, cos psi)``.
"""

from __future__ import annotations


import numpy as np

from ..profile import Profile

__all__ = [
    "tx4",
    "rx4",
    "rz4",
    "pose4",
    "ideal_gap",
    "joint_transforms",
    "vertex_distances",
    "hinge_rotation",
    "fold_and_plane",
    "rot_axis",
    "rx",
    "rz",
]


def tx4(x: float) -> np.ndarray:
    """4x4 translation by ``x`` mm along +X."""
    m = np.eye(4)
    m[0, 3] = x
    return m


def rx4(deg: float) -> np.ndarray:
    """4x4 rotation about +X by ``deg``."""
    m = np.eye(4)
    m[:3, :3] = rx(deg)
    return m


def rz4(deg: float) -> np.ndarray:
    """4x4 rotation about +Z by ``deg``."""
    m = np.eye(4)
    m[:3, :3] = rz(deg)
    return m


def pose4(r: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4x4 pose from a rotation matrix and a translation (mm)."""
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = t
    return m


def rx(deg: "float | np.ndarray") -> np.ndarray:
    a = np.radians(np.asarray(deg, float))
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    out[..., 0, 0] = 1
    out[..., 1, 1] = c
    out[..., 1, 2] = -s
    out[..., 2, 1] = s
    out[..., 2, 2] = c
    return out


def rz(deg: "float | np.ndarray") -> np.ndarray:
    a = np.radians(np.asarray(deg, float))
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    out[..., 2, 2] = 1
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    return out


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


def ideal_gap(profile: Profile, fold_deg: np.ndarray, column: str = "real") -> np.ndarray:
    """Stopper distance (mm, continuous) of the profile's calibration joint that stops at ``fold``."""
    phi = np.asarray(fold_deg, float)
    angle = 180.0 - phi
    amin, amax = profile.fold_range(column)  # type: ignore[arg-type]
    lo, hi = profile.fold_distance_range()
    off_lo, off_hi = profile._offset_at_ends(column)
    c0 = profile.fold.nominal_contact_radius
    k = profile.fold.gaps
    g = np.where(angle > amax, np.radians(phi) * (c0 - off_lo) / k, np.radians(phi) * (c0 - off_hi) / k)
    inside = (angle >= amin) & (angle <= amax)
    if np.any(inside):
        f = profile._pchip[column]
        df = f.derivative()
        d = profile.fold.distance
        a = profile.fold.angle[column]
        target = angle[inside]
        x = np.interp(target, a[::-1], d[::-1])
        for _ in range(30):
            step = (f(x) - target) / df(x)
            x = np.clip(x - step, lo, hi)
            if np.all(np.abs(step) < 1e-15):
                break
        g = g.copy()
        g[inside] = x
    return np.where(phi <= 0, 0.0, g)


def _arc(g: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    small = np.abs(theta) < 1e-6
    th = np.where(small, 1.0, theta)
    ax = np.where(small, g * (1 - theta**2 / 6), g * np.sin(th) / th)
    az = np.where(small, g * theta / 2, g * (1 - np.cos(th)) / th)
    return ax, az


def joint_transforms(gap: np.ndarray, diameter: np.ndarray, offset: np.ndarray, thickness: float, gaps: int,
                     fold_deg: np.ndarray) -> np.ndarray:
    """(n, 4, 4) start -> far-flange-start transforms (prototype frame, before the plane rotation) of
    joints with these parameters at ``fold``; the far flange face is at +X ``thickness`` from there."""
    g = np.asarray(gap, float)
    zb = np.broadcast_to(np.asarray(offset, float), g.shape)
    theta = np.radians(np.asarray(fold_deg, float)) / gaps
    c, s = np.cos(theta), np.sin(theta)
    rot = np.zeros(g.shape + (3, 3))
    rot[..., 0, 0] = c
    rot[..., 0, 2] = -s
    rot[..., 1, 1] = 1
    rot[..., 2, 0] = s
    rot[..., 2, 2] = c
    ax, az = _arc(g, theta)
    out = np.broadcast_to(np.eye(4), g.shape + (4, 4)).copy()
    for j in range(gaps):
        sj = thickness + j * (g + thickness)
        t = np.broadcast_to(np.eye(4), g.shape + (4, 4)).copy()
        t[..., :3, :3] = rot
        pre = np.stack([-(sj + g), np.zeros_like(g), -zb], -1)
        t[..., :3, 3] = np.stack([sj, np.zeros_like(g), zb], -1) + np.einsum("...ij,...j->...i", rot, pre) + \
            np.stack([ax, np.zeros_like(g), az], -1)
        out = out @ t
    return out


def vertex_distances(gap: np.ndarray, diameter: np.ndarray, offset: np.ndarray, thickness: float, gaps: int,
                     fold_deg: np.ndarray) -> np.ndarray:
    """Distance (mm) from each flange face to the joint's virtual vertex at ``fold`` (vectorized)."""
    g = np.asarray(gap, float)
    length = (gaps + 1) * thickness + gaps * g
    t = joint_transforms(g, diameter, offset, thickness, gaps, fold_deg)
    p = np.einsum("...ij,...j->...i", t[..., :3, :3], np.stack([length, np.zeros_like(g), np.zeros_like(g)], -1)) + t[..., :3, 3]
    phi = np.radians(np.asarray(fold_deg, float))
    small = np.abs(phi) < 1e-7
    sp = np.where(small, 1.0, np.sin(phi))
    sdist = -p[..., 2] / sp
    out = p[..., 0] + sdist * np.cos(phi)
    return np.where(small, length / 2, out)


def ideal_offset(profile: Profile, gap: np.ndarray, column: str = "real") -> np.ndarray:
    """Calibrated bending-line shift (mm) at stopper distances ``gap`` (vectorized
    :meth:`Profile.fold_offset`)."""
    g = np.asarray(gap, float)
    lo, hi = profile.fold_distance_range()
    off_lo, off_hi = profile._offset_at_ends(column)
    c0 = profile.fold.nominal_contact_radius
    out = np.where(g < lo, off_lo, off_hi).astype(float)
    inside = (g >= lo) & (g <= hi)
    if np.any(inside):
        phi = np.radians(180.0 - profile._pchip[column](g[inside]))
        out = out.copy()
        out[inside] = c0 - profile.fold.gaps * g[inside] / phi
    return out
