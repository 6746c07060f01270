"""The quantization-aware correction (evocad.simulation.correction): it never makes the simulated shape
worse, it finds a better stopper gap where one was deliberately spoiled, it is deterministic, its moves
keep the flat print and the ideal model intact, the layout JSON keeps its record, and ``--no-correct``
leaves the plain quantized layout."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from evocad import load_design, solve_layout
from evocad.app.cli import main
from evocad.layout import Layout, predict
from evocad.simulation.correction import Move, apply_moves, correct_layout
from evocad.simulation.mechanics import equilibrium
from evocad.metrics import shape_error

MODELS = Path(__file__).resolve().parents[1] / "models"
SINE4 = {"name": "sine4", "target": {"surface": "4*sin(2*pi*x/40)"}, "grid": {"size": [40.0, 40.0], "cells": [4, 4]},
         "alignment": {"method": "length"}, "layout": {"stretch": "none"}}


def _rms(layout: Layout) -> float:
    eq = equilibrium(layout, 1.0)
    pts = layout.points({b.id: eq.poses[i] for i, b in enumerate(layout.bodies)})
    return shape_error(pts, layout.target_points)["rms_mm"]


def _fold(layout: Layout, k: int = 0) -> int:
    """Index of the ``k``-th printed fold joint."""
    return [i for i, j in enumerate(layout.joints) if j.kind == "fold" and j.primitive is not None][k]


@pytest.fixture(scope="module")
def hexagon() -> Layout:
    return solve_layout(load_design(MODELS / "hexagon.toml"), correct=False)


@pytest.fixture(scope="module")
def sine4() -> Layout:
    return solve_layout(SINE4, correct=False)


def test_never_worse_and_records_what_it_did(hexagon):
    res = correct_layout(hexagon)
    rec = res.record
    assert rec["after"]["rms_mm"] <= rec["before"]["rms_mm"]
    # the hexagon's quantized joints leave room: the correction must actually find something
    assert rec["after"]["rms_mm"] < 0.8 * rec["before"]["rms_mm"]
    # the reported figures are the cold equilibrium of the returned layout, what the prediction solves
    assert _rms(res.layout) == pytest.approx(rec["after"]["rms_mm"], rel=1e-6, abs=1e-9)
    assert rec["before"]["rms_mm"] == pytest.approx(_rms(hexagon), rel=1e-9)
    assert rec["equilibrium_solves"] >= 2 and rec["rounds"] >= 1
    changed = [j for j in res.layout.joints if "correction" in j.meta]
    assert changed and sum(rec["changed"][k] for k in ("joints_gap", "joints_diameter", "joints_plane",
                                                         "joints_enabled")) >= len(changed)
    # the input is untouched
    assert not any("correction" in j.meta for j in hexagon.joints)


def test_moves_keep_the_flat_print_and_the_ideal_model(sine4):
    k = _fold(sine4, 3)
    ms = apply_moves(sine4, [Move(k, "gap", 2.0), Move(_fold(sine4, 7), "plane", 3.0), Move(_fold(sine4, 8), "diameter", -1.0)])
    assert ms is not None and ms.shifts
    lay = ms.layout
    res = sine4.profile.printer.xy_resolution
    assert lay.joints[k].primitive["gap_mm"] == pytest.approx(sine4.joints[k].primitive["gap_mm"] + 2 * res)
    # forward kinematics of the printed (straight) state still lands every body on its flat pose
    flat = lay.pose(0.0)
    for b in lay.bodies:
        assert np.allclose(flat[b.id], b.flat, atol=1e-9), b.id
    # the ideal model is untouched: it still reproduces the target
    assert predict(lay)["ideal_max_deviation_mm"] == pytest.approx(predict(sine4)["ideal_max_deviation_mm"], abs=1e-9)
    # a gap below one voxel is refused
    assert apply_moves(sine4, [Move(k, "gap", -1000.0)]) is None


@pytest.mark.slow
def test_finds_a_better_gap_than_a_spoiled_one(sine4):
    k = _fold(sine4, 1)  # a plain-disk joint (gentle folds carry levers, which one voxel moves little)
    spoiled = apply_moves(sine4, [Move(k, "gap", -2.0)]).layout
    res_mm = sine4.profile.printer.xy_resolution
    e_spoiled = _rms(spoiled)
    assert e_spoiled > _rms(sine4)
    out = correct_layout(spoiled, kinds=("gap",), floor_mm=0.0)
    # the voxel search undoes part of the damage: it compensates through other joints rather than returning
    # the spoiled one to its gap (measured 0.208 -> 0.157 mm, against 0.017 mm unspoiled; no gap may be
    # narrowed below the printable margin)
    assert out.record["after"]["rms_mm"] < 0.85 * e_spoiled
    moved = [j.meta["correction"]["gap_voxels"] for j in out.layout.joints if j.meta.get("correction")]
    assert moved and all(isinstance(v, int) and v != 0 for v in moved)
    assert all(abs(j.primitive["gap_mm"] / res_mm - round(j.primitive["gap_mm"] / res_mm)) < 1e-9
               for j in out.layout.joints if j.kind == "fold" and j.primitive is not None)


@pytest.mark.slow
def test_deterministic(sine4):
    a = correct_layout(sine4, floor_mm=0.0, rounds=1, kinds=("gap", "plane"))
    b = correct_layout(sine4, floor_mm=0.0, rounds=1, kinds=("gap", "plane"))
    strip = lambda lay: json.dumps([j.to_dict() for j in lay.joints], sort_keys=True)  # noqa: E731
    assert strip(a.layout) == strip(b.layout)
    assert a.record["rounds"] == 1 and a.record["equilibrium_solves"] >= 2
    assert a.record["after"] == b.record["after"] and a.record["history"] == b.record["history"]


def test_layout_json_round_trips_the_record(hexagon):
    res = correct_layout(hexagon)
    lay = res.layout
    lay.meta.setdefault("optimizer", {})["correction"] = res.record
    back = Layout.from_json(lay.to_json())
    assert back.to_dict() == json.loads(lay.to_json())
    assert back.meta["optimizer"]["correction"]["after"] == pytest.approx(res.record["after"])
    for j0, j1 in zip(lay.joints, back.joints):
        assert j1.ideal == j0.ideal and j1.meta == j0.meta and j1.plane_rotation == j0.plane_rotation
    assert _rms(back) == pytest.approx(res.record["after"]["rms_mm"], rel=1e-6)


HEX = (MODELS / "hexagon.toml").read_text()


def test_cli_no_correct_is_the_plain_quantized_layout(tmp_path, hexagon):
    d = tmp_path / "hexagon.toml"
    d.write_text(HEX)
    assert main(["build", str(d), "-o", str(tmp_path / "plain"), "--quiet", "--no-correct"]) == 0
    assert main(["build", str(d), "-o", str(tmp_path / "corr"), "--quiet"]) == 0
    plain = json.loads((tmp_path / "plain" / "hexagon.layout.json").read_text())
    corr = json.loads((tmp_path / "corr" / "hexagon.layout.json").read_text())
    assert "correction" not in plain["meta"].get("optimizer", {})
    assert plain["joints"] == json.loads(hexagon.to_json())["joints"]
    rec = corr["meta"]["optimizer"]["correction"]
    assert rec["after"]["rms_mm"] < rec["before"]["rms_mm"]
    assert rec["before"]["rms_mm"] == pytest.approx(plain["predicted"]["rms_mm"], rel=1e-9)
    assert corr["predicted"]["rms_mm"] == pytest.approx(rec["after"]["rms_mm"], rel=1e-9)
    rep = json.loads((tmp_path / "corr" / "hexagon.report.json").read_text())
    assert rep["correction"]["after"] == rec["after"]
    assert "correction" not in json.loads((tmp_path / "plain" / "hexagon.report.json").read_text())


def test_moves_keep_a_lever_joint_a_lever_joint():
    """A gap move on a stopper-lever joint keeps its ribs (contact radius the rib's); a rib inside the
    disk's rim is no lever."""
    from evocad.profile import load_profile
    from evocad.simulation.correction.moves import fold_primitive

    p = load_profile()
    res = p.printer.xy_resolution
    plain = fold_primitive(p, 5 * res, 3.0, column="real", printed=0.0, calibrated_only=False)
    lever = fold_primitive(p, 5 * res, 3.0, column="real", printed=0.0, calibrated_only=False, lever=3.0, lever_offset=0.1)
    assert plain is not None and lever is not None
    assert lever["lever_mm"] == 3.0 and lever["contact_radius_mm"] > plain["contact_radius_mm"]
    assert lever["stop_fold_deg"] < plain["stop_fold_deg"] and not lever["calibrated"]
    inside = fold_primitive(p, 5 * res, 3.0, column="real", printed=0.0, calibrated_only=False, lever=1.2)
    assert inside["lever_mm"] == 0.0 and inside["stop_fold_deg"] == plain["stop_fold_deg"]
