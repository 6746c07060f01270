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

__all__ = ["SurfaceTarget", "CurveTarget", "FlatGrid", "METHODS", "load_mesh", "count_mesh_faces", "MAX_COORDINATE_MM",
           "MAX_MESH_FACES"]

#: surface alignment methods (see :func:`evocad.align.align_surface`)
METHODS = ("sectional", "conformal", "length")


#: Largest coordinate (mm) a target may have: 100 m.  Beyond this no printable part exists, and squares
#: of coordinates near the double limit (1e154) would overflow inside the alignment.
MAX_COORDINATE_MM = 1e5
#: Largest target mesh accepted without ``force`` (triangles).  Reading, interpolating and aligning a
#: mesh cost about 230 us per triangle here (180,000 triangles: 7 s to read, 34 s for the sectional
#: alignment; docs/reliability.md), so 100,000 stay under ~25 s.  A grid samples only its nodes of the
#: surface: decimate bigger scans first.
MAX_MESH_FACES = 100_000
SECONDS_PER_MESH_FACE = 230e-6
_MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")


def count_mesh_faces(path: "str | os.PathLike[str]") -> int:
    """Triangles in a mesh file, read cheaply from its header or by counting face records (no parsing)."""
    p = Path(path)
    suffix = p.suffix.lower()
    with open(p, "rb") as fh:
        head = fh.read(84)
        if suffix == ".stl":
            size = p.stat().st_size
            if len(head) == 84 and not head[:5].lower() == b"solid":
                n = int.from_bytes(head[80:84], "little")
                if size == 84 + 50 * n:
                    return n
            fh.seek(0)
            return _count_records(fh, b"endfacet")
        fh.seek(0)
        if suffix == ".ply":
            header = fh.read(4096)
            for line in header.split(b"\n"):
                parts = line.split()
                if len(parts) == 3 and parts[0] == b"element" and parts[1] == b"face" and parts[2].isdigit():
                    return int(parts[2])
                if line.strip() == b"end_header":
                    break
            return 0
        if suffix == ".off":
            for line in fh:
                parts = line.split(b"#")[0].split()
                if parts and parts[0].upper() != b"OFF" and len(parts) >= 2 and parts[1].isdigit():
                    return int(parts[1])
            return 0
        if suffix == ".obj":
            return _count_records(fh, b"\nf ")
        return -1  # glTF: counted after reading


def _count_records(fh: Any, pattern: bytes) -> int:
    """Occurrences of ``pattern`` in the rest of ``fh``, read in 4 MiB blocks."""
    n, carry = 0, b"\n"
    while block := fh.read(1 << 22):
        chunk = carry + block
        n += chunk.count(pattern)
        carry = chunk[-(len(pattern) - 1):]
    return n


def load_mesh(path: "str | os.PathLike[str]", key: str = "target.mesh", *, max_faces: int | None = MAX_MESH_FACES):
    """Read a triangle mesh with trimesh; any failure is a :class:`DesignError` naming the file.

    Refused before parsing: more than ``max_faces`` triangles (``None``: no limit).  Refused after:
    non-finite or huge (> :data:`MAX_COORDINATE_MM`) vertex coordinates, no triangles, zero area.
    """
    import trimesh

    p = Path(path)
    if not p.is_file():
        raise DesignError(f"mesh file not found: {p}", key=key)
    if p.suffix.lower() not in _MESH_SUFFIXES:
        raise DesignError(f"mesh {p.name}: unsupported format {p.suffix!r}; use OBJ, STL, PLY or OFF", key=key)
    try:
        faces = count_mesh_faces(p)
    except OSError as exc:
        raise DesignError(f"cannot read mesh {p.name}: {exc.strerror or exc}", key=key) from None
    if max_faces is not None and faces > max_faces:
        raise DesignError(
            f"mesh {p.name} has {faces:,} triangles, more than the limit of {max_faces:,} (reading and aligning it "
            f"would take about {faces * SECONDS_PER_MESH_FACE:.0f} s); decimate it to under {max_faces:,} "
            "triangles, or pass --force", key=key)
    try:
        m = trimesh.load(str(p), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many kinds on corrupt files
        raise DesignError(f"cannot read mesh {p.name}: {type(exc).__name__}: {_first_line(exc)}", key=key) from None
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0 or len(m.vertices) < 3:
        raise DesignError(f"mesh {p.name} holds no triangles", key=key)
    v = np.asarray(m.vertices, float)
    bad = ~np.all(np.isfinite(v), axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise DesignError(f"mesh {p.name} has {int(bad.sum())} vertex(es) with non-finite coordinates "
                          f"(first: vertex {i}); every coordinate must be a finite number in mm", key=key)
    big = float(np.abs(v).max())
    if big > MAX_COORDINATE_MM:
        raise DesignError(f"mesh {p.name} has a coordinate of {big:.3g} mm, beyond the limit of "
                          f"{MAX_COORDINATE_MM:g} mm; give the mesh in millimetres", key=key)
    if max_faces is not None and len(m.faces) > max_faces:
        raise DesignError(f"mesh {p.name} has {len(m.faces):,} triangles, more than the limit of {max_faces:,}; "
                          "decimate it, or pass --force", key=key)
    m = trimesh.Trimesh(v, np.asarray(m.faces), process=True)
    if len(m.faces) == 0 or m.area <= 0:
        raise DesignError(f"mesh {p.name} has zero area", key=key)
    return m


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0][:200] if text else ""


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
        v = np.asarray(mesh.vertices, float)
        f = np.asarray(mesh.faces)
        _check_manifold(f, name, key)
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
        _check_height_field(local, f, name, key)
        from scipy.interpolate import CloughTocher2DInterpolator  # after the checks: scipy is slow to import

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
        """Refuse (naming ``key`` and the first bad point) heights that are not finite or beyond
        :data:`MAX_COORDINATE_MM` at the points (x, y) mm."""
        z = np.ravel(self.height(x, y))
        bad = ~np.isfinite(z) | (np.abs(np.nan_to_num(z)) > MAX_COORDINATE_MM)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            xi, yi = float(np.ravel(np.broadcast_to(x, np.shape(z) or (1,)))[i]), float(np.ravel(np.broadcast_to(y, np.shape(z) or (1,)))[i])
            if np.isfinite(z[i]):
                raise DesignError(f"the surface height {z[i]:.3g} mm at ({xi:.4g}, {yi:.4g}) mm is beyond the limit of "
                                  f"+-{MAX_COORDINATE_MM:g} mm, {what}", key=key)
            where = "outside the mesh" if self.domain is not None else "not finite"
            raise DesignError(f"the surface is {where} at ({xi:.4g}, {yi:.4g}) mm, needed for {what}", key=key)

    def check_over(self, size: tuple[float, float], key: str = "target.surface", samples: int = 41) -> None:
        """Sample ``samples`` x ``samples`` points over the grid (``size`` mm, centred) and refuse a surface
        that is not finite or beyond :data:`MAX_COORDINATE_MM` at any of them."""
        W, H = size
        Xg, Yg = np.meshgrid(np.linspace(-W / 2, W / 2, samples), np.linspace(-H / 2, H / 2, samples))
        z = np.ravel(self.height(Xg, Yg))
        bad = ~np.isfinite(z) | (np.abs(np.nan_to_num(z)) > MAX_COORDINATE_MM)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            at = f"({Xg.ravel()[k]:.4g}, {Yg.ravel()[k]:.4g}) mm inside the grid"
            if np.isfinite(z[k]):
                raise DesignError(f"is {z[k]:.3g} mm at {at}, beyond the limit of +-{MAX_COORDINATE_MM:g} mm", key=key)
            raise DesignError(f"is not finite at {at}", key=key)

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
            raise DesignError(f"point {i} must be [x, y] or [x, y, z], got {_short(p)}", key=key)
        if dim is None:
            dim = len(p)
        elif len(p) != dim:
            raise DesignError(f"point {i} has {len(p)} coordinates but point 0 has {dim}", key=key)
        vals = []
        for v in p:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise DesignError(f"point {i} has a non-numeric coordinate {_short(v)}", key=key)
            try:
                fv = float(v)
            except OverflowError:
                fv = math.inf
            if not math.isfinite(fv) or abs(fv) > MAX_COORDINATE_MM:
                raise DesignError(f"point {i} has coordinate {_short(v)}: coordinates must be finite and within "
                                  f"+-{MAX_COORDINATE_MM:g} mm", key=key)
            vals.append(fv)
        rows.append(vals + [0.0] * (3 - len(vals)))
    a = np.array(rows)
    seg = np.linalg.norm(np.diff(a, axis=0), axis=1)
    if np.any(seg <= 1e-9):
        i = int(np.flatnonzero(seg <= 1e-9)[0])
        raise DesignError(f"points {i} and {i + 1} coincide", key=key)
    return a


def _short(v: Any, limit: int = 40) -> str:
    """``repr`` of a value cut to ``limit`` characters (a 1000-digit number stays one readable line)."""
    try:
        r = repr(v)
    except ValueError:  # an int too long for str()
        r = f"<integer of {int(v.bit_length() * math.log10(2)) + 1} digits>"
    return r if len(r) <= limit else r[: limit - 3] + "..."


def _check_manifold(faces: np.ndarray, name: str, key: str) -> None:
    """Refuse edges shared by more than two triangles (a fin or a T-junction) and edges two triangles
    run the same way (inconsistent orientation)."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    es = np.sort(e, axis=1)
    _, inv, counts = np.unique(es, axis=0, return_inverse=True, return_counts=True)
    inv = np.ravel(inv)
    over = int(np.sum(counts > 2))
    if over:
        raise DesignError(f"mesh {name} is not manifold: {over} edge(s) are shared by more than two triangles "
                          "(a fin or a flap); give a single sheet where every edge has at most two triangles", key=key)
    _, dcounts = np.unique(e, axis=0, return_counts=True)
    same = int(np.sum(dcounts > 1))
    if same:
        raise DesignError(f"mesh {name} is inconsistently oriented: {same} edge(s) are walked the same way by both "
                          "their triangles; fix the winding (e.g. trimesh.repair.fix_winding)", key=key)


def _check_height_field(local: np.ndarray, faces: np.ndarray, name: str, key: str) -> None:
    """Refuse a mesh whose triangles overlap when seen from above (two stacked sheets, a fold-over):
    the centroid of every triangle must lie inside no other triangle's shadow."""
    tri = local[faces][:, :, :2]  # (n, 3, 2)
    n = len(tri)
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    # probes inside every triangle: its centroid and a point near each corner (a centroid alone can sit
    # exactly on another sheet's edges when two sheets are offset by a fraction of a cell)
    weights = np.array([[1 / 3, 1 / 3, 1 / 3], [0.6, 0.2, 0.2], [0.2, 0.6, 0.2], [0.2, 0.2, 0.6]])
    cen = np.einsum("pk,nkd->npd", weights, tri).reshape(-1, 2)
    owner = np.repeat(np.arange(n), len(weights))
    ext = float(np.median(np.max(hi - lo, axis=1)))
    span = float(np.max(hi.max(0) - lo.min(0)))
    cell = max(ext, span / 2048, 1e-9)
    # every triangle registers in the buckets its bounding box touches; grow the cell while that is too many
    while True:
        b0 = np.floor((lo - lo.min(0)) / cell).astype(np.int64)
        b1 = np.floor((hi - lo.min(0)) / cell).astype(np.int64)
        per = (b1[:, 0] - b0[:, 0] + 1) * (b1[:, 1] - b0[:, 1] + 1)
        if per.sum() <= 16 * n + 64:
            break
        cell *= 2
    ncol = int(b1[:, 1].max()) + 1
    reps = np.repeat(np.arange(n), per)
    off = np.arange(per.sum()) - np.repeat(np.cumsum(per) - per, per)
    wy = (b1[:, 1] - b0[:, 1] + 1)[reps]
    bx = b0[reps, 0] + off // wy
    by = b0[reps, 1] + off % wy
    bucket_tri = bx * ncol + by
    pc = np.floor((cen - lo.min(0)) / cell).astype(np.int64)
    bucket_pt = pc[:, 0] * ncol + pc[:, 1]
    order = np.argsort(bucket_tri, kind="stable")
    bt, tt = bucket_tri[order], reps[order]
    start = np.searchsorted(bt, bucket_pt, side="left")
    stop = np.searchsorted(bt, bucket_pt, side="right")
    cnt = stop - start
    probe = np.repeat(np.arange(len(cen)), cnt)
    cand = tt[np.repeat(start, cnt) + (np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt))]
    pts = owner[probe]
    keep = cand != pts
    pts, cand, probe = pts[keep], cand[keep], probe[keep]
    a, b, c = tri[cand, 0], tri[cand, 1], tri[cand, 2]
    p = cen[probe]

    def cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]

    area = cross(b - a, c - a)
    tol = 1e-9 * np.abs(area)
    inside = (cross(b - a, p - a) * np.sign(area) > tol) & (cross(c - b, p - b) * np.sign(area) > tol) & \
             (cross(a - c, p - c) * np.sign(area) > tol)
    if inside.any():
        k = int(np.flatnonzero(inside)[0])
        over = len(np.unique(pts[inside]))
        raise DesignError(
            f"mesh {name}: not a height field over its mean plane ({over} of {n} triangles lie above or below others, "
            f"e.g. triangles {int(pts[k])} and {int(cand[k])}: stacked sheets or a fold-over); give a single sheet "
            "that can be seen whole from one side", key=key)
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
