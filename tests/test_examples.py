"""Every example script runs as a user would run it and writes exactly the files it says it wrote.

Each script is run in a fresh interpreter (``python examples/NAME.py OUTDIR``) with a temporary output
folder; it must exit 0, print ``wrote PATH`` for every file it writes, and leave nothing else in the
folder.  No OCP CAD Viewer is reachable (``OCP_PORT`` points at a closed port), so ``show`` must return
promptly.  examples/draw_mit_sal.py is someone else's and is not run here.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
SKIP = {"draw_mit_sal.py"}

# the files each example must write (names relative to its output folder); anything else is an error
EXPECTED = {
    "primitives_build123d.py": {
        "fold_109deg.step", "fold_109deg.3mf", "linear_2.6mm.step", "linear_2.6mm.3mf", "ring_8mm.step",
        "ring_8mm.3mf", "fold_109deg_rigid.stl", "fold_109deg_expanding.stl", "fold_109deg_at_5min.step",
        "fold_109deg_activated.step", "fold_on_plate.3mf",
    },
    "cadquery_assembly.py": {
        "paddle_hinge_cadquery.step", "paddle_hinge.step", "paddle_hinge.3mf", "hexagon_coupon.glb",
        "joint_activated_cadquery.step",
    },
    "custom_profile.py": {"my-hydrogel.toml", "fold_110deg_my-hydrogel.step", "fold_110deg_my-hydrogel.3mf"},
    "surface_to_print.py": {
        "dome.step", "dome.3mf", "dome_rigid.stl", "dome_expanding.stl", "dome.layout.json", "dome.report.json",
    },
    "curve_to_print.py": {
        f"{n}.{ext}" for n in ("helix", "closing_arc") for ext in ("step", "3mf", "layout.json", "report.json")
    },
    "simulate_and_plot.py": {
        "hexagon.layout.json", "hexagon.sim.npz", "hexagon.sim.json", "hexagon.png", "hexagon.gif",
        "hexagon_fold_over_time.png",
    },
}


def _scripts() -> list[str]:
    return sorted(p.name for p in EXAMPLES.glob("*.py") if p.name not in SKIP)


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_every_example_is_covered():
    assert set(_scripts()) == set(EXPECTED), "add the new example's files to EXPECTED"


@pytest.mark.slow  # each example is a fresh interpreter: 7-15 s apiece
@pytest.mark.parametrize("script", sorted(EXPECTED))
def test_example_runs_and_writes_what_it_says(script, tmp_path):
    out = tmp_path / "out"
    env = dict(os.environ, OCP_PORT=str(_closed_port()), MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, str(EXAMPLES / script), str(out)], capture_output=True, text=True,
                          cwd=tmp_path, env=env, timeout=300)
    assert proc.returncode == 0, f"{script} failed:\n{proc.stdout}\n{proc.stderr}"
    said = [Path(line[len("wrote "):].strip()) for line in proc.stdout.splitlines() if line.startswith("wrote ")]
    assert said, f"{script} printed no 'wrote PATH' lines:\n{proc.stdout}"
    for p in said:
        p = p if p.is_absolute() else tmp_path / p
        assert p.is_file() and p.stat().st_size > 0, f"{script} said it wrote {p}, which is missing or empty"
        assert p.resolve().parent == out.resolve(), f"{script} wrote {p} outside its output folder"
    names = {p.name for p in said}
    assert len(names) == len(said), f"{script} reported a file twice"
    assert names == EXPECTED[script]
    on_disk = {p.name for p in out.iterdir()}
    assert on_disk == names, f"{script} left unreported files: {sorted(on_disk - names)}"
    assert not [p for p in tmp_path.iterdir() if p != out], "an example wrote into the working folder"
    if script in ("primitives_build123d.py",):
        # show() found no viewer: one line on stderr, no traceback
        assert "no OCP CAD Viewer is listening" in proc.stderr and "Traceback" not in proc.stderr
