"""The lab loop through its commands: coupon strip --for DESIGN -> sheet -> (the lab measures) ->
calibrate -> profile -> the design built with --profile marks exactly the joints inside the measured range
as calibrated.  Bad input: exit status 2, one line on stderr, nothing written."""

import argparse
import csv
import os

import numpy as np
import pytest

from evocad import load_profile
from evocad.coupon import ring_coupon
from evocad.app.lab.calibrate import calibrate
from evocad.app.lab.commands import add_commands, design_with_profile, run
from evocad.app.lab.sheets import read_sheet, write_sheet

CURVED = """name = "dome"
[target]
surface = "(x*x + y*y)/40"
[grid]
size = [40.0, 40.0]
cells = [4, 4]
"""
BUMP = """name = "bump"
[target]
surface = "8*exp(-(x*x + y*y)/200)"
[grid]
size = [40.0, 40.0]
cells = [4, 4]
"""


def hidden_angle(g, dia):
    delta = 0.22 - 0.35 * g + 0.25 * g**2
    return 180.0 - np.degrees(np.asarray(g) / (np.asarray(dia) / 2 - delta))


@pytest.fixture
def parser():
    ap = argparse.ArgumentParser(prog="evocad")
    sub = ap.add_subparsers(dest="command", required=True)
    add_commands(sub)
    return ap


def _fill(path, seed=1, noise=0.25):
    rng = np.random.default_rng(seed)
    rows = list(csv.DictReader(open(path, newline="")))
    for r in rows:
        r["measured_angle_deg"] = f"{hidden_angle(float(r['distance_mm']), float(r['stopper_diameter_mm'])) + rng.normal(0, noise):.2f}"
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def test_the_whole_loop(parser, tmp_path, capsys):
    from evocad import solve_layout

    design = tmp_path / "dome.toml"
    design.write_text(CURVED)
    assert run(parser, ["coupon", "strip", "--for", str(design), "-o", str(tmp_path / "coupons")]) == 0
    sheet = tmp_path / "coupons" / "dome_fold_coupon.sheet.csv"
    names = sorted(p.name for p in (tmp_path / "coupons").iterdir())
    assert {"dome_fold_coupon.step", "dome_fold_coupon.3mf", "dome_fold_coupon.sheet.csv",
            "dome_fold_coupon.kinetics.csv"} <= set(names)
    rows = list(csv.DictReader(open(sheet)))
    # the strip spans the stopper distances the design uses, three joints each
    used = solve_layout(design_with_profile(design, None))
    gaps = [j.primitive["gap_mm"] for j in used.joints if j.kind == "fold" and j.primitive]
    dist = np.array([float(r["distance_mm"]) for r in rows])
    assert dist.min() == pytest.approx(min(gaps)) and dist.max() == pytest.approx(max(gaps))
    assert np.all(np.unique(np.round(dist, 6), return_counts=True)[1] % 3 == 0)
    assert len(used.uncalibrated) == len(gaps), "with the paper's profile every grid joint is uncalibrated"
    # the lab measures, evocad calibrates
    _fill(sheet)
    out = tmp_path / "my.toml"
    capsys.readouterr()
    assert run(parser, ["calibrate", str(sheet), "-o", str(out)]) == 0
    said = capsys.readouterr().out
    assert "calibrated profile my" in said and "RMS" in said
    prof = load_profile(out)
    lo, hi = prof.fold_distance_range()
    # the design built with --profile: calibrated exactly where the stopper distance is in the range
    lay = solve_layout(design_with_profile(design, str(out)))
    folds = [j for j in lay.joints if j.kind == "fold" and j.primitive is not None]
    # (a joint with stopper levers was never measured: it stays uncalibrated whatever its gap)
    assert folds and all(j.calibrated == (lo - 1e-9 <= j.primitive["gap_mm"] <= hi + 1e-9 and not j.primitive["lever_mm"])
                         for j in folds)
    print(f"loop round 1: calibrated {lo:.4f}..{hi:.4f} mm; {len(folds) - len(lay.uncalibrated)} of {len(folds)} "
          "joints calibrated")
    # the rest need angles beyond the measured ones (the report lists them): a second round of coupons,
    # chosen with the new profile, covers them
    amin, amax = prof.fold_range()
    rest = [j for j in folds if not j.calibrated]
    assert all(not amin - 1e-6 <= 180 - j.fold_required <= amax + 1e-6 for j in rest)
    assert run(parser, ["coupon", "strip", "--for", str(design), "--profile", str(out), "-o", str(tmp_path / "round2")]) == 0
    sheet2 = tmp_path / "round2" / "dome_fold_coupon.sheet.csv"
    _fill(sheet2, seed=2)
    out2 = tmp_path / "my2.toml"
    assert run(parser, ["calibrate", str(sheet), str(sheet2), "--base", str(out), "-o", str(out2)]) == 0
    lay2 = solve_layout(design_with_profile(design, str(out2)))
    lo2, hi2 = load_profile(out2).fold_distance_range()
    folds2 = [j for j in lay2.joints if j.kind == "fold" and j.primitive is not None]
    assert all(j.calibrated == (lo2 - 1e-9 <= j.primitive["gap_mm"] <= hi2 + 1e-9 and not j.primitive["lever_mm"])
               for j in folds2)
    print(f"loop round 2: calibrated {lo2:.4f}..{hi2:.4f} mm; {len(folds2) - len(lay2.uncalibrated)} of {len(folds2)} "
          "joints calibrated")
    # every joint is calibrated but those with stopper levers (the coupons are plain-disk joints; a lever
    # coupon is not made yet): printable margins trade calibration for gap width only outside the table
    lever_ids = {j.id for j in folds2 if j.primitive["lever_mm"]}
    assert set(lay2.uncalibrated) <= lever_ids, (lay2.uncalibrated, lever_ids)
    folds = folds2
    # and those joints close where the hidden law (of plain-disk joints) says
    for j in [j for j in folds if not j.primitive["lever_mm"]][:10]:
        g, d = j.primitive["gap_mm"], j.primitive["stopper_diameter_mm"]
        assert abs((180 - j.fold_realized) - hidden_angle(g, d)) < 1.0


def test_coupon_for_a_design_with_stretch_adds_a_linear_coupon(parser, tmp_path):
    design = tmp_path / "bump.toml"
    design.write_text(BUMP)
    assert run(parser, ["coupon", "strip", "--for", str(design), "-o", str(tmp_path / "c"), "--repeats", "2"]) == 0
    lin = tmp_path / "c" / "bump_linear_coupon.sheet.csv"
    rows = list(csv.DictReader(open(lin)))
    assert len(rows) == 2 and rows[0]["measured_wet_thickness_mm"] == ""
    assert float(rows[0]["dry_thickness_mm"]) == pytest.approx(0.813)
    for r in rows:
        r["measured_wet_thickness_mm"] = "1.20"
    write_sheet(lin, list(rows[0]), rows)
    res = calibrate([lin], None, tmp_path / "lin.toml")
    assert res.profile.linear.layer_wet == pytest.approx(1.20) and res.profile.linear.step == pytest.approx(0.387)


def test_hexagon_and_distance_strip_write_sheets(parser, tmp_path, capsys):
    assert run(parser, ["coupon", "hexagon", "-o", str(tmp_path / "h")]) == 0
    hx = read_sheet_rows(tmp_path / "h" / "hexagon_coupon.sheet.csv")
    assert len(hx) == 5 and {r["measured_angle_deg"] for r in hx} == {""}
    kin = read_sheet_rows(tmp_path / "h" / "hexagon_coupon.kinetics.csv")
    assert list(kin[0]) == ["time_min", "predicted_angle_deg", "measured_angle_deg"]
    assert run(parser, ["coupon", "strip", "--distances", "0.2", "0.5", "-o", str(tmp_path / "s"), "--repeats", "2"]) == 0
    st = read_sheet_rows(tmp_path / "s" / "fold_strip_coupon.sheet.csv")
    assert [float(r["distance_mm"]) for r in st] == pytest.approx([0.1694, 0.1694, 0.5082, 0.5082])


def test_ring_sheet_is_checked_not_fitted(tmp_path):
    c = ring_coupon(4.5, samples=2)
    rows = c.sheet_rows()
    for r in rows:
        r["measured_length_mm"] = r["predicted_length_mm"] + 0.1
    ring = tmp_path / "ring.sheet.csv"
    write_sheet(ring, c.sheet_columns, rows)
    assert read_sheet(ring).measured.shape == (2,)
    kin = tmp_path / "k.csv"
    write_sheet(kin, ("time_min", "measured_angle_deg"), [{"time_min": t, "measured_angle_deg": 180 - 40 * (1 - np.exp(-t / 2))}
                                                         for t in np.arange(0.5, 12, 0.5)])
    res = calibrate([ring, kin], None, tmp_path / "r.toml")
    assert res.report["ring"]["residual_rms_mm"] == pytest.approx(0.1, abs=1e-6)


def read_sheet_rows(path):
    return list(csv.DictReader(open(path)))


def _only(tmp_path):
    return sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))


@pytest.mark.parametrize("case", ["no-measurements", "non-numeric", "single-distance", "missing-column"])
def test_calibrate_command_bad_sheet(parser, tmp_path, capsys, case):
    head = "joint,distance_mm,stopper_diameter_mm,predicted_angle_deg,measured_angle_deg\n"
    body = {"no-measurements": "1,0.2,3,170,\n", "non-numeric": "1,0.2,3,170,1x0\n2,0.4,3,160,150\n",
            "single-distance": "1,0.2,3,170,171\n2,0.2,3,170,172\n",
            "missing-column": None}[case]
    text = "joint,distance_mm,measured_angle_deg\n1,0.2,170\n" if body is None else head + body
    sheet = tmp_path / "s.sheet.csv"
    sheet.write_text(text)
    before = _only(tmp_path)
    capsys.readouterr()
    assert run(parser, ["calibrate", str(sheet), "-o", str(tmp_path / "my.toml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("evocad: error: ") and "s.sheet.csv" in err
    assert _only(tmp_path) == before


@pytest.mark.parametrize("scan,data", [("e.xyz", ""), ("x.obj2", "v 0 0 0\n"), ("m.csv", "id,x,y,z\na,0,0,0\n")])
def test_measure_command_bad_scan(parser, tmp_path, capsys, scan, data):
    from evocad.design import load_design
    from evocad import solve_layout

    lay = solve_layout(load_design({"name": "c", "target": {"curve": [[0, 0], [20, 8], [40, 0]], "initial": [[0, 0], [40, 0]]},
                                    "alignment": {"bars": 4}}))
    lp = tmp_path / "c.layout.json"
    lp.write_text(lay.to_json())
    (tmp_path / scan).write_text(data)
    before = _only(tmp_path)
    capsys.readouterr()
    assert run(parser, ["measure", str(lp), str(tmp_path / scan), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and scan in err
    assert _only(tmp_path) == before


def test_measure_command_on_curve_markers(parser, tmp_path, capsys):
    from evocad.design import load_design
    from evocad import solve_layout

    lay = solve_layout(load_design({"name": "c", "target": {"curve": [[0, 0], [20, 8], [40, 0], [55, 15]],
                                                           "initial": [[0, 0], [55, 0]]}, "alignment": {"bars": 6}}))
    lp = tmp_path / "c.layout.json"
    lp.write_text(lay.to_json())
    pts = lay.points(lay.pose(1.0))
    m = tmp_path / "print.csv"
    m.write_text("id,x,y,z\n" + "".join(f"{i},{p[0] + 5:.6f},{p[2]:.6f},{-p[1]:.6f}\n" for i, p in enumerate(pts) if i != 2))
    assert run(parser, ["measure", str(lp), str(m), "-o", str(tmp_path / "o")]) == 0
    assert "vs_prediction" in capsys.readouterr().out
    import json

    s = json.loads((tmp_path / "o" / "print.measure.json").read_text())
    assert s["vs_prediction"]["max_mm"] < 1e-6 and s["registration"]["missing"] == ["2"]


def test_coupon_command_bad_input(parser, tmp_path, capsys):
    d = tmp_path / "dome.toml"
    d.write_text(CURVED)
    capsys.readouterr()
    assert run(parser, ["coupon", "hexagon", "--for", str(d), "-o", str(tmp_path / "o")]) == 2
    assert run(parser, ["coupon", "strip", "--for", str(tmp_path / "none.toml"), "-o", str(tmp_path / "o")]) == 2
    assert run(parser, ["coupon", "strip", "--for", str(d), "--profile", str(tmp_path / "no.toml"), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 3 and "--for" in err[0] and "none.toml" in err[1] and "no.toml" in err[2]
    assert not (tmp_path / "o").exists()


def test_profile_override_revalidates_the_design(tmp_path):
    d = tmp_path / "dome.toml"
    d.write_text(CURVED)
    base = design_with_profile(d, None)
    other = design_with_profile(d, "connex-hydrogel")
    assert base.profile.name == other.profile.name and other.source == str(d)
    src = load_profile().source
    mine = tmp_path / "mine.toml"
    mine.write_text(open(src).read().replace('name = "connex-hydrogel"', 'name = "mine"'))
    cwd = os.getcwd()
    try:
        os.chdir(tmp_path)
        assert design_with_profile(d, "mine.toml").profile.name == "mine"
    finally:
        os.chdir(cwd)


def test_registers_on_the_application_parser(tmp_path, monkeypatch, capsys):
    from evocad.app import cli
    d = tmp_path / "dome.toml"
    d.write_text(CURVED)
    assert cli.main(["coupon", "strip", "--for", str(d), "-o", str(tmp_path / "o")]) == 0
    assert (tmp_path / "o" / "dome_fold_coupon.sheet.csv").is_file()
    assert cli.main(["calibrate", str(tmp_path / "o" / "dome_fold_coupon.sheet.csv"), "-o", str(tmp_path / "x.toml")]) == 2
    assert "no measured rows" in capsys.readouterr().err
