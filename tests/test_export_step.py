"""STEP export: round trip through OCCT XDE (names, colours, materials, volumes, placements), schema,
instancing and atomic writes."""

from __future__ import annotations

import re
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from build123d import Location

import evocad
from evocad import Assembly, Body, FoldJoint, LinearStretch, Part, RingStretch
from evocad.errors import ExportError, ParameterError
from evocad.export import export_step, read_step
from evocad.export import step as step_module
from evocad.model import location_matrix

from evocad.export._common import identifier

from _helpers import hand_assembly

# --------------------------------------------------------------------------------------------------
# Test objects
# --------------------------------------------------------------------------------------------------




OBJECTS = {
    "fold": lambda: FoldJoint.for_angle(109),
    "fold_rotated": lambda: FoldJoint.for_angle(150, plane_rotation=35.0, extrapolate=True),
    "linear": lambda: LinearStretch.for_extension(2.6),
    "ring": lambda: RingStretch.for_extension(8),
    "hand": hand_assembly,
}


def solid_frame(body: Body) -> np.ndarray:
    return location_matrix(Location(body.solid.wrapped.Location()))


def step_products(text: str) -> list[str]:
    return re.findall(r"=\s*PRODUCT\('([^']*)'", text)


def file_schema(path: Path) -> str:
    head = path.read_text(encoding="ascii", errors="replace").split("ENDSEC;", 1)[0]
    m = re.search(r"FILE_SCHEMA\s*\(\s*\(\s*'([^']*)'", head)
    assert m, "no FILE_SCHEMA in the header"
    return m.group(1)


# --------------------------------------------------------------------------------------------------
# Round trip
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", sorted(OBJECTS))
def test_round_trip_names_colours_materials_volumes(kind: str, tmp_path: Path) -> None:
    obj = OBJECTS[kind]()
    asm = evocad.as_assembly(obj)
    mats = asm.materials
    out = export_step(obj, tmp_path / f"{kind}.step")
    assert out == tmp_path / f"{kind}.step" and out.is_file()

    got = read_step(out)
    placements = list(asm.placements())
    assert len(got) == len(placements)
    assert Counter(d["material"] for d in got) == Counter(p.body.material for p in placements)

    assert len({d["path"] for d in got}) == len(got), "instance paths must be unique"
    names = [n for d in got for n in d["path"]] + [d["product"] for d in got]
    assert all(re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", n) for n in names), names
    assert len({d["name"] for d in got}) == len(got), "body instance names must be unique"
    unused = list(got)
    for pl in placements:  # body occurrence names: <part instance>_<body>, made identifiers (+ _2 ...)
        b = pl.body
        m = mats[b.material]
        base = identifier(f"{pl.path[-2]}_{b.name}")
        want = location_matrix(pl.location) @ solid_frame(b)
        match = [d for d in unused if (d["name"] == base or re.fullmatch(re.escape(base) + r"_\d+", d["name"]))
                 and np.allclose(d["matrix"], want, atol=1e-9)]
        assert len(match) == 1, (base, [d["name"] for d in unused])
        d = match[0]
        unused.remove(d)
        assert len(d["path"]) == len(pl.path)
        assert d["material"] == m.key
        assert d["material_description"] == m.printer_material
        assert d["density"] == pytest.approx(m.density, rel=1e-12)
        assert d["color"] == m.color
        assert d["volume"] == pytest.approx(b.volume, rel=1e-6)


def test_one_product_per_distinct_solid_part_and_assembly(tmp_path: Path) -> None:
    asm = hand_assembly()
    out = export_step(asm, tmp_path / "hand.step")
    products = step_products(out.read_text())
    solids = {(id(b.solid), b.material) for p in asm.parts() for b in p.bodies}
    # one product per distinct solid, one per placed part or sub-assembly (readers key on product names)
    n_placed = sum(1 for _ in _walk_instances(asm))
    assert len(products) == len(solids) + n_placed + 1
    assert len(set(products)) == len(products) and products.count("top") == 1


def test_materials_land_in_the_file(tmp_path: Path) -> None:
    j = FoldJoint.for_angle(109)
    mats = j.profile.materials
    text = export_step(j, tmp_path / "fold.step").read_text()
    for key, m in mats.items():
        if key not in {b.material for b in j.bodies()}:
            continue
        desc = re.search(rf"DESCRIPTIVE_REPRESENTATION_ITEM\('{key}',\s*'([^']*)'", text)
        assert desc, f"material {key!r} missing"
        assert re.sub(r"\s+", " ", desc.group(1)) == m.printer_material
        assert re.search(rf"MEASURE_REPRESENTATION_ITEM\('density',\s*POSITIVE_RATIO_MEASURE\(\s*{m.density:g}\s*\)", text)
    assert "'material property','material name'" in text.replace("\n", "").replace("  ", "")
    # density unit corrected to g * cm^-3 (OCCT writes g^3 * cm^2)
    exps = re.findall(r"DERIVED_UNIT_ELEMENT\(#\d+,(-?[\d.]+)\)", text)
    assert exps and set(exps) == {"1.", "-3."}


def test_colours_are_srgb_in_the_file(tmp_path: Path) -> None:
    j = FoldJoint.for_angle(109)
    text = export_step(j, tmp_path / "fold.step").read_text().replace("\n", "")
    rgbs = {tuple(round(float(x) * 255) for x in m) for m in re.findall(r"COLOUR_RGB\('[^']*',([\d.eE+-]+),\s*([\d.eE+-]+),\s*([\d.eE+-]+)\)", text)}
    want = {tuple(int(m.color[i : i + 2], 16) for i in (1, 3, 5)) for m in j.profile.materials.values()}
    assert rgbs == want


# --------------------------------------------------------------------------------------------------
# Schema
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("schema, expected", [("AP214", "AUTOMOTIVE_DESIGN"), ("AP242", "AP242_MANAGED_MODEL_BASED_3D_ENGINEERING"),
                                              ("ap242", "AP242_MANAGED_MODEL_BASED_3D_ENGINEERING")])
def test_schema_written(schema: str, expected: str, tmp_path: Path) -> None:
    out = export_step(FoldJoint.for_angle(109), tmp_path / "s.step", schema=schema)
    assert file_schema(out).startswith(expected)
    assert len(read_step(out)) == 6


def test_ap242_reads_back_as_ap214_does(tmp_path: Path) -> None:
    """The assembly structure evocad writes takes the schema's own statement forms: an AP242 file of a
    nested assembly reads back with the same solids, names, materials, colours and placements."""
    asm = hand_assembly()
    a = read_step(export_step(asm, tmp_path / "a.step"))
    b = read_step(export_step(asm, tmp_path / "b.step", schema="AP242"))
    key = lambda d: (d["path"], d["product"], d["material"], d["color"], round(d["volume"], 6))  # noqa: E731
    assert [key(d) for d in a] == [key(d) for d in b] and len(a) == len(list(asm.placements()))
    assert all(np.allclose(x["matrix"], y["matrix"], atol=1e-12) for x, y in zip(a, b))


def test_pcurves_are_optional_and_the_solids_the_same(tmp_path: Path) -> None:
    """Without p-curves (the default) the file is smaller and reads back to the same solids, materials
    and placements as with them; the OCCT mode a program's own writes use is left as it was."""
    from OCP.Interface import Interface_Static
    from OCP.STEPCAFControl import STEPCAFControl_Controller

    asm = hand_assembly()
    STEPCAFControl_Controller.Init_s()
    assert Interface_Static.IVal_s("write.surfacecurve.mode") == 1  # OCCT's default: with p-curves
    lean = export_step(asm, tmp_path / "lean.step")
    assert Interface_Static.IVal_s("write.surfacecurve.mode") == 1
    Interface_Static.SetIVal_s("write.surfacecurve.mode", 0)
    full = export_step(asm, tmp_path / "full.step", pcurves=True)
    assert Interface_Static.IVal_s("write.surfacecurve.mode") == 0
    Interface_Static.SetIVal_s("write.surfacecurve.mode", 1)
    lean_text, full_text = lean.read_text(), full.read_text()
    assert "PCURVE" not in lean_text and "SURFACE_CURVE" not in lean_text
    assert full_text.count("= PCURVE(") > 50 and full.stat().st_size > 1.3 * lean.stat().st_size
    a, b = read_step(lean), read_step(full)
    key = lambda d: (d["path"], d["product"], d["material"], d["color"])  # noqa: E731
    assert [key(d) for d in a] == [key(d) for d in b] and len(a) == len(list(asm.placements()))
    assert all(x["volume"] == pytest.approx(y["volume"], rel=1e-9) for x, y in zip(a, b))
    assert all(np.allclose(x["matrix"], y["matrix"], atol=1e-12) for x, y in zip(a, b))


def test_schema_is_set_on_every_call(tmp_path: Path) -> None:
    j = FoldJoint.for_angle(109)
    a = export_step(j, tmp_path / "a.step", schema="AP242")
    b = export_step(j, tmp_path / "b.step")  # default AP214 even after an AP242 write
    assert file_schema(a).startswith("AP242")
    assert file_schema(b).startswith("AUTOMOTIVE_DESIGN")


@pytest.mark.parametrize("bad", ["AP203", "", None, 214])
def test_bad_schema_raises_parameter_error(bad, tmp_path: Path) -> None:
    with pytest.raises(ParameterError) as exc:
        export_step(FoldJoint.for_angle(109), tmp_path / "x.step", schema=bad)
    assert "AP214" in str(exc.value) and "AP242" in str(exc.value)
    assert not (tmp_path / "x.step").exists()


# --------------------------------------------------------------------------------------------------
# Instancing
# --------------------------------------------------------------------------------------------------


def placed_many(n: int) -> Assembly:
    j = FoldJoint.for_angle(109)
    proto = j.prototype()
    a = Assembly(f"grid_{n}")
    for i in range(n):
        a.add(proto, Location((12.0 * (i % 10), 12.0 * (i // 10), 0.0)) * j.placement, f"j{i}")
    return a


def _walk_instances(a: Assembly):
    for inst in a.instances:
        yield inst
        if isinstance(inst.item, Assembly):
            yield from _walk_instances(inst.item)


def test_instancing_keeps_files_small(tmp_path: Path) -> None:
    sizes = {n: export_step(placed_many(n), tmp_path / f"g{n}.step").stat().st_size for n in (1, 10, 100)}
    # geometry is written once per distinct solid; a placement of the 6-body joint costs its own assembly
    # product (cadquery's importStep needs unique product names) and 6 occurrences: ~4.7 KB, against ~28 KB
    # for the joint's geometry (without p-curves; ~50 KB with them)
    assert sizes[100] < 0.2 * 100 * sizes[1]
    per_placement = (sizes[100] - sizes[10]) / 90
    assert per_placement < 0.2 * sizes[1] and per_placement < 5500, f"{per_placement:.0f} bytes per placement"
    assert len(step_products((tmp_path / "g100.step").read_text())) == 4 + 100 + 1
    assert len(read_step(tmp_path / "g100.step")) == 600


# --------------------------------------------------------------------------------------------------
# Inputs
# --------------------------------------------------------------------------------------------------


def test_accepts_part_body_and_body_list(tmp_path: Path) -> None:
    j = FoldJoint.for_angle(109)
    bodies = j.bodies()
    for name, obj, n in (("part", j.part(), 6), ("body", bodies[0], 1), ("list", bodies[:3], 3)):
        got = read_step(export_step(obj, tmp_path / f"{name}.step"))
        assert len(got) == n
        want = [b for b in (bodies[:n] if name != "part" else bodies)]
        assert Counter(d["material"] for d in got) == Counter(b.material for b in want)
        assert {d["product"] for d in got} <= {identifier(b.name) for b in want}


def test_unknown_material_is_an_export_error(tmp_path: Path) -> None:
    b = FoldJoint.for_angle(109).bodies()[0]
    odd = Body("odd", "unobtainium", b.solid)
    with pytest.raises(ExportError, match="unobtainium"):
        export_step(Part("p", (odd,)), tmp_path / "odd.step")
    assert not (tmp_path / "odd.step").exists()


def test_nothing_to_write_is_an_export_error(tmp_path: Path) -> None:
    with pytest.raises(ExportError, match="places no solids"):
        export_step(Assembly("empty"), tmp_path / "empty.step")
    assert not (tmp_path / "empty.step").exists()


def test_one_shape_in_two_materials_gets_two_products(tmp_path: Path) -> None:
    """Two bodies on the very same solid, in different materials: OCCT writes one product per shape, so
    the second material's body gets a copy of the shape (its own product, its own material)."""
    from build123d import Box

    box = Box(2, 3, 4)
    part = Part("p", (Body("a", "rigid", box), Body("b", "expanding", box, Location((5.0, 0.0, 0.0)))))
    got = read_step(export_step(part, tmp_path / "two.step"))
    assert sorted((d["material"], round(d["matrix"][0, 3], 9)) for d in got) == [("expanding", 5.0), ("rigid", 0.0)]
    assert len({d["product"] for d in got}) == 2
    assert all(d["volume"] == pytest.approx(24.0, rel=1e-9) for d in got)


def test_assembly_statements_are_numbered_in_file_order(tmp_path: Path) -> None:
    """evocad writes the assembly structure after OCCT's entities: every id once, increasing in file
    order, every reference to an entity of the file, one NEXT_ASSEMBLY_USAGE_OCCURRENCE per component
    numbered 1..n (what the canonical order and byte-identical output rely on)."""
    text = export_step(hand_assembly(), tmp_path / "hand.step").read_text(encoding="latin-1")
    data = text[text.index("\nDATA;\n") + 7:text.rindex("ENDSEC;")]
    ids = [int(x) for x in re.findall(r"^#(\d+) = ", data, flags=re.M)]
    assert ids == list(range(1, len(ids) + 1))
    refs = {int(x) for x in re.findall(r"#(\d+)", re.sub(r"'(?:[^']|'')*'", "", data.replace("\n", " ")))}
    assert refs <= set(ids)
    uses = re.findall(r"NEXT_ASSEMBLY_USAGE_OCCURRENCE\('(\d+)'", data)
    assert uses == [str(k) for k in range(1, len(uses) + 1)]
    asm = hand_assembly()
    assert len(uses) == len(list(asm.placements())) + sum(1 for _ in _walk_instances(asm))


@pytest.mark.parametrize("batch", [1, 2, 4])
def test_solids_transferred_in_batches_make_the_same_model(batch: int, tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    """A big grid's distinct solids go through OCCT a batch at a time (its transferred model is the
    export's peak memory) and the texts are merged: the file reads back to the same solids, names,
    colours, materials and placements as one transfer gives, every id once and in file order, every
    reference resolved, OCCT's application context written once, and the same bytes every time."""
    asm = hand_assembly()
    whole = export_step(asm, tmp_path / "whole.step", timestamp="2026-01-01T00:00:00")
    monkeypatch.setattr(step_module, "TRANSFER_BATCH", batch)
    parts = export_step(asm, tmp_path / "parts.step", timestamp="2026-01-01T00:00:00")
    again = export_step(asm, tmp_path / "again.step", timestamp="2026-01-01T00:00:00")
    text = parts.read_text(encoding="latin-1")
    assert text.replace("again.step", "parts.step") == again.read_text(encoding="latin-1").replace("again.step", "parts.step")
    assert text != whole.read_text(encoding="latin-1")  # several OCCT models, one file
    a, b = read_step(whole), read_step(parts)
    key = lambda d: (d["path"], d["name"], d["product"], d["material"], d["material_description"], d["density"],  # noqa: E731
                     d["color"], round(d["volume"], 9))
    assert [key(d) for d in a] == [key(d) for d in b] and len(b) == len(list(asm.placements()))
    assert all(np.allclose(x["matrix"], y["matrix"], atol=1e-12) for x, y in zip(a, b))
    data = text[text.index("\nDATA;\n") + 7:text.rindex("ENDSEC;")]
    ids = [int(x) for x in re.findall(r"^#(\d+) = ", data, flags=re.M)]
    assert ids == list(range(1, len(ids) + 1))
    refs = {int(x) for x in re.findall(r"#(\d+)", re.sub(r"'(?:[^']|'')*'", "", data.replace("\n", " ")))}
    assert refs <= set(ids)
    assert text.count("APPLICATION_CONTEXT(") == 1 and text.count("APPLICATION_PROTOCOL_DEFINITION(") == 1
    assert len(step_products(text)) == len(step_products(whole.read_text(encoding="latin-1")))


def test_batches_that_share_no_head_are_numbered_apart() -> None:
    """The merge keeps a batch's statements whole where its head is not the first batch's (another
    writer): every id of the second batch follows the first's, references moved with them, quoted text
    untouched."""
    head = "ISO-10303-21;\nHEADER;\nENDSEC;\nDATA;\n"
    one = head + "#1 = A('#1',#2);\n#2 = B();\nENDSEC;\nEND-ISO-10303-21;\n"
    two = head + "#1 = C(#2,'#2');\n#2 = B();\n#3 = D(#1);\nENDSEC;\nEND-ISO-10303-21;\n"
    pieces, last = step_module._merge_batches([(one, 2), (two, 3)])
    assert last == 5
    assert "".join(pieces) == (head + "#1 = A('#1',#2);\n#2 = B();\n#3 = C(#4,'#2');\n#4 = B();\n#5 = D(#3);\n"
                               "ENDSEC;\nEND-ISO-10303-21;\n")
    shared = head + "#1 = A('#1',#2);\n#2 = B();\n#3 = E(#2,#1);\nENDSEC;\nEND-ISO-10303-21;\n"
    pieces, last = step_module._merge_batches([(one, 2), (shared, 3)])
    assert last == 3 and "".join(pieces).count("#1 = A(") == 1 and "#3 = E(#2,#1);\n" in "".join(pieces)
    with pytest.raises(ExportError, match="outside its 1 entities"):
        step_module._merge_batches([(one, 2), (head + "#1 = C(#7);\nENDSEC;\n", 1)])


def test_export_leaves_no_reference_cycles(tmp_path: Path) -> None:
    """Everything the export made is freed when it returns, without waiting for Python's cycle collector:
    the assembly statements' recursive ``place`` once held them (and the product names) in a cycle, 30 MiB
    resident through the next writer at 30x30."""
    import gc

    gc.collect()
    gc.disable()
    try:
        export_step(hand_assembly(), tmp_path / "hand.step")
        gc.set_debug(gc.DEBUG_SAVEALL)
        gc.collect()
        left = [o for o in gc.garbage if isinstance(o, step_module.UniqueNames)
                or getattr(o, "__module__", None) == step_module.__name__]
    finally:
        gc.set_debug(0)
        gc.garbage.clear()
        gc.enable()
    assert left == []


def test_top_level_lazy_reexport() -> None:
    assert evocad.export_step is export_step


# --------------------------------------------------------------------------------------------------
# Atomic writes
# --------------------------------------------------------------------------------------------------


def test_missing_directory_is_an_export_error(tmp_path: Path) -> None:
    target = tmp_path / "nope" / "x.step"
    with pytest.raises(ExportError) as exc:
        export_step(FoldJoint.for_angle(109), target)
    assert str(tmp_path / "nope") in str(exc.value)
    assert not target.exists() and not target.parent.exists()


def test_failed_write_leaves_previous_file_intact(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "fold.step"
    export_step(FoldJoint.for_angle(109), target)
    before = target.read_bytes()

    def broken(writer, tmp):
        Path(tmp).write_text("ISO-10303-21; half a file")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(step_module, "_write_file", broken)
    with pytest.raises(ExportError) as exc:
        export_step(RingStretch.for_extension(8), target)
    assert str(target) in str(exc.value) and "No space left" in str(exc.value)
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fold.step"], "temporary file left behind"


def test_failed_first_write_leaves_no_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(step_module, "_write_file", lambda w, t: (_ for _ in ()).throw(RuntimeError("boom")))
    with pytest.raises(ExportError, match="boom"):
        export_step(FoldJoint.for_angle(109), tmp_path / "new.step")
    assert list(tmp_path.iterdir()) == []


def test_overwrite_replaces_previous_output(tmp_path: Path) -> None:
    target = tmp_path / "x.step"
    export_step(FoldJoint.for_angle(109), target)
    export_step(RingStretch.for_extension(8), target)
    assert {d["product"] for d in read_step(target)} == {b.name for b in RingStretch.for_extension(8).bodies()}


def test_path_that_is_a_directory(tmp_path: Path) -> None:
    with pytest.raises(ExportError, match="directory"):
        export_step(FoldJoint.for_angle(109), tmp_path)


def test_read_step_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ExportError, match="no such file"):
        read_step(tmp_path / "missing.step")


def test_material_designations_follow_the_written_products():
    """The designations are found in the written text: one per designated solid product, in product
    definition order, numbered on from the last entity; wrapped lines, the AP242 formation and quoted
    names are read; a product without a designation gets none."""
    text = ("DATA;\n#1 = PRODUCT_DEFINITION('design','',#2,#9);\n#2 = PRODUCT_DEFINITION_FORMATION('','',#3);\n"
            "#3 = PRODUCT('o''hare','o''hare','',(#8));\n#4 = PRODUCT('asm','asm','',(#8));\n"
            "#5 = PRODUCT_DEFINITION_FORMATION_WITH_SPECIFIED_SOURCE('','',#4,.NOT_KNOWN.);\n"
            "#6 = PRODUCT_DEFINITION('design','',#5,#9);\n#7 = PRODUCT('bar_1',\n  'bar_1','',(#8));\n"
            "#10 = PRODUCT_DEFINITION_FORMATION('','',#7);\n#11 = PRODUCT_DEFINITION('design',\n  '',#10,#9);\n"
            "#12 = PRODUCT_DEFINITION_SHAPE('','',#11);\nENDSEC;\n")
    got = step_module._designations(text, {"bar_1": "rigid", "o'hare": "expanding"}, 12)
    assert got == ["#13 = MATERIAL_DESIGNATION('expanding',#1);", "#14 = MATERIAL_DESIGNATION('rigid',#11);"]
    assert step_module._designations(text, {"asm": "it's"}, 12) == ["#13 = MATERIAL_DESIGNATION('it''s',#6);"]
    assert step_module._designations(text, {"bar_1": "st\u00e4rke"}, 12) == [
        "#13 = MATERIAL_DESIGNATION('st\\X2\\00E4\\X0\\rke',#11);"]


def test_material_designations_of_a_bare_statement_list():
    """OCCT's spacing without a DATA section around it: the one product table reads it too."""
    text = ("#1 = PRODUCT_DEFINITION('design','',#2,#9);\n#2 = PRODUCT_DEFINITION_FORMATION('','',#3);\n"
            "#3 = PRODUCT('bar_1','bar_1','',(#8));\n")
    assert step_module._designations(text, {"bar_1": "rigid"}, 9) == ["#10 = MATERIAL_DESIGNATION('rigid',#1);"]


def test_product_table_reads_pieces_as_the_whole_text(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The product table of a file's canonical pieces in spans of a few hundred characters (hundreds of
    them) is the one of the joined file, and its statements are those of the text with its line breaks
    removed (how the table read it before it read pieces); OCCT's wrapped lines are read as well."""
    from evocad.export import step_canon

    target = tmp_path / "t.step"
    export_step(hand_assembly(), target, timestamp="2026-01-01T00:00:00")
    text = target.read_text(encoding="latin-1")
    monkeypatch.setattr(step_canon, "_SPAN", 300)
    pieces = step_canon.canonical_pieces(text)
    assert len(pieces) > 50
    whole, split = step_module._Products(text), step_module._Products(pieces)
    assert split.of_name == whole.of_name and split.definitions == whole.definitions and split.definitions
    name = next(iter(whole.of_name))
    assert split.templates(name) == whole.templates(name)
    flat = re.sub(r"\n[ \t]*", "", text[text.find("DATA;"):text.rfind("ENDSEC;")])
    ids = [int(i) for i in re.findall(r"^#(\d+) =", text, re.M)]
    for ident in ids[::37] + ids[-3:]:
        m = re.search(r"(?:^|;)#" + str(ident) + r"\s*=\s*((?:[^';]+|'(?:[^']|'')*')*);", flat)
        assert split.statement(ident) == m.group(1)
    wrapped = step_module._Products(text.replace(",#", ",\n    #"))
    assert wrapped.of_name == whole.of_name and wrapped.statement(ids[-1]) == whole.statement(ids[-1])
    with pytest.raises(ExportError, match="no entity"):
        split.statement(ids[-1] + 1)


def test_occt_write_failure_is_an_export_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """OCCT's work library cannot open its output (here a directory): an ExportError, and nothing left at
    the destination."""
    real = step_module._write_file
    (tmp_path / "d").mkdir()
    monkeypatch.setattr(step_module, "_write_file", lambda writer, tmp: real(writer, tmp_path / "d"))
    with pytest.raises(ExportError, match="could not write"):
        export_step(FoldJoint.for_angle(109), tmp_path / "x.step")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]
