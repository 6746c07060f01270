"""The ``slicer`` 3MF layout written as a stream: the package (zip) and its model XML produced a block of
bodies at a time, so that memory stays bounded by one block whatever the grid size.

A 30x30 grid's slicer mesh has 5.4 million triangles; handed to lib3mf whole it needed our arrays, lib3mf's
own copy of them and its per-triangle property table at once (+340 MiB over the write's start, issue 13).
Here each block of placed bodies is transformed, formatted and deflated, then dropped.

The model XML is what lib3mf writes for the same mesh object (unit millimetre, one ``<basematerials>``
group, per-triangle ``pid``/``p1`` where a triangle's material is not the object's, one build item,
production-extension UUIDs), with two differences: coordinates are the exact decimal rounding to six
places of the double-precision world position (lib3mf formats the float32 value with its own float
arithmetic, off by up to 1e-4 mm at 1000 mm), and the namespaces of extensions the file does not use are
not declared.  A block's rows are formatted by one bytes ``%`` operation (C-level ``%d`` and ``%.6f``,
the latter the exact decimal value rounded half to even), not one Python string per number.  The zip
entries carry fixed time stamps and deflate at level 1 (lib3mf's level), so the same input gives a
byte-identical file.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Iterator
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from .mesh import transform_points

__all__ = ["SlicerPackage", "write_package"]

MODEL_PATH = "3D/3dmodel.model"
CORE_NS = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"
MATERIAL_NS = "http://schemas.microsoft.com/3dmanufacturing/material/2015/02"
PRODUCTION_NS = "http://schemas.microsoft.com/3dmanufacturing/production/2015/06"
MODEL_REL = "http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"
RELS_NS = "http://schemas.openxmlformats.org/package/2006/relationships"
CONFIG_REL = "http://schemas.evocad.org/3mf/slicer-config"

CONTENT_TYPES = (
    '<?xml version="1.0" encoding="utf-8"?>\n'
    '<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">\n'
    '\t<Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>\n'
    '\t<Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>\n'
    '\t<Default Extension="config" ContentType="application/xml"/>\n'
    '</Types>\n')

#: rows formatted at a time (about 1 MB of XML, and the Python numbers that fill it, per block; the
#: 30x30 benchmark grid's 3MF write peaks 23 MiB over its start, against 28 at 32,768 and 62 MiB at
#: 131,072 rows, with the same bytes and CPU time)
BLOCK_ROWS = 1 << 14
#: the largest coordinate written (mm); 3MF tools place nothing near it
MAX_COORDINATE_MM = 1e9

VERTEX_ROW = b'\t\t\t\t\t<vertex x="%.6f" y="%.6f" z="%.6f" />\n'


def _triangle_row(group_id: int, material: int | None) -> bytes:
    """A triangle's row; with ``material`` (a material index that is not the object's) its ``pid``/``p1``."""
    extra = f' pid="{group_id}" p1="{material}"' if material is not None else ""
    return f'\t\t\t\t\t<triangle v1="%d" v2="%d" v3="%d"{extra} />\n'.encode()


@dataclass
class SlicerPackage:
    """The ``slicer`` layout of one assembly, ready to stream: ``placed`` one (prototype vertices (k, 3),
    triangles (m, 3), world 4x4 matrix, material index) per body in file order; ``zmin`` the lowest world
    z (mm; subtracted so the print lies on z = 0); ``materials`` (name, ``#RRGGBBAA``) in index order;
    ``object_material`` the object-level material index; ``uuids`` the production UUIDs of the object,
    the build and its item; ``attachments`` (path in the package, a function giving its bytes in pieces)
    of the slicer configs (made as they are written: a 30x30 grid's two are 23 MB)."""

    name: str
    application: str
    materials: list[tuple[str, str]]
    object_material: int
    placed: list[tuple[np.ndarray, np.ndarray, np.ndarray, int]]
    zmin: float
    uuids: dict[str, str]
    attachments: list[tuple[str, Callable[[], Iterable[bytes]]]] = field(default_factory=list)
    object_id: int = 2
    group_id: int = 1


def _blocks(placed: list, rows_of: int) -> Iterator[list]:
    """Consecutive runs of ``placed`` with about :data:`BLOCK_ROWS` rows each (``rows_of``: 0 vertices,
    1 triangles)."""
    block, rows = [], 0
    for p in placed:
        block.append(p)
        rows += len(p[rows_of])
        if rows >= BLOCK_ROWS:
            yield block
            block, rows = [], 0
    if block:
        yield block


def _model_chunks(pkg: SlicerPackage) -> Iterator[bytes]:
    """The model XML, a block at a time."""
    head = [
        '<?xml version="1.0" encoding="utf-8"?>\n',
        f'<model xmlns="{CORE_NS}" unit="millimeter" xml:lang="en-US" xmlns:m="{MATERIAL_NS}" xmlns:p="{PRODUCTION_NS}">\n',
        f'\t<metadata name="Title">{escape(pkg.name)}</metadata>\n',
        f'\t<metadata name="Application">{escape(pkg.application)}</metadata>\n',
        '\t<resources>\n', f'\t\t<basematerials id="{pkg.group_id}">\n',
        *[f'\t\t\t<base name={quoteattr(n)} displaycolor="{c}"/>\n' for n, c in pkg.materials],
        '\t\t</basematerials>\n',
        f'\t\t<object id="{pkg.object_id}" name={quoteattr(pkg.name)} type="model" p:UUID="{pkg.uuids["object"]}" '
        f'pid="{pkg.group_id}" pindex="{pkg.object_material}">\n',
        '\t\t\t<mesh>\n', '\t\t\t\t<vertices>\n']
    yield "".join(head).encode("utf-8")
    for block in _blocks(pkg.placed, 0):
        w = np.concatenate([transform_points(m, v) for v, _t, m, _k in block])
        w[:, 2] -= pkg.zmin
        if not np.all(np.isfinite(w)) or np.abs(w).max(initial=0.0) >= MAX_COORDINATE_MM:
            # (a plain error: the atomic writer names the destination and removes the partial file)
            raise ValueError(f"a vertex of {pkg.name!r} is not finite or lies beyond {MAX_COORDINATE_MM:g} mm "
                             "of the origin")
        yield (VERTEX_ROW * len(w)) % tuple(w.ravel().tolist())  # C-level %.6f: exact decimal rounding
    yield b"\t\t\t\t</vertices>\n\t\t\t\t<triangles>\n"
    rows = {k: _triangle_row(pkg.group_id, None if k == pkg.object_material else k)
            for k in range(len(pkg.materials))}
    v0 = 0
    for block in _blocks(pkg.placed, 1):
        fmt, tri = [], []
        for v, t, _m, k in block:
            fmt.append(rows[k] * len(t))
            tri.append(t.astype(np.int64) + v0)
            v0 += len(v)
        yield b"".join(fmt) % tuple(np.concatenate(tri).ravel().tolist())
    yield (f'\t\t\t\t</triangles>\n\t\t\t</mesh>\n\t\t</object>\n\t</resources>\n'
           f'\t<build p:UUID="{pkg.uuids["build"]}">\n'
           f'\t\t<item objectid="{pkg.object_id}" p:UUID="{pkg.uuids["item"]}"/>\n'
           f'\t</build>\n</model>\n').encode("utf-8")


def _relationships(targets: list[tuple[str, str]], first: int) -> bytes:
    rows = "".join(f'\t<Relationship Type="{kind}" Target="/{path}" Id="rel{first + i}"/>\n'
                   for i, (kind, path) in enumerate(targets))
    return (f'<?xml version="1.0" encoding="utf-8"?>\n<Relationships xmlns="{RELS_NS}">\n{rows}'
            '</Relationships>\n').encode("utf-8")


def write_package(pkg: SlicerPackage, path: Path) -> None:
    """Write the 3MF package of ``pkg`` to ``path`` (the caller's temporary file: see
    :func:`evocad.export._atomic.atomic_output`)."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        # ZipFile.open(name) makes entries dated 1980-01-01 at the archive's compression level
        with zf.open(MODEL_PATH, "w", force_zip64=True) as fh:
            for chunk in _model_chunks(pkg):
                fh.write(chunk)
        for name, pieces in pkg.attachments:
            with zf.open(name, "w") as fh:
                for piece in pieces():
                    fh.write(piece)
        for name, data in (("[Content_Types].xml", CONTENT_TYPES.encode("utf-8")),
                           ("_rels/.rels", _relationships([(MODEL_REL, MODEL_PATH)], 0)),
                           ("3D/_rels/3dmodel.model.rels",
                            _relationships([(CONFIG_REL, n) for n, _ in pkg.attachments], 1))):
            with zf.open(name, "w") as fh:
                fh.write(data)
