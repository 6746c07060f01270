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
not declared.  Numbers are formatted by :func:`format_rows` in NumPy (digits and a mask of the
significant ones per row), not one Python string per number.  The zip entries carry fixed time stamps
and deflate at level 1 (lib3mf's level), so the same input gives a byte-identical file.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Sequence
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from .mesh import transform_points

__all__ = ["SlicerPackage", "write_package", "format_rows", "Int", "Fixed6"]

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

#: rows formatted at a time (about 10 MB of XML and 30 MB of scratch arrays per block)
BLOCK_ROWS = 1 << 17
#: the largest coordinate the fixed-point formatter takes (mm); 3MF tools place nothing near it
MAX_COORDINATE_MM = 1e9
_TRIPLES = np.array([[ord(c) for c in f"{i:03d}"] for i in range(1000)], np.uint8)  # 0..999 as 3 digits


@dataclass(frozen=True)
class Int:
    """A non-negative integer field (below 10^10), written without leading zeros."""


@dataclass(frozen=True)
class Fixed6:
    """A real field written with exactly six decimals: Python's ``%.6f`` (the exact decimal value rounded
    half to even), except that a value that rounds to zero is ``0.000000``, never ``-0.000000``."""


def _digits(a: np.ndarray, width: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """(n, ``width``) ASCII digits of the non-negative int64 ``a`` (below 10**width), zero-padded, and the
    mask of the significant ones (at least one digit).  Three digits at a time, from a table."""
    groups, rest = [], a
    for _ in range((width + 2) // 3):
        groups.append(rest % 1000)
        rest = rest // 1000
    d = np.concatenate([_TRIPLES[g] for g in reversed(groups)], axis=1)[:, -width:]
    n = np.searchsorted(10 ** np.arange(width, dtype=np.int64), a, side="right")  # 10^k <= a: digits
    return d, np.arange(width) >= width - np.maximum(n, 1)[:, None]


def _micro_units(x: np.ndarray) -> np.ndarray:
    """``x * 10^6`` rounded to the nearest integer, half to even, exactly (int64; what ``%.6f`` rounds):
    the product rounded to double, ``p``, can only mislead at an exact half, where the sign of the
    product's rounding error (Dekker's two-product, exact without FMA: 10^6 has 14 significant bits)
    decides."""
    p = x * 1e6
    c = 134217729.0 * x  # Veltkamp split of x into 26 + 27 significant bits
    hi = c - (c - x)
    err = (hi * 1e6 - p) + (x - hi) * 1e6  # x * 10^6 = p + err exactly
    q = np.rint(p)
    f = np.floor(p)
    tie = (p - f) == 0.5
    q[tie & (err > 0)] = f[tie & (err > 0)] + 1
    q[tie & (err < 0)] = f[tie & (err < 0)]
    return q.astype(np.int64)


def _width(a: np.ndarray) -> int:
    """Digits of the largest of the non-negative ``a`` (at least 1)."""
    return len(str(int(a.max()))) if a.size else 1


def format_rows(template: Sequence[Any], columns: Sequence[np.ndarray], present: np.ndarray | None = None,
                optional: Sequence[int] = ()) -> bytes:
    """The rows of ``template`` (byte strings, and :class:`Int` / :class:`Fixed6` fields that take the next
    of ``columns``, each (n,)) for n rows, concatenated.  ``optional``: indices into ``template`` of the
    pieces (text or fields) written only where ``present`` (n,) bool is set."""
    n = len(columns[0]) if columns else 0
    pieces: list[tuple[np.ndarray, np.ndarray | None]] = []  # (n, w) uint8 and its (n, w) mask (None: all)
    col = iter(columns)
    for k, item in enumerate(template):
        row_mask = present[:, None] if k in optional else None
        if isinstance(item, bytes):
            b = np.frombuffer(item, np.uint8)
            pieces.append((np.broadcast_to(b, (n, len(b))), None if row_mask is None else np.broadcast_to(row_mask, (n, len(b)))))
            continue
        x = np.asarray(next(col))
        if isinstance(item, Int):
            a = x.astype(np.int64)
            d, m = _digits(a, _width(a))
            pieces.append((d, m if row_mask is None else m & row_mask))
        elif isinstance(item, Fixed6):
            q = _micro_units(np.asarray(x, np.float64))
            a = np.abs(q)
            ip = a // 1_000_000
            ip, ip_mask = _digits(ip, _width(ip))
            fp, _ = _digits(a % 1_000_000, 6)
            sign = np.full((n, 1), ord("-"), np.uint8)
            parts = [(sign, (q < 0)[:, None]), (ip, ip_mask), (np.full((n, 1), ord("."), np.uint8), None), (fp, None)]
            pieces += [(p, m if row_mask is None else (row_mask if m is None else m & row_mask)) for p, m in parts]
        else:
            raise TypeError(f"template piece {item!r}: expected bytes, Int() or Fixed6()")
    width = sum(p.shape[1] for p, _ in pieces)
    buf = np.empty((n, width), np.uint8)
    keep = np.ones((n, width), bool)
    c = 0
    for p, m in pieces:
        w = p.shape[1]
        buf[:, c:c + w] = p
        if m is not None:
            keep[:, c:c + w] = m
        c += w
    return buf[keep].tobytes()


VERTEX_ROW = (b'\t\t\t\t\t<vertex x="', Fixed6(), b'" y="', Fixed6(), b'" z="', Fixed6(), b'" />\n')


def _triangle_row(group_id: int) -> tuple:
    """A triangle's row; its ``pid``/``p1`` (template pieces 7-9) only where its material is not the
    object's."""
    return (b'\t\t\t\t\t<triangle v1="', Int(), b'" v2="', Int(), b'" v3="', Int(), b'"',
            f' pid="{group_id}" p1="'.encode(), Int(), b'"', b' />\n')


@dataclass
class SlicerPackage:
    """The ``slicer`` layout of one assembly, ready to stream: ``placed`` one (prototype vertices (k, 3),
    triangles (m, 3), world 4x4 matrix, material index) per body in file order; ``zmin`` the lowest world
    z (mm; subtracted so the print lies on z = 0); ``materials`` (name, ``#RRGGBBAA``) in index order;
    ``object_material`` the object-level material index; ``uuids`` the production UUIDs of the object,
    the build and its item; ``attachments`` (path in the package, bytes) of the slicer configs."""

    name: str
    application: str
    materials: list[tuple[str, str]]
    object_material: int
    placed: list[tuple[np.ndarray, np.ndarray, np.ndarray, int]]
    zmin: float
    uuids: dict[str, str]
    attachments: list[tuple[str, bytes]] = field(default_factory=list)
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
        yield format_rows(VERTEX_ROW, [w[:, 0], w[:, 1], w[:, 2]])
    yield b"\t\t\t\t</vertices>\n\t\t\t\t<triangles>\n"
    row = _triangle_row(pkg.group_id)
    v0 = 0
    for block in _blocks(pkg.placed, 1):
        tri, mat = [], []
        for v, t, _m, k in block:
            tri.append(t.astype(np.int64) + v0)
            mat.append(np.full(len(t), k, np.int64))
            v0 += len(v)
        t, k = np.concatenate(tri), np.concatenate(mat)
        yield format_rows(row, [t[:, 0], t[:, 1], t[:, 2], k], k != pkg.object_material, optional=(7, 8, 9))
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
        for name, data in pkg.attachments:
            with zf.open(name, "w") as fh:
                fh.write(data)
        for name, data in (("[Content_Types].xml", CONTENT_TYPES.encode("utf-8")),
                           ("_rels/.rels", _relationships([(MODEL_REL, MODEL_PATH)], 0)),
                           ("3D/_rels/3dmodel.model.rels",
                            _relationships([(CONFIG_REL, n) for n, _ in pkg.attachments], 1))):
            with zf.open(name, "w") as fh:
                fh.write(data)
