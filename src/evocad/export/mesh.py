"""Tessellation shared by the mesh exporters (3MF, STL): one watertight triangle mesh per solid.

:func:`mesh_solid` meshes a B-rep solid with OCCT's ``BRepMesh_IncrementalMesh`` using an *absolute*
linear deflection in millimetres (and an angular deflection in radians), after clearing any triangulation
already stored on the shape (``BRepMesh`` never coarsens an existing mesh, so without the clean the output
would depend on who meshed the shape before).  The per-face triangulations are stitched into one mesh:
vertices that coincide within :data:`WELD_TOLERANCE` are merged, so faces share their edge nodes and the
shell is closed; triangles of reversed faces are flipped, so every triangle is wound counter-clockwise
seen from outside (outward normals).

Results are cached per solid object and tolerances; the cache holds the solid only weakly.  Solids that
came from the prototype cache (:mod:`evocad.prototype_cache`) also have their meshes cached on disk,
keyed by the solid's content, so a later run reads them instead of meshing.  Coordinates
are the solid's own (its ``TopoDS`` location included), in millimetres.
"""

from __future__ import annotations

import math
import threading
import weakref
from typing import Any, NamedTuple

import numpy as np

from ..errors import GeometryError, ParameterError
from ..model import trsf_matrix

__all__ = ["mesh_solid", "MeshData", "WELD_TOLERANCE", "clear_mesh_cache", "transform_points", "closed_edges",
           "triangle_corners", "face_normals"]

#: Vertices closer than this (mm) are merged when the face meshes are stitched.  Far below any printable
#: feature (the printer's voxel is ~0.04 mm) and far above OCCT's round-off on shared edge nodes.
WELD_TOLERANCE = 1e-6


class MeshData(NamedTuple):
    """A welded triangle mesh: ``vertices`` float64 (n, 3) in mm and ``triangles`` int64 (m, 3)."""

    vertices: np.ndarray
    triangles: np.ndarray


_CACHE: dict[tuple[int, float, float], tuple[Any, MeshData]] = {}
_LOCK = threading.RLock()


def clear_mesh_cache() -> None:
    """Forget every cached mesh."""
    with _LOCK:
        _CACHE.clear()


def _check_tol(name: str, value: Any, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ParameterError(name, value, f"must be a number ({unit})")
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise ParameterError(name, v, f"must be a finite number > 0 ({unit})")
    return v


def _topods(solid: Any):
    from OCP.TopoDS import TopoDS_Shape

    shape = getattr(solid, "wrapped", solid)
    if not isinstance(shape, TopoDS_Shape) or shape.IsNull():
        raise GeometryError(f"cannot mesh {type(solid).__name__}: not a (non-null) shape")
    return shape


def _ref(solid: Any):
    """A weak reference when possible (build123d shapes), else the object itself."""
    try:
        return weakref.ref(solid, lambda _r, k=id(solid): _drop(k))
    except TypeError:
        return solid


def _drop(key_id: int) -> None:
    with _LOCK:
        for k in [k for k in _CACHE if k[0] == key_id]:
            del _CACHE[k]


def _alive(ref: Any) -> Any:
    return ref() if isinstance(ref, weakref.ref) else ref


def mesh_solid(solid: Any, tolerance: float = 0.01, angular_tolerance: float = 0.2) -> MeshData:
    """Watertight, outward-oriented triangle mesh of a solid.

    ``solid`` is a build123d shape (or a raw ``TopoDS_Shape``).  ``tolerance`` is the absolute linear
    deflection in mm (the largest distance between the mesh and the true surface), ``angular_tolerance``
    the angular deflection in radians.  Returns ``(vertices, triangles)``: float64 (n, 3) coordinates in mm
    in the solid's own frame and int64 (m, 3) vertex indices, counter-clockwise seen from outside.  Both
    arrays are read-only (they are cached and shared).

    Raises :class:`~evocad.errors.GeometryError` if OCCT produces no triangulation for a face.
    """
    tol = _check_tol("tolerance", tolerance, "mm")
    atol = _check_tol("angular_tolerance", angular_tolerance, "radians")
    key = (id(solid), tol, atol)
    with _LOCK:
        hit = _CACHE.get(key)
        if hit is not None and _alive(hit[0]) is solid:
            return hit[1]
    from ..prototype_cache import load_mesh, store_mesh

    stored = load_mesh(solid, tol, atol, WELD_TOLERANCE)
    if stored is not None:
        data = MeshData(*stored)
    else:
        data = _tessellate(_topods(solid), tol, atol)
        store_mesh(solid, tol, atol, WELD_TOLERANCE, data.vertices, data.triangles)
    with _LOCK:
        _CACHE[key] = (_ref(solid), data)
    return data


def _tessellate(shape: Any, tol: float, atol: float) -> MeshData:
    from OCP.BRep import BRep_Tool
    from OCP.BRepMesh import BRepMesh_IncrementalMesh
    from OCP.BRepTools import BRepTools
    from OCP.TopAbs import TopAbs_FACE, TopAbs_REVERSED
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopLoc import TopLoc_Location
    from OCP.TopoDS import TopoDS

    BRepTools.Clean_s(shape)
    mesher = BRepMesh_IncrementalMesh(shape, tol, False, atol, False)
    if not mesher.IsDone():
        raise GeometryError("BRepMesh_IncrementalMesh failed")

    points: list[np.ndarray] = []
    tris: list[np.ndarray] = []
    offset = 0
    exp = TopExp_Explorer(shape, TopAbs_FACE)
    while exp.More():
        face = TopoDS.Face_s(exp.Current())
        exp.Next()
        loc = TopLoc_Location()
        tri = BRep_Tool.Triangulation_s(face, loc)
        if tri is None:
            raise GeometryError("a face has no triangulation after meshing (degenerate face?)")
        n = tri.NbNodes()
        m = tri.NbTriangles()
        if n == 0 or m == 0:
            continue
        xyz = np.empty((n, 3))
        for i in range(n):
            p = tri.Node(i + 1)
            xyz[i] = (p.X(), p.Y(), p.Z())
        if not loc.IsIdentity():
            xyz = transform_points(trsf_matrix(loc.Transformation()), xyz)
        ijk = np.empty((m, 3), dtype=np.int64)
        for i in range(m):
            ijk[i] = tri.Triangle(i + 1).Get()
        ijk -= 1
        if face.Orientation() == TopAbs_REVERSED:
            ijk = ijk[:, ::-1]
        points.append(xyz)
        tris.append(ijk + offset)
        offset += n
    # the faces' triangulations off the shape again: OCCT keeps them on the (shared, long-lived) prototype
    # solids otherwise, 30x30 grid: 39 MiB held through the rest of a build (the mesh is in MeshData now)
    BRepTools.Clean_s(shape)
    if not points:
        raise GeometryError("the shape has no faces to mesh")
    vertices = np.concatenate(points)
    triangles = np.concatenate(tris)
    vertices, triangles = _weld(vertices, triangles, WELD_TOLERANCE)
    vertices.setflags(write=False)
    triangles.setflags(write=False)
    return MeshData(vertices, triangles)


def _weld(vertices: np.ndarray, triangles: np.ndarray, eps: float) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices closer than ``eps`` (transitively), drop collapsed triangles and unused vertices."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(vertices)
    pairs = cKDTree(vertices).query_pairs(eps, output_type="ndarray")
    if len(pairs):
        g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        _, label = connected_components(g, directed=False)
    else:
        label = np.arange(n)
    # representative = first vertex of each group, groups numbered in order of first appearance
    _, first, inverse = np.unique(label, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    new_index = rank[inverse]
    new_vertices = vertices[first[order]]
    t = new_index[triangles]
    keep = (t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 0] != t[:, 2])
    t = t[keep]
    used = np.zeros(len(new_vertices), dtype=bool)
    used[t.ravel()] = True
    if not used.all():
        remap = np.cumsum(used) - 1
        t = remap[t]
        new_vertices = new_vertices[used]
    return np.ascontiguousarray(new_vertices, dtype=np.float64), np.ascontiguousarray(t, dtype=np.int64)


def triangle_corners(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """The corners (m, 3, 3; float64, mm) of an indexed mesh's triangles."""
    return np.asarray(vertices, dtype=np.float64)[np.asarray(triangles, dtype=np.int64)]


def face_normals(corners: np.ndarray) -> np.ndarray:
    """Unit normals (m, 3) of triangles given by their corners (outward for counter-clockwise ones seen
    from outside); zero for a degenerate triangle."""
    n = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def transform_points(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 homogeneous transform (mm) to (n, 3) points."""
    m = np.asarray(matrix, dtype=float)
    return points @ m[:3, :3].T + m[:3, 3]


def closed_edges(triangles: np.ndarray) -> bool:
    """True if every directed edge appears exactly once and its reverse exactly once (closed, oriented)."""
    t = np.asarray(triangles, dtype=np.int64)
    if len(t) == 0:
        return False
    e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    n = int(t.max()) + 1
    code = e[:, 0] * n + e[:, 1]
    rev = e[:, 1] * n + e[:, 0]
    uniq, counts = np.unique(code, return_counts=True)
    if (counts != 1).any():
        return False
    return bool(np.isin(rev, uniq, assume_unique=False).all())
