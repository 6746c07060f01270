"""Bad API calls and generated bad values: every one is an EvocadError naming what is wrong, never a bare
TypeError, a NaN result or a numpy warning (issue 12, items 5 and 6)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, strategies as st

import _meshes as M
from evocad.design import load_design
from evocad.errors import DesignError, EvocadError, ParameterError
from evocad.expr import compile_expression
from evocad.target import MAX_COORDINATE_MM, SurfaceTarget, load_mesh

GRID = {"size": [20.0, 20.0], "cells": [2, 2]}
BASE = {"name": "fz", "target": {"surface": "2*sin(2*pi*x/40)"}, "grid": GRID}


@pytest.mark.parametrize("arg", [None, 123, 1.5, True, b"d.toml", ["d.toml"], ""])
def test_load_design_refuses_non_designs(arg):
    with pytest.raises(DesignError, match="load_design takes a design file path or a dict"):
        load_design(arg)


def test_solve_layout_none_is_a_design_error():
    from evocad import solve_layout

    with pytest.raises(DesignError, match="design file path or a dict, got NoneType"):
        solve_layout(None)


@pytest.mark.parametrize("arg", [None, 123, "layout"])
def test_build_assembly_refuses_non_layouts(arg):
    from evocad.assembly import build_assembly

    with pytest.raises(ParameterError, match="layout=.*Layout"):
        build_assembly(arg)


def test_load_profile_refuses_non_paths():
    from evocad.profile import load_profile

    with pytest.raises(EvocadError, match="profile"):
        load_profile(123)


# ---- expressions -------------------------------------------------------------------------------------


@pytest.mark.parametrize("source,pattern", [
    ("9" * 1000 + "*x", "about 1000 digits"),
    ("0x" + "f" * 300 + "*x", "digits, beyond the largest double"),
    ("1e999*x", "beyond the largest double"),
])
def test_huge_literals_are_refused_at_compile(source, pattern):
    with pytest.raises(DesignError, match=r"\[target.surface\] .*" + pattern):
        compile_expression(source)


@pytest.mark.parametrize("source", ["1e300*x", "1e300*exp(-(x*x))", "1e200*x*x", "1e6*x"])
def test_surfaces_beyond_the_coordinate_limit_name_the_key(source):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(DesignError, match=r"\[target.surface\] is .* mm at .*beyond the limit of \+-100000 mm"):
            load_design(dict(BASE, target={"surface": source}))


_ATOMS = st.sampled_from(["x", "y", "u", "v", "W", "H", "pi", "e", "1e300", "1e-300", "0", "1e154", "9" * 400,
                          "2", "0.5", "1e308"])
_FUNCS = st.sampled_from(["sin", "exp", "log", "sqrt", "cosh", "tan", "abs", "floor"])
_OPS = st.sampled_from(["+", "-", "*", "/", "**", "%"])
_EXPR = st.recursive(_ATOMS, lambda inner: st.one_of(
    st.builds(lambda a, o, b: f"({a}{o}{b})", inner, _OPS, inner),
    st.builds(lambda f, a: f"{f}({a})", _FUNCS, inner)), max_leaves=8)


@given(_EXPR)
def test_generated_surfaces_are_accepted_or_refused_by_key(source):
    """Any expression built from the allowed grammar: a design with it loads and aligns, or is refused by
    a DesignError naming a key; no numpy warning, no other exception."""
    from evocad.align import align_surface

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            d = load_design(dict(BASE, target={"surface": source}))
        except DesignError as exc:
            assert "[target.surface]" in str(exc)
            return
        try:
            al = align_surface(d.target, d.grid, "sectional")
        except DesignError as exc:
            assert "[target" in str(exc) or "[grid" in str(exc)
            return
        assert np.all(np.isfinite(al.points)) and np.abs(al.points).max() <= MAX_COORDINATE_MM


_VALUES = st.one_of(st.none(), st.booleans(), st.integers(-10**30, 10**30), st.floats(allow_nan=True, allow_infinity=True),
                    st.text(max_size=12), st.lists(st.floats(), max_size=3), st.dictionaries(st.text(max_size=4), st.integers(), max_size=2))
_PATHS = st.sampled_from(["name", "profile", "description", "target.surface", "target.curve", "target.initial",
                          "grid.size", "grid.cells", "alignment.method", "alignment.regularization", "layout.node_arm",
                          "layout.stretch", "layout.strict", "layout.shrink_tolerance", "layout.twist_warning",
                          "simulation.frames", "simulation.final_fraction", "grid", "layout", "target"])


@given(st.dictionaries(_PATHS, _VALUES, min_size=1, max_size=3))
def test_mutated_designs_raise_only_design_errors(patch):
    d = {k: (dict(v) if isinstance(v, dict) else v) for k, v in BASE.items()}
    for path, value in patch.items():
        sec, _, key = path.partition(".")
        if key:
            if not isinstance(d.get(sec), dict):
                d[sec] = {}
            d[sec][key] = value
        else:
            d[sec] = value
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            load_design(d)
        except DesignError as exc:
            assert "\n" not in str(exc).strip()


# ---- curves ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("coord", [1e300, -1e300, 10**1000, 1e5 + 1])
def test_huge_curve_coordinates_are_refused(coord):
    with pytest.raises(DesignError, match=r"\[target.curve\] point 1 has coordinate .*within \+-100000 mm"):
        load_design({"name": "c", "target": {"curve": [[0, 0], [coord, 0], [5, 5]], "initial": [[0, 0], [30, 0]]}})


# ---- meshes ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_mesh_vertices_are_refused_not_dropped(tmp_path, value):
    p = M.write_obj(tmp_path / "m.obj", *M.nan_patch(value))
    with pytest.raises(DesignError, match=r"\[target.mesh\] mesh m.obj has 1 vertex\(es\) with non-finite"):
        load_mesh(p)


def test_good_patch_loads_and_is_a_height_field(tmp_path):
    p = M.write_obj(tmp_path / "m.obj", *M.patch())
    t = SurfaceTarget.from_mesh(load_mesh(p), "m.obj")
    assert abs(float(t.height(0.0, 0.0)) - float(t.height(0.5, 0.0))) < 1.0


@pytest.mark.parametrize("shift", [0.0, 7.5, 20.0])
def test_stacked_sheets_are_not_a_height_field(tmp_path, shift):
    v, f = M.stacked_sheets()
    v[len(v) // 2:, 0] += shift  # partly overlapping sheets too
    p = M.write_binary_stl(tmp_path / "m.stl", v, f)
    with pytest.raises(DesignError, match=r"\[target.mesh\] mesh m.stl: not a height field .*stacked sheets"):
        SurfaceTarget.from_mesh(load_mesh(p), "m.stl")


def test_two_separate_sheets_side_by_side_are_a_height_field(tmp_path):
    v, f = M.stacked_sheets(gap=0.0)
    v[len(v) // 2:, 0] += 61.0
    SurfaceTarget.from_mesh(load_mesh(M.write_obj(tmp_path / "m.obj", v, f)), "m.obj")


def test_non_manifold_fin_is_refused(tmp_path):
    p = M.write_obj(tmp_path / "m.obj", *M.fin_patch())
    with pytest.raises(DesignError, match=r"mesh m.obj is not manifold: 1 edge\(s\) are shared by more than two"):
        SurfaceTarget.from_mesh(load_mesh(p), "m.obj")


def test_huge_mesh_is_refused_up_front_with_an_estimate(tmp_path):
    import time

    p = M.huge_stl_header(tmp_path / "big.stl", 980_000)
    t = time.perf_counter()
    with pytest.raises(DesignError, match=r"980,000 triangles, more than the limit of 100,000 .*about \d+ s.*--force"):
        load_design({"name": "m", "target": {"mesh": str(p)}, "grid": GRID})
    assert time.perf_counter() - t < 5.0  # refused from the header, not after parsing 49 MB


def test_force_lifts_the_mesh_limit(tmp_path, monkeypatch):
    import evocad.target as target

    p = M.write_binary_stl(tmp_path / "m.stl", *M.patch(12))  # 288 triangles
    monkeypatch.setattr(target, "MAX_MESH_FACES", 100)
    monkeypatch.setattr("evocad.design.MAX_MESH_FACES", 100, raising=False)
    with pytest.raises(DesignError, match="288 triangles"):
        load_mesh(p, max_faces=100)
    assert len(load_mesh(p, max_faces=None).faces) == 288


@pytest.mark.parametrize("writer,name", [(M.write_obj, "m.obj"), (M.write_binary_stl, "m.stl")])
def test_face_counts_from_headers(tmp_path, writer, name):
    from evocad.target import count_mesh_faces

    v, f = M.patch(9)
    assert count_mesh_faces(writer(tmp_path / name, v, f)) == len(f)


@given(st.lists(st.sampled_from([float("nan"), float("inf"), 1e300, -1e6, 3.0]), min_size=1, max_size=4),
       st.lists(st.integers(0, 80), min_size=1, max_size=4))
def test_meshes_with_bad_vertices_are_refused_or_finite(tmp_path_factory, values, where):
    v, f = M.patch()
    v = v.copy()
    for val, i in zip(values, where):
        v[i, 2] = val
    p = M.write_obj(tmp_path_factory.mktemp("m") / "m.obj", v, f)
    try:
        m = load_mesh(p)
    except DesignError as exc:
        assert "[target.mesh] mesh m.obj" in str(exc)
        return
    assert np.all(np.isfinite(m.vertices)) and np.abs(m.vertices).max() <= MAX_COORDINATE_MM


# ---- slivers --------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["sectional", "conformal", "length"])
def test_steep_surface_sampled_as_a_sliver_is_refused_with_numbers(method):
    from evocad.align import align_surface

    d = load_design({"name": "s", "target": {"surface": "1000*sin(x)"}, "grid": {"size": [80.0, 80.0], "cells": [4, 4]}})
    with pytest.raises(DesignError, match=r"\[target\] the 80 mm grid covers only [0-9.]+ mm of the target along x "
                                          r"\([0-9.]+%, limit 20%\)"):
        align_surface(d.target, d.grid, method)


def test_ordinary_surface_covers_most_of_its_grid():
    from evocad.align import align_surface

    d = load_design({"name": "s", "target": {"surface": "4*sin(2*pi*x/40)"}, "grid": {"size": [80.0, 80.0], "cells": [8, 8]}})
    al = align_surface(d.target, d.grid, "sectional")
    assert 0.9 < al.info["coverage_x"] < 1.0 and math.isclose(al.info["coverage_y"], 1.0)
