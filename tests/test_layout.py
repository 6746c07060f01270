"""Layout solver: exact ideal reconstruction, quantized prediction, primitive choice, infeasibility flags."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from evocad import DesignError, InfeasibleDesignError, solve_layout
from evocad.design import load_design
from evocad.layout import Layout


def _surface(expr, size=60.0, cells=6, method="sectional", **layout):
    d = {"name": "s", "target": {"surface": expr}, "grid": {"size": [size, size], "cells": [cells, cells]},
         "alignment": {"method": method}}
    if layout:
        d["layout"] = layout
    return load_design(d)


def _ideal_error(L):
    return float(np.abs(L.points(L.pose(1.0, "ideal"), "ideal") - L.target_points).max())


# ------------------------------------------------------------------------------------------ curves

def _zigzag_target(n=10, seg=10.0, seed=0):
    rng = np.random.default_rng(seed)
    ang = np.cumsum(rng.uniform(-0.7, 0.7, n))
    pts = np.vstack([[0, 0], np.cumsum(np.stack([np.cos(ang), np.sin(ang)], 1) * seg, 0)])
    return pts.tolist()


def test_curve_chain_reproduces_target_polyline_unquantized():
    d = load_design({"name": "c", "target": {"curve": _zigzag_target(), "initial": [[0, 0], [100, 0]]},
                     "alignment": {"bars": 10, "scale": "match-length"}})
    L = solve_layout(d)
    assert _ideal_error(L) < 1e-9
    assert L.predicted["ideal_max_deviation_mm"] < 1e-9
    assert not L.infeasible
    # printed flat along the initial curve
    flat = L.points(L.pose(0.0, "realized", root_pose=L.bodies[0].flat))
    assert np.abs(flat[:, 1:]).max() < 1e-9


def test_3d_curve_from_straight_print_is_exact():
    t = np.linspace(0, 2 * np.pi, 13)
    helix = np.stack([20 * np.cos(t), 20 * np.sin(t), 8 * t], 1).tolist()
    d = load_design({"name": "h", "target": {"curve": helix, "initial": [[0, 0], [150, 0]]},
                     "alignment": {"bars": 12, "scale": "match-length"}})
    L = solve_layout(d)
    assert _ideal_error(L) < 1e-9
    assert L.predicted["max_pct_diag"] < 2.0
    folds = [j for j in L.joints if j.kind == "fold"]
    assert len({round(j.plane_rotation, 3) for j in folds}) > 3, "a helix folds in many planes"


@settings(max_examples=15)
@given(seed=st.integers(0, 10_000), bars=st.integers(3, 14), bent=st.booleans())
def test_random_curves_rebuild_alignment(seed, bars, bent):
    rng = np.random.default_rng(seed)
    target = _zigzag_target(bars, 12.0, seed)
    if bent:
        # a gently bent print: joints printed bent to its turns
        a = np.cumsum(rng.uniform(-0.15, 0.15, bars))
        init = np.vstack([[0, 0], np.cumsum(np.stack([np.cos(a), np.sin(a)], 1) * 12.0, 0)]).tolist()
    else:
        init = [[0, 0], [12.0 * bars, 0]]
    d = load_design({"name": "r", "target": {"curve": target, "initial": init}, "alignment": {"bars": bars, "scale": "match-length"}})
    L = solve_layout(d)
    assert _ideal_error(L) < 1e-8
    p = L.predicted
    assert math.isfinite(p["rms_mm"]) and p["rms_mm"] <= p["max_mm"] + 1e-12
    # every infeasible element is a real element of the layout
    ids = {b.id for b in L.bodies} | {j.id for j in L.joints} | {b["bar"] for b in L.meta["bars"]}
    assert all(i.element in ids for i in L.issues)


def test_curve_shrink_and_overfold_are_flagged():
    short = load_design({"name": "c", "target": {"curve": [[0, 0], [40, 0], [60, 10]], "initial": [[0, 0], [100, 0]]},
                         "alignment": {"bars": 4}})
    L = solve_layout(short)
    bad = {i.element for i in L.infeasible if i.kind == "shrink"}
    assert bad == {"b0", "b1", "b2", "b3"}, L.infeasible
    hair = load_design({"name": "c", "target": {"curve": [[0, 0], [30, 0], [0.5, 2.0]], "initial": [[0, 0], [60, 0]]},
                        "alignment": {"resample": False, "scale": "match-length"} if False else {"bars": 2, "scale": "match-length"}})
    L = solve_layout(hair)
    assert any(i.kind == "fold" and i.element == "j1" for i in L.infeasible), L.issues
    with pytest.raises(InfeasibleDesignError, match="b0") as exc:
        solve_layout(load_design({**{"name": "c", "target": {"curve": [[0, 0], [40, 0], [60, 10]],
                                                              "initial": [[0, 0], [100, 0]]}},
                                  "alignment": {"bars": 4}, "layout": {"strict": True}}))
    assert len(exc.value.issues) == 4


def test_bent_print_that_must_unfold_is_flagged():
    # printed with a 40 deg left turn, the target turns only 10 deg left: a joint cannot unfold
    init = [[0, 0], [20, 0], [20 + 20 * math.cos(math.radians(40)), 20 * math.sin(math.radians(40))]]
    tgt = [[0, 0], [20, 0], [20 + 20 * math.cos(math.radians(10)), 20 * math.sin(math.radians(10))]]
    L = solve_layout(load_design({"name": "u", "target": {"curve": tgt, "initial": init}, "alignment": {"resample": False}}))
    assert any(i.element == "j1" and i.kind == "fold-direction" for i in L.infeasible), L.issues


# ------------------------------------------------------------------------------------------ grids

def test_sine_length_method_needs_no_stretch_only_folds():
    L = solve_layout(_surface("4*sin(2*pi*x/40)", 80.0, 8, "length"))
    c = L.counts()
    assert c["linear"] == 0 and c["ring"] == 0
    assert c["fold"] > 0
    assert not L.infeasible
    assert _ideal_error(L) < 1e-9
    assert L.predicted["max_pct_diag"] < 1.0
    # developable: the length method keeps every *bar* (between its joints) at its flat length
    assert max(abs(b["extension_ideal_mm"]) for b in L.meta["bars"]) < 1e-4


@pytest.mark.parametrize("method", ["sectional", "conformal", "length"])
def test_grid_ideal_reproduces_alignment(method):
    L = solve_layout(_surface("(x*x - y*y)/200 + 3*sin(x/15)", 60.0, 6, method))
    assert _ideal_error(L) < 1e-9
    assert L.kind == "grid" and len(L.point_bodies) == 49


@pytest.mark.slow  # eight random surfaces through every alignment method, ~20 s
@settings(max_examples=8)
@given(
    a=st.floats(-8, 8), b=st.floats(-8, 8), c=st.floats(-0.004, 0.004),
    cells=st.integers(2, 5), method=st.sampled_from(["sectional", "conformal", "length"]),
)
def test_random_smooth_surfaces(a, b, c, cells, method):
    expr = f"{a}*exp(-(u*u+v*v)*6) + {b}*sin(2*pi*(u+0.3*v)) + {c}*x*y"
    L = solve_layout(_surface(expr, 16.0 * cells, cells, method))
    assert _ideal_error(L) < 1e-8
    assert np.isfinite(L.predicted["rms_mm"])
    ids = {x.id for x in L.bodies} | {j.id for j in L.joints} | {b["bar"] for b in L.meta["bars"]}
    assert all(i.element in ids for i in L.issues)
    L2 = Layout.from_json(L.to_json())
    assert np.allclose(L2.points(L2.pose(1.0)), L.points(L.pose(1.0)), atol=1e-8)


def test_double_curvature_uses_rings_beyond_the_linear_limit(profile):
    # (amplitude 40 mm: with the one swelling model rings extend by >= 3.77 mm, so the bump must ask that much)
    d = _surface("40*exp(-(u*u+v*v)*7) - 8*exp(-((u-0.33)**2+(v+0.3)**2)*30)", 120.0, 6, "sectional")
    L = solve_layout(d)
    res = profile.resolution
    c = L.counts()
    assert c["ring"] > 0 and c["linear"] > 0
    stretch = {j.a[:-1]: j for j in L.joints if j.kind == "stretch"}
    for b in L.meta["bars"]:
        need = b["extension_required_mm"]
        linear_cap = profile.linear.max_strain * (b["section_mm"] - 4 * res)
        j = stretch.get(b["bar"])
        if need > linear_cap + profile.linear.step / 2:
            assert j is not None and j.primitive["kind"] == "ring", (b, j and j.primitive)
        elif need >= profile.linear.step / 2 and j is not None:
            assert j.primitive["kind"] in ("linear", "ring")
    for j in stretch.values():
        if j.primitive["kind"] == "linear":
            assert j.primitive["strain"] <= profile.linear.max_strain + 1e-12


def test_folding_only_saddle_reports_stretch_it_cannot_make():
    L = solve_layout(_surface("(x*x - y*y)/150", 80.0, 8, "sectional", stretch="none"))
    assert L.counts()["linear"] == L.counts()["ring"] == 0
    assert np.isfinite(L.predicted["rms_pct_diag"])
    assert all(i.kind in ("stretch", "shrink") for i in L.infeasible)


def test_cell_too_small_is_flagged():
    L = solve_layout(_surface("0*x", 12.0, 3, "sectional"))
    assert any(i.kind == "cell-too-small" for i in L.infeasible)


def test_layout_json_in_pieces_is_the_json_of_its_dict():
    """json_pieces (the build writes the layout a body, joint or issue at a time) joins to json.dumps of
    to_dict, byte for byte, compact; with an indent to_json is json.dumps's indented form."""
    from evocad.layout.model import _json_default

    L = solve_layout(_surface("4*sin(2*pi*x/40)", 40.0, 4, "length"))
    pieces = list(L.json_pieces())
    whole = json.dumps(L.to_dict(), separators=(",", ":"), default=_json_default) + "\n"
    assert "".join(pieces) == L.to_json() == whole
    assert len(pieces) > len(L.joints) + len(L.bodies)  # not one string of the whole file
    assert L.to_json(indent=1) == json.dumps(L.to_dict(), indent=1, default=_json_default) + "\n"


def test_layout_json_is_versioned_and_roundtrips():
    L = solve_layout(_surface("4*sin(2*pi*x/40)", 40.0, 4, "length"))
    d = json.loads(L.to_json())
    assert d["format"] == "evocad-layout" and d["version"] == 1
    assert d["units"] == {"length": "mm", "angle": "deg", "time": "min"}
    assert set(d["summary"]) == {"primitives", "infeasible", "uncalibrated"}
    j = next(x for x in d["joints"] if x["kind"] == "fold" and x["primitive"])
    for k in ("fold_required_deg", "fold_realized_deg", "fold_residual_deg", "plane_rotation_deg", "direction",
              "calibrated", "angle_between_bars_deg"):
        assert k in j
    L2 = Layout.from_json(L.to_json())
    assert L2.counts() == L.counts()
    assert np.allclose(L2.points(L2.pose(1.0, "ideal"), "ideal"), L.target_points, atol=1e-9)
    with pytest.raises(DesignError, match="not an evocad layout"):
        Layout.from_json('{"format": "other"}')
    with pytest.raises(DesignError, match="version"):
        Layout.from_json(json.dumps({**d, "version": 99}))
    with pytest.raises(DesignError, match="not a layout JSON"):
        Layout.from_json("{not json")


def test_assembly_bodies_valid_and_disjoint():
    from itertools import combinations

    from evocad.assembly import build_assembly
    from evocad.geometry import common_volume, is_valid

    L = solve_layout(_surface("(x*x - y*y)/120", 36.0, 2, "sectional"))
    A = build_assembly(L)
    cnt = A.count()
    assert cnt["distinct_solids"] < cnt["bodies"]
    bodies = A.bodies()
    shapes = [b.shape for b in bodies]
    for s in shapes:
        assert is_valid(s) and s.volume > 0
    boxes = [s.bounding_box() for s in shapes]
    for i, j in combinations(range(len(shapes)), 2):
        bi, bj = boxes[i], boxes[j]
        if bi.max.X < bj.min.X or bj.max.X < bi.min.X or bi.max.Y < bj.min.Y or bj.max.Y < bi.min.Y:
            continue
        assert common_volume(shapes[i], shapes[j]) <= 1e-6, (bodies[i].name, bodies[j].name)


def test_layout_json_profile_that_fails_is_an_error_naming_it(tmp_path):
    """No silent swap: a layout whose profile cannot be loaded is refused naming it; profile= still works."""
    from pathlib import Path

    from evocad import load_profile

    src = Path(__file__).resolve().parents[1] / "primitives" / "connex-hydrogel.toml"
    mine = tmp_path / "my-resin.toml"
    mine.write_text(src.read_text().replace('name = "connex-hydrogel"', 'name = "my-resin"')
                    .replace("max_strain = 0.30", "max_strain = 0.25"))
    d = load_design({"name": "c", "target": {"curve": _zigzag_target(4), "initial": [[0, 0], [40, 0]]},
                     "alignment": {"bars": 4, "scale": "match-length"}, "profile": str(mine)})
    L = solve_layout(d)
    text = L.to_json()
    assert Layout.from_json(text).profile.linear.max_strain == 0.25  # the layout's own profile file
    mine.write_text(mine.read_text().replace("max_strain = 0.25", "max_strian = 0.25"))
    with pytest.raises(DesignError, match=r"layout profile 'my-resin'.*my-resin\.toml.*max_strian"):
        Layout.from_json(text)
    mine.unlink()
    with pytest.raises(DesignError, match=r"layout profile 'my-resin'.*not found.*profile="):
        Layout.from_json(text)
    # an explicit profile is used as given
    L2 = Layout.from_json(text, profile=load_profile())
    assert L2.profile.name == "connex-hydrogel" and L2.counts() == L.counts()
    # a layout naming an unknown bundled profile (no source) is refused too
    raw = json.loads(text)
    raw["profile"] = {"name": "no-such-profile", "source": None}
    with pytest.raises(DesignError, match=r"layout profile 'no-such-profile'"):
        Layout.from_json(raw)


def test_joint_params_are_typed():
    from evocad.primitives import FoldParams, LinearParams, RingParams

    d = load_design({"name": "c", "target": {"curve": _zigzag_target(6), "initial": [[0, 0], [60, 0]]},
                     "alignment": {"bars": 6, "scale": "match-length"}})
    L = solve_layout(d)
    for j in L.joints:
        if j.primitive is None:
            assert j.params is None
        else:
            t = j.params
            assert isinstance(t, (FoldParams, LinearParams, RingParams)) and t.to_dict() == j.primitive


# ------------------------------------------------------------------- compatibility before quantization

def _model_design(name):
    from evocad.app.demo import models_dir

    return load_design(models_dir() / f"{name}.toml")


def _grid(design, **kw):
    from evocad.align import align_surface
    from evocad.layout.grid import solve_grid

    al = align_surface(design.target, design.grid, design.method, regularization=design.regularization)
    o = design.layout
    return solve_grid(al, design.profile, stretch=o.stretch, column=o.column, name=design.name, **kw)


def test_bar_twist_of_a_rolled_node_is_the_roll():
    from evocad.layout.compat import bar_twist
    from evocad.physics import rx, rz

    # a straight bar along +X between two flat nodes; node B rolled by 5 deg about the bar axis
    MA = np.eye(3)[None]
    MB = (rx(5.0) @ rz(180.0))[None]
    fa, pa, fb, pb, tw = bar_twist(MA, MB, np.array([[1.0, 0.0, 0.0]]))
    assert abs(fa[0]) < 1e-12 and abs(fb[0]) < 1e-12
    assert abs(abs(tw[0]) - 5.0) < 1e-9


def test_levenberg_marquardt_finds_a_sparse_least_squares_minimum():
    from scipy.sparse import coo_matrix

    from evocad.layout.compat import levenberg_marquardt

    # chained Rosenbrock residuals: r_2k = 10 (x_{k+1} - x_k^2), r_2k+1 = 1 - x_k; minimum at all ones
    n = 12

    def fun(x):
        return np.concatenate([10 * (x[1:] - x[:-1] ** 2), 1 - x[:-1]])

    rows = np.concatenate([np.repeat(np.arange(n - 1), 2), n - 1 + np.arange(n - 1)])
    cols = np.concatenate([np.stack([np.arange(n - 1), np.arange(1, n)], 1).ravel(), np.arange(n - 1)])
    pattern = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(2 * (n - 1), n))
    res = levenberg_marquardt(fun, np.full(n, -0.5), pattern, np.arange(n) % 2, max_iterations=200)
    assert res.converged and res.cost < 1e-12
    assert np.allclose(res.x, 1.0, atol=1e-5)


def test_compatible_frames_remove_the_bar_twist_of_double_curvature():
    d = _model_design("double_curvature")
    off = _grid(d, compatibility=False)
    on = _grid(d)
    rec = on.meta["optimizer"]["compatibility"]
    assert off.meta["twist_max_deg"] > 10.0  # the normal-following frames imply 14 deg of twist
    assert rec["twist_before_deg"]["max"] == pytest.approx(off.meta["twist_max_deg"], abs=0.05)
    assert rec["converged"] and rec["iterations"] >= 1 and rec["cost_Nmm"] < rec["cost_start_Nmm"] / 100
    assert on.meta["twist_max_deg"] < 0.05 and rec["twist_after_deg"]["max"] == on.meta["twist_max_deg"]
    assert on.meta["twist_rms_deg"] < off.meta["twist_rms_deg"] / 100
    # the ideal model still rebuilds the alignment exactly: only frames, folds and plane rotations moved
    assert _ideal_error(on) < 1e-9
    # the record survives the JSON form
    assert Layout.from_json(on.to_json()).meta["optimizer"]["compatibility"]["iterations"] == rec["iterations"]


def test_compatible_double_curvature_equilibrium_is_near_its_target():
    """The mechanics (what will really happen) lands within the issue's 1.5 % for the twist-free frames;
    the normal-following frames' equilibrium missed by several %."""
    from evocad.metrics import shape_error
    from evocad.simulation.mechanics import equilibrium

    d = _model_design("double_curvature")
    errs = {}
    for on in (True, False):
        L = _grid(d, compatibility=on)
        eq = equilibrium(L)
        pts = L.points({b.id: eq.poses[i] for i, b in enumerate(L.bodies)})
        errs[on] = shape_error(pts, L.target_points, register=True)["rms_pct_diag"]
    assert errs[True] < 1.5 and errs[False] > 3.0, errs


def test_developable_target_keeps_its_normal_frames():
    # a cylinder (developable): the normal-following frames already need no twist; nothing moves
    d = _surface("sqrt(3600 - x*x)", 60.0, 6, "sectional")
    on, off = _grid(d), _grid(d, compatibility=False)
    rec = on.meta["optimizer"]["compatibility"]
    assert rec["twist_before_deg"]["max"] < 1e-6 and rec["node_rotation_deg"]["max"] < 1e-6
    for a, b in zip(on.joints, off.joints):
        assert abs(a.fold_required - b.fold_required) < 1e-6
        assert np.allclose(a.anchor_a, b.anchor_a, atol=1e-9) and np.allclose(a.anchor_b, b.anchor_b, atol=1e-9)
    for a, b in zip(on.bodies, off.bodies):
        assert np.allclose(a.target, b.target, atol=1e-7)


def test_compatible_frames_are_deterministic():
    d = _model_design("hyperbolic_grid")
    a, b = _grid(d), _grid(d)
    assert [x.target.tolist() for x in a.bodies] == [x.target.tolist() for x in b.bodies]
    assert [j.plane_rotation for j in a.joints] == [j.plane_rotation for j in b.joints]
    ra, rb = a.meta["optimizer"]["compatibility"], b.meta["optimizer"]["compatibility"]
    assert ra["cost_Nmm"] == rb["cost_Nmm"] and ra["iterations"] == rb["iterations"]


def test_unprintable_folds_can_be_pinned_to_what_the_quantizer_makes():
    from evocad.layout.quantize import Quantizer

    d = _model_design("double_curvature")
    L = _grid(d, compat_options={"pin_rounds": 2})
    rec = L.meta["optimizer"]["compatibility"]
    assert rec["pinned_folds"] > 0 and rec["pinned_fold_error_deg"]["max"] < 0.2
    assert len(rec["rounds"]) >= 2 and rec["rounds"][1]["pins"] > 0
    q = Quantizer(d.profile, d.layout.column)
    # a pinned fold sits where the quantizer puts it, so fewer folds land in its dead band
    dead = [j for j in L.joints if j.kind == "fold" and 0.3 < j.fold_required < q.min_fold
            and abs(j.fold_realized - j.fold_required) > 0.3]
    assert len(dead) <= 4, [(j.id, j.fold_required, j.fold_realized) for j in dead]


def test_compat_options_are_checked():
    d = _model_design("hyperbolic_grid")
    from evocad.errors import ParameterError

    with pytest.raises(ParameterError, match="solver"):
        _grid(d, compat_options={"solver": "newton"})

def test_gentle_folds_get_printable_margins(profile):
    from evocad.layout.quantize import Quantizer
    from evocad.primitives.lever import LEVER_ANGLE_TOLERANCE_DEG, MARGIN_VOXELS

    res = profile.printer.xy_resolution
    q = Quantizer(profile)
    for fold, want in ((2.5, 3), (4.0, MARGIN_VOXELS), (5.0, MARGIN_VOXELS), (8.0, MARGIN_VOXELS)):
        plain, lever = q.fold(fold), q.fold(fold, plane=0.0)
        assert plain.primitive["lever_mm"] == 0.0 and round(plain.primitive["gap_mm"] / res) < MARGIN_VOXELS
        # >= 4 voxels where a 3-bar-diameter lever can give them (below ~3.4 deg it cannot: as many as it can)
        assert lever.primitive["lever_mm"] > 0 and round(lever.primitive["gap_mm"] / res) >= want
        assert abs(lever.fold - fold) <= abs(plain.fold - fold) + LEVER_ANGLE_TOLERANCE_DEG + 1e-9
        assert not lever.calibrated
        # one voxel of print error moves it much less
        c = lever.primitive["contact_radius_mm"]
        assert math.degrees(res / c) < 0.6 * math.degrees(res / plain.primitive["contact_radius_mm"])
    # a fold already printable with a wide gap and calibrated folds keep plain disks
    assert q.fold(25.0, plane=0.0).primitive["lever_mm"] == 0.0
    assert q.fold(70.0, plane=0.0).primitive["lever_mm"] == 0.0
    # deterministic: a fresh quantizer (no cache) gives the same parameters
    assert Quantizer(profile).fold(5.0, plane=37.0) == q.fold(5.0, plane=37.0)
    # and margins=False is the plain choice
    assert Quantizer(profile, margins=False).fold(5.0, plane=0.0) == q.fold(5.0)


def test_the_stretch_gap_between_linear_and_ring_is_closed(profile):
    from evocad.layout.quantize import Quantizer

    q = Quantizer(profile)
    c = q.stretch(2.97, 6.9, 10.0)  # the double-curvature case that used to get no primitive
    assert c.problem is None and c.primitive["kind"] == "ring" and c.primitive["partial"]
    assert abs(c.extension - 2.97) <= profile.linear.step / 2 and c.printed_length <= 6.9


def test_bundled_grids_keep_gaps_off_the_voxel_floor():
    res = None
    for name, floor in (("sine_grid", 4), ("hyperbolic_grid", 2), ("double_curvature", 2)):
        L = solve_layout(load_design(Path(__file__).resolve().parents[1] / "models" / f"{name}.toml"))
        res = L.profile.printer.xy_resolution
        vox = [round(j.primitive["gap_mm"] / res) for j in L.joints if j.kind == "fold" and j.primitive]
        assert min(vox) >= floor, (name, min(vox))
        if name == "hyperbolic_grid":  # one voxel of print error moved its median joint 3.7 deg before levers
            from evocad.app.build import _sensitivity

            sens = _sensitivity(L)
            assert sens["median"] < 2.0 and len(sens["joints"]) == len(vox)  # measured 1.53 with compatible frames
        if name == "double_curvature":
            # the partial rings take the 2.97 mm bars of the surface-normal frames; the compatible frames leave
            # 12 bars needing 2.15 mm (in the gap left between linear stack and partial ring) or 3.53 mm in a
            # 5.5 mm section: stretch infeasibilities only, nearest design built (README, Limits)
            assert len(L.infeasible) <= 12 and all(i.kind == "stretch" for i in L.infeasible)
