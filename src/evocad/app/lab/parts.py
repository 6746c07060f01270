"""The predicted activated part as files: a watertight STL of the bodies and a markers CSV.

The part is the layout's rigid skeleton posed: every bar, node arm and joint span as a capped round tube
of the bar diameter, every grid node / curve elbow as a hub disk of the node diameter (axis = the body's
local Z), each a closed shell, so the mesh is watertight (shells touch and overlap, as the printed bodies
do).  World coordinates, millimetres.  Used for ``NAME.final.stl`` (the simulated final state) and by
:mod:`evocad.app.lab.measure` as the surface a scan is registered and compared against.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["skeleton_mesh", "write_final_stl", "write_markers_csv", "marker_ids", "final_poses"]

TUBE_SIDES = 16
SIMPLIFY_MM = 5e-3  # 5 um: far below any printer voxel (30-85 um)


def _manifold() -> Any:
    try:
        import manifold3d
    except ImportError as exc:  # pragma: no cover - depends on the installation
        from ...errors import ExportError

        raise ExportError(f"the predicted part needs manifold3d ({exc}); pip install 'evocad[lab]'") from None
    return manifold3d


def _frame_z(p0: np.ndarray, p1: np.ndarray) -> tuple[np.ndarray, float]:
    """3x4 transform taking +Z (from the origin) onto the segment p0 -> p1, and the segment length."""
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    z = axis / length
    ref = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(z, ref)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z, p0]), length


def skeleton_mesh(layout: Any, poses: np.ndarray, sides: int = TUBE_SIDES) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (mm) and triangles of the layout's skeleton at body poses ``poses`` (B, 4, 4): the union
    (one closed, watertight surface per connected part) of a tube of the bar diameter along every bar,
    arm and joint span and a hub disk of the node diameter at every node."""
    from ...errors import GeometryError
    from ...render import Skeleton  # one definition of the layout's segments (shared with the pictures)

    mf = _manifold()
    sk = Skeleton(layout)
    prof = layout.profile
    solids = []
    for p0, p1 in sk.segments(np.asarray(poses, float)):
        if np.linalg.norm(p1 - p0) < 1e-6:
            continue
        m, length = _frame_z(p0, p1)
        solids.append(mf.Manifold.cylinder(length, prof.bar.diameter / 2, prof.bar.diameter / 2, sides).transform(m))
    h = prof.bar.diameter / 2
    for i in sk.node_index:
        pose = np.asarray(poses[i], float)
        c, z = pose[:3, 3], pose[:3, 2]
        m, length = _frame_z(c - h * z, c + h * z)
        r = prof.bar.node_diameter / 2
        solids.append(mf.Manifold.cylinder(length, r, r, 2 * sides).transform(m))
    if not solids:
        raise GeometryError(f"layout {layout.name!r} has no bodies to mesh")
    # features below a few micrometres (slivers where tubes meet) would collapse in an STL's float32 corners
    part = mf.Manifold.batch_boolean(solids, mf.OpType.Add).simplify(SIMPLIFY_MM)
    mesh = part.to_mesh64() if hasattr(part, "to_mesh64") else part.to_mesh()
    v = np.asarray(mesh.vert_properties, float)[:, :3]
    t = np.asarray(mesh.tri_verts, np.int64)
    if len(t) == 0:
        raise GeometryError(f"the union of layout {layout.name!r}'s bodies is empty")
    return v, t


def final_poses(trajectory: Any) -> np.ndarray:
    """The last frame's body poses (B, 4, 4) of a simulated trajectory."""
    return np.asarray(trajectory.poses, float)[-1]


def write_final_stl(trajectory: Any, path: "str | os.PathLike[str]") -> Path:
    """Write the final simulated state's bodies as one binary STL (world coordinates, mm), atomically."""
    from ...export.stl import stl_triangles, write_binary_stl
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
