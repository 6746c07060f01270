"""3MF export (one material per body), and read-back with lib3mf's strict reader.

Two layouts (unit: millimetre), both with one ``<basematerials>`` group holding every material of the
assembly's profile, named by key (``rigid``, ``expanding``) with ``displaycolor`` from the profile's sRGB
colour, and exactly one build item:

``layout="slicer"`` (default; what ``evocad build`` writes)
    One *mesh object* named after the assembly: the print as it lies on the bed.  Every placed body is a
    closed shell of its own inside that mesh (its prototype's welded mesh, moved to its world placement),
    every triangle carries its body's material (per-triangle ``pid``/``p1``), and the whole object is
    shifted in z so that its lowest point is z = 0 (x and y stay where the layout put them).  Beside the
    model, ``Metadata/Slic3r_PE_model.config`` (PrusaSlicer) and ``Metadata/model_settings.config``
    (Bambu Studio / OrcaSlicer) declare one volume per body (its triangle range) and the extruder of its
    material (:attr:`evocad.profile.Material.extruder`), see :mod:`evocad.export.slicer_config`.
    PrusaSlicer 2.5 then loads one object with one part per body, in place, and slices each material
    with its own tool.  (FFF slicers ignore basematerials and turn every mesh object into an object of
    its own that they drop to the bed and arrange separately, so instancing cannot be used here.)
    The package is streamed by evocad (:mod:`.threemf_stream`), a block of bodies at a time: its
    memory does not grow with the grid (30x30: 5.4 million triangles, +99 MiB over the write's start
    against +346 MiB when lib3mf held the whole mesh), and coordinates are exact to six decimals.

``layout="instanced"`` (for PolyJet-style tools that read the Materials extension)
    One mesh object per distinct body solid (the prototype, tessellated once, object-level material),
    one components object per distinct :class:`~evocad.model.Part`, one root components object with one
    component per placed part.  The mesh data grows with the number of distinct solids only; lib3mf
    writes it.

The output is deterministic: the same assembly gives a byte-identical file (the production-extension
UUIDs are name-based, from a digest of the content, and the zip entries carry fixed timestamps).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import threading
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import EvocadError, ExportError, ParameterError
from ..model import Assembly, location_matrix
from ._atomic import atomic_output, check_destination
from ._common import UniqueNames, collect, materials_of, part_instances, resolve, solid_key
from .mesh import mesh_solid, transform_points
from .slicer_config import BAMBU_CONFIG, PRUSA_CONFIG, Volume, bambu_config_pieces, prusa_config_pieces
from .threemf_stream import SlicerPackage, write_package

LAYOUTS = ("slicer", "instanced")

__all__ = ["export_3mf", "read_3mf", "LAYOUTS"]

_WRAPPER: Any = None
_WRAPPER_LOCK = threading.Lock()


def _lib3mf():
    try:
        import lib3mf
    except ImportError as exc:  # pragma: no cover - lib3mf is a dependency
        raise ExportError(f"3MF export needs the 'lib3mf' package: {exc}") from None
    return lib3mf


def _wrapper():
    """The process-wide lib3mf wrapper (loading the shared library once)."""
    global _WRAPPER
    with _WRAPPER_LOCK:
        if _WRAPPER is None:
            _WRAPPER = _lib3mf().get_wrapper()
        return _WRAPPER


def _transform(m: np.ndarray):
    """lib3mf Transform of a 4x4 column-vector matrix (3MF stores the transpose, row-vector convention)."""
    lib3mf = _lib3mf()
    t = lib3mf.Transform()
    for i in range(3):
        for j in range(3):
            t.Fields[i][j] = float(m[j, i])
    for j in range(3):
        t.Fields[3][j] = float(m[j, 3])
    return t


def _matrix(t: Any) -> np.ndarray:
    """4x4 column-vector matrix of a lib3mf Transform."""
    m = np.eye(4)
    for i in range(3):
        for j in range(3):
            m[j, i] = t.Fields[i][j]
    for j in range(3):
        m[j, 3] = t.Fields[3][j]
    return m


def _set_geometry(mesh_object: Any, vertices: np.ndarray, triangles: np.ndarray) -> None:
    """Hand the arrays to lib3mf in one call, without building per-vertex Python structures.

    The generated binding's ``SetGeometry`` copies each vertex into a ctypes structure in a Python loop;
    this passes pointers into contiguous float32 / uint32 numpy buffers (whose memory layout is exactly
    lib3mf's packed ``Position``/``Triangle`` arrays) to the same C function.
    """
    lib3mf = _lib3mf()
    v = np.ascontiguousarray(vertices, dtype=np.float32)
    t = np.ascontiguousarray(triangles, dtype=np.uint32)
    w = mesh_object._wrapper
    fn = getattr(w.lib, "lib3mf_meshobject_setgeometry", None)
    if fn is None:  # pragma: no cover - other binding versions: slow but correct
        mesh_object.SetGeometry([lib3mf.Position((ctypes.c_float * 3)(*p)) for p in v],
                                [lib3mf.Triangle((ctypes.c_uint32 * 3)(*q)) for q in t])
        return
    w.checkError(mesh_object, fn(
        mesh_object._handle,
        ctypes.c_uint64(len(v)), v.ctypes.data_as(ctypes.POINTER(lib3mf.Position)),
        ctypes.c_uint64(len(t)), t.ctypes.data_as(ctypes.POINTER(lib3mf.Triangle)),
    ))


def _get_geometry(mesh_object: Any) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (float64 (n, 3), mm) and triangles (int64 (m, 3)) of a lib3mf mesh object, in bulk."""
    lib3mf = _lib3mf()
    w = mesh_object._wrapper
    n = mesh_object.GetVertexCount()
    m = mesh_object.GetTriangleCount()
    v = np.zeros((n, 3), dtype=np.float32)
    t = np.zeros((m, 3), dtype=np.uint32)
    needed = ctypes.c_uint64(0)
    w.checkError(mesh_object, w.lib.lib3mf_meshobject_getvertices(
        mesh_object._handle, ctypes.c_uint64(n), ctypes.byref(needed), v.ctypes.data_as(ctypes.POINTER(lib3mf.Position))))
    w.checkError(mesh_object, w.lib.lib3mf_meshobject_gettriangleindices(
        mesh_object._handle, ctypes.c_uint64(m), ctypes.byref(needed), t.ctypes.data_as(ctypes.POINTER(lib3mf.Triangle))))
    return v.astype(np.float64), t.astype(np.int64)


def _rgba(hex_color: str) -> tuple[int, int, int, int]:
    s = hex_color.lstrip("#")
    return int(s[0:2], 16), int(s[2:4], 16), int(s[4:6], 16), 255


def _new_model(asm: Assembly):
    """A lib3mf model with unit, metadata and the basematerials group; returns (model, gid, pindex by key)."""
    from .. import __version__

    lib3mf = _lib3mf()
    wrapper = _wrapper()
    mats = materials_of(asm)
    model = wrapper.CreateModel()
    model.SetUnit(lib3mf.ModelUnit.MilliMeter)
    meta = model.GetMetaDataGroup()
    meta.AddMetaData("", "Title", asm.name, "xs:string", False)
    meta.AddMetaData("", "Application", f"evocad {__version__}", "xs:string", False)
    group = model.AddBaseMaterialGroup()
    pids = {key: group.AddMaterial(m.key, wrapper.RGBAToColor(*_rgba(m.color))) for key, m in mats.items()}
    return model, group.GetUniqueResourceID(), pids


def _build_slicer_model(asm: Assembly, tolerance: float, angular_tolerance: float) -> SlicerPackage:
    """The ``slicer`` layout: one mesh object, one shell per placed body, slicer volume metadata; streamed
    by :func:`_write_file` (:mod:`.threemf_stream`: bounded memory whatever the grid size)."""
    from .. import __version__

    mats = materials_of(asm)
    index = {key: i for i, key in enumerate(mats)}
    protos = collect(asm)
    meshes = {key: mesh_solid(b.solid, tolerance, angular_tolerance) for key, b in protos.solids.items()}
    names = UniqueNames()
    placed, volumes = [], []  # (prototype vertices, triangles, world matrix, material index) per body
    nt = 0
    zmin = np.inf
    digest = hashlib.sha256(asm.name.encode("utf-8"))  # the content: prototype meshes, placements, materials
    order = {key: i for i, key in enumerate(meshes)}
    for key, (v, t) in meshes.items():
        digest.update(np.ascontiguousarray(v, np.float64).data)
        digest.update(np.ascontiguousarray(t, np.int64).data)
    for part, world, path in part_instances(asm):
        for b in part.bodies:
            key = solid_key(b)
            v, t = meshes[key]
            m = world @ location_matrix(b.location)
            zmin = min(zmin, float((v @ m[2, :3] + m[2, 3]).min(initial=np.inf)))
            placed.append((v, t, m, index[b.material]))
            digest.update(np.array([order[key], index[b.material]], np.int64).data)
            digest.update(np.ascontiguousarray(m, np.float64).data)
            volumes.append(Volume(names("_".join(path[1:] + (b.name,))), b.material, mats[b.material].extruder,
                                  nt, nt + len(t) - 1))
            nt += len(t)
    if not volumes:
        raise ExportError(f"cannot export {asm.name!r}: the assembly places no parts")
    ns = _uuid_namespace(digest.hexdigest())
    oid = 2
    return SlicerPackage(
        name=asm.name, application=f"evocad {__version__}",
        materials=[(m.key, "#%02X%02X%02X%02X" % _rgba(m.color)) for m in mats.values()],
        object_material=index[volumes[0].material], placed=placed, zmin=zmin,
        uuids={"object": str(uuid.uuid5(ns, f"object/{oid}")), "build": str(uuid.uuid5(ns, "build")),
               "item": str(uuid.uuid5(ns, "item/0"))},
        attachments=[(PRUSA_CONFIG, lambda: prusa_config_pieces(oid, asm.name, volumes)),
                     (BAMBU_CONFIG, lambda: bambu_config_pieces(oid, asm.name, volumes))],
        object_id=oid)


def _build_model(asm: Assembly, tolerance: float, angular_tolerance: float):
    """The ``instanced`` layout: shared mesh objects, components per part, one root components object."""
    lib3mf = _lib3mf()
    protos = collect(asm)
    # mesh first: invalid tolerances or meshing failures surface before lib3mf work
    meshes = {key: mesh_solid(b.solid, tolerance, angular_tolerance) for key, b in protos.solids.items()}
    model, gid, pids = _new_model(asm)

    mesh_objects = {}
    for key, body in protos.solids.items():
        v, t = meshes[key]
        mo = model.AddMeshObject()
        mo.SetName(body.name)
        mo.SetType(lib3mf.ObjectType.Model)
        _set_geometry(mo, v, t)
        mo.SetObjectLevelProperty(gid, pids[body.material])
        mesh_objects[key] = mo

    part_objects = {}
    for pid, part in protos.parts.items():
        co = model.AddComponentsObject()
        co.SetName(part.name)
        for b in part.bodies:
            co.AddComponent(mesh_objects[solid_key(b)], _transform(location_matrix(b.location)))
        part_objects[pid] = co

    root = model.AddComponentsObject()
    root.SetName(asm.name)
    n = 0
    for part, world, _path in part_instances(asm):
        root.AddComponent(part_objects[id(part)], _transform(world))
        n += 1
    if n == 0:
        raise ExportError(f"cannot export {asm.name!r}: the assembly places no parts")
    model.AddBuildItem(root, _wrapper().GetIdentityTransform())
    _stable_uuids(model, _content_seed(asm, meshes) + f"/{n}")
    return model


def _uuid_namespace(seed: str) -> uuid.UUID:
    """The namespace of a file's name-based (RFC 4122 version 5) UUIDs, from ``seed`` (a content digest)."""
    return uuid.uuid5(uuid.NAMESPACE_URL, "https://evocad.invalid/3mf/" + seed)


def _stable_uuids(model: Any, seed: str) -> None:
    """Replace lib3mf's random production UUIDs by name-based ones (RFC 4122 version 5) derived from
    ``seed`` (a digest of the content), so that the same input gives a byte-identical file."""
    ns = _uuid_namespace(seed)
    model.SetBuildUUID(str(uuid.uuid5(ns, "build")))
    it = model.GetObjects()
    while it.MoveNext():
        o = it.GetCurrentObject()
        oid = o.GetUniqueResourceID()
        o.SetUUID(str(uuid.uuid5(ns, f"object/{oid}")))
        if o.IsComponentsObject():
            co = model.GetComponentsObjectByID(oid)
            for k in range(co.GetComponentCount()):
                co.GetComponent(k).SetUUID(str(uuid.uuid5(ns, f"object/{oid}/component/{k}")))
    it = model.GetBuildItems()
    k = 0
    while it.MoveNext():
        it.GetCurrent().SetUUID(str(uuid.uuid5(ns, f"item/{k}")))
        k += 1


def _content_seed(asm: Assembly, meshes: "dict[Any, Any]") -> str:
    h = hashlib.sha256(asm.name.encode("utf-8"))
    for v, t in meshes.values():  # (the arrays' buffers: no bytes copies of a large grid's mesh)
        h.update(np.ascontiguousarray(v, dtype=np.float32).data)
        h.update(np.ascontiguousarray(t, dtype=np.uint32).data)
    return h.hexdigest()


def _write_file(model: Any, tmp: Path) -> None:
    """Write the model (a lib3mf model, or a :class:`SlicerPackage` to stream) to ``tmp`` (separate so
    tests can inject a failure)."""
    if isinstance(model, SlicerPackage):
        write_package(model, tmp)
        return
    writer = model.QueryWriter("3mf")
    writer.WriteToFile(os.fspath(tmp))


def export_3mf(obj: Any, path: "str | os.PathLike[str]", *, tolerance: float = 0.01,
               angular_tolerance: float = 0.2, layout: str = "slicer") -> Path:
    """Write ``obj`` as a 3MF file: one material per body, one build item.

    ``obj``: anything :func:`evocad.model.as_assembly` takes (evocad objects, build123d shapes, cadquery
    workplanes/assemblies).  ``layout`` is ``"slicer"`` (one object lying on z = 0 with one volume per body
    and the extruder of each material; for FFF slicers) or ``"instanced"`` (shared meshes placed by
    components, geometry where it is); see the module docs.  ``tolerance`` is the absolute linear mesh
    deflection in mm, ``angular_tolerance`` the angular one in radians.
    The write is atomic: on failure nothing new is left at ``path`` and a previous file there is kept.
    Returns the path written.  Raises :class:`~evocad.errors.ExportError` naming the path and the cause,
    :class:`~evocad.errors.ParameterError` for a non-positive tolerance.
    """
    if layout not in LAYOUTS:
        raise ParameterError("layout", layout, f"valid: {', '.join(LAYOUTS)}")
    dest = check_destination(path)
    asm = resolve(obj)
    build = _build_slicer_model if layout == "slicer" else _build_model
    try:
        model = build(asm, tolerance, angular_tolerance)
    except EvocadError:
        raise
    except Exception as exc:
        raise ExportError(f"cannot write {dest}: building the 3MF model failed: {exc}") from exc
    with atomic_output(dest) as tmp:
        _write_file(model, tmp)
    return dest


# --------------------------------------------------------------------------------------------------
# Reading back
# --------------------------------------------------------------------------------------------------


def _read_model(path: Path, strict: bool) -> tuple[Any, list[tuple[int, str]]]:
    wrapper = _wrapper()
    model = wrapper.CreateModel()
    reader = model.QueryReader("3mf")
    reader.SetStrictModeActive(strict)
    reader.ReadFromFile(os.fspath(path))
    warnings = [reader.GetWarning(i) for i in range(reader.GetWarningCount())]
    return model, warnings


def _read_strict_then_lenient(p: Path) -> tuple[Any, list[tuple[int, str]], "str | None"]:
    """Read ``p`` in lib3mf's strict mode, else leniently: ``(model, warnings, strict_error)``, where
    ``strict_error`` is the strict-mode error (None if the strict read succeeded)."""
    lib3mf = _lib3mf()
    strict_error = None
    try:
        model, warnings = _read_model(p, True)
    except lib3mf.ELib3MFException as exc:
        strict_error = str(exc)
        try:
            model, warnings = _read_model(p, False)
        except lib3mf.ELib3MFException as exc2:
            raise ExportError(f"cannot read {p}: {exc2}") from None
    return model, warnings, strict_error


def _read_metadata(model: Any) -> dict[str, str]:
    """The model's metadata, name -> value."""
    meta = {}
    mg = model.GetMetaDataGroup()
    for i in range(mg.GetMetaDataCount()):
        md = mg.GetMetaData(i)
        meta[md.GetName()] = md.GetValue()
    return meta


def _read_material_groups(model: Any) -> tuple[list[dict[str, Any]], dict[tuple[int, int], str]]:
    """The base material groups (:func:`read_3mf`'s ``material_groups``) and the material name of every
    (group resource id, property index)."""
    wrapper = _wrapper()
    groups = []
    mat_names: dict[tuple[int, int], str] = {}
    it = model.GetBaseMaterialGroups()
    while it.MoveNext():
        g = it.GetCurrentBaseMaterialGroup()
        gid = g.GetUniqueResourceID()
        entries = []
        for pid in g.GetAllPropertyIDs():
            r, gg, b, a = wrapper.ColorToRGBA(g.GetDisplayColor(pid))
            name = g.GetName(pid)
            entries.append({"pindex": pid, "name": name, "color": f"#{r:02x}{gg:02x}{b:02x}", "alpha": a})
            mat_names[(gid, pid)] = name
        groups.append({"id": gid, "materials": entries})
    return groups, mat_names


def _read_object(model: Any, o: Any, mat_names: dict[tuple[int, int], str], geometry: bool) -> dict[str, Any]:
    """:func:`read_3mf`'s description of the object resource ``o``."""
    oid = o.GetUniqueResourceID()
    entry: dict[str, Any] = {"id": oid, "name": o.GetName(), "material": None, "components": []}
    if o.IsMeshObject():
        mo = model.GetMeshObjectByID(oid)
        entry["type"] = "mesh"
        entry["vertices"] = mo.GetVertexCount()
        entry["triangles"] = mo.GetTriangleCount()
        gid, pid, has = mo.GetObjectLevelProperty()
        if has:
            entry["material"] = mat_names.get((gid, pid), f"<resource {gid} index {pid}>")
        if geometry:
            entry["mesh"] = _get_geometry(mo)
    elif o.IsComponentsObject():
        co = model.GetComponentsObjectByID(oid)
        entry["type"] = "components"
        entry["vertices"] = entry["triangles"] = 0
        for k in range(co.GetComponentCount()):
            c = co.GetComponent(k)
            m = _matrix(c.GetTransform()) if c.HasTransform() else np.eye(4)
            entry["components"].append((c.GetObjectResourceID(), m))
    else:  # pragma: no cover - other object kinds (e.g. beam lattices) are not written by evocad
        entry["type"] = "other"
        entry["vertices"] = entry["triangles"] = 0
    return entry


def _read_build_items(model: Any) -> list[dict[str, Any]]:
    """The build items: object resource id and 4x4 transform (mm)."""
    items = []
    it = model.GetBuildItems()
    while it.MoveNext():
        bi = it.GetCurrent()
        m = _matrix(bi.GetObjectTransform()) if bi.HasObjectTransform() else np.eye(4)
        items.append({"object": bi.GetObjectResourceID(), "transform": m})
    return items


def _flatten_placements(p: Path, objects: dict[int, dict[str, Any]],
                        items: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Every mesh object at its world transform (build item times component transforms); raises
    :class:`~evocad.errors.ExportError` naming ``p`` if components nest deeper than 64 levels."""
    placements: list[dict[str, Any]] = []

    def flatten(oid: int, m: np.ndarray, depth: int) -> None:
        if depth > 64:
            raise ExportError(f"cannot read {p}: components nest deeper than 64 levels (a cycle?)")
        o = objects.get(oid)
        if o is None:
            return
        if o["type"] == "mesh":
            placements.append({"object": oid, "name": o["name"], "material": o["material"], "matrix": m})
        for cid, cm in o["components"]:
            flatten(cid, m @ cm, depth + 1)

    for bi in items:
        flatten(bi["object"], bi["transform"], 0)
    return placements


def read_3mf(path: "str | os.PathLike[str]", *, geometry: bool = False) -> dict[str, Any]:
    """Read a 3MF file with lib3mf and describe it.

    First reads in lib3mf's strict mode; ``strict`` is True when that succeeded with no warnings (the
    strict-mode error, if any, is in ``strict_error`` and the file is then read leniently).  Returns::

        {"path", "unit", "strict", "strict_error", "warnings": [(code, text)], "metadata": {name: value},
         "material_groups": [{"id", "materials": [{"pindex", "name", "color", "alpha"}]}],
         "materials": {name: "#rrggbb"} (every group),
         "objects": {id: {"id", "name", "type": "mesh" | "components", "material": name | None,
                          "vertices": n, "triangles": m, "components": [(object id, 4x4)],
                          "mesh": (vertices, triangles) if geometry}},
         "build_items": [{"object": id, "transform": 4x4}],
         "placements": [{"object": id, "name", "material", "matrix": 4x4}]}

    ``placements`` lists every mesh object at its world transform (build item times component
    transforms).  Units: millimetres.  Raises :class:`~evocad.errors.ExportError` if the file cannot be read.
    """
    p = Path(os.fspath(path))
    if not p.is_file():
        raise ExportError(f"cannot read {p}: no such file")
    model, warnings, strict_error = _read_strict_then_lenient(p)
    unit = model.GetUnit()
    groups, mat_names = _read_material_groups(model)
    objects: dict[int, dict[str, Any]] = {}
    it = model.GetObjects()
    while it.MoveNext():
        entry = _read_object(model, it.GetCurrentObject(), mat_names, geometry)
        objects[entry["id"]] = entry
    items = _read_build_items(model)
    return {
        "path": str(p),
        "unit": getattr(unit, "name", str(unit)),
        "strict": strict_error is None and not warnings,
        "strict_error": strict_error,
        "warnings": warnings,
        "metadata": _read_metadata(model),
        "material_groups": groups,
        "materials": {m["name"]: m["color"] for g in groups for m in g["materials"]},
        "objects": objects,
        "build_items": items,
        "placements": _flatten_placements(p, objects, items),
    }
