"""One test per numbered case of issue 12 that is not already a corpus case (the corpus cases are named in
docs/reliability.md): each failed on the code before the fix."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import _meshes as M
from _fuzz import OLD_OUTPUT, run_cli, snapshot

SMALL = """name = "small"
[target]
mesh = "{mesh}"
[grid]
size = [20.0, 20.0]
cells = [2, 2]
"""


def _one_line(r: subprocess.CompletedProcess) -> str:
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, (r.returncode, r.stderr)
    return lines[0]


# item 1: a design built into its own folder never overwrites its mesh (or any other input)
def test_item1_output_never_overwrites_the_designs_mesh(tmp_path):
    M.write_binary_stl(tmp_path / "small_rigid.stl", *M.patch())
    (tmp_path / "small.toml").write_text(SMALL.format(mesh="small_rigid.stl"))
    before = snapshot(tmp_path)
    line = _one_line(run_cli(["build", "small.toml", "-o", "."], cwd=tmp_path))
    assert "small_rigid.stl" in line and "input" in line
    assert snapshot(tmp_path) == before


def test_item1_profile_in_the_output_folder_is_protected(tmp_path):
    from evocad.profile import bundled_profiles, profile_dirs

    src = next(d / f"{bundled_profiles()[0]}.toml" for d in profile_dirs() if (d / f"{bundled_profiles()[0]}.toml").is_file())
    (tmp_path / "small.report.json").write_bytes(src.read_bytes())  # a profile named like an output
    (tmp_path / "d.toml").write_text('name = "small"\nprofile = "small.report.json"\n'
                                     '[target]\nsurface = "x"\n[grid]\nsize = [20.0, 20.0]\ncells = [2, 2]\n')
    before = snapshot(tmp_path)
    r = run_cli(["build", "d.toml", "-o", "."], cwd=tmp_path)
    assert r.returncode == 2 and snapshot(tmp_path) == before  # refused: not a .toml profile, or protected


# item 2: exit 2 only when nothing was written (--frames checked before the build)
@pytest.mark.parametrize("frames", ["1", "0", "-3", "100000000"])
def test_item2_bad_frames_refused_before_anything_is_written(tmp_path, frames):
    (tmp_path / "d.toml").write_text(SMALL.format(mesh="m.obj").replace('mesh = "m.obj"', 'surface = "x"'))
    line = _one_line(run_cli(["build", "d.toml", "--simulate", "--frames", frames, "-o", "newdir"], cwd=tmp_path))
    assert "--frames" in line and not (tmp_path / "newdir").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["d.toml"]


# item 4: names are matched in full, and file names derive from the one validated name
def test_item4_trailing_newline_in_name_is_refused(tmp_path):
    (tmp_path / "d.toml").write_text('name = "small\\n"\n[target]\nsurface = "x"\n[grid]\nsize = [20.0, 20.0]\ncells = [2, 2]\n')
    line = _one_line(run_cli(["build", "d.toml", "-o", "out"], cwd=tmp_path))
    assert "[name]" in line and not (tmp_path / "out").exists()


def test_item4_name_check_is_a_full_match():
    from evocad.design import check_name
    from evocad.errors import DesignError

    for bad in ("small\n", "a\nb", "small\r", "", ".hidden", "a/b", "a" * 65):
        with pytest.raises(DesignError, match=r"\[name\]"):
            check_name(bad)
    assert check_name("sine_grid.v2-1") == "sine_grid.v2-1"


# item 5: internal errors become one EvocadError line; output paths checked before the build
@pytest.mark.parametrize("out,needle", [("", "-o/--output is empty"), ("/proc/evocad-x", "/proc/evocad-x")])
def test_item5_bad_output_paths_refused_before_the_build(tmp_path, out, needle):
    (tmp_path / "d.toml").write_text('name = "s"\n[target]\nsurface = "x"\n[grid]\nsize = [20.0, 20.0]\ncells = [2, 2]\n')
    r = run_cli(["build", "d.toml", "-o", out, "--quiet"], cwd=tmp_path)
    line = _one_line(r)
    assert needle in line
    assert [p.name for p in tmp_path.iterdir()] == ["d.toml"]


def test_item5_bad_output_path_found_without_importing_the_kernel(tmp_path):
    (tmp_path / "d.toml").write_text('name = "s"\n[target]\nsurface = "x"\n[grid]\nsize = [20.0, 20.0]\ncells = [2, 2]\n')
    r = subprocess.run([sys.executable, "-X", "importtime", "-m", "evocad", "build", "d.toml", "-o", "/proc/evocad-x"],
                       cwd=tmp_path, capture_output=True, text=True, env=__import__("_fuzz").cli_env())
    assert r.returncode == 2
    imported = {ln.split("|")[-1].strip() for ln in r.stderr.splitlines() if ln.startswith("import time:")}
    assert not imported & {"OCP", "build123d", "pyvista", "cadquery"}, sorted(imported & {"OCP", "build123d", "pyvista"})


# item 8: the job is estimated up front and refused beyond the limits unless --force
def test_item8_huge_grid_refused_up_front_with_the_estimate(tmp_path):
    (tmp_path / "d.toml").write_text('name = "big"\n[target]\nsurface = "x"\n[grid]\nsize = [2000.0, 2000.0]\ncells = [200, 200]\n')
    line = _one_line(run_cli(["build", "d.toml", "-o", "out"], cwd=tmp_path))
    assert "281,601 bodies" in line and "triangles" in line and "GiB of files" in line and "--force" in line
    assert not (tmp_path / "out").exists()


def test_item8_force_lifts_the_estimate_limit():
    from types import SimpleNamespace

    from evocad.app.preflight import PreflightError, check_estimate, estimate_design

    d = SimpleNamespace(kind="surface", grid=SimpleNamespace(cells=(200, 200)), simulation={})
    est = estimate_design(d)
    assert est.bodies == 281_601 and est.output_bytes > 8 * 2**30
    with pytest.raises(PreflightError, match="beyond the limit of 2.0 GiB of files and 4.0 GiB of memory"):
        check_estimate(est)
    assert check_estimate(est, force=True) is est
    small = estimate_design(SimpleNamespace(kind="surface", grid=SimpleNamespace(cells=(8, 8)), simulation={}))
    assert small.bodies == 81 + 3 * 144 and check_estimate(small) is small  # the bundled 8 x 8 models pass


# item 11: arguments and inputs are checked before the heavy imports
def test_item11_missing_design_answers_without_heavy_imports(tmp_path):
    r = subprocess.run([sys.executable, "-X", "importtime", "-m", "evocad", "build", "missing.toml", "-o", "x"],
                       cwd=tmp_path, capture_output=True, text=True, env=__import__("_fuzz").cli_env())
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if not ln.startswith("import time:")]
    assert len(lines) == 1 and "missing.toml" in lines[0], r.stderr[-500:]
    imported = {ln.split("|")[-1].strip() for ln in r.stderr.splitlines() if ln.startswith("import time:")}
    assert not imported & {"OCP", "build123d", "cadquery", "scipy", "pyvista", "trimesh"}  # numpy: the lab parser
    assert not (tmp_path / "x").exists()


def test_old_output_is_kept_when_a_build_is_refused(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / OLD_OUTPUT[0]).write_bytes(OLD_OUTPUT[1])
    (tmp_path / "d.toml").write_text('name = "s"\n[target]\nsurface = "log(x)"\n[grid]\nsize = [20.0, 20.0]\ncells = [2, 2]\n')
    before = snapshot(tmp_path)
    _one_line(run_cli(["build", "d.toml", "-o", "out"], cwd=tmp_path))
    assert snapshot(tmp_path) == before


def test_item2_failed_simulation_after_the_build_writes_nothing(tmp_path, monkeypatch, capsys):
    """build --simulate is one job: a simulation that fails after the B-rep files were staged leaves the
    output folder absent and exits 2 (before: the six build files were already committed)."""
    import evocad.simulation
    from evocad.app.cli import main
    from evocad.errors import ParameterError

    def broken(*_a, **_k):
        raise ParameterError("frames", 5, "a simulation that converges")

    monkeypatch.setattr(evocad.simulation, "simulate", broken)
    (tmp_path / "d.toml").write_text('name = "s"\n[target]\nsurface = "x"\n[grid]\nsize = [20.0, 20.0]\ncells = [2, 2]\n')
    assert main(["build", str(tmp_path / "d.toml"), "--simulate", "-o", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "frames=5" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.toml"]
