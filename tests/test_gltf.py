"""GLB export: a valid glTF 2.0 binary (read back by trimesh), material colours, instanced meshes, the
flat part and simulated states, deterministic bytes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

import evocad
from evocad import FoldJoint
from evocad.errors import ExportError, ParameterError
from evocad.export import export_gltf, read_glb
from evocad.export._common import part_instances
from evocad.export.gltf import posed_matrices
from evocad.model import location_matrix


def _srgb(linear: float) -> float:
    return 12.92 * linear if linear <= 0.0031308 else 1.055 * linear ** (1 / 2.4) - 0.055


def test_glb_structure_colours_and_bounds(tmp_path: Path, profile) -> None:
    j = FoldJoint.for_angle(109, plane_rotation=30.0)
    asm = evocad.as_assembly(j)
    path = export_gltf(j, tmp_path / "j.glb")
    js, blob = read_glb(path)
    assert js["asset"]["version"] == "2.0" and len(js["buffers"]) == 1 and js["buffers"][0]["byteLength"] == len(blob)
    placements = list(asm.placements())
    leaves = [n for n in js["nodes"] if "mesh" in n]
    assert len(leaves) == len(placements)
    assert len(js["meshes"]) == asm.count()["distinct_solids"]
    for m in js["materials"]:
        want = profile.materials[m["name"]].rgb
        got = [_srgb(c) for c in m["pbrMetallicRoughness"]["baseColorFactor"][:3]]
        np.testing.assert_allclose(got, want, atol=1e-6)
    scene = trimesh.load(path)
    lo = np.min([tuple(p.shape.bounding_box().min) for p in placements], axis=0)
    hi = np.max([tuple(p.shape.bounding_box().max) for p in placements], axis=0)
    np.testing.assert_allclose(scene.bounds, [lo, hi], atol=0.05)
    vol = sum(g.volume for g in scene.dump())
    assert vol == pytest.approx(sum(p.body.volume for p in placements), rel=0.02)


def test_simulated_state_and_posed_bodies(tmp_path: Path) -> None:
    from evocad.assembly import build_assembly
    from evocad.design import load_design
    from evocad import solve_layout
    from evocad.simulation import simulate

    lay = solve_layout(load_design({"name": "g2", "target": {"surface": "3*sin(2*pi*x/40)"},
                                    "grid": {"size": [20.0, 20.0], "cells": [2, 2]},
                                    "alignment": {"method": "length"}, "layout": {"stretch": "none"}}))
    asm = build_assembly(lay)
    traj = simulate(lay, frames=3)
    flat = trimesh.load(export_gltf(asm, tmp_path / "flat.glb")).bounds
    first = trimesh.load(export_gltf(asm, tmp_path / "first.glb", trajectory=traj, frame=0)).bounds
    final = trimesh.load(export_gltf(traj, tmp_path / "final.glb")).bounds  # a Trajectory alone works too
    np.testing.assert_allclose(first, flat, atol=1e-4)
    assert (final[1, 2] - final[0, 2]) > (flat[1, 2] - flat[0, 2]) + 0.5  # it folded out of the plane
    # the GLB nodes sit exactly at the posed matrices
    js, _ = read_glb(tmp_path / "final.glb")
    mats = posed_matrices(asm, traj, -1)
    first_node = np.array(js["nodes"][0]["matrix"]).reshape(4, 4).T
    part, _w, _p = next(iter(part_instances(asm)))
    np.testing.assert_allclose(first_node, mats[0] @ location_matrix(part.bodies[0].location), atol=1e-5)
    with pytest.raises(ParameterError, match="frame"):
        export_gltf(asm, tmp_path / "bad.glb", trajectory=traj, frame=99)
    assert not (tmp_path / "bad.glb").exists()
    # a list of posed bodies (a fold joint at 150 deg)
    posed = FoldJoint.for_angle(109).posed(150.0)
    assert len(trimesh.load(export_gltf(posed, tmp_path / "posed.glb")).geometry) >= 1


def test_glb_is_deterministic_and_atomic(tmp_path: Path) -> None:
    a = export_gltf(FoldJoint.for_angle(109), tmp_path / "a.glb").read_bytes()
    b = export_gltf(FoldJoint.for_angle(109), tmp_path / "b.glb").read_bytes()
    assert a == b
    with pytest.raises(ExportError):
        export_gltf(FoldJoint.for_angle(109), tmp_path / "missing" / "x.glb")
    with pytest.raises(ExportError, match="not a GLB"):
        (tmp_path / "bad.glb").write_bytes(b"nope" * 10)
        read_glb(tmp_path / "bad.glb")
