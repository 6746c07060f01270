"""Binary STL export, one file per material (for printers that take one mesh per material channel).

Each file holds every placed body of one material in world coordinates (mm): each body is one closed,
outward-oriented shell (the welded mesh of its prototype solid, :func:`evocad.export.mesh.mesh_solid`,
moved to its placement), in placement order.  Each prototype is meshed once; the records are computed
with numpy for all placements of a prototype at once and written in chunks of about
:data:`CHUNK_TRIANGLES` triangles, so memory stays bounded however large the grid.  Bodies are not fused: touching bodies of the same material stay separate
shells, which slicers union.  Materials no body uses get no file.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import EvocadError, ExportError
from ..model import location_matrix
from ._atomic import atomic_outputs
from ._common import materials_of, part_instances, resolve, safe_name, solid_key
from .mesh import face_normals, mesh_solid, triangle_corners

__all__ = ["export_stl_per_material", "write_binary_stl", "stl_triangles", "StlStream", "CHUNK_TRIANGLES"]

#: triangles per chunk of a streamed STL (50 bytes each: 1.6 MB; with the chunk's float64 corners and
#: normals, the 30x30 benchmark grid's write peaks 28 MiB over its start, against 60 MiB at 131,072 and
#: 170 MiB at 500,000 triangles a chunk, the same bytes in the same 1.6-3.4 s CPU)
CHUNK_TRIANGLES = 32_768

_STL_DTYPE = np.dtype([("normal", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])


def stl_triangles(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """The binary-STL record array (normals, corners, attribute 0) of an indexed triangle mesh."""
    return _corner_records(triangle_corners(vertices, triangles))


def _corner_records(corners: np.ndarray) -> np.ndarray:
    """Records of triangles given by their corners (k, 3, 3) in mm (float64)."""
    rec = np.zeros(len(corners), dtype=_STL_DTYPE)
    rec["normal"] = face_normals(corners)
    rec["v"] = corners
    return rec


class StlStream:
    """The records of many placed meshes, produced chunk by chunk in placement order.

    ``items`` lists ``(mesh, matrix)``: a prototype's indexed mesh (``(vertices, triangles)``, e.g. a
    :class:`~evocad.export.mesh.MeshData`, mm; the same object for all its placements) and one placement's
    4x4 world matrix.  Within a chunk the triangle corners of each prototype are taken once and its
    placements transformed in one numpy operation (vertices @ R^T + t, as
    :func:`evocad.export.mesh.transform_points` does one at a time), so no more than a chunk's corners are
    held (30x30 grid: every prototype's corners were 18 MB).  ``len()`` is the triangle count.
    """

    def __init__(self, items: "list[tuple[Any, np.ndarray]]", chunk: int = CHUNK_TRIANGLES):
        self.items = items
        self.chunk = max(1, int(chunk))
        self._count = sum(len(mesh[1]) for mesh, _ in items)

    def __len__(self) -> int:
        return self._count

    def chunks(self):
        """Record arrays of consecutive placements, about ``chunk`` triangles each."""
        start = 0
        while start < len(self.items):
            stop, n = start, 0
            while stop < len(self.items) and (n == 0 or n + len(self.items[stop][0][1]) <= self.chunk):
                n += len(self.items[stop][0][1])
                stop += 1
            yield self._records(self.items[start:stop], n)
            start = stop

    @staticmethod
    def _records(items: "list[tuple[Any, np.ndarray]]", n: int) -> np.ndarray:
        out = np.empty(n, dtype=_STL_DTYPE)
        groups: dict[int, list[tuple[int, np.ndarray]]] = {}
        protos: dict[int, Any] = {}
        offset = 0
        for mesh, m in items:
            groups.setdefault(id(mesh), []).append((offset, m))
            protos[id(mesh)] = mesh
            offset += len(mesh[1])
        for key, placed in groups.items():
            c = triangle_corners(*protos[key])  # (k, 3, 3)
            k = len(c)
            mats = np.stack([m for _, m in placed])  # (P, 4, 4)
            pts = c.reshape(1, 3 * k, 3) @ np.transpose(mats[:, :3, :3], (0, 2, 1)) + mats[:, None, :3, 3]
            rec = _corner_records(pts.reshape(len(placed) * k, 3, 3))
            idx = (np.array([o for o, _ in placed])[:, None] + np.arange(k)).ravel()
            out[idx] = rec
        return out

    def __getitem__(self, index: slice) -> np.ndarray:
        """The records of a slice (materialises them; for tests and small meshes)."""
        return np.concatenate(list(self.chunks()) or [np.zeros(0, _STL_DTYPE)])[index]


def write_binary_stl(path: "str | os.PathLike[str]", records: "np.ndarray | StlStream", header: str = "") -> None:
    """Write binary STL records (see :func:`stl_triangles`, or a :class:`StlStream` written chunk by chunk)
    to ``path`` (not atomic; see the exporter)."""
    head = header.encode("ascii", "replace")[:80].ljust(80, b" ")
    if head.lower().startswith(b"solid"):  # a binary STL must not look like an ASCII one
        head = (b"evocad " + head)[:80]
    with open(path, "wb") as f:
        f.write(head)
        f.write(np.uint32(len(records)).tobytes())
        if isinstance(records, StlStream):
            for chunk in records.chunks():
                f.write(chunk.tobytes())
        else:
            f.write(np.ascontiguousarray(records, dtype=_STL_DTYPE).tobytes())


def export_stl_per_material(obj: Any, directory: "str | os.PathLike[str]", *, stem: str | None = None,
                            tolerance: float = 0.01) -> dict[str, Path]:
    """Write one binary STL per material: ``<directory>/<stem>_<material>.stl``.

    ``stem`` defaults to the assembly's name (made file-name safe); ``tolerance`` is the absolute mesh
    deflection in mm.  Every file is written atomically and only once all of them are complete, so a
    failure leaves no new file behind (previous files with the same names are kept).  Returns
    ``{material key: path}`` for the materials that have bodies.  Raises
    :class:`~evocad.errors.ExportError` (e.g. when ``directory`` does not exist) naming the path and cause.
    """
    d = Path(os.fspath(directory))
    if not d.is_dir():
        what = "is not a directory" if d.exists() else "does not exist"
        raise ExportError(f"cannot write STL files into {d}: the directory {what}")
    asm = resolve(obj)
    mats = materials_of(asm)
    base = safe_name(stem if stem is not None else asm.name)
    try:
        per_material = _placed_meshes(asm, tolerance)
    except EvocadError:
        raise
    except Exception as exc:
        raise ExportError(f"cannot write STL files into {d}: meshing failed: {exc}") from exc
    if not per_material:
        raise ExportError(f"cannot write STL files into {d}: assembly {asm.name!r} places no bodies")
    keys = [k for k in mats if k in per_material]
    paths = {k: d / f"{base}_{safe_name(k)}.stl" for k in keys}
    with atomic_outputs([paths[k] for k in keys]) as temps:
        for k, tmp in zip(keys, temps):
            _write_file(tmp, StlStream(per_material[k]), f"evocad {asm.name} material {k} (mm)")
    return paths


def _placed_meshes(asm: Any, tolerance: float) -> "dict[str, list[tuple[Any, np.ndarray]]]":
    """Per material, (prototype mesh, world matrix) of every placed body in placement order."""
    meshes: dict[tuple[int, str], Any] = {}
    body_mats: dict[int, list[tuple[str, Any, np.ndarray]]] = {}
    out: dict[str, list[tuple[Any, np.ndarray]]] = {}
    for part, world, _path in part_instances(asm):
        per_body = body_mats.get(id(part))
        if per_body is None:
            per_body = []
            for b in part.bodies:
                key = solid_key(b)
                mesh = meshes.get(key)
                if mesh is None:
                    mesh = meshes[key] = mesh_solid(b.solid, tolerance)
                per_body.append((b.material, mesh, location_matrix(b.location)))
            body_mats[id(part)] = per_body
        for material, mesh, bm in per_body:
            out.setdefault(material, []).append((mesh, world @ bm))
    return out


def _write_file(tmp: Path, records: np.ndarray, header: str) -> None:
    """Write one STL (separate so tests can inject a failure)."""
    write_binary_stl(tmp, records, header)
