"""Start-up: how long ``python -m evocad`` takes to answer ``--help`` or refuse a bad command line or
design file, and ``import evocad`` (issue 13, item 1: ``--help`` < 0.5 s, a bad design file < 1 s).

Each case runs in a fresh interpreter ``--runs`` times (default 5); printed: the minimum wall time, the
minimum CPU time of the child (user + system, from ``os.wait4``) and its peak memory (ru_maxrss).  The
refusals come before OCP, build123d or pyvista are imported (tests/test_startup.py checks the imported
modules, not the time).  ``--json PATH`` writes the rows for benchmarks/run_all.py.  The tree measured is
``--src``, else the first ``PYTHONPATH`` entry, else the one this file sits in.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: the tree measured: the first PYTHONPATH entry if set (benchmarks/run_all.py selects trees so), else this checkout's
SRC = Path(os.environ["PYTHONPATH"].split(os.pathsep)[0]) if os.environ.get("PYTHONPATH") else Path(__file__).resolve().parents[1] / "src"
GOOD = 'name = "d"\n[target]\nsurface = "x"\n[grid]\nsize = [20.0, 20.0]\ncells = [2, 2]\n'
CASES = {
    "import evocad": ["-c", "import evocad"],
    "evocad --help": ["-m", "evocad", "--help"],
    "evocad build --help": ["-m", "evocad", "build", "--help"],
    "build missing.toml": ["-m", "evocad", "build", "missing.toml", "-o", "x"],
    "build malformed.toml": ["-m", "evocad", "build", "malformed.toml", "-o", "x"],
    "build bad-surface.toml": ["-m", "evocad", "build", "bad.toml", "-o", "x"],
    "build d.toml -o /proc/x": ["-m", "evocad", "build", "d.toml", "-o", "/proc/x"],
    "build --profile no-such": ["-m", "evocad", "build", "d.toml", "-o", "x", "--profile", "no-such-profile"],
    # (evocad.primitives alone is lazy: it loads no kernel) the build path with build123d and OCP, as a build
    # imports it (the kernel after the layout: build123d through evocad._build123d)
    "import the build path (kernel)": ["-c", "import evocad.app.pipeline, evocad.assembly, evocad.export\n"
                                             "try:\n    import evocad._build123d\n"
                                             "except ImportError:\n    pass  # an older tree: the modules above load it"],
}


def run_once(argv: list[str], cwd: str, env: dict[str, str]) -> tuple[float, float, float, int]:
    """(wall s, child CPU s, child peak RSS MiB, exit status) of one ``python ARGV``."""
    t = time.perf_counter()
    p = subprocess.Popen([sys.executable, *argv], cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, ru = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t
    p.returncode = os.waitstatus_to_exitcode(status)
    return wall, ru.ru_utime + ru.ru_stime, ru.ru_maxrss / 1024.0, p.returncode


def measure(runs: int = 5, src: Path = SRC) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "d.toml").write_text(GOOD)
        (Path(tmp) / "bad.toml").write_text(GOOD.replace('"x"', '"1e300*x"'))
        (Path(tmp) / "malformed.toml").write_text('name = "d"\n[target\nsurface = "x"\n')
        env = {"PYTHONPATH": str(src), "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"}
        for label, argv in CASES.items():
            res = [run_once(argv, tmp, env) for _ in range(runs)]
            rows.append({"stage": label, "size": "-", "wall_s": min(r[0] for r in res), "cpu_s": min(r[1] for r in res),
                         "peak_rss_mb": max(r[2] for r in res), "exit": res[-1][3]})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5, help="runs per case (the minimum is reported; default 5)")
    ap.add_argument("--src", type=Path, default=SRC, help="the source tree to measure (default: this checkout's src)")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows as JSON (benchmarks/run_all.py)")
    args = ap.parse_args(argv)
    rows = measure(args.runs, args.src)
    print(f"{'case':36s} {'wall s':>7s} {'CPU s':>7s} {'peak MiB':>9s} {'exit':>4s}   (min of {args.runs} runs)")
    for r in rows:
        print(f"{r['stage']:36s} {r['wall_s']:7.3f} {r['cpu_s']:7.3f} {r['peak_rss_mb']:9.1f} {r['exit']:4d}")
    print("goals: evocad --help < 0.5 s wall; a bad design file answered < 1 s")
    if args.json:
        args.json.write_text(json.dumps({"bench": "startup", "rows": rows, "exponents": {}, "floors": {},
                                         "peak_rss_mb": max(r["peak_rss_mb"] for r in rows)}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
