"""PrusaSlicer as a real client of the 3MF: one object, one part per body, two extruders, assembled.

The G-code is read back (tests/_gcode.py): both tools extrude, and each tool's extrusions cover the box
of its material's bodies (to 0.5 mm) at the position the 3MF gave, so no body was dropped or moved on its
own.  Also: every body of the flat part is printable (touches the bed or, through touching bodies, rests
on something that does) whatever the fold-plane rotation, checked geometrically without a slicer.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import evocad
from evocad import FoldJoint
from evocad.coupon import hexagon_coupon
from evocad.export import export_3mf

from _gcode import extrusion_extents, tool_changes
from _geomcheck import unsupported_bodies
from _helpers import needs_prusa, run_prusa

#: Two-extruder options that PrusaSlicer 2.5 needs on the command line (DESIGN.md, "Lessons").
TWO_EXTRUDERS = ["--nozzle-diameter", "0.4,0.4", "--temperature", "215,215", "--first-layer-temperature", "215,215",
                 "--filament-diameter", "1.75,1.75", "--extruder-offset", "0x0,0x0", "--retract-length", "0.8,0.8",
                 "--retract-lift", "0,0", "--use-relative-e-distances", "--wipe-tower", "--dont-arrange"]


def small_grid():
    """A 2 x 2 cell, 20 mm grid folding onto a sine wave, built through the API (fast)."""
    from evocad.assembly import build_assembly
    from evocad.design import load_design
    from evocad import solve_layout

    d = load_design({"name": "grid2", "target": {"surface": "3*sin(2*pi*x/40)"},
                     "grid": {"size": [20.0, 20.0], "cells": [2, 2]},
                     "alignment": {"method": "length"}, "layout": {"stretch": "none"}})
    return build_assembly(solve_layout(d))


MODELS = {
    "hexagon": lambda: evocad.as_assembly(hexagon_coupon()),
    "grid2": small_grid,
    "fold30": lambda: evocad.as_assembly(FoldJoint.for_angle(109, plane_rotation=30.0)),
}


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple]:
    d = tmp_path_factory.mktemp("slicer")
    out = {}
    for kind, make in MODELS.items():
        asm = make()
        out[kind] = (asm, export_3mf(asm, d / f"{kind}.3mf"))
    return out


def material_boxes(asm) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per material, the box (mm) of its bodies in the 3MF's frame (the part shifted onto z = 0)."""
    boxes: dict[str, list] = {}
    for pl in asm.placements():
        bb = pl.shape.bounding_box()
        boxes.setdefault(pl.body.material, []).append(([bb.min.X, bb.min.Y, bb.min.Z], [bb.max.X, bb.max.Y, bb.max.Z]))
    z0 = min(lo[2] for v in boxes.values() for lo, _ in v)
    shift = np.array([0.0, 0.0, z0])
    return {m: (np.min([lo for lo, _ in v], axis=0) - shift, np.max([hi for _, hi in v], axis=0) - shift)
            for m, v in boxes.items()}


def slice_gcode(path: Path, tmp_path: Path, layer: float) -> str:
    gcode = tmp_path / (path.stem + ".gcode")
    r = run_prusa(["--export-gcode", str(path), "--output", str(gcode), "--layer-height", f"{layer:g}",
                   "--first-layer-height", f"{layer:g}", *TWO_EXTRUDERS], tmp_path / "home", timeout=900.0)
    assert r.returncode == 0 and gcode.is_file(), (r.stdout[-2000:], r.stderr[-2000:])
    return gcode.read_text(errors="replace")


@pytest.mark.slicer
@needs_prusa
@pytest.mark.parametrize("kind", sorted(MODELS))
def test_prusaslicer_loads_one_object_with_a_part_per_body(kind: str, files, tmp_path: Path) -> None:
    asm, path = files[kind]
    r = run_prusa(["--info", str(path)], tmp_path / "home")
    assert r.returncode == 0, r.stderr[-2000:]
    assert re.findall(r"^manifold = (\w+)", r.stdout, flags=re.M) == ["yes"], r.stdout[-2000:]
    parts = re.findall(r"^number_of_parts =\s*(\d+)", r.stdout, flags=re.M)
    assert parts == [str(len(list(asm.placements())))]
    volume = float(re.search(r"^volume = ([\d.eE+-]+)", r.stdout, flags=re.M).group(1))
    assert volume == pytest.approx(sum(p.body.volume for p in asm.placements()), rel=0.01)
    assert float(re.search(r"^min_z = ([\d.eE+-]+)", r.stdout, flags=re.M).group(1)) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.slow
@pytest.mark.slicer
@needs_prusa
@pytest.mark.parametrize("kind,layer", [("hexagon", 0.05), ("grid2", 0.1)])
def test_two_extruder_gcode_keeps_the_part_assembled(kind: str, layer: float, files, tmp_path: Path, profile) -> None:
    asm, path = files[kind]
    text = slice_gcode(path, tmp_path, layer)
    tools = tool_changes(text)
    assert tools.get("T0", 0) > 0 and tools.get("T1", 0) > 0, tools
    ext = extrusion_extents(text)
    boxes = material_boxes(asm)
    assert set(ext) == {profile.materials[m].extruder - 1 for m in boxes}
    for material, (lo, hi) in boxes.items():
        e = ext[profile.materials[material].extruder - 1]
        assert e.moves > 0
        # x, y: the extruded paths (grown by half their width) cover the bodies' box to 0.5 mm
        np.testing.assert_allclose(e.lo[:2], lo[:2], atol=0.5, err_msg=material)
        np.testing.assert_allclose(e.hi[:2], hi[:2], atol=0.5, err_msg=material)
        # z: layer tops; the first one lies within a layer of the bodies' bottom, the last at their top
        assert lo[2] - 1e-6 <= e.lo[2] <= lo[2] + layer + 0.5, (material, e.lo[2], lo[2])
        assert e.hi[2] == pytest.approx(hi[2], abs=0.5), material


@pytest.mark.slow
@pytest.mark.slicer
@needs_prusa
def test_rotated_fold_joint_slices_at_the_profile_layer_height(files, tmp_path: Path, profile) -> None:
    asm, path = files["fold30"]
    layer = profile.printer.z_resolution
    text = slice_gcode(path, tmp_path, layer)
    assert "no extrusions in the first layer" not in text
    tools = tool_changes(text)
    assert tools.get("T0", 0) > 0 and tools.get("T1", 0) > 0, tools
    zs = sorted({round(float(z), 4) for z in re.findall(r"^;Z:([\d.]+)", text, flags=re.M)})
    assert zs[0] == pytest.approx(layer, abs=1e-4)
    steps = np.diff(zs)
    # PrusaSlicer merges a nearly empty second layer (the round bodies touch the bed on a line) into one
    # double layer; every other layer is the profile's
    assert np.median(steps) == pytest.approx(layer, abs=1e-4)
    assert np.mean(np.abs(steps - layer) < 1e-4) > 0.9 and steps.max() <= 2 * layer + 1e-4, steps
    top = max(hi[2] for _, hi in material_boxes(asm).values())
    assert zs[-1] == pytest.approx(top, abs=0.1)  # the round stoppers end in a sliver too thin to extrude


@pytest.mark.parametrize("rotation", [0.0, 15.0, 30.0, 45.0, 60.0, 90.0, 120.0, 150.0, 180.0])
@pytest.mark.parametrize("direction", [1, -1])
def test_every_body_of_a_fold_joint_is_printable(rotation: float, direction: int) -> None:
    j = FoldJoint.for_angle(109, plane_rotation=rotation, direction=direction)
    assert unsupported_bodies(evocad.as_assembly(j)) == []


@pytest.mark.parametrize("kind", ["hexagon", "grid2"])
def test_every_body_of_the_flat_part_is_printable(kind: str, files) -> None:
    asm, _ = files[kind]
    assert unsupported_bodies(asm) == []


def test_the_check_finds_a_floating_body() -> None:
    from build123d import Location

    j = FoldJoint.for_angle(109)
    part = j.part()
    asm = evocad.Assembly("float", dict(j.profile.materials))
    asm.add(part, Location(), "joint")
    asm.add(part, Location((0.0, 0.0, 5.0)), "lifted")
    bad = unsupported_bodies(asm)
    assert bad and all(name.startswith("lifted/") for name in bad)
