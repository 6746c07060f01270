"""benchmarks/run_all.py (``make bench``): runs benchmarks as children on a chosen tree, reads their
``--json`` rows, prints one table per tree and the ratios between two trees; a benchmark without
``--json`` has its output kept as it is.  Fake benchmark scripts stand in for the real (slow) ones."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def run_all():
    spec = importlib.util.spec_from_file_location("run_all", ROOT / "benchmarks" / "run_all.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["run_all"] = mod
    spec.loader.exec_module(mod)
    return mod


JSON_BENCH = '''import argparse, json, os, sys, evocad
ap = argparse.ArgumentParser(); ap.add_argument("sizes", nargs="*"); ap.add_argument("--json")
a = ap.parse_args()
scale = float(os.environ.get("FAKE_SCALE", "1"))
rows = []
for n in a.sizes:
    t = scale * int(n) ** 2 / 100
    rows += [{"stage": "step", "size": f"{n}x{n}", "wall_s": t / 2, "cpu_s": t / 4, "share": 0.5, "bytes": 4096},
             {"stage": "total", "size": f"{n}x{n}", "wall_s": t, "cpu_s": t / 2, "share": 1.0}]
print("evocad from", evocad.__file__)
json.dump({"bench": "fake", "rows": rows, "exponents": {}, "floors": {"raw XDE": {"wall_s": 0.25}},
           "peak_rss_mb": 12.5}, open(a.json, "w"))
'''
PLAIN_BENCH = 'print("plain table: 1.00 s")\n'


def test_bench_rows_table_and_ratios(run_all, tmp_path, monkeypatch):
    scripts = tmp_path / "benchmarks"
    scripts.mkdir()
    (scripts / "bench_fake.py").write_text(JSON_BENCH)
    (scripts / "bench_plain.py").write_text(PLAIN_BENCH)
    fake = run_all.Bench("fake", "bench_fake.py", ("10", "20"), ("10",))
    plain = run_all.Bench("plain", "bench_plain.py", (), ())
    src = ROOT / "src"
    run_all.check_tree(src)
    new = [run_all.run_bench(fake, scripts, src, "new", quick=False), run_all.run_bench(plain, scripts, src, "new", False)]
    monkeypatch.setenv("FAKE_SCALE", "3")
    old = [run_all.run_bench(fake, scripts, src, "old", quick=False)]
    assert new[0].exit == 0 and str(src) in new[0].stdout  # PYTHONPATH chose the tree
    assert [r["size"] for r in new[0].rows] == ["10x10", "10x10", "20x20", "20x20"]
    assert new[1].rows == [] and "plain table: 1.00 s" in new[1].stdout and new[1].data is None
    text = run_all.report(new, "new")
    assert "step" in text and "10x10" in text and "20x20" in text and "4K" in text and "50.0%" in text
    assert "exponent total ~ cells^p: 1.00" in text  # fitted from the totals: t ~ n^2 = cells^1
    assert "floor raw XDE: wall_s 0.250" in text and "(no --json: its output is above)" in text
    ratio = run_all.ratios(old, new, "old", "new")
    assert "3.00x" in ratio and "CPU" in ratio and "plain" not in ratio


@pytest.mark.skipif(subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True).returncode != 0,
                    reason="not a git checkout")
def test_compare_exports_a_revision_tree(run_all, tmp_path):
    src = run_all.export_rev("HEAD", tmp_path / "rev")
    assert (src / "evocad" / "__init__.py").is_file() and (tmp_path / "rev" / "primitives").is_dir()
    run_all.check_tree(src)
    with pytest.raises(SystemExit, match="git archive no-such-rev failed"):
        run_all.export_rev("no-such-rev", tmp_path / "bad")


def test_unknown_benchmark_is_refused(run_all, capsys):
    with pytest.raises(SystemExit) as exc:
        run_all.main(["--only", "startup,nope"])
    assert exc.value.code == 2 and "unknown benchmark(s) nope" in capsys.readouterr().err


def test_bad_args_override_is_refused(run_all, capsys):
    with pytest.raises(SystemExit) as exc:
        run_all.main(["--args", "nope=1"])
    assert exc.value.code == 2 and "--args wants NAME=ARGS" in capsys.readouterr().err


def test_simulate_benchmark_runs_amplitude_variants_and_refuses_bad_ones(tmp_path):
    """benchmarks/bench_simulate.py --amplitudes: the first amplitude gives the main rows (the default
    0.14 is the unchanged benchmark surface), the others variant rows, and a spread line per size."""
    bench = ROOT / "benchmarks" / "bench_simulate.py"
    spec = importlib.util.spec_from_file_location("bench_simulate", bench)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.design(3).raw["target"]["surface"] == mod.SURFACE
    out = tmp_path / "sim.json"
    run = subprocess.run([sys.executable, str(bench), "--amplitudes", "0.14,0.10", "--json", str(out), "3"],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    import json

    rows = json.loads(out.read_text())["rows"]
    assert [(r["stage"], r.get("amplitude")) for r in rows] == [("layout", None), ("simulate", 0.14),
                                                                 ("simulate_variant", 0.1)]
    assert all(r["converged"] for r in rows if "converged" in r)
    assert "3x3 over 2 amplitudes" in run.stdout
    bad = subprocess.run([sys.executable, str(bench), "--amplitudes", "0.14,x", "3"], capture_output=True,
                         text=True, timeout=120)
    assert bad.returncode != 0 and "--amplitudes" in bad.stderr


def test_simulate_benchmark_repeats_and_counts_the_least_time(tmp_path):
    """bench_simulate.py --repeat K: each grid is simulated K times (the grids in turn); the row's CPU and
    wall times are the least of the K it lists (``cpu_s_runs``, ``wall_s_runs``), the exponent is fitted
    to those and split into the iterations' growth and the cost per iteration; a bad count is refused."""
    bench = ROOT / "benchmarks" / "bench_simulate.py"
    out = tmp_path / "sim.json"
    run = subprocess.run([sys.executable, str(bench), "--repeat", "2", "--json", str(out), "3", "4"],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    import json

    doc = json.loads(out.read_text())
    sims = [r for r in doc["rows"] if r["stage"] == "simulate"]
    assert [r["size"] for r in sims] == ["3x3", "4x4"]
    for r in sims:
        assert len(r["cpu_s_runs"]) == 2 and r["cpu_s"] == min(r["cpu_s_runs"]) > 0
        assert len(r["wall_s_runs"]) == 2 and r["wall_s"] == min(r["wall_s_runs"])
    assert "least of 2 runs" in run.stdout
    els = [r["elements"] for r in sims]
    p = (np.log(sims[1]["cpu_s"]) - np.log(sims[0]["cpu_s"])) / (np.log(els[1]) - np.log(els[0]))
    assert doc["exponents"]["simulate"] == pytest.approx(p, rel=1e-9)
    # the exponent split into the iteration growth and the cost per iteration (they add up to it)
    its = [r["iterations"] for r in sims]
    p_it = (np.log(its[1]) - np.log(its[0])) / (np.log(els[1]) - np.log(els[0]))
    assert doc["exponents"]["iterations"] == pytest.approx(p_it, rel=1e-9)
    assert doc["exponents"]["iterations"] + doc["exponents"]["cpu_per_iteration"] == pytest.approx(p, rel=1e-9)
    assert "of which iterations ~ elements^" in run.stdout
    for bad in ("0", "x"):
        r = subprocess.run([sys.executable, str(bench), "--repeat", bad, "3"], capture_output=True, text=True,
                           timeout=120)
        assert r.returncode != 0 and "--repeat" in r.stderr and ">= 1" in r.stderr


def test_simulate_benchmark_saves_a_layout_once_and_reads_it_after(tmp_path):
    """bench_simulate.py --layouts DIR: the first run solves the grid and saves its layout there, a second
    run reads that file instead of solving (and so simulates the very same input: the same iterations);
    a file given as the folder is refused."""
    bench = ROOT / "benchmarks" / "bench_simulate.py"
    folder = tmp_path / "layouts"
    import json

    docs = []
    for k in range(2):
        out = tmp_path / f"sim{k}.json"
        run = subprocess.run([sys.executable, str(bench), "--layouts", str(folder), "--json", str(out), "3"],
                             capture_output=True, text=True, timeout=600)
        assert run.returncode == 0, run.stderr
        docs.append(json.loads(out.read_text()))
        assert ("(layout saved)" if k == 0 else "(layout read)") in run.stdout
    assert [p.name for p in folder.iterdir()] == ["dc3_0.14.layout.json"]
    src = [[r["source"] for r in d["rows"] if r["stage"] == "layout"] for d in docs]
    assert src == [["saved"], ["read"]]
    its = [[r["iterations"] for r in d["rows"] if r["stage"] == "simulate"] for d in docs]
    assert its[0] == its[1]
    bad = subprocess.run([sys.executable, str(bench), "--layouts", str(folder / "dc3_0.14.layout.json"), "3"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode != 0 and "must be a folder" in bad.stderr
