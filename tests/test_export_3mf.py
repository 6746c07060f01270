"""3MF export: lib3mf strict reading, one material group, the instanced layout (shared meshes, placements),
the slicer layout (one object on z = 0, one volume per body, extruders), determinism and atomic writes.
PrusaSlicer as a real client: tests/test_slicer.py."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import trimesh
from build123d import Location

import evocad
from evocad import Assembly, FoldJoint, LinearStretch, RingStretch
from evocad.errors import ExportError, ParameterError
from evocad.export import clear_mesh_cache, export_3mf, read_3mf
from evocad.export import threemf as threemf_module
from evocad.export.slicer_config import read_volumes
from evocad.model import location_matrix

from _helpers import hand_assembly




OBJECTS = {
    "fold": lambda: FoldJoint.for_angle(109),
    "fold_rotated": lambda: FoldJoint.for_angle(150, plane_rotation=35.0, extrapolate=True),
    "linear": lambda: LinearStretch.for_extension(2.6),
    "ring": lambda: RingStretch.for_extension(8),
    "hand": hand_assembly,
}


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Assembly, Path]]:
    d = tmp_path_factory.mktemp("3mf")
    out = {}
    for kind, make in OBJECTS.items():
        obj = make()
        out[kind] = (evocad.as_assembly(obj), export_3mf(obj, d / f"{kind}.3mf", layout="instanced"))
    return out


def solid_frame(body) -> np.ndarray:
    return location_matrix(Location(body.solid.wrapped.Location()))


# --------------------------------------------------------------------------------------------------
# Structure
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", sorted(OBJECTS))
def test_strict_read_and_materials(kind: str, written) -> None:
    asm, path = written[kind]
    info = read_3mf(path)
    assert info["strict"], (info["strict_error"], info["warnings"])
    assert info["warnings"] == []
    assert info["unit"] == "MilliMeter"
    groups = info["material_groups"]
    assert len(groups) == 1
    names = [m["name"] for m in groups[0]["materials"]]
    assert names == list(asm.materials)
    assert {"rigid", "expanding"} <= set(names)
    for m in groups[0]["materials"]:
        assert m["color"] == asm.materials[m["name"]].color and m["alpha"] == 255
    assert info["materials"] == {k: m.color for k, m in asm.materials.items()}
    meshes = [o for o in info["objects"].values() if o["type"] == "mesh"]
    assert meshes and all(o["material"] in asm.materials for o in meshes)


def test_accepts_part_body_and_body_list(tmp_path: Path) -> None:
    j = FoldJoint.for_angle(109)
    bodies = j.bodies()
    for name, obj, n in (("part", j.part(), 6), ("body", bodies[3], 1), ("list", bodies[:3], 3)):
        info = read_3mf(export_3mf(obj, tmp_path / f"{name}.3mf", layout="instanced"))
        assert info["strict"] and len(info["placements"]) == n
        vols = read_volumes(export_3mf(obj, tmp_path / f"{name}_s.3mf"))
        assert len(vols["prusa"]) == len(vols["bambu"]) == n


@pytest.mark.parametrize("kind", sorted(OBJECTS))
def test_one_mesh_per_distinct_solid_and_placements(kind: str, written) -> None:
    asm, path = written[kind]
    info = read_3mf(path)
    objs = info["objects"]
    meshes = [o for o in objs.values() if o["type"] == "mesh"]
    comps = [o for o in objs.values() if o["type"] == "components"]
    solids = {(id(b.solid), b.material) for p in asm.parts() for b in p.bodies}
    assert len(meshes) == len(solids)
    assert len(comps) == len(asm.parts()) + 1  # one per part + the root
    assert len(info["build_items"]) == 1
    root = objs[info["build_items"][0]["object"]]
    assert root["name"] == asm.name
    n_part_instances = sum(1 for _ in _part_instances(asm))
    assert len(root["components"]) == n_part_instances

    placements = list(asm.placements())
    got = info["placements"]
    assert len(got) == len(placements)
    for pl, g in zip(placements, got):
        assert g["material"] == pl.body.material
        want = location_matrix(pl.location) @ solid_frame(pl.body)
        np.testing.assert_allclose(g["matrix"], want, atol=1e-4)  # float32 transforms in the file


def _part_instances(asm: Assembly):
    for inst in asm.instances:
        if isinstance(inst.item, Assembly):
            yield from _part_instances(inst.item)
        else:
            yield inst


@pytest.mark.parametrize("kind", sorted(OBJECTS))
def test_meshes_watertight_with_brep_volume(kind: str, written) -> None:
    asm, path = written[kind]
    info = read_3mf(path, geometry=True)
    objs = info["objects"]
    seen = set()
    for pl, g in zip(asm.placements(), info["placements"]):
        if g["object"] in seen:
            continue
        seen.add(g["object"])
        v, t = objs[g["object"]]["mesh"]
        m = trimesh.Trimesh(v, t, process=True)
        assert m.is_watertight and m.is_winding_consistent, g["name"]
        assert m.volume > 0, "outward orientation"
        assert m.volume == pytest.approx(pl.body.volume, rel=0.01), g["name"]
    assert len(seen) == sum(o["type"] == "mesh" for o in objs.values())


def test_file_size_follows_distinct_solids(tmp_path: Path) -> None:
    j = FoldJoint.for_angle(109)
    proto = j.prototype()
    sizes = {}
    for n in (10, 100):
        a = Assembly(f"g{n}")
        for i in range(n):
            a.add(proto, Location((12.0 * (i % 10), 12.0 * (i // 10), 0.0)) * j.placement, f"j{i}")
        sizes[n] = export_3mf(a, tmp_path / f"g{n}.3mf", layout="instanced").stat().st_size
        info = read_3mf(tmp_path / f"g{n}.3mf")
        assert sum(o["type"] == "mesh" for o in info["objects"].values()) == 4
        assert len(info["placements"]) == 6 * n
    # measured: ~8.2 KB for 10 placements, ~11 KB for 100 (a component line each, meshes written once)
    assert sizes[100] < 2 * sizes[10]


def test_tolerance_controls_mesh_density(tmp_path: Path) -> None:
    ring = RingStretch.for_extension(8)
    fine = read_3mf(export_3mf(ring, tmp_path / "fine.3mf", tolerance=0.002))
    coarse = read_3mf(export_3mf(ring, tmp_path / "coarse.3mf", tolerance=0.05, angular_tolerance=0.5))
    tri = lambda info: sum(o["triangles"] for o in info["objects"].values())  # noqa: E731
    assert tri(fine) > 2 * tri(coarse)
    with pytest.raises(ParameterError, match="tolerance"):
        export_3mf(ring, tmp_path / "bad.3mf", tolerance=0)
    assert not (tmp_path / "bad.3mf").exists()


def test_output_is_reproducible_geometry(tmp_path: Path) -> None:
    j = FoldJoint.for_angle(109)
    a = read_3mf(export_3mf(j, tmp_path / "a.3mf"), geometry=True)
    # meshing the same solids finer leaves a finer triangulation on the shapes; BRepMesh would keep it
    export_3mf(j, tmp_path / "fine.3mf", tolerance=0.001)
    clear_mesh_cache()
    b = read_3mf(export_3mf(j, tmp_path / "b.3mf"), geometry=True)
    for oa, ob in zip(a["objects"].values(), b["objects"].values()):
        if oa["type"] == "mesh":
            np.testing.assert_array_equal(oa["mesh"][0], ob["mesh"][0])
            np.testing.assert_array_equal(oa["mesh"][1], ob["mesh"][1])


def test_top_level_lazy_reexport() -> None:
    assert evocad.export_3mf is export_3mf


# --------------------------------------------------------------------------------------------------
# Atomic writes
# --------------------------------------------------------------------------------------------------


def test_missing_directory_is_an_export_error(tmp_path: Path) -> None:
    target = tmp_path / "missing" / "x.3mf"
    with pytest.raises(ExportError) as exc:
        export_3mf(FoldJoint.for_angle(109), target)
    assert str(tmp_path / "missing") in str(exc.value)
    assert not target.parent.exists()


def test_failed_write_leaves_previous_file_intact(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "x.3mf"
    export_3mf(FoldJoint.for_angle(109), target)
    before = target.read_bytes()

    def broken(model, tmp):
        Path(tmp).write_bytes(b"PK\x03\x04 truncated")
        raise RuntimeError("disk full")

    monkeypatch.setattr(threemf_module, "_write_file", broken)
    with pytest.raises(ExportError) as exc:
        export_3mf(RingStretch.for_extension(8), target)
    assert str(target) in str(exc.value) and "disk full" in str(exc.value)
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["x.3mf"]


def test_read_3mf_reports_a_broken_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.3mf"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ExportError, match="bad.3mf"):
        read_3mf(bad)


# --------------------------------------------------------------------------------------------------
# Slicer layout (default) and determinism
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["fold_rotated", "hand", "ring"])
def test_slicer_layout_one_object_on_the_bed_with_a_volume_per_body(kind: str, tmp_path: Path, profile) -> None:
    obj = OBJECTS[kind]()
    asm = evocad.as_assembly(obj)
    path = export_3mf(obj, tmp_path / f"{kind}.3mf")
    info = read_3mf(path, geometry=True)
    assert info["strict"], (info["strict_error"], info["warnings"])
    assert [m["name"] for m in info["material_groups"][0]["materials"]] == list(asm.materials)
    (obj_info,) = info["objects"].values()
    assert obj_info["type"] == "mesh" and obj_info["name"] == asm.name
    assert len(info["build_items"]) == 1
    v, t = obj_info["mesh"]
    assert v[:, 2].min() == pytest.approx(0.0, abs=1e-6)
    placements = list(asm.placements())
    vols = read_volumes(path)
    assert len(vols["prusa"]) == len(placements) and len(vols["bambu"]) == len(placements)
    names = [x["name"] for x in vols["prusa"]]
    assert len(set(names)) == len(names) and all(re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", n) for n in names)
    assert [x["extruder"] for x in vols["bambu"]] == [x["extruder"] for x in vols["prusa"]]
    # every volume is one closed shell of its body, at its world position (shifted onto the bed)
    z0 = min(pl.shape.bounding_box().min.Z for pl in placements)
    end = -1
    for pl, vol in zip(placements, vols["prusa"]):
        assert vol["first"] == end + 1
        end = vol["last"]
        assert vol["extruder"] == profile.materials[pl.body.material].extruder
        m = trimesh.Trimesh(v, t[vol["first"]: vol["last"] + 1], process=True)
        assert m.is_watertight and m.volume == pytest.approx(pl.body.volume, rel=0.01)
        bb = pl.shape.bounding_box()
        np.testing.assert_allclose(m.bounds[0], [bb.min.X, bb.min.Y, bb.min.Z - z0], atol=0.02)
        np.testing.assert_allclose(m.bounds[1], [bb.max.X, bb.max.Y, bb.max.Z - z0], atol=0.02)
    assert end == len(t) - 1


def test_profile_assigns_rigid_and_expanding_to_extruders(profile) -> None:
    assert profile.materials["rigid"].extruder == 1
    assert profile.materials["expanding"].extruder == 2


@pytest.mark.parametrize("layout", ["slicer", "instanced"])
def test_same_input_gives_byte_identical_files(layout: str, tmp_path: Path) -> None:
    a = export_3mf(hand_assembly(), tmp_path / "a.3mf", layout=layout)
    clear_mesh_cache()
    b = export_3mf(hand_assembly(), tmp_path / "b.3mf", layout=layout)
    assert a.read_bytes() == b.read_bytes()
    if layout == "slicer":  # evocad's own package: no clock in it (writes a second apart would differ)
        import zipfile

        assert {i.date_time for i in zipfile.ZipFile(a).infolist()} == {(1980, 1, 1, 0, 0, 0)}
    c = export_3mf(RingStretch.for_extension(8), tmp_path / "c.3mf", layout=layout)
    assert c.read_bytes() != a.read_bytes()


def test_unknown_layout_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="layout.*slicer, instanced"):
        export_3mf(FoldJoint.for_angle(109), tmp_path / "x.3mf", layout="flat")
    assert not (tmp_path / "x.3mf").exists()


# --------------------------------------------------------------------------------------------------
# The streamed slicer layout (evocad.export.threemf_stream)
# --------------------------------------------------------------------------------------------------


def _world_vertices(pkg) -> np.ndarray:
    """The slicer package's vertices at their world positions on the bed (float64, mm), in file order."""
    from evocad.export.mesh import transform_points

    w = np.concatenate([transform_points(m, pv) for pv, _pt, m, _k in pkg.placed])
    w[:, 2] -= pkg.zmin
    return w


def test_slicer_xml_rows_are_percent_formatted_world_positions(tmp_path: Path) -> None:
    import zipfile

    asm = hand_assembly()
    path = export_3mf(asm, tmp_path / "h.3mf")
    xml = zipfile.ZipFile(path).read("3D/3dmodel.model").decode()
    pkg = threemf_module._build_slicer_model(asm, 0.01, 0.2)
    true = _world_vertices(pkg)
    got = re.findall(r'<vertex x="([^"]+)" y="([^"]+)" z="([^"]+)" />', xml)
    assert got == [tuple(f"{c:.6f}" for c in p) for p in true.tolist()]  # exact to six decimals
    tris = re.findall(r'<triangle v1="(\d+)" v2="(\d+)" v3="(\d+)"( pid="\d+" p1="\d+")? />', xml)
    offsets = np.cumsum([0] + [len(pv) for pv, _pt, _m, _k in pkg.placed])
    want = np.concatenate([pt + o for (_pv, pt, _m, _k), o in zip(pkg.placed, offsets)])
    np.testing.assert_array_equal(np.array([t[:3] for t in tris], int), want)
    # a triangle names its material only where it is not the object's (pindex)
    obj = re.search(r'<object [^>]*pindex="(\d+)"', xml).group(1)
    kinds = np.concatenate([np.full(len(pt), k) for _pv, pt, _m, k in pkg.placed])
    assert [t[3] for t in tris] == [("" if k == int(obj) else f' pid="1" p1="{k}"') for k in kinds]


def test_slicer_vertices_are_the_world_positions_to_float32(tmp_path: Path) -> None:
    asm = hand_assembly()
    info = read_3mf(export_3mf(asm, tmp_path / "h.3mf"), geometry=True)
    (obj,) = info["objects"].values()
    v, _t = obj["mesh"]
    pkg = threemf_module._build_slicer_model(asm, 0.01, 0.2)
    true = _world_vertices(pkg)
    err = np.abs(v - true)
    # six decimals (5e-7 mm), then lib3mf's float32: within one float32 step of each coordinate + 5e-7
    assert np.all(err <= np.spacing(np.abs(true).astype(np.float32)) + 5e-7)


def test_slicer_triangles_carry_their_body_material(tmp_path: Path) -> None:
    import ctypes
    import lib3mf

    asm = hand_assembly()
    path = export_3mf(asm, tmp_path / "h.3mf")
    w = threemf_module._wrapper()
    model = w.CreateModel()
    model.QueryReader("3mf").ReadFromFile(str(path))
    it = model.GetMeshObjects()
    assert it.MoveNext()
    mo = it.GetCurrentMeshObject()
    n = mo.GetTriangleCount()
    props = np.zeros((n, 4), np.uint32)
    need = ctypes.c_uint64(0)
    w.checkError(mo, w.lib.lib3mf_meshobject_getalltriangleproperties(
        mo._handle, ctypes.c_uint64(n), ctypes.byref(need), props.ctypes.data_as(ctypes.POINTER(lib3mf.TriangleProperties))))
    (group,), names = threemf_module._read_material_groups(model)  # one group: property id -> material
    by_pid = {pid: name for (_gid, pid), name in names.items()}
    assert len(set(props[:, 0].tolist())) == 1  # every triangle in that group
    vols = read_volumes(path)["prusa"]
    placements = list(asm.placements())  # the volumes' order
    assert len(vols) == len(placements) and {pl.body.material for pl in placements} == {"rigid", "expanding"}
    for vol, pl in zip(vols, placements):
        rows = props[vol["first"]: vol["last"] + 1, 1:]
        assert {by_pid[int(p)] for p in np.unique(rows)} == {pl.body.material}


def test_a_failing_stream_leaves_no_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from evocad.export import threemf_stream

    target = tmp_path / "x.3mf"
    export_3mf(FoldJoint.for_angle(109), target)
    before = target.read_bytes()
    monkeypatch.setattr(threemf_stream, "MAX_COORDINATE_MM", 1.0)  # every real vertex now "too far"
    with pytest.raises(ExportError, match="beyond 1 mm") as exc:
        export_3mf(hand_assembly(), target)
    assert str(target) in str(exc.value)
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["x.3mf"]


def test_slicer_configs_are_streamed_in_pieces_to_the_same_bytes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The slicer configs are written a few volumes at a time: one volume per piece gives the same file
    as the default pieces, and each config entry is the whole config of the package's volumes."""
    import zipfile

    from evocad.export import slicer_config
    from evocad.export.slicer_config import BAMBU_CONFIG, PRUSA_CONFIG

    a = export_3mf(hand_assembly(), tmp_path / "a.3mf")
    monkeypatch.setattr(slicer_config, "PIECE_VOLUMES", 1)
    b = export_3mf(hand_assembly(), tmp_path / "b.3mf")
    assert a.read_bytes() == b.read_bytes()
    vols = slicer_config.read_volumes(b)
    assert len(vols["prusa"]) == len(vols["bambu"]) == hand_assembly().count()["bodies"] > 1
    pieces = list(slicer_config.prusa_config_pieces(2, "x", [slicer_config.Volume(f"v{i}", "rigid", 1, i, i)
                                                             for i in range(3)]))
    assert len(pieces) == 4  # the head with the first volume, one per volume after it, the tail
    z = zipfile.ZipFile(b)
    assert z.read(PRUSA_CONFIG).startswith(b'<?xml') and z.read(BAMBU_CONFIG).endswith(b"</config>\n")
