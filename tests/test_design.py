"""Design files are data: validated with clear errors; expressions cannot run code."""


import numpy as np
import pytest

from evocad import DesignError
from evocad.design import load_design
from evocad.expr import compile_expression

BASE = {"name": "t", "target": {"surface": "4*sin(2*pi*x/40)"}, "grid": {"size": [40.0, 40.0], "cells": [4, 4]}}


def test_expression_evaluates_numpy():
    e = compile_expression("4*sin(2*pi*x/40) + y**2/100 - hypot(x, y) + u*W - max(x, 0)")
    x = np.array([0.0, 10.0, -5.0])
    y = np.array([1.0, 2.0, 3.0])
    W = 40.0
    want = 4 * np.sin(2 * np.pi * x / 40) + y**2 / 100 - np.hypot(x, y) + (x / W) * W - np.maximum(x, 0)
    assert np.allclose(e(x, y, W, 40.0), want)
    assert compile_expression("3").__call__(np.zeros(4), np.zeros(4)).shape == (4,)


@pytest.mark.parametrize(
    "src,pattern",
    [
        ("__import__('os').system('echo hacked')", "calls|not allowed"),
        ("import os", "not a valid expression"),
        ("open('/etc/passwd')", "calls 'open'"),
        ("x.__class__", "Attribute"),
        ("().__class__.__bases__[0]", "not allowed|Attribute|Subscript|Tuple"),
        ("[c for c in ()]", "not allowed"),
        ("lambda: 1", "not allowed"),
        ("eval('1')", "calls 'eval'"),
        ("sin(x=1)", "keyword"),
        ("sin(x, y)", "takes 1"),
        ("'abc'", "only numbers"),
        ("x if y else 1", "not allowed"),
        ("x < y", "not allowed"),
        ("q + 1", "unknown name 'q'"),
        ("sin + 1", "without calling"),
        ("", "empty"),
        ("x" * 3000, "longer than"),
    ],
)
def test_expression_refuses_code(src, pattern):
    with pytest.raises(DesignError, match=pattern):
        compile_expression(src)


def test_expression_in_design_cannot_execute(tmp_path):
    marker = tmp_path / "pwned"
    bad = dict(BASE, target={"surface": f"__import__('pathlib').Path('{marker}').touch()"})
    with pytest.raises(DesignError, match=r"\[target.surface\]"):
        load_design(bad)
    assert not marker.exists()


def test_power_overflow_is_reported_not_hung():
    with pytest.raises(DesignError, match="not finite"):
        load_design(dict(BASE, target={"surface": "9**9**9**9 * x"}))


@pytest.mark.parametrize(
    "patch,pattern",
    [
        ({"name": None}, r"\[name\] missing"),
        ({"name": "../evil"}, r"\[name\].*letters"),
        ({"target": None}, r"\[target\] missing"),
        ({"target": {"surface": "x", "mesh": "a.obj"}}, "exactly one"),
        ({"grid": None}, r"\[grid\] missing"),
        ({"grid": {"size": [40.0, 40.0]}}, r"\[grid.cells\] missing"),
        ({"grid": {"size": "big", "cells": [4, 4]}}, r"\[grid.size\] must be a list of two"),
        ({"grid": {"size": [40.0, -1.0], "cells": [4, 4]}}, r"\[grid.size\[1\]\].*> 0"),
        ({"grid": {"size": [40.0, 40.0], "cells": [4.5, 4]}}, r"\[grid.cells\[0\]\] must be an integer"),
        ({"alignment": {"method": "magic"}}, r"\[alignment.method\] unknown alignment method 'magic'.*sectional"),
        ({"alignment": {"methd": "length"}}, r"unknown key\(s\) methd"),
        ({"layout": {"stretch": "glue"}}, r"\[layout.stretch\]"),
        ({"layout": {"strict": "yes"}}, r"\[layout.strict\] must be true or false"),
        ({"layout": {"node_arm": float("nan")}}, r"\[layout.node_arm\] must be finite"),
        ({"profile": "nope"}, r"\[profile\].*unknown profile"),
        ({"colour": "red"}, r"unknown key\(s\) colour"),
        ({"target": {"surface": 5}}, r"\[target.surface\] must be a string"),
        ({"target": {"surface": "log(x)"}}, r"\[target.surface\] is not finite"),
    ],
)
def test_malformed_designs(patch, pattern):
    d = {k: v for k, v in BASE.items()}
    for k, v in patch.items():
        if v is None:
            d.pop(k, None)
        else:
            d[k] = v
    with pytest.raises(DesignError, match=pattern):
        load_design(d)


def test_curve_design_errors():
    ok = {"name": "c", "target": {"curve": [[0, 0], [10, 5], [20, 0]], "initial": [[0, 0], [20, 0]]}}
    assert load_design(ok).kind == "curve"
    with pytest.raises(DesignError, match=r"\[target.initial\].*needs the printed curve"):
        load_design({"name": "c", "target": {"curve": [[0, 0], [1, 1]]}})
    with pytest.raises(DesignError, match=r"point 1.*coordinates"):
        load_design({"name": "c", "target": {"curve": [[0, 0], [1, 1, 1]], "initial": [[0, 0], [1, 0]]}})
    with pytest.raises(DesignError, match="coincide"):
        load_design({"name": "c", "target": {"curve": [[0, 0], [0, 0], [1, 1]], "initial": [[0, 0], [1, 0]]}})
    with pytest.raises(DesignError, match="flat"):
        load_design({"name": "c", "target": {"curve": [[0, 0], [1, 1]], "initial": [[0, 0, 0], [1, 0, 1]]}})
    with pytest.raises(DesignError, match="has no grid"):
        load_design({**ok, "grid": {"size": [1.0, 1.0], "cells": [1, 1]}})
    with pytest.raises(DesignError, match="same number of points"):
        load_design({**ok, "alignment": {"resample": False}})
    with pytest.raises(DesignError, match=r"point 0.*non-numeric"):
        load_design({"name": "c", "target": {"curve": [["a", 0], [1, 1]], "initial": [[0, 0], [1, 0]]}})


def test_mesh_targets(tmp_path):
    import trimesh

    xs = np.linspace(-30, 30, 25)
    X, Y = np.meshgrid(xs, xs)
    Z = 3 * np.sin(X / 10)
    v = np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1)
    ids = np.arange(25 * 25).reshape(25, 25)
    f = np.concatenate([np.stack([ids[:-1, :-1], ids[:-1, 1:], ids[1:, 1:]], -1).reshape(-1, 3),
                        np.stack([ids[:-1, :-1], ids[1:, 1:], ids[1:, :-1]], -1).reshape(-1, 3)])
    trimesh.Trimesh(v, f).export(tmp_path / "wave.obj")
    design = tmp_path / "d.toml"
    design.write_text('name = "m"\n[target]\nmesh = "wave.obj"\n[grid]\nsize = [40.0, 40.0]\ncells = [4, 4]\n')
    d = load_design(design)
    assert d.kind == "surface" and d.target.mesh_source is not None
    # the mesh sits in its own frame (mean normal along +Z); mapped back it lies on the original surface
    loc = d.target.point(np.linspace(-20, 20, 9), np.zeros(9))
    orig = loc @ d.target.frame[:3, :3].T + d.target.frame[:3, 3]
    assert np.abs(orig[:, 2] - 3 * np.sin(orig[:, 0] / 10)).max() < 0.02
    # missing and corrupt meshes
    design.write_text('name = "m"\n[target]\nmesh = "gone.obj"\n[grid]\nsize = [40.0, 40.0]\ncells = [4, 4]\n')
    with pytest.raises(DesignError, match=r"\[target.mesh\] mesh file not found"):
        load_design(design)
    (tmp_path / "bad.stl").write_bytes(b"solid x\nfacet normal oops\n" + b"\x00\xff" * 50)
    design.write_text('name = "m"\n[target]\nmesh = "bad.stl"\n[grid]\nsize = [40.0, 40.0]\ncells = [4, 4]\n')
    with pytest.raises(DesignError, match=r"\[target.mesh\]"):
        load_design(design)
    (tmp_path / "x.txt").write_text("hello")
    design.write_text('name = "m"\n[target]\nmesh = "x.txt"\n[grid]\nsize = [40.0, 40.0]\ncells = [4, 4]\n')
    with pytest.raises(DesignError, match="unsupported format"):
        load_design(design)
    # a closed mesh (sphere) is not a height field
    trimesh.creation.icosphere(2, 20.0).export(tmp_path / "ball.stl")
    design.write_text('name = "m"\n[target]\nmesh = "ball.stl"\n[grid]\nsize = [20.0, 20.0]\ncells = [2, 2]\n')
    with pytest.raises(DesignError, match="height field|oriented"):
        load_design(design)


def test_toml_errors(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text("name = [unterminated\n")
    with pytest.raises(DesignError, match="not valid TOML"):
        load_design(p)
    with pytest.raises(DesignError, match="not found"):
        load_design(tmp_path / "missing.toml")


def test_simulation_section():
    d = load_design({**BASE, "simulation": {"frames": 7, "final_fraction": 0.99}})
    assert d.simulation == {"frames": 7, "final_fraction": 0.99}
    with pytest.raises(DesignError, match=r"\[simulation.frames\].*2\.\.10000"):
        load_design({**BASE, "simulation": {"frames": 1}})
    with pytest.raises(DesignError, match=r"\[simulation.final_fraction\]"):
        load_design({**BASE, "simulation": {"final_fraction": 1.0}})
    with pytest.raises(DesignError, match=r"unknown key\(s\) steps"):
        load_design({**BASE, "simulation": {"steps": 3}})


def test_errors_name_the_file(tmp_path):
    p = tmp_path / "expr.toml"
    p.write_text('name = "x"\n[target]\nsurface = "foo(x)"\n[grid]\nsize = [40.0, 40.0]\ncells = [4, 4]\n')
    with pytest.raises(DesignError, match=r"expr\.toml: \[target.surface\]"):
        load_design(p)
