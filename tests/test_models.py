"""The paper's models in models/: every design file builds, its outputs read back (STEP per material,
3MF strict, PrusaSlicer manifold for the small ones), and each model meets its own acceptance check:

- hexagon (Fig. 2D): the five joints fold to 120 deg between bars, inside Table 1 (calibrated);
- mit_sal (Fig. 4C): every MIT -> SAL joint is printable and the quantized shape is within 1 % of the
  bounding-box diagonal;
- sine_grid (Fig. 4A): the length-preserving method needs no stretching primitive at all;
- hyperbolic_grid (Fig. 4B): folding only; the approximation's error is reported;
- double_curvature (Fig. 5): ring primitives wherever a linear stack cannot give the stretch.

One build per model (module-scoped cache).
"""

from __future__ import annotations

import math
import re
from collections import Counter
from dataclasses import replace
from pathlib import Path

import pytest

from evocad.app.build import build_design
from evocad.design import load_design
from evocad.errors import EvocadError
from evocad.export import read_3mf, read_step
from evocad import solve_layout
from evocad.primitives import LinearStretch

MODELS_DIR = Path(__file__).resolve().parents[1] / "models"
MODELS = sorted(p.stem for p in MODELS_DIR.glob("*.toml"))
EXPECTED = {"hexagon", "mit_sal", "sine_grid", "hyperbolic_grid", "double_curvature"}
from _helpers import PRUSA, run_prusa


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory):
    """``built(name)`` -> (BuildResult, output folder); each model is built once per module."""
    cache: dict[str, tuple] = {}

    def get(name: str):
        if name not in cache:
            out = tmp_path_factory.mktemp(name)
            cache[name] = (build_design(MODELS_DIR / f"{name}.toml", out, quiet=True), out)
        return cache[name]

    return get


def test_every_paper_model_is_there() -> None:
    assert EXPECTED <= set(MODELS), f"missing model files: {sorted(EXPECTED - set(MODELS))}"


# --------------------------------------------------------------------------------------------------
# Every model: loads, builds, outputs read back
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", MODELS)
def test_loads_and_builds(name: str, built) -> None:
    design = load_design(MODELS_DIR / f"{name}.toml")
    assert design.name == name
    res, out = built(name)
    files = {p.name for p in res.files}
    for suffix in (".step", ".3mf", ".layout.json", ".report.json"):
        assert f"{name}{suffix}" in files
    assert any(f.endswith(".stl") for f in files)
    rep = res.report
    assert rep["name"] == name
    assert math.isfinite(rep["predicted"]["rms_pct_diag"]) and math.isfinite(rep["predicted"]["max_pct_diag"])
    assert rep["primitives"]["fold"] > 0


@pytest.mark.parametrize("name", MODELS)
def test_step_has_every_placement_per_material(name: str, built) -> None:
    res, out = built(name)
    solids = read_step(out / f"{name}.step")
    want = Counter(p.body.material for p in res.assembly.placements())
    got = Counter(s["material"] for s in solids)
    assert got == want


@pytest.mark.parametrize("name", MODELS)
def test_3mf_reads_strict(name: str, built) -> None:
    res, out = built(name)
    info = read_3mf(out / f"{name}.3mf")
    assert info["strict"], (info["strict_error"], info["warnings"])
    from evocad.export.slicer_config import read_volumes

    vols = read_volumes(out / f"{name}.3mf")  # one object for slicers, one volume per placed body
    assert len(info["placements"]) == 1
    assert len(vols["prusa"]) == len(vols["bambu"]) == len(list(res.assembly.placements()))




@pytest.mark.slicer
@pytest.mark.skipif(PRUSA is None, reason="prusa-slicer is not on PATH")
@pytest.mark.parametrize("name", ["hexagon", "mit_sal"])
def test_prusaslicer_reads_every_object_manifold(name: str, built, tmp_path: Path) -> None:
    res, out = built(name)
    r = run_prusa(["--info", str(out / f"{name}.3mf")], tmp_path / "home")
    assert r.returncode == 0, r.stderr[-2000:]
    # one object (the flat part) with one part per placed body
    assert re.findall(r"^manifold = (\w+)", r.stdout, flags=re.M) == ["yes"], r.stdout[-2000:]
    parts = re.findall(r"^number_of_parts =\s*(\d+)", r.stdout, flags=re.M)
    assert parts == [str(len(list(res.assembly.placements())))]


# --------------------------------------------------------------------------------------------------
# Model-specific acceptance
# --------------------------------------------------------------------------------------------------


def test_hexagon_joints_calibrated_at_120(built) -> None:
    res, _ = built("hexagon")
    rep, lay = res.report, res.layout
    assert rep["infeasible"] == []
    assert rep["uncalibrated"] == []
    folds = [j for j in lay.joints if j.kind == "fold"]
    assert len(folds) == 5
    for j in folds:
        assert j.calibrated
        assert j.fold_printed == 0.0  # printed straight
        assert j.fold_required == pytest.approx(60.0, abs=1e-6)
        # quantized to whole voxels (gap and stopper diameter): within a degree of 120 between bars
        assert 180.0 - j.fold_realized == pytest.approx(120.0, abs=1.0)
    assert rep["primitives"]["linear"] == rep["primitives"]["ring"] == 0
    # printed straight, activated a hexagon: 120 deg between consecutive bars of the predicted chain
    import numpy as np

    pts = np.asarray(lay.predicted["points_mm"])
    d = np.diff(pts, axis=0)
    cosang = -(d[:-1] * d[1:]).sum(1) / (np.linalg.norm(d[:-1], axis=1) * np.linalg.norm(d[1:], axis=1))
    np.testing.assert_allclose(np.degrees(np.arccos(cosang)), 120.0, atol=1.0)


def test_mit_sal_feasible_and_within_one_percent(built) -> None:
    res, _ = built("mit_sal")
    rep, lay = res.report, res.layout
    assert rep["infeasible"] == [], rep["infeasible"][:5]
    assert rep["predicted"]["max_pct_diag"] < 1.0
    assert rep["primitives"]["fold"] >= 30
    # the joints are printed bent to MIT's turns and fold further to SAL's (never back)
    bent = [j for j in lay.joints if j.kind == "fold" and j.fold_printed]
    assert len(bent) >= 10
    assert all(j.fold_realized > j.fold_printed for j in bent)


def test_sine_length_method_needs_no_stretch(built) -> None:
    res, _ = built("sine_grid")
    c = res.report["primitives"]
    assert res.report["method"] == "length"
    assert c["linear"] == 0 and c["ring"] == 0
    assert res.report["infeasible"] == []
    # also when stretching primitives are allowed: the isometric map needs none
    design = load_design(MODELS_DIR / "sine_grid.toml")
    auto = solve_layout(replace(design, layout=replace(design.layout, stretch="auto")))
    assert auto.counts()["linear"] == 0 and auto.counts()["ring"] == 0
    assert not [i for i in auto.issues if i.severity == "infeasible"]


def test_hyperbolic_folding_only_error_reported(built) -> None:
    res, _ = built("hyperbolic_grid")
    rep = res.report
    assert rep["primitives"]["linear"] == 0 and rep["primitives"]["ring"] == 0
    assert "loop_mismatch_max_mm" in rep["predicted"]["tree_diagnostic"]
    for key in ("rms_pct_diag", "max_pct_diag", "surface_distance_max_mm"):
        assert isinstance(rep["predicted"][key], float) and math.isfinite(rep["predicted"][key])
    # the saddle's loops are incompatible: the equilibrium holds some folds off their stops
    assert 0 < rep["predicted"]["stops_engaged"] < rep["predicted"]["stops_total"]
    # the folding-only approximation may leave bars that would need stretch (or shrink): nothing else
    assert {i["kind"] for i in rep["infeasible"]} <= {"stretch", "shrink"}


def _linear_capacity(section_mm: float, profile) -> float:
    """Largest extension (mm) a linear stack can give in a bar section (what the quantizer may use)."""
    available = section_mm - 4 * profile.resolution  # a printable piece of bar at both ends
    n = int(available * profile.linear.max_strain / profile.linear.step + 1e-9)
    while n >= 1:
        try:
            LinearStretch.for_extension(n * profile.linear.step, profile, max_length=available)
            return n * profile.linear.step
        except EvocadError:
            n -= 1
    return 0.0


def test_double_curvature_rings_where_linear_falls_short(built) -> None:
    res, _ = built("double_curvature")
    rep, lay = res.report, res.layout
    p = lay.profile
    kind = {j.id[1:]: j.primitive["kind"] for j in lay.joints if j.kind == "stretch"}
    # with the one swelling model (15.3 % free strain) the smallest ring extends by 3.77 mm and is
    # 7.1 mm long: where it does not fit a bar section the bar is reported infeasible, never silently short
    infeasible = {i.element for i in lay.infeasible if i.kind == "stretch"}
    assert {i["element"] for i in rep["infeasible"]} == infeasible
    beyond = []
    for k, bar in enumerate(lay.meta["bars"]):
        need = bar["extension_required_mm"]
        if need > _linear_capacity(bar["section_mm"], p) + p.linear.step / 2:
            beyond.append(k)
            assert kind.get(str(k)) == "ring" or f"b{k}" in infeasible, (k, need, bar["section_mm"])
    assert beyond, "the model should need more stretch than linear stacks give somewhere"
    assert all(v in ("linear", "ring") for v in kind.values())
