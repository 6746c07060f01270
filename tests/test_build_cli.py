"""evocad build: the outputs, the report, the method comparison, strict mode and bad designs."""

import json

import pytest

from evocad.app.cli import main
from evocad.export import read_3mf, read_step

SINE = 'name = "sine"\n[target]\nsurface = "4*sin(2*pi*x/40)"\n[grid]\nsize = [40.0, 40.0]\ncells = [4, 4]\n[alignment]\nmethod = "length"\n'


def test_build_writes_all_outputs(tmp_path, capsys):
    d = tmp_path / "sine.toml"
    d.write_text(SINE)
    out = tmp_path / "out"
    assert main(["build", str(d), "-o", str(out), "--quiet"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(["sine.step", "sine.3mf", "sine_rigid.stl", "sine_expanding.stl", "sine.layout.json",
                            "sine.report.json", "sine.report.html"])
    page = (out / "sine.report.html").read_text()
    assert "sine" in page and "evocadGlbView" in page and "http://" not in page and "https://" not in page
    rep = json.loads((out / "sine.report.json").read_text())
    for k in ("primitives", "infeasible", "uncalibrated", "predicted", "method"):
        assert k in rep
    assert rep["method"] == "length"
    assert {"rms_pct_diag", "max_pct_diag"} <= set(rep["predicted"])
    assert set(rep["primitives"]) >= {"fold", "linear", "ring", "bar", "node"}
    # one voxel of stopper gap moves each printed fold joint's stop by this much (issue 9's sensitivity)
    sens = rep["fold_sensitivity"]
    assert len(sens["joints"]) == rep["primitives"]["fold"] and 0 < sens["median"] <= sens["max"] < 10
    lay = json.loads((out / "sine.layout.json").read_text())
    assert lay["format"] == "evocad-layout"
    solids = read_step(out / "sine.step")
    assert len(solids) == rep["assembly"]["bodies"]
    assert read_3mf(out / "sine.3mf")["strict"]
    text = capsys.readouterr().out
    assert "predicted" in text and "sine.step" in text
    # the design file itself is untouched
    assert d.read_text() == SINE


def test_method_all_compares(tmp_path, capsys):
    d = tmp_path / "sine.toml"
    d.write_text(SINE)
    assert main(["build", str(d), "-o", str(tmp_path / "all"), "--method", "all", "--quiet"]) == 0
    table = capsys.readouterr().out
    for m in ("sectional", "conformal", "length"):
        assert m in table
        assert (tmp_path / "all" / f"sine.{m}.report.json").is_file()
    comp = json.loads((tmp_path / "all" / "sine.methods.json").read_text())
    assert set(comp["methods"]) == {"sectional", "conformal", "length"}


def test_strict_infeasible_exits_2_and_writes_nothing(tmp_path, capsys):
    d = tmp_path / "short.toml"
    d.write_text('name = "short"\n[target]\ncurve = [[0, 0], [40, 0], [60, 10]]\ninitial = [[0, 0], [100, 0]]\n'
                 '[alignment]\nbars = 4\n')
    out = tmp_path / "o"
    assert main(["build", str(d), "-o", str(out), "--strict", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "infeasible" in err[0] and "b0" in err[0]
    assert not out.exists()
    # without --strict: flagged, nearest printable design built
    assert main(["build", str(d), "-o", str(out), "--quiet"]) == 0
    rep = json.loads((out / "short.report.json").read_text())
    assert {i["element"] for i in rep["infeasible"]} == {"b0", "b1", "b2", "b3"}


@pytest.mark.parametrize("content,pattern", [
    ('name = "x"\n', r"\[target\] missing"),
    ('name = "x"\n[target]\nsurface = "1"\n[grid]\nsize = [40.0, 40.0]\ncells = [4, 4]\n[alignment]\nmethod = "warp"\n',
     r"unknown alignment method 'warp'"),
    ('name = "x"\n[target]\nsurface = "open(1)"\n[grid]\nsize = [40.0, 40.0]\ncells = [4, 4]\n', r"calls 'open'"),
    ('name = "x"\n[target]\nmesh = "nope.obj"\n[grid]\nsize = [40.0, 40.0]\ncells = [4, 4]\n', r"mesh file not found"),
    ('name = "x"\n[grid]\nsize = 3\n', r"grid|target"),
])
def test_bad_designs_one_line_exit_2(tmp_path, capsys, content, pattern):
    import re

    d = tmp_path / "d.toml"
    d.write_text(content)
    out = tmp_path / "o"
    assert main(["build", str(d), "-o", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re.search(pattern, err[0]), err
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.toml"]


def test_formats_choose_the_files_and_the_report_states_their_sizes(tmp_path, capsys):
    """--formats step,json writes only those (plus the report, which states every file's size in bytes)."""
    d = tmp_path / "sine.toml"
    d.write_text(SINE)
    out = tmp_path / "out"
    assert main(["build", str(d), "-o", str(out), "--quiet", "--formats", "json,STEP"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["sine.layout.json", "sine.report.json", "sine.step"]
    rep = json.loads((out / "sine.report.json").read_text())
    assert rep["files"] == {n: (out / n).stat().st_size for n in ("sine.layout.json", "sine.step")}
    assert "stl_per_material_bytes" not in rep and set(rep["timing_s"]) == {"layout", "kernel_import", "assembly", "step", "json"}
    assert len(read_step(out / "sine.step")) == rep["assembly"]["bodies"]
    assert "files        STEP" in capsys.readouterr().out
    # the layout JSON is compact (the C encoder) and reads back as the same layout
    from evocad.layout import Layout

    text = (out / "sine.layout.json").read_text()
    assert text.count("\n") == 1 and '": ' not in text and '", "' not in text
    lay = Layout.from_json(text)
    assert json.loads(lay.to_json()) == json.loads(text) == json.loads(lay.to_json(indent=1))


def test_default_formats_report_the_stl_total(tmp_path, capsys):
    d = tmp_path / "sine.toml"
    d.write_text(SINE)
    out = tmp_path / "out"
    assert main(["build", str(d), "-o", str(out), "--quiet", "--formats", "stl"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["sine.report.json", "sine_expanding.stl", "sine_rigid.stl"]
    rep = json.loads((out / "sine.report.json").read_text())
    stl = [out / "sine_expanding.stl", out / "sine_rigid.stl"]
    assert rep["stl_per_material_bytes"] == sum(p.stat().st_size for p in stl) > 0
    assert "STL per material (2 files)" in capsys.readouterr().out


@pytest.mark.parametrize("formats, needle", [("step,obj", "unknown format(s) 'obj'"), (",", "no format given"),
                                             ("gltf", "valid formats: step, 3mf, stl, json, html")])
def test_unknown_format_one_line_exit_2_nothing_written(tmp_path, capsys, formats, needle):
    d = tmp_path / "sine.toml"
    d.write_text(SINE)
    with pytest.raises(SystemExit) as exc:
        main(["build", str(d), "-o", str(tmp_path / "out"), "--formats", formats])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and "step, 3mf, stl, json, html" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sine.toml"]


def test_formats_with_method_all_is_refused(tmp_path, capsys):
    d = tmp_path / "sine.toml"
    d.write_text(SINE)
    assert main(["build", str(d), "-o", str(tmp_path / "out"), "--method", "all", "--formats", "step"]) == 2
    assert "--method all" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sine.toml"]


def test_build_design_api_refuses_unknown_formats(tmp_path):
    from evocad.app.build import build_design
    from evocad.errors import EvocadError

    with pytest.raises(EvocadError, match=r"unknown format\(s\) 'pdf'; valid formats: step, 3mf, stl, json, html"):
        build_design({"name": "s", "target": {"surface": "x"}, "grid": {"size": [20.0, 20.0], "cells": [2, 2]}},
                     tmp_path / "out", formats=["step", "pdf"], quiet=True)
    assert not (tmp_path / "out").exists()
