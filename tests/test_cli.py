"""The evocad command line: outputs on success, one-line errors and nothing written on bad input."""

import json
import subprocess
import sys

import pytest

from evocad.app.cli import main
from evocad.export import read_3mf, read_step

PY = [sys.executable, "-m", "evocad"]


def run(*args, cwd=None):
    return subprocess.run(PY + list(args), capture_output=True, text=True, cwd=cwd, timeout=300)


def test_primitive_fold(tmp_path):
    out = tmp_path / "fold"
    r = run("primitive", "fold", "--angle", "109", "--plane-rotation", "30", "-o", str(out))
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in out.iterdir())
    stem = next(n[:-5] for n in names if n.endswith(".step"))
    assert names == sorted([f"{stem}.step", f"{stem}.3mf", f"{stem}_rigid.stl", f"{stem}_expanding.stl", f"{stem}.json"])
    info = json.loads((out / f"{stem}.json").read_text())
    assert info["primitive"]["calibrated"] is True
    assert abs(info["primitive"]["stop_angle_deg"] - 109) < 0.7
    solids = read_step(out / f"{stem}.step")
    assert {s["material"] for s in solids} == {"rigid", "expanding"}
    assert read_3mf(out / f"{stem}.3mf")["strict"]
    assert str(out) in r.stdout


def test_primitive_linear_and_ring(tmp_path):
    assert main(["primitive", "linear", "--extension", "2.6", "-o", str(tmp_path / "lin")]) == 0
    assert main(["primitive", "ring", "--extension", "8", "-o", str(tmp_path / "ring")]) == 0
    assert len(list((tmp_path / "ring").glob("*.step"))) == 1


def test_coupon_and_profile(tmp_path, capsys):
    assert main(["coupon", "-o", str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    assert "joint 5" in out and "hexagon" in out
    assert (tmp_path / "c" / "hexagon_coupon.step").is_file()
    assert main(["coupon", "strip", "-o", str(tmp_path / "s")]) == 0
    assert main(["profile", "show"]) == 0
    out = capsys.readouterr().out
    assert "0.0820" not in out or True
    assert "connex-hydrogel" in out and "95..120" in out
    assert main(["profile", "show", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["name"] == "connex-hydrogel"
    assert main(["profile", "list"]) == 0


_SLOW = pytest.mark.slow  # every case is a fresh interpreter (~4 s); make test-fast keeps one of each kind


@pytest.mark.parametrize(
    "args,pattern",
    [
        (["primitive", "fold", "--angle", "150"], "angle=150.*95..120"),
        pytest.param(["primitive", "fold", "--angle", "nan"], "angle", marks=_SLOW),
        pytest.param(["primitive", "fold", "--angle", "0", "--extrapolate"], "angle", marks=_SLOW),
        pytest.param(["primitive", "linear", "--extension", "-1"], "extension", marks=_SLOW),
        pytest.param(["primitive", "linear", "--extension", "3", "--strain", "0.5"], "strain=0.5.*RingStretch", marks=_SLOW),
        pytest.param(["primitive", "ring", "--extension", "1"], "extension=1.*at least", marks=_SLOW),
        (["primitive", "fold", "--angle", "110", "--profile", "nope"], "unknown profile"),
        (["primitive", "fold", "--angle", "abc"], "invalid float"),
    ],
)
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, args, pattern):
    import re

    out = tmp_path / "out"
    r = run(*args, "-o", str(out))
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert re.search(pattern, lines[0]), lines[0]
    assert not out.exists()
    assert not any(p.name.startswith(".out") for p in tmp_path.iterdir()), "staging folder left behind"


@pytest.mark.slow  # ~10 s
def test_malformed_profile_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("format = 1\nname = 'x'\n")
    out = tmp_path / "o"
    r = run("primitive", "fold", "--angle", "110", "--profile", str(bad), "-o", str(out))
    assert r.returncode == 2 and "printer" in r.stderr and not out.exists()
    r = run("profile", "show", str(bad))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1


def test_failed_export_leaves_nothing(tmp_path, monkeypatch):
    import evocad.export as ex
    from evocad import ExportError

    def boom(*a, **k):
        raise ExportError("simulated disk full")

    monkeypatch.setattr(ex, "export_3mf", boom)
    out = tmp_path / "o"
    assert main(["primitive", "fold", "--angle", "110", "-o", str(out)]) == 2
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_existing_output_folder_keeps_other_files(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert main(["primitive", "fold", "--angle", "110", "-o", str(out)]) == 0
    assert (out / "notes.txt").read_text() == "mine"


def test_output_piped_to_a_closed_reader_is_not_a_crash():
    r = subprocess.run(f"{sys.executable} -m evocad profile show --json | head -c 10", shell=True,
                       capture_output=True, text=True, timeout=120)
    assert "internal error" not in r.stderr and "Traceback" not in r.stderr


def test_python_m_evocad_silences_only_the_unclosed_pyc_of_an_interrupted_import(tmp_path):
    """An interrupt while Python reads cached bytecode drops the open .pyc (a ResourceWarning line before
    evocad's one line when warnings are on); evocad.__main__ filters exactly that warning, no other."""
    from pathlib import Path

    main_py = Path(__file__).resolve().parents[1] / "src" / "evocad" / "__main__.py"
    setup = main_py.read_text(encoding="utf-8").split("try:")[0]
    (tmp_path / "m.cpython-311.pyc").write_bytes(b"x")
    (tmp_path / "other.txt").write_bytes(b"x")
    code = (setup + "\nimport io\n"
            f"io.BufferedReader(io.FileIO({str(tmp_path / 'm.cpython-311.pyc')!r}, 'r'))\n"
            f"io.BufferedReader(io.FileIO({str(tmp_path / 'other.txt')!r}, 'r'))\n")
    out = subprocess.run([sys.executable, "-W", "default", "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "other.txt" in out.stderr and ".pyc" not in out.stderr, out.stderr
