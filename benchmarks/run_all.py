"""Run the benchmarks and print one table (``make bench``; ``make bench-quick`` for 10x10 only).

Each benchmark runs as a child process with ``PYTHONPATH=<tree>/src`` (the code measured) and, when it
supports it, ``--json PATH`` (schema: ``{"bench", "rows": [{"stage", "size", "wall_s", "cpu_s", "share"?,
"bytes"?}], "exponents", "floors", "peak_rss_mb"}``); one without ``--json`` has its output printed as it
is.  The table gives, per benchmark, each stage's wall time and share at each size, the fitted growth
exponents, the floors the benchmarks measure, the child's peak memory (``ru_maxrss``) and CPU time.

``--compare REV`` measures a second tree in the same run, one after the other on this machine: git
revision REV (e.g. ``47c7922``), exported with ``git archive`` into a temporary folder, run
by the same benchmark scripts (this tree's, copied to a folder without a ``src`` beside it, so that
``PYTHONPATH`` alone chooses the code); then both tables and the ratios REV / this tree are printed.

Run: ``python benchmarks/run_all.py [--quick] [--only build,simulate] [--compare REV] [--json OUT]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


@dataclass(frozen=True)
class Bench:
    name: str
    script: str
    full: tuple[str, ...]
    quick: tuple[str, ...]
    default: bool = True


BENCHES = (
    Bench("startup", "bench_startup.py", (), ("--runs", "3")),
    Bench("build", "bench_layout.py", ("10", "20", "30", "--warm"), ("10", "--warm")),
    Bench("simulate", "bench_simulate.py", ("10", "20", "40", "--render", "--repeat", "3"), ("10", "--render")),
    Bench("export", "bench_export.py", (), ("--repeat", "1")),
    Bench("mechanics", "bench_mechanics.py", ("10", "20", "40"), ("10",), default=False),
    Bench("models", "bench_models.py", (), (), default=False),
    Bench("tolerance", "bench_tolerance.py", (), ("--samples", "4", "--samples-dc", "4"), default=False),
)


@dataclass
class Result:
    bench: str
    tree: str
    wall_s: float
    cpu_s: float
    peak_rss_mb: float
    exit: int
    data: dict | None = None  # the bench's --json document
    stdout: str = ""
    rows: list = field(default_factory=list)


def supports_json(script: Path) -> bool:
    return "--json" in script.read_text()


def run_bench(b: Bench, scripts: Path, src: Path, label: str, quick: bool) -> Result:
    """One benchmark as a child process on the code in ``src``; its output is echoed as it runs."""
    script = scripts / b.script
    args = list(b.quick if quick else b.full)
    env = dict(os.environ, PYTHONPATH=str(src))
    with tempfile.TemporaryDirectory() as td:
        out = Path(td) / f"{b.name}.json"
        if supports_json(script):
            args += ["--json", str(out)]
        print(f"== [{label}] {b.script} {' '.join(a for a in args if not a.startswith(td))}", flush=True)
        w = time.perf_counter()
        p = subprocess.Popen([sys.executable, str(script), *args], cwd=td, env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)
        lines = []
        assert p.stdout is not None
        for line in p.stdout:
            lines.append(line)
            print(f"   {line}", end="", flush=True)
        _, status, ru = os.wait4(p.pid, 0)
        wall = time.perf_counter() - w
        data = json.loads(out.read_text()) if out.is_file() else None
    code = os.waitstatus_to_exitcode(status)
    if code != 0:
        print(f"   !! {b.script} exited {code}", flush=True)
    return Result(b.name, label, wall, ru.ru_utime + ru.ru_stime, ru.ru_maxrss / 1024.0, code, data, "".join(lines),
                  list(data.get("rows", [])) if data else [])


def check_tree(src: Path) -> None:
    """Refuse a tree whose ``src`` is not what ``import evocad`` would load under its PYTHONPATH."""
    r = subprocess.run([sys.executable, "-c", "import evocad; print(evocad.__file__)"], env=dict(os.environ, PYTHONPATH=str(src)),
                       capture_output=True, text=True)
    got = Path(r.stdout.strip()).resolve() if r.returncode == 0 else None
    if got is None or src.resolve() not in got.parents:
        raise SystemExit(f"run_all: PYTHONPATH={src} does not select that tree's evocad (got {got}): {r.stderr[-300:]}")


def export_rev(rev: str, dest: Path) -> Path:
    """The tree of git revision ``rev`` of this repository (1.5 MB: the code and its bundled profiles and
    models), unpacked into ``dest`` without touching the repository's worktrees; returns its ``src``."""
    dest.mkdir(parents=True, exist_ok=True)
    arch = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", rev], capture_output=True)
    if arch.returncode != 0:
        raise SystemExit(f"run_all: git archive {rev} failed: {arch.stderr.decode()[-300:]}")
    subprocess.run(["tar", "-x", "-C", str(dest)], input=arch.stdout, check=True)
    return dest / "src"


# --------------------------------------------------------------------------------------------------
# tables
# --------------------------------------------------------------------------------------------------

def _key(row: dict) -> tuple[str, str]:
    size = str(row.get("size", "-"))
    return str(row["stage"]), size + (f" {row['variant']}" if row.get("variant") else "")


def _sizes(rows: list[dict]) -> list[str]:
    return list(dict.fromkeys(_key(r)[1] for r in rows))


def _fmt_bytes(n: float | None) -> str:
    if n is None:
        return ""
    return f"{n / 2**20:.1f}M" if n >= 2**20 else f"{n / 1024:.0f}K"


def table(res: Result) -> str:
    """The pivot of one benchmark's rows: stage x size -> wall s (share %) [bytes]."""
    rows = res.rows
    sizes = _sizes(rows)
    stages = list(dict.fromkeys(_key(r)[0] for r in rows))
    cell = {_key(r): r for r in rows}
    w = max(24, *(len(s) for s in stages))
    out = [f"{'stage':{w}s} " + " ".join(f"{s:>32s}" for s in sizes) + "   (wall s, CPU s, share of wall, bytes)"]
    for st in stages:
        cols = []
        for s in sizes:
            r = cell.get((st, s))
            if r is None:
                cols.append(f"{'-':>32s}")
                continue
            txt = f"{r['wall_s']:.3f}"
            if r.get("cpu_s") is not None:
                txt += f" cpu {r['cpu_s']:.3f}"
            if r.get("share") is not None:
                txt += f" {100 * r['share']:4.1f}%"
            if r.get("bytes"):
                txt += f" {_fmt_bytes(r['bytes'])}"
            cols.append(f"{txt:>32s}")
        out.append(f"{st:{w}s} " + " ".join(cols))
    return "\n".join(out)


def fitted(res: Result) -> dict[str, float]:
    """The bench's own exponents, else total time ~ cells^p over its sizes (NxN)."""
    ex = dict((res.data or {}).get("exponents") or {})
    if ex:
        return ex
    tot: dict[str, list[tuple[int, float]]] = {}
    for r in res.rows:
        stage, size = _key(r)
        n = size.split()[0].split("x")[0]
        if stage == "total" and n.isdigit():
            tot.setdefault(size.split(" ", 1)[1] if " " in size else "", []).append((int(n) ** 2, r["wall_s"]))
    for var, pts in tot.items():
        if len(pts) >= 2:
            xs, ys = [math.log(p[0]) for p in pts], [math.log(p[1]) for p in pts]
            mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
            sxx = sum((x - mx) ** 2 for x in xs)
            if sxx > 0:
                ex[f"total ~ cells^p {var}".strip()] = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx
    return ex


def report(results: list[Result], label: str) -> str:
    out = [f"######## {label}"]
    for res in results:
        peak = max(res.peak_rss_mb, float((res.data or {}).get("peak_rss_mb") or 0.0))
        out.append(f"--- {res.bench}: {res.wall_s:.1f} s wall, {res.cpu_s:.1f} s CPU (child), peak {peak:.0f} MiB, exit {res.exit}")
        if not res.rows:
            out.append("    (no --json: its output is above)")
            continue
        out.append(table(res))
        for k, v in fitted(res).items():
            out.append(f"    exponent {k}: {v:.2f}")
        for k, v in ((res.data or {}).get("floors") or {}).items():
            out.append(f"    floor {k}: " + ", ".join(f"{a} {b:.3f}" if isinstance(b, float) else f"{a} {b}" for a, b in v.items()))
    return "\n".join(out)


def ratios(old: list[Result], new: list[Result], old_label: str, new_label: str) -> str:
    """old / new wall time (and CPU where given) for every stage and size both measured."""
    out = [f"######## ratio {old_label} / {new_label} (> 1: {new_label} is faster; on a loaded machine read the CPU ratio)"]
    by = {r.bench: r for r in old}
    for n in new:
        o = by.get(n.bench)
        if o is None:
            continue
        out.append(f"--- {n.bench}: whole benchmark {o.wall_s / max(n.wall_s, 1e-9):.2f}x wall, "
                   f"{o.cpu_s / max(n.cpu_s, 1e-9):.2f}x CPU, peak {o.peak_rss_mb:.0f} -> {n.peak_rss_mb:.0f} MiB")
        oc = {_key(r): r for r in o.rows}
        for r in n.rows:
            k = _key(r)
            if k in oc and oc[k]["wall_s"] and r["wall_s"]:
                cpu = ""
                if r.get("cpu_s") and oc[k].get("cpu_s"):
                    cpu = f", CPU {oc[k]['cpu_s']:.3f} -> {r['cpu_s']:.3f} s ({oc[k]['cpu_s'] / r['cpu_s']:.2f}x)"
                out.append(f"    {k[0]:28s} {k[1]:12s} {oc[k]['wall_s']:8.3f} -> {r['wall_s']:8.3f} s  "
                           f"{oc[k]['wall_s'] / r['wall_s']:6.2f}x{cpu}")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="10x10 only (and fewer repetitions)")
    ap.add_argument("--only", default=None, help="comma-separated benchmarks, of " + ",".join(b.name for b in BENCHES)
                    + " (default: " + ",".join(b.name for b in BENCHES if b.default) + ")")
    ap.add_argument("--tree", type=Path, default=ROOT, help="the source tree to measure (default: this checkout)")
    ap.add_argument("--compare", metavar="REV", default=None, help="also measure git revision REV's src, then print ratios")
    ap.add_argument("--json", type=Path, default=None, help="write every result as one JSON document")
    ap.add_argument("--args", action="append", default=[], metavar="NAME=ARGS",
                    help="replace one benchmark's arguments, e.g. --args 'build=20 --warm' (repeatable)")
    args = ap.parse_args(argv)
    names = args.only.split(",") if args.only else [b.name for b in BENCHES if b.default]
    known = {b.name: b for b in BENCHES}
    bad = [n for n in names if n not in known]
    for item in args.args:
        name, sep, rest = item.partition("=")
        if not sep or name not in known:
            ap.error(f"--args wants NAME=ARGS with NAME one of {', '.join(known)}, got {item!r}")
        b = known[name]
        known[name] = Bench(b.name, b.script, tuple(rest.split()), tuple(rest.split()), b.default)
    if bad:
        ap.error(f"unknown benchmark(s) {', '.join(bad)}; valid: {', '.join(known)}")
    with tempfile.TemporaryDirectory(prefix="evocad-bench-") as td:
        scripts = Path(td) / "harness" / "benchmarks"  # no src beside it: PYTHONPATH chooses the code
        shutil.copytree(HERE, scripts, ignore=shutil.ignore_patterns("__pycache__"))
        trees = [(f"this tree ({args.tree.resolve().name})", args.tree.resolve() / "src")]
        if args.compare:
            trees.insert(0, (f"rev {args.compare}", export_rev(args.compare, Path(td) / "rev")))
        for _, src in trees:
            check_tree(src)
        results: dict[str, list[Result]] = {label: [] for label, _ in trees}
        for n in names:  # bench by bench, the trees one after the other: the machine's load drifts less between them
            for label, src in trees:
                results[label].append(run_bench(known[n], scripts, src, label, args.quick))
    for label, res in results.items():
        print(report(res, label))
    if args.compare:
        (ol, o), (nl, n) = list(results.items())
        print(ratios(o, n, ol, nl))
    if args.json:
        args.json.write_text(json.dumps({label: [{"bench": r.bench, "wall_s": r.wall_s, "cpu_s": r.cpu_s,
                                                  "peak_rss_mb": r.peak_rss_mb, "exit": r.exit, "data": r.data,
                                                  **({} if r.data else {"stdout": r.stdout})} for r in res]
                                         for label, res in results.items()}, indent=1) + "\n")
    return 1 if any(r.exit for res in results.values() for r in res) else 0


if __name__ == "__main__":
    sys.exit(main())
