"""glTF 2.0 binary (GLB) export: the part as printed or any simulated state, coloured by material.

One glTF *mesh* per distinct body solid (tessellated once, :func:`evocad.export.mesh.mesh_solid`, flat
shaded: three vertices with the face normal per triangle), one *node* per placed body with its 4x4
matrix, all under one root node named after the assembly, and one *material* per profile material
(``baseColorFactor`` = the profile's sRGB colour converted to linear, as glTF requires).  Units: glTF
metres are used as millimetres (scale 1), z up as in evocad (viewers that assume y up show it lying on
its side; evocad's own report viewer uses z up).  The file is deterministic.

A simulated state: pass ``trajectory=`` (and ``frame=``, default the last) together with the assembly of
its layout (:func:`evocad.assembly.build_assembly`); each placed group member moves with the layout body
that carries it, as in the viewer animation.  A list of posed :class:`~evocad.model.Body` objects (e.g.
``FoldJoint.posed(angle)``) works as it is.
"""

from __future__ import annotations

import itertools
import json
import os
import struct
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from ..errors import EvocadError, ExportError, ParameterError
from ..model import Assembly, location_matrix
from ._atomic import atomic_output, check_destination
from ._common import collect, materials_of, part_instances, resolve, solid_key
from .mesh import face_normals, mesh_solid, triangle_corners

__all__ = ["export_gltf", "gltf_bytes", "gltf_pieces", "read_glb", "posed_matrices"]

_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_FLOAT, _UINT = 5126, 5125


def _linear(c: float) -> float:
    return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4


def posed_matrices(asm: Assembly, trajectory: Any, frame: int = -1) -> list[np.ndarray]:
    """World matrices (4x4, mm) of ``asm``'s placed parts (order of :func:`part_instances`) in a frame of
    ``trajectory``: a member of a group moves with the layout body that carries it."""
    from ..assembly import assembly_placements

    layout = trajectory.layout
    poses = np.asarray(trajectory.poses, float)
    n = poses.shape[0]
    if not isinstance(frame, (int, np.integer)) or not -n <= int(frame) < n:
        raise ParameterError("frame", frame, f"must be an integer frame index in {-n}..{n - 1}")
    carriers = assembly_placements(layout, asm)
    index = {b.id: i for i, b in enumerate(layout.bodies)}
    out = []
    for _part, world, path in part_instances(asm):
        key = "/".join(path[1:3])
        carried = carriers.get(key)
        if carried is None:
            out.append(world)
            continue
        bi = index[carried[0]]
        out.append(poses[frame, bi] @ np.linalg.inv(poses[0, bi]) @ world)
    return out


def _glb(asm: Assembly, tolerance: float, angular_tolerance: float, trajectory: Any, frame: int) -> Iterator[Any]:
    """The GLB file as the bytes-like pieces that join to it: its headers, its JSON in pieces and then
    each mesh's vertex arrays, made as they are taken (from the cached meshes), so that neither the file
    nor its binary chunk is held whole (a 30x30 grid's: 18 and 12 MB)."""
    mats = materials_of(asm)
    protos = collect(asm)
    worlds = posed_matrices(asm, trajectory, frame) if trajectory is not None else None
    mat_index = {k: i for i, k in enumerate(mats)}
    meshes: list[Any] = []  # the binary chunk, in order: each prototype's mesh, as its two arrays
    blob_size = 0
    gltf: dict[str, Any] = {"asset": {"version": "2.0", "generator": "evocad"}, "scene": 0,
                            "buffers": [], "bufferViews": [], "accessors": [], "meshes": [], "nodes": [],
                            "materials": [{"name": k, "doubleSided": False, "pbrMetallicRoughness": {
                                "baseColorFactor": [*(_linear(c) for c in m.rgb), 1.0],
                                "metallicFactor": 0.0, "roughnessFactor": 0.7}} for k, m in mats.items()]}

    def view(nbytes: int, target: int) -> int:  # float32 vectors: every view stays 4-byte aligned
        nonlocal blob_size
        gltf["bufferViews"].append({"buffer": 0, "byteOffset": blob_size, "byteLength": nbytes, "target": target})
        blob_size += nbytes
        return len(gltf["bufferViews"]) - 1

    mesh_of: dict[Any, int] = {}
    for key, body in protos.solids.items():
        mesh = mesh_solid(body.solid, tolerance, angular_tolerance)
        meshes.append(mesh)
        pos = _positions(*mesh)
        acc = len(gltf["accessors"])
        gltf["accessors"] += [
            {"bufferView": view(pos.nbytes, _ARRAY_BUFFER), "componentType": _FLOAT, "count": len(pos),
             "type": "VEC3", "min": pos.min(axis=0).tolist(), "max": pos.max(axis=0).tolist()},
            {"bufferView": view(pos.nbytes, _ARRAY_BUFFER), "componentType": _FLOAT, "count": len(pos), "type": "VEC3"},
        ]
        gltf["meshes"].append({"name": body.name, "primitives": [
            {"attributes": {"POSITION": acc, "NORMAL": acc + 1}, "material": mat_index[body.material]}]})
        mesh_of[key] = len(gltf["meshes"]) - 1

    # the nodes as their JSON text, one at a time (a 30x30 grid places 27,230 bodies: as dicts of Python
    # floats they held 27 MB until the whole document was encoded)
    nodes: list[bytes] = []
    for i, (part, world, path) in enumerate(part_instances(asm)):
        w = worlds[i] if worlds is not None else world
        for b in part.bodies:
            m = w @ location_matrix(b.location)
            nodes.append(_json({"name": "/".join(path[1:] + (b.name,)), "mesh": mesh_of[solid_key(b)],
                                "matrix": [float(x) for x in m.T.reshape(-1)]}))
    if not nodes:
        raise ExportError(f"cannot export {asm.name!r}: the assembly places no parts")
    nodes.append(_json({"name": asm.name, "children": list(range(len(nodes)))}))
    gltf["scenes"] = [{"name": asm.name, "nodes": [len(nodes) - 1]}]
    gltf["buffers"] = [{"byteLength": blob_size}]
    # the document's JSON as json.dumps writes it, with the nodes' text in their place (its keys in order)
    keys = list(gltf)
    at = keys.index("nodes")
    before = _json({k: gltf[k] for k in keys[:at]})
    after = _json({k: gltf[k] for k in keys[at + 1:]})
    js = [before[:-1], b',"nodes":[', b",".join(nodes), b"],", after[1:]]
    del nodes
    size = sum(map(len, js))
    js.append(b" " * (-size % 4))
    size += len(js[-1])
    total = 12 + 8 + size + 8 + blob_size
    head = [struct.pack("<III", 0x46546C67, 2, total), struct.pack("<II", size, 0x4E4F534A), *js,
            struct.pack("<II", blob_size, 0x004E4942)]
    return itertools.chain(head, _vertex_arrays(meshes))


def _positions(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """The flat-shaded mesh's vertex positions: three per triangle, its corners (float32, mm)."""
    return triangle_corners(vertices, triangles).reshape(-1, 3).astype(np.float32)


def _vertex_arrays(meshes: list[Any]) -> Iterator[memoryview]:
    """Each mesh's POSITION and NORMAL arrays (float32; the face normal at each of a triangle's corners),
    the bytes of the GLB's binary chunk in order, one mesh at a time."""
    for v, t in meshes:
        corners = triangle_corners(v, t)  # (m, 3, 3): flat shading
        yield memoryview(corners.reshape(-1, 3).astype(np.float32)).cast("B")
        yield memoryview(np.repeat(face_normals(corners), 3, axis=0).astype(np.float32)).cast("B")


def _json(value: Any) -> bytes:
    """``value`` as compact JSON (UTF-8): the form of the whole document's JSON chunk."""
    return json.dumps(value, separators=(",", ":")).encode("utf-8")


def export_gltf(obj: Any, path: "str | os.PathLike[str]", *, trajectory: Any = None, frame: int = -1,
                tolerance: float = 0.02, angular_tolerance: float = 0.3) -> Path:
    """Write ``obj`` as a GLB file (glTF 2.0 binary) with material colours; see the module docs.

    ``obj``: anything :func:`evocad.model.as_assembly` takes, or a simulation
    :class:`~evocad.simulate.Trajectory` (its layout's assembly is built); ``trajectory``/``frame`` pose
    the assembly in a simulated frame (default: the last).  ``tolerance`` (mm) and ``angular_tolerance``
    (rad) set the tessellation.  Atomic write; returns the path.  Raises
    :class:`~evocad.errors.ExportError` naming the path and the cause.
    """
    dest = check_destination(path)
    try:
        data = gltf_pieces(obj, trajectory=trajectory, frame=frame, tolerance=tolerance,
                           angular_tolerance=angular_tolerance)
    except EvocadError:
        raise
    except Exception as exc:
        raise ExportError(f"cannot write {dest}: building the glTF failed: {exc}") from exc
    with atomic_output(dest) as tmp, open(tmp, "wb") as fh:
        for piece in data:
            fh.write(piece)
    return dest


def gltf_bytes(obj: Any, *, trajectory: Any = None, frame: int = -1, tolerance: float = 0.02,
               angular_tolerance: float = 0.3) -> bytes:
    """The GLB file :func:`export_gltf` writes, as bytes (for notebooks and HTML reports)."""
    return b"".join(gltf_pieces(obj, trajectory=trajectory, frame=frame, tolerance=tolerance,
                                angular_tolerance=angular_tolerance))


def gltf_pieces(obj: Any, *, trajectory: Any = None, frame: int = -1, tolerance: float = 0.02,
                angular_tolerance: float = 0.3) -> Iterator[Any]:
    """The GLB file of :func:`gltf_bytes` as bytes-like pieces that join to it, in order: for a writer that
    takes them one by one (:func:`evocad.export.write_report_html`), without a copy of the whole file.
    The document is made (and checked) first; each mesh's vertex arrays are made as they are taken."""
    if trajectory is None and hasattr(obj, "poses") and hasattr(obj, "layout"):
        from ..assembly import build_assembly

        obj, trajectory = build_assembly(obj.layout), obj
    return _glb(resolve(obj), tolerance, angular_tolerance, trajectory, frame)


def read_glb(path: "str | os.PathLike[str]") -> tuple[dict[str, Any], bytes]:
    """The JSON and binary chunks of a GLB file (checks the header); raises ExportError if malformed."""
    p = Path(os.fspath(path))
    data = p.read_bytes()
    if len(data) < 20 or data[:4] != b"glTF":
        raise ExportError(f"cannot read {p}: not a GLB file")
    _magic, version, total = struct.unpack("<III", data[:12])
    if version != 2 or total != len(data):
        raise ExportError(f"cannot read {p}: GLB version {version}, length {total} (file has {len(data)} bytes)")
    n, kind = struct.unpack("<II", data[12:20])
    if kind != 0x4E4F534A:
        raise ExportError(f"cannot read {p}: first chunk is not JSON")
    js = json.loads(data[20:20 + n])
    rest = data[20 + n:]
    blob = b""
    if len(rest) >= 8:
        m, kind2 = struct.unpack("<II", rest[:8])
        blob = rest[8:8 + m] if kind2 == 0x004E4942 else b""
    return js, blob
