"""Per-material binary STL export and the shared tessellation helper."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

import evocad
from evocad import FoldJoint, LinearStretch, RingStretch
from evocad.errors import ExportError, ParameterError
from evocad.export import export_stl_per_material, mesh_solid
from evocad.export import stl as stl_module
from evocad.export.mesh import closed_edges

from _helpers import hand_assembly




OBJECTS = {
    "fold": lambda: FoldJoint.for_angle(109),
    "fold_rotated": lambda: FoldJoint.for_angle(150, plane_rotation=35.0, extrapolate=True),
    "linear": lambda: LinearStretch.for_extension(2.6),
    "ring": lambda: RingStretch.for_extension(8),
    "hand": hand_assembly,
}


@pytest.mark.parametrize("kind", sorted(OBJECTS))
def test_one_watertight_file_per_material(kind: str, tmp_path: Path) -> None:
    obj = OBJECTS[kind]()
    asm = evocad.as_assembly(obj)
    out = export_stl_per_material(obj, tmp_path, stem=kind)
    used = {p.body.material for p in asm.placements()}
    assert set(out) == used
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(f"{kind}_{m}.stl" for m in used)
    for mat, path in out.items():
        assert path == tmp_path / f"{kind}_{mat}.stl"
        assert path.read_bytes()[:5].lower() != b"solid", "must be binary STL"
        mesh = trimesh.load(path, file_type="stl")
        assert mesh.is_watertight and mesh.is_winding_consistent
        want = sum(p.body.volume for p in asm.placements() if p.body.material == mat)
        assert mesh.volume == pytest.approx(want, rel=0.01)
        n_bodies = sum(1 for p in asm.placements() if p.body.material == mat)
        assert len(mesh.split(only_watertight=True)) == n_bodies, "one closed shell per placed body"


def test_world_coordinates(tmp_path: Path) -> None:
    asm = hand_assembly()
    out = export_stl_per_material(asm, tmp_path)
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for pl in asm.placements():
        bb = pl.shape.bounding_box(optimal=True)
        lo = np.minimum(lo, [bb.min.X, bb.min.Y, bb.min.Z])
        hi = np.maximum(hi, [bb.max.X, bb.max.Y, bb.max.Z])
    pts = np.concatenate([trimesh.load(p, file_type="stl").vertices for p in out.values()])
    np.testing.assert_allclose(pts.min(axis=0), lo, atol=0.02)  # mesh deflection 0.01 mm
    np.testing.assert_allclose(pts.max(axis=0), hi, atol=0.02)


def test_default_stem_is_the_assembly_name(tmp_path: Path) -> None:
    j = FoldJoint.for_angle(109)
    out = export_stl_per_material(j, tmp_path)
    assert {p.name for p in out.values()} == {f"{j.name}_rigid.stl", f"{j.name}_expanding.stl"}
    weird = export_stl_per_material(j, tmp_path, stem="my part/v2")
    assert {p.name for p in weird.values()} == {"my_part_v2_rigid.stl", "my_part_v2_expanding.stl"}


def test_top_level_lazy_reexport() -> None:
    assert evocad.export_stl_per_material is export_stl_per_material


def test_missing_directory_is_an_export_error(tmp_path: Path) -> None:
    with pytest.raises(ExportError) as exc:
        export_stl_per_material(FoldJoint.for_angle(109), tmp_path / "nope")
    assert str(tmp_path / "nope") in str(exc.value)


def test_failure_writes_no_file_and_keeps_old_ones(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    j = FoldJoint.for_angle(109)
    first = export_stl_per_material(j, tmp_path, stem="x")
    before = {k: p.read_bytes() for k, p in first.items()}
    calls = []

    def broken(tmp, records, header):
        calls.append(tmp)
        if len(calls) == 2:  # the first material's file is complete, the second fails
            raise OSError(5, "Input/output error")
        stl_module.write_binary_stl(tmp, records[:1], header)

    monkeypatch.setattr(stl_module, "_write_file", broken)
    with pytest.raises(ExportError, match="Input/output error"):
        export_stl_per_material(RingStretch.for_extension(8), tmp_path, stem="x")
    assert {k: p.read_bytes() for k, p in first.items()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x_expanding.stl", "x_rigid.stl"]


# --------------------------------------------------------------------------------------------------
# mesh_solid
# --------------------------------------------------------------------------------------------------


def test_mesh_solid_closed_outward_and_cached() -> None:
    for b in FoldJoint.for_angle(109).prototype().bodies + RingStretch.for_extension(8).prototype().bodies:
        v, t = mesh_solid(b.solid, 0.01, 0.2)
        assert v.dtype == np.float64 and v.shape[1] == 3 and t.shape[1] == 3
        assert closed_edges(t), b.name
        m = trimesh.Trimesh(v, t, process=False)
        assert m.is_watertight and m.volume > 0
        assert m.volume == pytest.approx(b.volume, rel=0.01)
        again = mesh_solid(b.solid, 0.01, 0.2)
        assert again.vertices is v and again.triangles is t
        assert not v.flags.writeable


def test_mesh_solid_reversed_solid_stays_outward() -> None:
    from build123d import Solid

    b = RingStretch.for_extension(8).prototype().bodies[0]
    rev = Solid(b.solid.wrapped.Reversed())
    v, t = mesh_solid(rev, 0.01, 0.2)
    m = trimesh.Trimesh(v, t, process=False)
    # every face of the reversed solid is reversed: the mesh is the same closed surface wound inward
    assert closed_edges(t)
    assert m.volume == pytest.approx(-b.volume, rel=0.01)


def test_mesh_solid_deflection_is_absolute() -> None:
    big = RingStretch.for_extension(8).prototype().bodies[1]
    fine = mesh_solid(big.solid, 0.002, 0.5)
    coarse = mesh_solid(big.solid, 0.05, 0.5)
    assert len(fine.triangles) > 2 * len(coarse.triangles)
    assert abs(trimesh.Trimesh(*fine).volume - big.volume) < abs(trimesh.Trimesh(*coarse).volume - big.volume)


@pytest.mark.parametrize("bad", [0, -1.0, float("nan"), "0.1", True])
def test_mesh_solid_rejects_bad_tolerance(bad) -> None:
    b = FoldJoint.for_angle(109).prototype().bodies[0]
    with pytest.raises(ParameterError):
        mesh_solid(b.solid, bad)
