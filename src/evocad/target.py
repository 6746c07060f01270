"""Targets: the shape a printed part must become.

* :class:`SurfaceTarget` - a height field ``z = h(x, y)`` (mm) over the print plane, from a whitelisted
  expression or from a triangle mesh file (OBJ/STL/PLY via trimesh).  A mesh is moved into its own frame
  (centroid at the origin, mean normal along +Z) and interpolated with a C1 Clough-Tocher surface; it must
  be a height field over its mean plane (every face seen from above).
* :class:`CurveTarget` - a target polyline (2D or 3D) and the initial (printed) polyline, flat in XY.
* :class:`FlatGrid` - the flat (printed) grid a surface target is made from, and :data:`METHODS`, the
  names of the alignment methods that map it onto the surface (implemented in :mod:`evocad.align`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from .errors import DesignError
from .expr import Expression

__all__ = ["SurfaceTarget", "CurveTarget", "FlatGrid", "METHODS", "load_mesh"]

#: surface alignment methods (see :func:`evocad.align.align_surface`)
METHODS = ("sectional", "conformal", "length")


def load_mesh(path: "str | os.PathLike[str]", key: str = "target.mesh"):
    """Read a triangle mesh with trimesh; any failure is a :class:`DesignError` naming the file."""
    import trimesh

    p = Path(path)
    if not p.is_file():
        raise DesignError(f"mesh file not found: {p}", key=key)
    if p.suffix.lower() not in (".obj", ".stl", ".ply", ".off", ".glb", ".gltf"):
        raise DesignError(f"mesh {p.name}: unsupported format {p.suffix!r}; use OBJ, STL or PLY", key=key)
    try:
        m = trimesh.load(str(p), force="mesh", process=True)
    except Exception as exc:  # trimesh raises many kinds on corrupt files
        raise DesignError(f"cannot read mesh {p.name}: {type(exc).__name__}: {exc}", key=key) from None
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0 or len(m.vertices) < 3:
        raise DesignError(f"mesh {p.name} holds no triangles", key=key)
    if not np.all(np.isfinite(m.vertices)):
        raise DesignError(f"mesh {p.name} has non-finite vertex coordinates", key=key)
    if m.area <= 0:
        raise DesignError(f"mesh {p.name} has zero area", key=key)
    return m


@dataclass
class SurfaceTarget:
    """A height-field target surface ``z = h(x, y)`` in mm.

    ``height`` evaluates arrays; ``gradient`` returns (dh/dx, dh/dy).  ``source`` describes where it came
    from (for reports); ``domain`` (xmin, xmax, ymin, ymax) limits where ``h`` is defined (``None``:
    everywhere).
    """

    height_fn: Callable[[np.ndarray, np.ndarray], np.ndarray]
    source: str
    domain: tuple[float, float, float, float] | None = None
    frame: np.ndarray = field(default_factory=lambda: np.eye(4))  # target frame -> original coordinates
    mesh_source: Any = None  # the trimesh in target frame, for mesh targets
    gradient_fn: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None

    # ---- construction ------------------------------------------------------------------------------

    @classmethod
    def from_expression(cls, expr: Expression, size: tuple[float, float]) -> "SurfaceTarget":
        W, H = size
        return cls(lambda x, y: expr(x, y, W, H), f"z = {expr.source}")

    @classmethod
    def from_mesh(cls, mesh, name: str = "mesh", key: str = "target.mesh") -> "SurfaceTarget":
        from scipy.interpolate import CloughTocher2DInterpolator

        v = np.asarray(mesh.vertices, float)
        f = np.asarray(mesh.faces)
        fn = np.asarray(mesh.face_normals, float)
        areas = np.asarray(mesh.area_faces, float)
        n = (fn * areas[:, None]).sum(0)
        if np.linalg.norm(n) < 1e-12:
            raise DesignError(f"mesh {name}: its area-weighted mean normal is zero (a closed or inconsistently oriented "
                              "mesh); give an open surface patch that can be seen whole from one side", key=key)
        n /= np.linalg.norm(n)
        c = (mesh.triangles_center * areas[:, None]).sum(0) / areas.sum()
        # frame: z along the mean normal; x along the file's X axis projected onto the mean plane
        ref = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
        ex = ref - n * np.dot(ref, n)
        ex /= np.linalg.norm(ex)
        ey = np.cross(n, ex)
        rot = np.stack([ex, ey, n], axis=1)  # columns: target-frame axes in original coords
        local = (v - c) @ rot
        # in-plane: centre on the bounding box middle of the projection
        mid = np.array([(local[:, 0].max() + local[:, 0].min()) / 2, (local[:, 1].max() + local[:, 1].min()) / 2, 0.0])
        local -= mid
        c = c + rot @ mid
        fl = (fn @ rot)
        if np.any(fl[:, 2] <= 1e-9):
            bad = int(np.sum(fl[:, 2] <= 1e-9))
            raise DesignError(
                f"mesh {name}: not a height field over its mean plane ({bad} of {len(f)} faces face sideways or down); "
                "give a surface patch that can be seen whole from one side", key=key)
        interp = CloughTocher2DInterpolator(local[:, :2], local[:, 2])
        frame = np.eye(4)
        frame[:3, :3] = rot
        frame[:3, 3] = c
        import trimesh

        tm = trimesh.Trimesh(local, f, process=False)

        def height(x: np.ndarray, y: np.ndarray) -> np.ndarray:
            xb, yb = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
            z = np.asarray(interp(np.stack([xb.ravel(), yb.ravel()], -1)), float)
            return z.reshape(xb.shape)

        dom = (float(local[:, 0].min()), float(local[:, 0].max()), float(local[:, 1].min()), float(local[:, 1].max()))
        return cls(height, f"mesh {name}", dom, frame, tm)

    # ---- evaluation --------------------------------------------------------------------------------

    def height(self, x: "np.ndarray | float", y: "np.ndarray | float") -> np.ndarray:
        return np.asarray(self.height_fn(np.asarray(x, float), np.asarray(y, float)), float)

    def gradient(self, x: "np.ndarray | float", y: "np.ndarray | float", h: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:
        """(dh/dx, dh/dy) by central differences (step ``h`` mm)."""
        if self.gradient_fn is not None:
            return self.gradient_fn(x, y)
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        gx = (self.height(x + h, y) - self.height(x - h, y)) / (2 * h)
        gy = (self.height(x, y + h) - self.height(x, y - h)) / (2 * h)
        return gx, gy

    def point(self, x: "np.ndarray | float", y: "np.ndarray | float") -> np.ndarray:
        """3D points (..., 3) on the surface above (x, y)."""
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        x, y = np.broadcast_arrays(x, y)
        return np.stack([x, y, self.height(x, y)], -1)

    def normal(self, x: "np.ndarray | float", y: "np.ndarray | float") -> np.ndarray:
        """Unit upward normals (..., 3)."""
        gx, gy = self.gradient(x, y)
        n = np.stack([-gx, -gy, np.ones_like(gx)], -1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    def closest(self, points: np.ndarray, iterations: int = 30) -> tuple[np.ndarray, np.ndarray]:
        """Closest surface points (n, 3) and distances (n,) for query points (n, 3), by Gauss-Newton on
        the surface coordinates (x, y) from the points' own (x, y)."""
        q = np.asarray(points, float).reshape(-1, 3)
        x, y = q[:, 0].copy(), q[:, 1].copy()
        for _ in range(iterations):
            h = self.height(x, y)
            gx, gy = self.gradient(x, y)
            r0, r1, r2 = x - q[:, 0], y - q[:, 1], h - q[:, 2]
            a11, a12, a22 = 1 + gx * gx, gx * gy, 1 + gy * gy
            b1, b2 = r0 + gx * r2, r1 + gy * r2
            det = a11 * a22 - a12 * a12
            dx = -(a22 * b1 - a12 * b2) / det
            dy = -(a11 * b2 - a12 * b1) / det
            x, y = x + dx, y + dy
            if np.nanmax(np.abs(np.concatenate([dx, dy]))) < 1e-12:
                break
        c = self.point(x, y)
        return c, np.linalg.norm(c - q, axis=1)

    def check_defined(self, x: np.ndarray, y: np.ndarray, what: str, key: str = "target") -> None:
        z = self.height(x, y)
        if not np.all(np.isfinite(z)):
            i = int(np.flatnonzero(~np.isfinite(np.ravel(z)))[0])
            xi, yi = float(np.ravel(x)[i]), float(np.ravel(y)[i])
            where = "outside the mesh" if self.domain is not None else "not finite"
            raise DesignError(f"the surface is {where} at ({xi:.4g}, {yi:.4g}) mm, needed for {what}", key=key)

    def triangulate(self, extent: tuple[float, float, float, float], n: int = 80):
        """A trimesh of the surface over ``extent`` (xmin, xmax, ymin, ymax) with about n x n vertices."""
        import trimesh

        x0, x1, y0, y1 = extent
        nx = max(4, int(n))
        ny = max(4, int(round(n * (y1 - y0) / max(x1 - x0, 1e-9))))
        xs = np.linspace(x0, x1, nx + 1)
        ys = np.linspace(y0, y1, ny + 1)
        X, Y = np.meshgrid(xs, ys)
        P = self.point(X, Y).reshape(-1, 3)
        ids = np.arange((nx + 1) * (ny + 1)).reshape(ny + 1, nx + 1)
        a, b, c, d = ids[:-1, :-1], ids[:-1, 1:], ids[1:, 1:], ids[1:, :-1]
        faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
        ok = np.all(np.isfinite(P), axis=1)
        if not ok.all():
            keep = ok[faces].all(axis=1)
            faces = faces[keep]
        m = trimesh.Trimesh(np.where(ok[:, None], P, 0.0), faces, process=False)
        m.remove_unreferenced_vertices()
        return m


@dataclass
class CurveTarget:
    """A target polyline and the initial (printed, flat) polyline, both (n, 3) in mm."""

    target: np.ndarray
    initial: np.ndarray

    @classmethod
    def from_points(cls, target: Sequence[Sequence[float]], initial: Sequence[Sequence[float]]) -> "CurveTarget":
        t = _polyline(target, "target.curve")
        i = _polyline(initial, "target.initial")
        if np.ptp(i[:, 2]) > 1e-9:
            raise DesignError("the initial (printed) curve must be flat: give [x, y] points or a constant z",
                              key="target.initial")
        i[:, 2] = 0.0
        return cls(t, i)

    @property
    def planar(self) -> bool:
        """True when the target lies in a plane parallel to the print plane."""
        return bool(np.ptp(self.target[:, 2]) <= 1e-9)


def _polyline(pts: Any, key: str) -> np.ndarray:
    if not isinstance(pts, (list, tuple)) or len(pts) < 2:
        raise DesignError("must be a list of at least two [x, y] or [x, y, z] points", key=key)
    rows = []
    dim = None
    for i, p in enumerate(pts):
        if not isinstance(p, (list, tuple)) or len(p) not in (2, 3):
            raise DesignError(f"point {i} must be [x, y] or [x, y, z], got {p!r}", key=key)
        if dim is None:
            dim = len(p)
        elif len(p) != dim:
            raise DesignError(f"point {i} has {len(p)} coordinates but point 0 has {dim}", key=key)
        vals = []
        for v in p:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise DesignError(f"point {i} has a non-numeric or non-finite coordinate {v!r}", key=key)
            vals.append(float(v))
        rows.append(vals + [0.0] * (3 - len(vals)))
    a = np.array(rows)
    seg = np.linalg.norm(np.diff(a, axis=0), axis=1)
    if np.any(seg <= 1e-9):
        i = int(np.flatnonzero(seg <= 1e-9)[0])
        raise DesignError(f"points {i} and {i + 1} coincide", key=key)
    return a


@dataclass(frozen=True)
class FlatGrid:
    """A rectangular grid of ``cells = (nx, ny)`` over ``size = (W, H)`` mm, centred on the origin.

    Node ``(i, j)`` (``0 <= i <= nx``, ``0 <= j <= ny``) sits at ``(X[i], Y[j])``; arrays are indexed
    ``[j, i]`` (rows along y).
    """

    size: tuple[float, float]
    cells: tuple[int, int]

    @property
    def X(self) -> np.ndarray:
        return np.linspace(-self.size[0] / 2, self.size[0] / 2, self.cells[0] + 1)

    @property
    def Y(self) -> np.ndarray:
        return np.linspace(-self.size[1] / 2, self.size[1] / 2, self.cells[1] + 1)

    @property
    def spacing(self) -> tuple[float, float]:
        return self.size[0] / self.cells[0], self.size[1] / self.cells[1]

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) = (ny + 1, nx + 1)."""
        return self.cells[1] + 1, self.cells[0] + 1

    def flat_points(self) -> np.ndarray:
        """(ny+1, nx+1, 2) flat node positions."""
        Xg, Yg = np.meshgrid(self.X, self.Y)
        return np.stack([Xg, Yg], -1)

    def bars(self) -> np.ndarray:
        """(n_bars, 4) int array ``(j0, i0, j1, i1)``: x-bars first (row by row), then y-bars."""
        ny, nx = self.cells[1], self.cells[0]
        xb = [(j, i, j, i + 1) for j in range(ny + 1) for i in range(nx)]
        yb = [(j, i, j + 1, i) for j in range(ny) for i in range(nx + 1)]
        return np.array(xb + yb, dtype=int)

    def flat_lengths(self) -> np.ndarray:
        sx, sy = self.spacing
        b = self.bars()
        return np.where(b[:, 0] == b[:, 2], sx, sy).astype(float)
