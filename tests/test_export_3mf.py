"""3MF export: lib3mf strict reading, one material group, shared meshes, watertight meshes, placements,
atomic writes, and PrusaSlicer 2.5 as a real client."""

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
        out[kind] = (evocad.as_assembly(obj), export_3mf(obj, d / f"{kind}.3mf"))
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
        info = read_3mf(export_3mf(obj, tmp_path / f"{name}.3mf"))
        assert info["strict"] and len(info["placements"]) == n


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
        sizes[n] = export_3mf(a, tmp_path / f"g{n}.3mf").stat().st_size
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
# PrusaSlicer 2.5 as a client
# --------------------------------------------------------------------------------------------------

from _helpers import needs_prusa, run_prusa


@pytest.mark.slicer
@needs_prusa
@pytest.mark.parametrize("kind", ["fold", "linear", "ring", "hand"])
def test_prusaslicer_reads_every_object_manifold(kind: str, written, tmp_path: Path) -> None:
    asm, path = written[kind]
    r = run_prusa(["--info", str(path)], tmp_path / "home")
    assert r.returncode == 0, r.stderr[-2000:]
    manifold = re.findall(r"^manifold = (\w+)", r.stdout, flags=re.M)
    # PrusaSlicer 2.5 turns each component of a foreign 3MF into its own object: one per placed body
    assert len(manifold) == len(list(asm.placements()))
    assert set(manifold) == {"yes"}, r.stdout[-2000:]
    volumes = sorted(float(v) for v in re.findall(r"^volume = ([\d.eE+-]+)", r.stdout, flags=re.M))
    want = sorted(p.body.volume for p in asm.placements())
    np.testing.assert_allclose(volumes, want, rtol=0.01)


@pytest.mark.slow  # slicing the hand takes ~30 s
@pytest.mark.slicer
@needs_prusa
@pytest.mark.parametrize("kind", ["fold", "hand"])
def test_prusaslicer_slices_to_gcode(kind: str, written, tmp_path: Path) -> None:
    _, path = written[kind]
    gcode = tmp_path / f"{kind}.gcode"
    # The hinge strips are 0.17 mm thick (PolyJet-scale).  PrusaSlicer drops each body onto the bed as
    # its own object, so with its FDM default 0.2 mm first layer the strips would yield no layer at all
    # ("No layers were detected"); 0.05 mm layers slice every body.
    r = run_prusa(["--export-gcode", str(path), "--output", str(gcode),
               "--layer-height", "0.05", "--first-layer-height", "0.05"], tmp_path / "home", timeout=300.0)
    assert r.returncode == 0, (r.stdout[-2000:], r.stderr[-2000:])
    assert gcode.is_file() and gcode.stat().st_size > 1000
    text = gcode.read_text(errors="replace")
    assert re.search(r"^G1 .*E[\d.]+", text, flags=re.M), "no extrusion moves"
