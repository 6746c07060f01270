"""The joint transform ``X(f)`` of every joint kind: one implementation, vectorized over joints.

A joint's local frame: origin on its attachment face, +X along the joint away from the attachment, +Z the
reference normal (the print normal as printed).  ``X`` maps that start frame to the frame of the far
attachment face (mm, degrees):

* **fold** (disk-stopped arc hinge, :mod:`evocad.primitives.fold`): ``K`` gaps of width ``g`` between
  ``K + 1`` stopper disks of thickness ``d``; each gap's bilayer bends with uniform curvature about a
  bending line at ``z = delta`` (the calibrated offset) by ``theta = phi / K``.  In the prototype frame
  the far flange's start is ``T_end(phi)`` (the product of the ``K`` gap transforms), and in the joint's
  frame, turned by ``psi`` about the bar axis (its fold-plane rotation, +180 deg for ``direction = -1``)::

      X = Rx(-psi) T_end(phi) Rx(psi) Trans(l),      l = (K + 1) d + K g

  whose rotation is a hinge about ``Rx(-psi)(-Y)``: +X turns toward ``n(psi) = (0, sin psi, cos psi)``.
  At activation fraction ``f`` the fold is ``phi = printed + f (final - printed)``.
* **stretch** (linear or ring primitive): ``Trans(length + f * extension)`` along +X.
* **fixed** (a rigid connection, or a fold too small to print): the identity.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Sequence

import numpy as np

from .frames import homogeneous, rx, ry_neg, tx4

__all__ = ["JointSet", "JointKind", "fold_length", "effective_plane", "fold_at", "arc_offsets",
           "fold_segment_transforms", "fold_end_transform", "fold_vertex_distance", "fold_transform",
           "stretch_transform", "joint_transform"]

JointKind = Literal["fold", "stretch", "fixed"]


def fold_length(gap: "float | np.ndarray", thickness: float, gaps: int) -> "float | np.ndarray":
    """Fold joint length along its axis, flange face to flange face, as if straight (mm)."""
    return (gaps + 1) * thickness + gaps * gap


def effective_plane(plane_rotation: "float | np.ndarray", direction: "int | np.ndarray") -> "float | np.ndarray":
    """The prototype's rotation about the bar axis (deg in [0, 360)): ``direction = -1`` (material order
    swapped) folds the other way, which is the same prototype turned by a further 180 degrees."""
    return (np.asarray(plane_rotation, float) + np.where(np.asarray(direction) < 0, 180.0, 0.0)) % 360.0


def fold_at(printed: "float | np.ndarray", final: "float | np.ndarray", fraction: float) -> "float | np.ndarray":
    """Signed fold (deg) at activation ``fraction``: from the printed fold to the final one."""
    return printed + fraction * (final - printed)


def arc_offsets(g: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rho sin theta, rho (1 - cos theta)) for rho = g / theta, stable as theta -> 0 (mm)."""
    small = np.abs(theta) < 1e-6
    th = np.where(small, 1.0, theta)
    ax = np.where(small, g * (1 - theta**2 / 6), g * np.sin(th) / th)
    az = np.where(small, g * theta / 2, g * (1 - np.cos(th)) / th)
    return ax, az


def fold_segment_transforms(gap: "float | np.ndarray", offset: "float | np.ndarray", thickness: float, gaps: int,
                            fold_deg: "float | np.ndarray") -> np.ndarray:
    """(..., K + 1, 4, 4) transforms (prototype frame, mm) of the ``K + 1`` rigid segments (stopper disks)
    of fold joints at signed folds ``fold_deg``; segment 0 is the identity.

    Gap ``j`` starts at ``s_j = d + j (g + d)`` and moves what follows by
    ``Trans(s_j, 0, delta) . Arc(g, theta) . Trans(-(s_j + g), 0, -delta)``.
    """
    g, zb, fold = np.broadcast_arrays(np.asarray(gap, float), np.asarray(offset, float), np.asarray(fold_deg, float))
    theta = np.radians(fold) / gaps
    rot = ry_neg(theta)
    ax, az = arc_offsets(g, theta)
    zero = np.zeros_like(g)
    out = np.empty(g.shape + (gaps + 1, 4, 4))
    out[..., 0, :, :] = np.eye(4)
    for j in range(gaps):
        sj = thickness + j * (g + thickness)
        pre = np.stack([-(sj + g), zero, -zb], -1)
        t = homogeneous(rot, np.stack([sj, zero, zb], -1) + np.einsum("...ij,...j->...i", rot, pre)
                        + np.stack([ax, zero, az], -1))
        out[..., j + 1, :, :] = out[..., j, :, :] @ t
    return out


def fold_end_transform(gap: "float | np.ndarray", offset: "float | np.ndarray", thickness: float, gaps: int,
                       fold_deg: "float | np.ndarray") -> np.ndarray:
    """(..., 4, 4) start -> far-flange-start transforms (prototype frame, before the plane rotation) of
    fold joints at ``fold_deg``; the far flange face is at +X ``thickness`` from there."""
    return fold_segment_transforms(gap, offset, thickness, gaps, fold_deg)[..., -1, :, :]


def fold_vertex_distance(gap: "float | np.ndarray", offset: "float | np.ndarray", thickness: float, gaps: int,
                         fold_deg: "float | np.ndarray") -> "float | np.ndarray":
    """Distance (mm) from each flange face to the joint's virtual vertex (where the two bar axes meet) at
    ``fold_deg``; half the length when straight.  The joint is symmetric: the same at both ends."""
    g = np.asarray(gap, float)
    fold = np.asarray(fold_deg, float)
    length = fold_length(g, thickness, gaps)
    t = fold_end_transform(g, offset, thickness, gaps, fold)
    g_b, length_b = np.broadcast_arrays(g, length)
    p = np.einsum("...ij,...j->...i", t[..., :3, :3], np.stack([length_b, np.zeros_like(g_b), np.zeros_like(g_b)], -1)) \
        + t[..., :3, 3]
    phi = np.radians(fold)
    small = np.abs(phi) < 1e-7
    sp = np.where(small, 1.0, np.sin(phi))
    out = np.where(small, length / 2, p[..., 0] + (-p[..., 2] / sp) * np.cos(phi))
    return float(out) if out.ndim == 0 else out


def fold_transform(gap: "float | np.ndarray", offset: "float | np.ndarray", thickness: float, gaps: int,
                   fold_deg: "float | np.ndarray", psi_deg: "float | np.ndarray") -> np.ndarray:
    """``X = Rx(-psi) T_end(fold) Rx(psi) Trans(l)`` (..., 4, 4): a fold joint's start face -> far face."""
    g, off, fold, psi = np.broadcast_arrays(*(np.asarray(v, float) for v in (gap, offset, fold_deg, psi_deg)))
    t = fold_end_transform(g, off, thickness, gaps, fold)
    return homogeneous(rx(-psi)) @ t @ homogeneous(rx(psi)) @ tx4(fold_length(g, thickness, gaps))


def stretch_transform(length: "float | np.ndarray", extension: "float | np.ndarray" = 0.0,
                      fraction: float = 0.0) -> np.ndarray:
    """A stretch primitive's start face -> end face: ``Trans(length + fraction * extension)`` (mm)."""
    return tx4(np.asarray(length, float) + fraction * np.asarray(extension, float))


@dataclass(frozen=True)
class JointSet:
    """The kinematic parameters of many joints, as arrays (mm, degrees), for vectorized ``X(f)``.

    ``kind`` per joint (``fold`` / ``stretch`` / ``fixed``).  Fold entries use ``gap``, ``offset``, ``psi``
    (:func:`effective_plane`), ``fold_printed`` and ``fold_final``; stretch entries ``length`` and
    ``extension``; the other entries of each array are ignored.  ``thickness`` and ``gaps`` are the
    stopper thickness and gap count shared by every fold joint.
    """

    kind: np.ndarray
    thickness: float
    gaps: int
    gap: np.ndarray
    offset: np.ndarray
    psi: np.ndarray
    fold_printed: np.ndarray
    fold_final: np.ndarray
    length: np.ndarray
    extension: np.ndarray

    @classmethod
    def from_rows(cls, rows: Sequence[dict], thickness: float, gaps: int) -> "JointSet":
        """From one dict per joint holding ``kind`` and that kind's fields (missing fields are 0)."""
        def col(name: str) -> np.ndarray:
            return np.array([float(r.get(name, 0.0)) for r in rows], float)

        return cls(np.array([r["kind"] for r in rows], dtype=object), float(thickness), int(gaps), col("gap"),
                   col("offset"), col("psi"), col("fold_printed"), col("fold_final"), col("length"), col("extension"))

    def __len__(self) -> int:
        return len(self.kind)

    def folds(self, fraction: float) -> np.ndarray:
        """Signed fold (deg) of every joint at ``fraction`` (0 for non-fold joints)."""
        return np.where(self.kind == "fold", fold_at(self.fold_printed, self.fold_final, fraction), 0.0)

    def transforms(self, fraction: float) -> np.ndarray:
        """``X(f)`` of every joint (n, 4, 4)."""
        out = np.broadcast_to(np.eye(4), (len(self), 4, 4)).copy()
        k = np.flatnonzero(self.kind == "fold")
        if k.size:
            out[k] = fold_transform(self.gap[k], self.offset[k], self.thickness, self.gaps,
                                    fold_at(self.fold_printed[k], self.fold_final[k], fraction), self.psi[k])
        s = np.flatnonzero(self.kind == "stretch")
        if s.size:
            out[s, 0, 3] = self.length[s] + fraction * self.extension[s]
        return out

    def vertex_distances(self, fraction: float) -> np.ndarray:
        """Flange face to virtual vertex (mm) of every fold joint at ``fraction`` (0 for the others)."""
        out = np.zeros(len(self))
        k = np.flatnonzero(self.kind == "fold")
        if k.size:
            out[k] = fold_vertex_distance(self.gap[k], self.offset[k], self.thickness, self.gaps,
                                          fold_at(self.fold_printed[k], self.fold_final[k], fraction))
        return out


def joint_transform(kind: JointKind, fraction: float = 0.0, *, gap: float = 0.0, offset: float = 0.0,
                    thickness: float = 0.0, gaps: int = 1, psi: float = 0.0, fold_printed: float = 0.0,
                    fold_final: float = 0.0, length: float = 0.0, extension: float = 0.0) -> np.ndarray:
    """``X(f)`` (4, 4) of one joint: the scalar convenience of :class:`JointSet`."""
    row = dict(kind=kind, gap=gap, offset=offset, psi=psi, fold_printed=fold_printed, fold_final=fold_final,
               length=length, extension=extension)
    return JointSet.from_rows([row], thickness, gaps).transforms(fraction)[0]
