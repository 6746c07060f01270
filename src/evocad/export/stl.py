"""Binary STL export, one file per material (for printers that take one mesh per material channel).

Each file holds every placed body of one material in world coordinates (mm): each body is one closed,
outward-oriented shell (the welded mesh of its prototype solid, :func:`evocad.export.mesh.mesh_solid`,
moved to its placement).  Bodies are not fused: touching bodies of the same material stay separate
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
from ._common import materials_of, resolve, safe_name
from .mesh import mesh_solid, transform_points

__all__ = ["export_stl_per_material", "write_binary_stl", "stl_triangles"]

_STL_DTYPE = np.dtype([("normal", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])


def stl_triangles(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """The binary-STL record array (normals, corners, attribute 0) of an indexed triangle mesh."""
    corners = np.asarray(vertices, dtype=np.float64)[np.asarray(triangles, dtype=np.int64)]
    n = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
    rec = np.zeros(len(corners), dtype=_STL_DTYPE)
    rec["normal"] = n
    rec["v"] = corners
    return rec


def write_binary_stl(path: "str | os.PathLike[str]", records: np.ndarray, header: str = "") -> None:
    """Write binary STL records (see :func:`stl_triangles`) to ``path`` (not atomic; see the exporter)."""
    head = header.encode("ascii", "replace")[:80].ljust(80, b" ")
    if head.lower().startswith(b"solid"):  # a binary STL must not look like an ASCII one
        head = (b"evocad " + head)[:80]
    with open(path, "wb") as f:
        f.write(head)
        f.write(np.uint32(len(records)).tobytes())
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
        per_material: dict[str, list[np.ndarray]] = {}
        for pl in asm.placements():
            v, t = mesh_solid(pl.body.solid, tolerance)
            world = transform_points(location_matrix(pl.location), v)
            per_material.setdefault(pl.body.material, []).append(stl_triangles(world, t))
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
            records = np.concatenate(per_material[k])
            _write_file(tmp, records, f"evocad {asm.name} material {k} (mm)")
    return paths


def _write_file(tmp: Path, records: np.ndarray, header: str) -> None:
    """Write one STL (separate so tests can inject a failure)."""
    write_binary_stl(tmp, records, header)
