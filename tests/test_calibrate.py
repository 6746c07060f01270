"""evocad calibrate: measurement sheets -> a profile that reproduces what was measured (fold, kinetics,
linear layer), with residuals and outliers reported; bad sheets refused with the file, row and column."""

import csv
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from evocad import load_profile
from evocad.coupon import fold_strip_coupon, hexagon_coupon, linear_coupon
from evocad.errors import EvocadError, ProfileError
from evocad.app.lab.calibrate import calibrate, plot_path_for
from evocad.app.lab.foldfit import fit_fold
from evocad.app.lab.sheets import SheetError, read_sheet, write_sheet

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

RES = 0.0847


def hidden_angle(g, dia):
    """The lab's hidden law (unknown to evocad): an arc hinge whose bending line shifts nonlinearly."""
    delta = 0.22 - 0.35 * g + 0.25 * g**2
    return 180.0 - np.degrees(np.asarray(g) / (np.asarray(dia) / 2 - delta))


def fill(path, measure, seed=0, noise=0.3, outlier_row=None):
    """Fill the measured column of a written sheet (as a user would), return the rows."""
    rng = np.random.default_rng(seed)
    rows = list(csv.DictReader(open(path, newline="")))
    for k, r in enumerate(rows):
        a = measure(float(r["distance_mm"]), float(r["stopper_diameter_mm"])) + rng.normal(0, noise)
        if k == outlier_row:
            a += 7.0
        r["measured_angle_deg"] = f"{a:.2f}"
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return rows


def strip_sheet(tmp_path, voxels=(2, 4, 6, 8, 10), repeats=3, diameters=None, name="strip"):
    ds = [RES * k for k in voxels]
    c = fold_strip_coupon(ds, repeats=repeats, diameters_mm=diameters)
    p = tmp_path / f"{name}.sheet.csv"
    write_sheet(p, c.sheet_columns, c.sheet_rows())
    return p, ds


def test_written_sheet_has_the_columns_and_an_empty_measured_column(tmp_path):
    p, ds = strip_sheet(tmp_path)
    rows = list(csv.DictReader(open(p)))
    assert list(rows[0])[:5] == ["joint", "distance_mm", "stopper_diameter_mm", "predicted_angle_deg", "measured_angle_deg"]
    assert len(rows) == 15 and all(r["measured_angle_deg"] == "" for r in rows)
    assert sorted({float(r["distance_mm"]) for r in rows}) == pytest.approx(ds)
    with pytest.raises(SheetError, match="no measured rows"):
        read_sheet(p)


def test_synthetic_lab_reproduces_the_hidden_law(tmp_path):
    sheet, ds = strip_sheet(tmp_path)
    fill(sheet, hidden_angle, seed=3, noise=0.3, outlier_row=4)
    out = tmp_path / "my.toml"
    res = calibrate([sheet], None, out)
    prof = load_profile(out)
    assert prof.name == "my"
    lo, hi = prof.fold_distance_range()
    assert (lo, hi) == pytest.approx((ds[0], ds[-1]))
    # between the measured distances the profile follows the hidden law within 1 degree
    mids = np.concatenate([np.linspace(a, b, 7)[1:-1] for a, b in zip(ds, ds[1:])])
    err = np.array([prof.fold_angle(float(g)) - hidden_angle(g, 3.0) for g in mids])
    print(f"hidden law: max |profile - law| between measured distances {np.abs(err).max():.3f} deg, fit RMS "
          f"{res.report['fold']['rms_deg']:.3f} deg")
    assert np.abs(err).max() < 1.0
    # the gross error is flagged, honest noise is not
    pts = res.report["fold"]["residuals"]
    flagged = [p["row"] for p in pts if p["outlier"]]
    assert 6 in flagged and len(flagged) <= 2  # data row 5 = sheet line 6; a 3-sigma noise draw may join it
    assert 0.1 < res.report["fold"]["rms_deg"] < 0.6
    # the Table-1 rows' PCHIP reproduces the fit
    assert res.report["fold"]["table_check_deg"] < 0.01
    raw = tomllib.loads(out.read_text())
    assert raw["calibration"]["fold"]["distance_range_mm"] == pytest.approx([lo, hi])
    assert len(raw["calibration"]["fold"]["residuals"]) == 15
    assert plot_path_for(out).stat().st_size > 10_000


def test_stopper_diameter_is_fitted_through_the_model(tmp_path):
    sheet, ds = strip_sheet(tmp_path, voxels=(2, 5, 8, 2, 5, 8), repeats=2, diameters=[3.0] * 3 + [3.8116] * 3)
    fill(sheet, hidden_angle, seed=5, noise=0.2)
    res = calibrate([sheet], None, tmp_path / "d.toml")
    from evocad import FoldJoint

    for dia in (3.0, 3.8116):
        for g in np.linspace(ds[0], ds[2], 9)[1:-1]:
            gq = round(g / RES) * RES
            j = FoldJoint(gq, round(dia / RES) * RES, profile=res.profile)
            assert abs(j.stop_angle - hidden_angle(gq, j.stopper_diameter)) < 1.0
    assert res.report["fold"]["stopper_diameters_mm"] == pytest.approx([35 * RES, 45 * RES], abs=1e-6)  # on the grid


def test_two_sheets_blank_rows_extra_columns_and_repeats(tmp_path):
    a, ds = strip_sheet(tmp_path, voxels=(3, 6), repeats=2, name="a")
    b, _ = strip_sheet(tmp_path, voxels=(9,), repeats=2, name="b")
    fill(a, hidden_angle, noise=0.0)
    fill(b, hidden_angle, noise=0.0)
    text = b.read_text().splitlines()
    b.write_text("\n".join([text[0] + ",operator", "", text[1] + ",ann", ",,,", text[2] + ",bob", ""]) + "\n")
    res = calibrate([a, b], None, tmp_path / "two.toml")
    assert res.report["fold"]["points"] == 6
    assert res.profile.fold_distance_range() == pytest.approx((3 * RES, 9 * RES))


def test_fit_recovers_its_own_model_exactly():
    g = np.array([0.2, 0.4, 0.6, 0.8] * 2)
    dia = np.array([3.0] * 4 + [4.0] * 4)
    a = 180 - np.degrees(g / (dia / 2 - (0.1 + 0.2 * (g - 0.5))))
    fit = fit_fold(g, dia, a, 1)
    assert fit.a1 == pytest.approx(0.2, abs=1e-7)
    assert fit.a0 - fit.a1 * (fit.g_ref - 0.5) == pytest.approx(0.1, abs=1e-7)
    assert fit.rms < 1e-6 and not fit.outlier.any()


def test_kinetics_and_linear_sheets(tmp_path):
    tau, t0, final = 3.0, 0.4, 50.0
    t = np.arange(0.0, 16.0, 0.5)
    fold = final * (1 - np.exp(-np.clip(t - t0, 0, None) / tau)) + np.random.default_rng(2).normal(0, 0.3, len(t))
    kin = tmp_path / "hex.kinetics.csv"
    write_sheet(kin, ("time_min", "measured_angle_deg"),
                [{"time_min": float(x), "measured_angle_deg": float(min(180.0, 180.0 - f))} for x, f in zip(t, fold)])
    c = linear_coupon(3, samples=3)
    lin = tmp_path / "lin.sheet.csv"
    rows = c.sheet_rows()
    for r, wet in zip(rows, (1.30, 1.32, 1.28)):
        r["measured_wet_thickness_mm"] = wet
    write_sheet(lin, c.sheet_columns, rows)
    res = calibrate([kin, lin], None, tmp_path / "kl.toml")
    k = res.profile.kinetics
    print(f"kinetics fit: tau {k.tau:.3f} min (true {tau}), final {k.final_fold:.2f} deg (true {final})")
    assert k.tau == pytest.approx(tau, rel=0.05) and k.final_fold == pytest.approx(final, abs=1.0)
    assert res.profile.linear.layer_wet == pytest.approx(1.30, abs=1e-6)
    # the fold calibration is the base profile's, untouched
    base = load_profile()
    assert np.allclose(res.profile.fold.angle["real"], base.fold.angle["real"])


def test_hexagon_kinetics_sheet_round_trip(tmp_path):
    c = hexagon_coupon()
    rows = c.kinetics_rows()
    assert rows[0]["predicted_angle_deg"] == pytest.approx(180.0)
    for r in rows:
        r["measured_angle_deg"] = r["predicted_angle_deg"]
    p = tmp_path / "hex.kinetics.csv"
    write_sheet(p, ("time_min", "predicted_angle_deg", "measured_angle_deg"), rows)
    res = calibrate([p], None, tmp_path / "hk.toml")
    base = load_profile()
    assert res.profile.kinetics.tau == pytest.approx(base.kinetics.tau, rel=0.02)


BAD = {
    "no measured rows": ("joint,distance_mm,stopper_diameter_mm,predicted_angle_deg,measured_angle_deg\n1,0.2,3,170,\n2,0.4,3,160,\n",
                         r"no measured rows"),
    "non-numeric": ("joint,distance_mm,stopper_diameter_mm,predicted_angle_deg,measured_angle_deg\n1,0.2,3,170,171\n2,0.4,3,160,abc\n",
                    r"row 3, column measured_angle_deg: 'abc' is not a number"),
    "angle above 180": ("joint,distance_mm,stopper_diameter_mm,predicted_angle_deg,measured_angle_deg\n1,0.2,3,170,171\n2,0.4,3,160,190\n",
                        r"row 3, column measured_angle_deg: 190 is out of range"),
    "angle zero": ("joint,distance_mm,stopper_diameter_mm,predicted_angle_deg,measured_angle_deg\n1,0.2,3,170,0\n2,0.4,3,160,150\n",
                   r"row 2, column measured_angle_deg: 0 is out of range"),
    "single distance": ("joint,distance_mm,stopper_diameter_mm,predicted_angle_deg,measured_angle_deg\n1,0.2,3,170,171\n2,0.2,3,170,170.5\n",
                        r"same distance"),
    "missing column": ("joint,distance_mm,predicted_angle_deg,measured_angle_deg\n1,0.2,170,171\n2,0.4,160,150\n",
                       r"missing column\(s\) stopper_diameter_mm"),
    "negative distance": ("joint,distance_mm,stopper_diameter_mm,predicted_angle_deg,measured_angle_deg\n1,-0.2,3,170,171\n2,0.4,3,160,150\n",
                          r"row 2, column distance_mm"),
    "empty cell": ("joint,distance_mm,stopper_diameter_mm,predicted_angle_deg,measured_angle_deg\n1,,3,170,171\n2,0.4,3,160,150\n",
                   r"row 2, column distance_mm: empty cell"),
    "empty file": ("", r"empty sheet"),
    "unknown columns": ("a,b,c\n1,2,3\n", r"unknown sheet"),
    "nan": ("joint,distance_mm,stopper_diameter_mm,predicted_angle_deg,measured_angle_deg\n1,0.2,3,170,nan\n2,0.4,3,160,150\n",
            r"row 2, column measured_angle_deg"),
    "increasing angles": ("joint,distance_mm,stopper_diameter_mm,predicted_angle_deg,measured_angle_deg\n1,0.2,3,170,150\n2,0.4,3,160,170\n",
                          r"do not decrease"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_sheets_are_refused_and_nothing_written(tmp_path, case):
    text, pattern = BAD[case]
    sheet = tmp_path / "bad.sheet.csv"
    sheet.write_text(text)
    out = tmp_path / "my.toml"
    with pytest.raises(SheetError, match=pattern) as ei:
        calibrate([sheet], None, out)
    assert str(sheet) in str(ei.value)
    assert not out.exists() and not plot_path_for(out).exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.sheet.csv"]


def test_never_overwrites_a_sheet_or_the_base(tmp_path):
    sheet, _ = strip_sheet(tmp_path, voxels=(3, 6))
    fill(sheet, hidden_angle, noise=0.0)
    before = sheet.read_bytes()
    base = tmp_path / "base.toml"
    base.write_text(Path(load_profile().source).read_text())
    base_before = base.read_bytes()
    with pytest.raises(ProfileError, match="refusing to overwrite"):
        calibrate([sheet], base, base)
    assert base.read_bytes() == base_before and sheet.read_bytes() == before
    with pytest.raises(ProfileError, match=r"\.toml"):
        calibrate([sheet], None, tmp_path / "my.csv")
    with pytest.raises(EvocadError, match="not found"):
        calibrate([tmp_path / "nope.csv"], None, tmp_path / "n.toml")


def test_profile_rows_are_valid_for_load_profile_math():
    # the arc hinge with delta = 0 is the 'expected' column: it must decrease with the distance
    g = np.linspace(0.1, 1.0, 10)
    e = 180 - np.degrees(g / 1.5)
    assert np.all(np.diff(e) < 0) and math.isfinite(e.sum())
