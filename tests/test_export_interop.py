"""Interop edges: exporters take build123d shapes and cadquery Workplanes/Assemblies; Body.shape is placed
and Body.solid the prototype; Assembly.to_cadquery keeps the hierarchy with names cadquery accepts."""

from __future__ import annotations

import re
from collections import Counter
from pathlib import Path

import cadquery as cq
import pytest
from build123d import Box, Color, Compound, Cylinder, Location, Pos

import evocad
from evocad import FoldJoint
from evocad.errors import ParameterError
from evocad.export import export_3mf, export_step, export_stl_per_material, read_3mf, read_step
from evocad.model import Body, as_assembly

IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def b3d_tree() -> Compound:
    plate = Box(10, 10, 2)
    plate.label = "expanding"  # a label naming a profile material sets it
    post = Pos(0, 0, 3.5) * Cylinder(2, 5)
    post.label = "post"
    post.color = Color(0.1, 0.1, 0.1)  # nearest profile colour: rigid (#1f1f1f)
    return Compound(children=[plate, post], label="thing")


@pytest.mark.parametrize("make,n,materials", [
    (lambda: Box(1, 2, 3), 1, {"rigid"}),
    (b3d_tree, 2, {"rigid", "expanding"}),
    (lambda: cq.Workplane().box(1, 2, 3).faces(">Z").workplane().circle(0.4).extrude(1), 1, {"rigid"}),
    (lambda: as_assembly(FoldJoint.for_angle(109)).to_cadquery(), 6, {"rigid", "expanding"}),
], ids=["b3d_box", "b3d_tree", "cq_workplane", "cq_assembly"])
def test_exporters_take_foreign_objects(make, n: int, materials: set, tmp_path: Path) -> None:
    obj = make()
    steps = read_step(export_step(obj, tmp_path / "x.step"))
    assert len(steps) == n and {d["material"] for d in steps} == materials
    info = read_3mf(export_3mf(obj, tmp_path / "x.3mf"))
    assert info["strict"]
    assert set(export_stl_per_material(obj, tmp_path)) == materials
    total = sum(p.body.volume for p in as_assembly(obj).placements())
    assert sum(d["volume"] for d in steps) == pytest.approx(total, rel=1e-6)


def test_cadquery_round_trip_keeps_materials_and_places(profile) -> None:
    a = as_assembly(FoldJoint.for_angle(109))
    back = as_assembly(a.to_cadquery())
    want = Counter(p.body.material for p in a.placements())
    assert Counter(p.body.material for p in back.placements()) == want
    for p, q in zip(a.placements(), back.placements()):
        bp, bq = p.shape.bounding_box(), q.shape.bounding_box()
        assert (bp.min - bq.min).length < 1e-9 and (bp.max - bq.max).length < 1e-9


def test_to_cadquery_keeps_the_hierarchy_with_identifier_names() -> None:
    from test_slicer import small_grid

    asm = small_grid()
    q = asm.to_cadquery()
    assert [c.name for c in q.children] == ["nodes", "bars", "joints"]
    keys = list(q.objects)
    assert all(all(IDENT.fullmatch(p) for p in k.split("/")) for k in keys), keys[:5]
    leaves = [k for k in keys if q.objects[k].obj is not None]
    assert len(leaves) == len(list(asm.placements()))
    joint_leaf = next(k for k in leaves if k.startswith("joints/"))
    assert joint_leaf.count("/") == 2  # joints / <joint instance> / <body>
    q.constrain(f"{leaves[0]}@faces@>Z", f"{joint_leaf}@faces@<Z", "Plane")  # selectors parse the names
    q.constrain(leaves[0], "Fixed")
    assert q.objects[joint_leaf].material.name in ("rigid", "expanding")


def test_body_shape_is_placed_and_solid_is_the_prototype() -> None:
    b = FoldJoint.for_angle(109).bodies()[0]
    moved = b.moved(Location((5.0, 0.0, 0.0)))
    assert moved.solid is b.solid
    assert moved.shape.bounding_box().min.X == pytest.approx(b.shape.bounding_box().min.X + 5.0)
    assert moved.solid.bounding_box().min.X == pytest.approx(b.solid.bounding_box().min.X)


def test_identifier_rules() -> None:
    from evocad.model import UniqueNames, identifier

    assert identifier("bar_L17.3601_D2.0000") == "bar_L17_3601_D2_0000"
    assert identifier("3/x@rigid") == "n3_x_rigid"
    assert identifier("///") == "item"
    u = UniqueNames()
    assert [u("a.b"), u("a_b"), u("a-b")] == ["a_b", "a_b_2", "a_b_3"]


@pytest.mark.parametrize("bad", [None, 3, "fold", [], cq.Workplane()])
def test_bad_object_names_what_is_accepted(bad) -> None:
    with pytest.raises(ParameterError) as exc:
        as_assembly(bad)
    assert "build123d" in str(exc.value) or "no solids" in str(exc.value)
