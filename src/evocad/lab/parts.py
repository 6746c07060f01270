"""The predicted activated part as files: a watertight STL of the bodies and a markers CSV.

The part is the layout's rigid skeleton posed: every bar, node arm and joint span as a capped round tube
of the bar diameter, every grid node / curve elbow as a hub disk of the node diameter (axis = the body's
local Z), each a closed shell, so the mesh is watertight (shells touch and overlap, as the printed bodies
do).  World coordinates, millimetres.  Used for ``NAME.final.stl`` (the simulated final state) and by
:mod:`evocad.lab.measure` as the surface a scan is registered and compared against.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["skeleton_mesh", "write_final_stl", "write_markers_csv", "marker_ids", "final_poses"]

TUBE_SIDES = 16


def _tube(p0: np.ndarray, p1: np.ndarray, radius: float, sides: int) -> tuple[np.ndarray, np.ndarray]:
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    z = axis / length
    ref = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(z, ref)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    ang = np.linspace(0.0, 2 * np.pi, sides, endpoint=False)
    ring = radius * (np.cos(ang)[:, None] * x + np.sin(ang)[:, None] * y)
    v = np.vstack([p0 + ring, p1 + ring, p0, p1])
    n = sides
    i = np.arange(n)
    j = (i + 1) % n
    side = np.vstack([np.c_[i, j, n + j], np.c_[i, n + j, n + i]])
    cap0 = np.c_[np.full(n, 2 * n), j, i]
    cap1 = np.c_[np.full(n, 2 * n + 1), n + i, n + j]
    return v, np.vstack([side, cap0, cap1])


def skeleton_mesh(layout: Any, poses: np.ndarray, sides: int = TUBE_SIDES) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (mm) and triangles of the layout's skeleton at body poses ``poses`` (B, 4, 4)."""
    from ..render import _Skeleton  # one definition of the layout's segments (shared with the pictures)

    sk = _Skeleton(layout)
    prof = layout.profile
    r_bar = prof.bar.diameter / 2
    verts, tris, off = [], [], 0
    for p0, p1 in sk.segments(np.asarray(poses, float)):
        if np.linalg.norm(p1 - p0) < 1e-6:
            continue
        v, t = _tube(p0, p1, r_bar, sides)
        verts.append(v)
        tris.append(t + off)
        off += len(v)
    h = prof.bar.diameter / 2
    for i in sk.node_index:
        m = np.asarray(poses[i], float)
        c, z = m[:3, 3], m[:3, 2]
        v, t = _tube(c - h * z, c + h * z, prof.bar.node_diameter / 2, sides * 2)
        verts.append(v)
        tris.append(t + off)
        off += len(v)
    if not verts:
        from ..errors import GeometryError

        raise GeometryError(f"layout {layout.name!r} has no bodies to mesh")
    return np.vstack(verts), np.vstack(tris)


def final_poses(trajectory: Any) -> np.ndarray:
    """The last frame's body poses (B, 4, 4) of a simulated trajectory."""
    return np.asarray(trajectory.poses, float)[-1]


def write_final_stl(trajectory: Any, path: "str | os.PathLike[str]") -> Path:
    """Write the final simulated state's bodies as one binary STL (world coordinates, mm), atomically."""
    from ..export.stl import stl_triangles, write_binary_stl
    from ..outputs import atomic_write

    v, t = skeleton_mesh(trajectory.layout, final_poses(trajectory))
    rec = stl_triangles(v, t)
    return atomic_write(path, lambda tmp: write_binary_stl(tmp, rec, header=f"evocad final state {trajectory.layout.name} (mm)"))


def marker_ids(layout: Any) -> list[str]:
    """Marker ids of a layout's measured points: grid node body ids, or curve vertex indices 0..n-1."""
    if layout.kind == "grid":
        return [str(b) for b in layout.point_bodies]
    return [str(i) for i in range(len(layout.target_points))]


def write_markers_csv(trajectory: Any, path: "str | os.PathLike[str]") -> Path:
    """Write ``id,x,y,z`` (mm) of every grid node or curve vertex in the final simulated state, atomically."""
    from ..outputs import atomic_write_text

    pts = np.asarray(trajectory.positions, float)[-1]
    ids = marker_ids(trajectory.layout)
    if len(ids) != len(pts):
        ids = [str(i) for i in range(len(pts))]
    lines = ["id,x,y,z"] + [f"{i},{p[0]:.6f},{p[1]:.6f},{p[2]:.6f}" for i, p in zip(ids, pts)]
    return atomic_write_text(path, "\n".join(lines) + "\n")
