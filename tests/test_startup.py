"""Start-up stays light (issue 13, item 1): ``import evocad``, the command line's argument parsing and the
refusal of a bad design file or profile happen before the CAD kernel (build123d, OCP), pyvista or trimesh
are imported.  These tests check the set of imported modules in a fresh interpreter, not the time (the
time is benchmarks/bench_startup.py's figure)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
KERNEL = ("build123d", "OCP", "cadquery", "pyvista", "trimesh", "lib3mf")

#: runs in a fresh interpreter: each step prints which of the heavy modules are loaded after it
_PROBE = r"""
import contextlib, io, json, sys
HEAVY = %r
def loaded():
    return sorted(m for m in HEAVY if m in sys.modules)
steps = {}
import evocad
steps["import evocad"] = loaded()
from evocad import EvocadError, DesignError, load_design, load_profile, Design, Profile, bundled_profiles
steps["from evocad import errors, load_design, load_profile"] = loaded()
from evocad.app.cli import main
out = io.StringIO()
for label, argv in %r:
    err = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code
    steps[label] = {"code": code, "stderr": err.getvalue(), "loaded": loaded()}
if %r:
    bar = evocad.Bar(10.0)  # a primitive's parameters need no kernel (the layout solver's use)
    steps["evocad.Bar(10.0)"] = loaded()
    bar.part()  # its shape: now the kernel loads
    steps["Bar.part()"] = loaded()
print(json.dumps(steps))
"""


def _probe(tmp_path: Path, runs: list[tuple[str, list[str]]], touch_shape: bool = False) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(SRC), *filter(None, [env.get("PYTHONPATH")])])
    env.pop("EVOCAD_DEBUG", None)
    r = subprocess.run([sys.executable, "-c", _PROBE % (KERNEL, runs, touch_shape)], cwd=tmp_path,
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_import_and_help_do_not_load_the_kernel(tmp_path):
    steps = _probe(tmp_path, [("--help", ["--help"]), ("build --help", ["build", "--help"]),
                              ("simulate --help", ["simulate", "--help"]), ("--version", ["--version"])],
                   touch_shape=True)
    assert steps["import evocad"] == []
    assert steps["from evocad import errors, load_design, load_profile"] == []
    for label in ("--help", "build --help", "simulate --help", "--version"):
        assert steps[label]["code"] == 0, (label, steps[label])
        assert steps[label]["loaded"] == [], (label, steps[label]["loaded"])
    # the public API is the same: a primitive resolves and takes its parameters without the kernel,
    # which is imported when its shape is built
    assert steps["evocad.Bar(10.0)"] == []
    assert "build123d" in steps["Bar.part()"] and "OCP" in steps["Bar.part()"]


BAD_DESIGNS = {
    "malformed.toml": 'name = "d"\n[target\nsurface = "x"\n',
    "unknown-key.toml": 'name = "d"\n[target]\nsurface = "x"\n[grid]\nsize = [20.0, 20.0]\ncells = [2, 2]\nbogus = 1\n',
    "bad-surface.toml": 'name = "d"\n[target]\nsurface = "1e300*x"\n[grid]\nsize = [20.0, 20.0]\ncells = [2, 2]\n',
    "bad-profile.toml": 'name = "d"\nprofile = "no-such.toml"\n[target]\nsurface = "x"\n[grid]\nsize = [20.0, 20.0]\ncells = [2, 2]\n',
}


@pytest.mark.parametrize("command", ["build", "simulate"])
def test_bad_design_is_refused_before_the_kernel(tmp_path, command):
    for name, text in BAD_DESIGNS.items():
        (tmp_path / name).write_text(text)
    runs = [(n, [command, n, "-o", "out"]) for n in ["missing.toml", *BAD_DESIGNS]]
    runs.append(("unknown profile", [command, "unknown-key.toml", "-o", "out", "--profile", "no-such-profile"]))
    steps = _probe(tmp_path, runs)
    for label, _ in runs:
        s = steps[label]
        assert s["code"] == 2, (label, s)
        lines = s["stderr"].strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("evocad: error:"), (label, s["stderr"])
        assert s["loaded"] == [], (label, s["loaded"])
    assert "missing.toml" in steps["missing.toml"]["stderr"]
    assert "bogus" in steps["unknown-key.toml"]["stderr"]
    assert not (tmp_path / "out").exists()


def test_bad_profile_for_a_primitive_or_coupon_is_refused_before_the_kernel(tmp_path):
    (tmp_path / "bad-profile.toml").write_text(BAD_DESIGNS["bad-profile.toml"])
    runs = [("coupon --for", ["coupon", "strip", "--for", "bad-profile.toml", "-o", "out"]),
            ("coupon", ["coupon", "-o", "out", "--profile", "no-such-profile"]),
            ("primitive", ["primitive", "fold", "--angle", "90", "-o", "out", "--profile", "no-such-profile"]),
            ("profile show", ["profile", "show", "no-such-profile"])]
    steps = _probe(tmp_path, runs)
    for label, _ in runs:
        s = steps[label]
        assert s["code"] == 2 and "no-such" in s["stderr"], (label, s)
        assert s["loaded"] == [], (label, s["loaded"])
    assert not (tmp_path / "out").exists()


def test_fold_angle_outside_the_table_or_impossible_is_refused_before_the_kernel(tmp_path):
    runs = [("uncalibrated", ["primitive", "fold", "--angle", "150", "-o", "out"]),
            ("straight", ["primitive", "fold", "--angle", "180", "-o", "out"]),
            ("too far", ["primitive", "fold", "--angle", "5", "-o", "out", "--extrapolate"])]
    steps = _probe(tmp_path, runs)
    assert "calibrated range" in steps["uncalibrated"]["stderr"] and "extrapolate" in steps["uncalibrated"]["stderr"]
    assert "180 is straight" in steps["straight"]["stderr"]
    assert "folds less than 170" in steps["too far"]["stderr"]
    for label, _ in runs:
        s = steps[label]
        assert s["code"] == 2 and s["stderr"].count("\n") <= 1, (label, s)
        assert s["loaded"] == [], (label, s["loaded"])
    assert not (tmp_path / "out").exists()


def test_primitives_package_loads_its_modules_on_first_use():
    """A primitive's module is imported on first use of its name; the kernel only when a shape is built
    (the layout solver chooses every joint's parameters without it)."""
    code = ("import sys, evocad.primitives as P; from evocad.primitives.fold_choice import check_angle;"
            "a = ('evocad.primitives.fold' in sys.modules, 'build123d' in sys.modules); j = P.FoldJoint.for_angle(120.0);"
            "b = ('evocad.primitives.fold' in sys.modules, 'build123d' in sys.modules); j.part();"
            "print(*a, *b, 'build123d' in sys.modules, 'OCP' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                       env={**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), *filter(None, [os.environ.get("PYTHONPATH")])])})
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["False", "False", "True", "False", "True", "True"]


#: a fresh interpreter: the build path's modules, then which of scikit-learn's are loaded and what build123d's
#: mesh-to-B-rep module calls DBSCAN
_KERNEL_PROBE = r"""
import json, sys
%s
import evocad.app.pipeline, evocad.assembly, evocad.export, evocad.app.build
import evocad
evocad.Bar(10.0).part()  # the first shape imports the kernel
import build123d.brep_from_stl as b
out = {"sklearn": "sklearn" in sys.modules, "scipy.stats": "scipy.stats" in sys.modules,
       "stand_in_left": getattr(sys.modules.get("sklearn.cluster"), "__doc__", "") == "evocad's stand-in while build123d is imported",
       "dbscan": f"{b.DBSCAN.__module__}.{b.DBSCAN.__name__}"}
import numpy as np
pts = np.array([[0.0, 0, 0], [0.1, 0, 0], [5.0, 5, 5], [5.1, 5, 5]])
out["labels"] = b.DBSCAN(eps=0.5, min_samples=1).fit(pts).labels_.tolist()  # the real class, imported now
import sklearn.cluster
out["real_after"] = sklearn.cluster.DBSCAN.__module__
print(json.dumps(out))
"""


def _kernel_probe(tmp_path: Path, before: str = "") -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(SRC), *filter(None, [env.get("PYTHONPATH")])])
    r = subprocess.run([sys.executable, "-c", _KERNEL_PROBE % before], cwd=tmp_path, capture_output=True, text=True,
                       env=env, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_the_build_path_imports_build123d_without_scikit_learn(tmp_path):
    """evocad imports build123d through evocad._build123d: scikit-learn (and the scipy.stats it pulls in,
    ~50 MiB) stays out of a build, and build123d's DBSCAN still works, importing the real class on use."""
    pytest.importorskip("sklearn")
    got = _kernel_probe(tmp_path)
    assert not got["sklearn"] and not got["scipy.stats"], got
    assert got["dbscan"] == "evocad._build123d.DBSCAN" and not got["stand_in_left"]
    assert got["labels"] == [0, 0, 1, 1]
    assert got["real_after"].startswith("sklearn.cluster")


def test_scikit_learn_imported_first_is_left_alone(tmp_path):
    """A program that imported scikit-learn's clustering before evocad keeps it: build123d gets the real
    DBSCAN and no stand-in is put in its place."""
    pytest.importorskip("sklearn")
    got = _kernel_probe(tmp_path, "import sklearn.cluster")
    assert got["dbscan"].startswith("sklearn.cluster") and not got["stand_in_left"]
    assert got["labels"] == [0, 0, 1, 1]
