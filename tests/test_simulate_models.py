"""The bundled models simulated end to end, and the simulate command's outputs."""

import json

import numpy as np
import pytest

from evocad.app.demo import models_dir
from evocad.design import load_design
from evocad import solve_layout
from evocad.simulation import simulate

MODELS = models_dir()


def _sim(name, frames=9):
    d = load_design(MODELS / f"{name}.toml")
    L = solve_layout(d)
    return L, simulate(L, frames=frames, design=d)


@pytest.mark.parametrize("name,limit", [("sine_grid", 1.0), ("mit_sal", 1.0)])
def test_models_end_within_their_limits(name, limit):
    L, tr = _sim(name, frames=3)
    m = tr.metrics
    assert m["converged"] and m["model"] == "mechanics"
    assert m["final"]["rms_pct_diag"] < limit and m["final"]["max_pct_diag"] < limit, m["final"]
    # every fold joint of these models reaches its stop: the mechanics says they fold as designed
    assert m["final"]["stops_engaged"] == m["final"]["stops_total"] > 0
    assert set(m["final"]["energy_by_kind"]) >= {"fold_hinge", "fold_other"}


@pytest.mark.slow  # the double-curvature grid's activation path, ~1 min
def test_double_curvature_reaches_its_target_with_compatible_frames():
    """With node frames that need no bar twist (evocad.layout.compat) the mechanics puts the bundled
    double-curvature grid within 1.5 % of its diagonal (the normal-following frames missed by 5 %)."""
    L, tr = _sim("double_curvature", frames=3)
    f = tr.metrics["final"]
    assert f["rms_pct_diag"] < 1.5, f
    # the build report predicts the same final shape (one prediction)
    assert abs(L.predicted["rms_pct_diag"] - f["rms_pct_diag"]) < 0.05


def test_hyperbolic_folding_only_error_is_reported():
    L, tr = _sim("hyperbolic_grid")
    f = tr.metrics["final"]
    for k in ("rms_mm", "max_mm", "rms_pct_diag", "max_pct_diag", "surface_distance_max_mm"):
        assert np.isfinite(f[k]) and f[k] >= 0
    assert L.counts()["linear"] == L.counts()["ring"] == 0


def test_simulate_cli_writes_trajectory_summary_and_pictures(tmp_path):
    import imageio.v3 as iio

    from evocad.app.cli import main

    out = tmp_path / "sim"
    assert main(["simulate", str(MODELS / "hexagon.toml"), "-o", str(out), "--frames", "8", "--quiet"]) == 0
    npz = np.load(out / "hexagon.sim.npz")
    for k in ("times", "fractions", "poses", "positions", "joint_angles", "target", "registration", "joint_ids", "body_ids"):
        assert k in npz.files
    assert npz["positions"].shape[0] == 8 and npz["times"][0] == 0
    s = json.loads((out / "hexagon.sim.json").read_text())
    for k in ("steps", "converged"):
        assert k in s
    for k in ("rms_pct_diag", "max_pct_diag", "energy_by_kind", "stops_engaged", "contact_force_max_N"):
        assert k in s["final"]
    assert "max_bar_strain" not in s["final"] and s["model"] == "mechanics"
    png = iio.imread(out / "hexagon.png")
    assert png.ndim == 3 and png.std() > 5
    gif = iio.imread(out / "hexagon.gif", index=None)
    assert gif.shape[0] > 1 and not np.array_equal(gif[0], gif[-1])


def test_build_simulate_does_both(tmp_path):
    from evocad.app.cli import main

    out = tmp_path / "b"
    assert main(["build", str(MODELS / "hexagon.toml"), "-o", str(out), "--simulate", "--frames", "5", "--quiet"]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"hexagon.step", "hexagon.3mf", "hexagon.layout.json", "hexagon.report.json", "hexagon.sim.npz",
            "hexagon.sim.json", "hexagon.png", "hexagon.gif", "hexagon.final.glb", "hexagon.final.stl",
            "hexagon.markers.csv", "hexagon.report.html"} <= names
    import trimesh

    from evocad.export import read_glb

    gltf, _blob = read_glb(out / "hexagon.final.glb")
    assert gltf["meshes"] and gltf["materials"]
    part = trimesh.load(out / "hexagon.final.stl")
    assert part.is_watertight and part.volume > 0
    rows = (out / "hexagon.markers.csv").read_text().splitlines()
    assert rows[0] == "id,x,y,z" and len(rows) == 1 + 7  # the hexagon's seven curve vertices
    page = (out / "hexagon.report.html").read_text()
    # both reports (build and simulation), the pictures inline and the 3D view, nothing from the network
    assert page.count("data:image/") >= 2 and "evocadGlbView" in page and "https://" not in page


@pytest.mark.slow  # two CLI subprocesses, ~6 s
def test_malformed_design_cli_exit_2_nothing_written(tmp_path):
    import subprocess
    import sys

    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[target]\nsurface = "__import__(\'os\').system(\'touch pwned\')"\n[grid]\nsize = [40.0, 40.0]\ncells = [4, 4]\n')
    for cmd in ("build", "simulate"):
        out = tmp_path / f"o_{cmd}"
        r = subprocess.run([sys.executable, "-m", "evocad", cmd, str(bad), "-o", str(out)], capture_output=True, text=True,
                           cwd=tmp_path, timeout=300)
        assert r.returncode == 2, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and "target.surface" in r.stderr
        assert not out.exists() and not (tmp_path / "pwned").exists()


@pytest.mark.parametrize("name", ["hexagon", "mit_sal", "sine_grid", "hyperbolic_grid",
                                  pytest.param("double_curvature", marks=pytest.mark.slow)])
def test_build_report_and_simulation_agree_on_the_final_shape(name):
    """One prediction: the build report's equilibrium and the simulated activation end in the same shape
    (within 0.05 % of the diagonal at every node / vertex), on compatible and incompatible layouts."""
    from evocad.metrics import shape_error

    L, tr = _sim(name, frames=3)
    predicted = np.array(L.predicted["points_mm"])
    e = shape_error(tr.positions[-1], predicted, register=True)
    assert e["max_mm"] < 5e-4 * L.predicted["diag_mm"], (e, L.predicted["diag_mm"])
    assert tr.metrics["final"]["rms_pct_diag"] == pytest.approx(L.predicted["rms_pct_diag"], abs=0.05)


def test_incompatible_grid_report_and_simulation_agree():
    d = load_design({"name": "g", "target": {"surface": "(x*x - y*y)/150"}, "grid": {"size": [60.0, 60.0], "cells": [4, 4]},
                     "alignment": {"method": "conformal"}})
    L = solve_layout(d)
    tr = simulate(L, frames=3, design=d)
    assert L.predicted["tree_diagnostic"]["loop_mismatch_max_mm"] > 1e-3  # its loops do not close
    from evocad.metrics import shape_error

    e = shape_error(tr.positions[-1], np.array(L.predicted["points_mm"]), register=True)
    assert e["max_mm"] < 5e-4 * L.predicted["diag_mm"]


@pytest.mark.slow
def test_the_prediction_reports_a_second_equilibrium_branch(monkeypatch):
    """The surface-normal node frames of double curvature make a part with two stable states: the cold solve
    lands with the bump inverted, the solve from the design configuration near the target.  The report
    says so (the compatible frames, the default, have one)."""
    import evocad.layout.grid as grid
    plain = grid.solve_grid
    monkeypatch.setattr(grid, "solve_grid", lambda *a, **k: plain(*a, **{**k, "compatibility": False}))
    lay = solve_layout(load_design(MODELS / "double_curvature.toml"), correct=False)
    br = lay.predicted["branch_check"]
    assert br["multistable"] and br["converged"]
    assert br["max_apart_mm"] > 10.0
    assert br["lower_energy"] == "other" and br["energy_Nmm"] < br["prediction_energy_Nmm"]
    assert br["rms_pct_diag"] < lay.predicted["rms_pct_diag"] / 3
    monkeypatch.undo()
    one = solve_layout(load_design(MODELS / "double_curvature.toml"), correct=False).predicted["branch_check"]
    assert not one["multistable"] and one["max_apart_mm"] < 2 * 0.0423
