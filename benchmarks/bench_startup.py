"""How long ``python -m evocad`` takes to refuse a bad command line (issue 12, item 11).

Prints the median wall time of a few runs for each case; the refusals must come before OCP, scipy or
pyvista are imported (tests/fuzz/test_fuzz_items.py checks the imports, not the time).
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
CASES = {
    "build missing.toml -o x": ["build", "missing.toml", "-o", "x"],
    "build d.toml -o /proc/x": ["build", "d.toml", "-o", "/proc/x"],
    "build d.toml --frames 1 --simulate -o x": ["build", "d.toml", "--simulate", "--frames", "1", "-o", "x"],
    "build bad-surface.toml -o x (loads the design)": ["build", "bad.toml", "-o", "x"],
    "--version": ["--version"],
}


def main(runs: int = 5) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "d.toml").write_text('name = "d"\n[target]\nsurface = "x"\n[grid]\nsize = [20.0, 20.0]\ncells = [2, 2]\n')
        (Path(tmp) / "bad.toml").write_text('name = "d"\n[target]\nsurface = "1e300*x"\n[grid]\nsize = [20.0, 20.0]\ncells = [2, 2]\n')
        env = {"PYTHONPATH": str(SRC), "PATH": "/usr/bin:/bin"}
        for label, args in CASES.items():
            times = []
            for _ in range(runs):
                t = time.perf_counter()
                subprocess.run([sys.executable, "-m", "evocad", *args], cwd=tmp, env=env, capture_output=True)
                times.append(time.perf_counter() - t)
            print(f"{label:50s} median {statistics.median(times):.3f} s  (min {min(times):.3f}, max {max(times):.3f}, {runs} runs)")


if __name__ == "__main__":
    main()
