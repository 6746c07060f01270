"""STEP files that other CAD tools read as they are: cadquery's ``Assembly.importStep``, build123d's
``import_step`` and gmsh get every body (PrusaSlicer: every body as a part of one object, at its volume) with a unique identifier name and its colour; materials are in
the file both as XCAF material properties and as ``MATERIAL_DESIGNATION``; the same input gives the same
bytes (time stamp fixed)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import evocad
from evocad.coupon import hexagon_coupon
from evocad.errors import ParameterError
from evocad.export import export_step, read_step
from evocad.export._common import identifier

from _helpers import PRUSA, hand_assembly, run_prusa

IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
MODELS_DIR = Path(__file__).resolve().parents[1] / "models"


def small_grid():
    from test_slicer import small_grid as make

    return make()


SMALL = {"hexagon": lambda: evocad.as_assembly(hexagon_coupon()), "grid2": small_grid, "hand": hand_assembly,
         "hand_batched": hand_assembly}
#: files whose distinct solids OCCT transfers a few at a time (as a big grid's), merged into one file
BATCHED = {"hand_batched": 2}


@pytest.fixture(scope="module")
def steps(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple]:
    from evocad.export import step as step_module

    d = tmp_path_factory.mktemp("step_readers")
    out = {}
    for k, make in SMALL.items():
        asm = make()
        batch, step_module.TRANSFER_BATCH = step_module.TRANSFER_BATCH, BATCHED.get(k, step_module.TRANSFER_BATCH)
        try:
            out[k] = (asm, export_step(asm, d / f"{k}.step"))
        finally:
            step_module.TRANSFER_BATCH = batch
    return out


def check_cadquery(asm, path: Path) -> None:
    import cadquery as cq

    a = cq.Assembly.importStep(str(path))
    leaves = [(name, node) for name, node in a.traverse() if node.obj is not None]
    placements = list(asm.placements())
    assert len(leaves) == len(placements)
    names = [n for n, _ in a.traverse()]
    assert len(set(names)) == len(names) and all(IDENT.fullmatch(n) for n in names), names
    colours = {tuple(round(c * 255) for c in node.color.toTuple()[:3]) for _, node in leaves}
    assert colours == {tuple(round(c * 255) for c in asm.materials[p.body.material].rgb) for p in placements}
    assert {node.material.name for _, node in leaves if node.material} == {p.body.material for p in placements}
    # names cadquery's selectors and constraints parse (keys are paths of identifiers)
    keys = [k for k, node in a.objects.items() if node.obj is not None]
    assert all(all(IDENT.fullmatch(p) for p in k.split("/")) for k in keys), keys[:5]
    a.constrain(keys[0], "Fixed")
    a.constrain(f"{keys[0]}@faces@>Z", f"{keys[-1]}@faces@>Z", "Plane")


def check_build123d(asm, path: Path) -> None:
    from build123d import import_step

    c = import_step(str(path))
    assert c.label == identifier(asm.name)
    leaves, todo = [], [c]
    while todo:
        n = todo.pop()
        todo.extend(n.children)
        if not n.children:
            leaves.append(n)
    assert len(leaves) == len(c.solids()) == len(list(asm.placements()))
    # build123d labels each solid with its product (the distinct solid), each group with its placement
    assert all(IDENT.fullmatch(s.label) and s.color is not None for s in leaves), [s.label for s in leaves][:5]
    groups = [n.label for n in c.children]
    assert all(IDENT.fullmatch(g) for g in groups) and len(set(groups)) == len(groups)


# gmsh's import of STEP names and colours (Geometry.OCCImportLabels) grows much faster than the file:
# measured 145 s CPU for the 1593 bodies of double_curvature against 1.2 s without labels (gmsh 4.15.2), so
# above this many bodies gmsh is checked for the solids only (names and colours: cadquery and build123d,
# and gmsh itself on the smaller files)
GMSH_LABELS_MAX = 600


def check_gmsh(asm, path: Path) -> None:
    gmsh = pytest.importorskip("gmsh", reason="gmsh (pip) is in the 'test' extra")
    placements = list(asm.placements())
    labels = len(placements) <= GMSH_LABELS_MAX
    gmsh.initialize(["gmsh"])
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("Geometry.OCCImportLabels", 1 if labels else 0)
        gmsh.model.occ.importShapes(str(path))
        gmsh.model.occ.synchronize()
        vols = gmsh.model.getEntities(3)
        assert len(vols) == len(placements)
        total = sum(gmsh.model.occ.getMass(*v) for v in vols)
        assert total == pytest.approx(sum(p.body.volume for p in placements), rel=1e-6)
        if not labels:
            return
        names = [gmsh.model.getEntityName(*v) for v in vols]
        assert all(n.startswith("Shapes/" + asm.name) for n in names), names[:3]
        assert len(set(names)) == len(names)
        colours = {tuple(gmsh.model.getColor(*v)[:3]) for v in vols}
        want = {tuple(int(m.color[i:i + 2], 16) for i in (1, 3, 5)) for k, m in asm.materials.items()
                if any(p.body.material == k for p in asm.placements())}
        assert colours == want
    finally:
        gmsh.finalize()


def check_prusaslicer(asm, path: Path) -> None:
    """PrusaSlicer (its OCCT-based STEP import, headless ``--info``) loads one object with a part per body,
    manifold, at the bodies' total volume (its tessellation: within 1 %)."""
    if PRUSA is None:
        pytest.skip("prusa-slicer is not on PATH (CI installs it)")
    r = run_prusa(["--info", str(path)], path.parent / "prusa_home")
    assert r.returncode == 0, r.stderr[-2000:]
    placements = list(asm.placements())
    assert re.findall(r"^number_of_parts =\s*(\d+)", r.stdout, flags=re.M) == [str(len(placements))], r.stdout[-2000:]
    assert re.findall(r"^manifold = (\w+)", r.stdout, flags=re.M) == ["yes"]
    volume = float(re.search(r"^volume = ([\d.eE+-]+)", r.stdout, flags=re.M).group(1))
    assert volume == pytest.approx(sum(p.body.volume for p in placements), rel=0.01)


@pytest.mark.parametrize("kind", sorted(SMALL))
@pytest.mark.parametrize("reader", [check_cadquery, check_build123d, check_gmsh, check_prusaslicer],
                         ids=["cadquery", "build123d", "gmsh", "prusaslicer"])
def test_cad_readers_get_names_and_colours(kind: str, reader, steps) -> None:
    asm, path = steps[kind]
    reader(asm, path)


@pytest.mark.slow
@pytest.mark.parametrize("model", sorted(p.stem for p in MODELS_DIR.glob("*.toml")))
def test_bundled_models_read_in_cad_tools(model: str, tmp_path: Path) -> None:
    from evocad.assembly import build_assembly
    from evocad import solve_layout

    asm = build_assembly(solve_layout(MODELS_DIR / f"{model}.toml"))
    path = export_step(asm, tmp_path / f"{model}.step")
    for reader in (check_cadquery, check_build123d, check_gmsh):
        reader(asm, path)


def test_materials_as_designations_and_xcaf(steps) -> None:
    asm, path = steps["hexagon"]
    text = path.read_text()
    products = dict(re.findall(r"#(\d+) = PRODUCT_DEFINITION\('design','',#(\d+)", text))
    designated = re.findall(r"MATERIAL_DESIGNATION\('(\w+)',#(\d+)\)", text)
    assert {m for m, _ in designated} == {p.body.material for p in asm.placements()}
    assert all(pd in products for _, pd in designated)
    assert "'density'" in text
    assert {d["material"] for d in read_step(path)} == {"rigid", "expanding"}


_WRITE = """
import sys
sys.path.insert(0, {tests!r})
from _helpers import hand_assembly
from evocad.export import export_step
export_step(hand_assembly(), sys.argv[1]{extra})
"""


def _write_in_subprocess(path: Path, extra: str = "", env: dict | None = None) -> bytes:
    code = _WRITE.format(tests=str(Path(__file__).parent), extra=extra)
    e = dict(os.environ, **(env or {}))
    r = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, env=e, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return path.read_bytes()


def test_same_input_gives_byte_identical_step(tmp_path: Path) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a = _write_in_subprocess(tmp_path / "a" / "hand.step", ", timestamp='2026-01-02T03:04:05'")
    # in this process, after other writes (OCCT's counters have moved on)
    export_step(hexagon_coupon(), tmp_path / "b" / "other.step")
    b = export_step(hand_assembly(), tmp_path / "b" / "hand.step", timestamp="2026-01-02T03:04:05").read_bytes()
    assert a == b
    assert b"'2026-01-02T03:04:05'" in a


def test_source_date_epoch_sets_the_time_stamp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "0")
    text = export_step(hexagon_coupon(), tmp_path / "x.step").read_text()
    assert "'1970-01-01T00:00:00'" in text.split("ENDSEC;")[0]
    with pytest.raises(ParameterError, match="timestamp"):
        export_step(hexagon_coupon(), tmp_path / "y.step", timestamp="yesterday")
    assert not (tmp_path / "y.step").exists()


def test_grid_nodes_read_back_within_their_bound_without_p_curves(tmp_path: Path) -> None:
    """Without p-curves (the default) a reader computes each edge's curve on its faces: on a grid node's
    fused arms (B-spline intersection edges) that is an approximation, and the nodes' volumes read back
    within 1e-5 of the B-rep's (the sine grid model: 2.4e-6; with ``pcurves=True`` 2.1e-7); the other
    bodies' (planes, cylinders, revolved strips) as with p-curves, to round-off."""
    asm = small_grid()
    lean = read_step(export_step(asm, tmp_path / "lean.step"))
    full = read_step(export_step(asm, tmp_path / "full.step", pcurves=True))
    placements = list(asm.placements())
    assert len(lean) == len(full) == len(placements)
    worst = {}
    for p, a, b in zip(placements, lean, full):
        v, kind = p.body.volume, "node" if p.body.name.startswith("node") else "other"
        assert abs(b["volume"] - v) <= 1e-6 * v, (p.body.name, b["volume"], v)
        assert abs(a["volume"] - v) <= (1e-5 if kind == "node" else 1e-9) * v, (p.body.name, a["volume"], v)
        worst[kind] = max(worst.get(kind, 0.0), abs(a["volume"] - v) / v)
    assert set(worst) == {"node", "other"}
