"""The profile reproduces the paper's Tables 1 and 2 and rejects malformed profiles clearly."""

import math
import re
from pathlib import Path

import numpy as np
import pytest

from evocad import CalibrationRangeError, ParameterError, ProfileError, load_profile
from evocad.profile import INCH_MM, bundled_profiles

TABLE1 = [  # inch, expected deg, real deg (paper Table 1)
    (0.082, 101, 95), (0.073, 109, 103), (0.069, 113, 105), (0.065, 117, 109),
    (0.062, 120, 115), (0.054, 127, 119), (0.053, 128, 120),
]
TABLE2 = [(0.6951, 3.9), (1.3896, 10.1), (2.0840, 13.6), (2.7785, 16.9), (3.4729, 21.7),
          (4.1674, 23.1), (4.8618, 27.6), (5.5563, 29.8), (6.2507, 33.6), (6.9451, 35.6)]

SRC = Path(__file__).resolve().parents[1] / "primitives" / "connex-hydrogel.toml"


def test_default_profile_numbers(profile):
    assert profile.name == "connex-hydrogel"
    assert "connex-hydrogel" in bundled_profiles()
    assert profile.linear.layer_dry == 0.813 and profile.linear.layer_wet == 1.245
    assert profile.linear.step == pytest.approx(0.432)
    assert profile.linear.max_strain == 0.30
    assert profile.printer.xy_resolution == pytest.approx(25.4 / 300, rel=1e-3)
    assert profile.printer.z_resolution == pytest.approx(0.030)
    assert profile.materials["rigid"].youngs_modulus == 2000 and profile.materials["rigid"].poisson_ratio == 0.4
    exp = profile.materials["expanding"]
    assert (exp.youngs_modulus, exp.youngs_modulus_swollen, exp.poisson_ratio) == (40, 5, 0.5)
    assert exp.swelling_volume_ratio == 2.0
    assert set(profile.materials) == {"rigid", "expanding"}
    for m in profile.materials.values():
        assert re.fullmatch(r"#[0-9a-f]{6}", m.color) and m.density > 0 and m.printer_material


@pytest.mark.parametrize("column,idx", [("expected", 1), ("real", 2)])
def test_table1_reproduced_at_all_points(profile, column, idx):
    for row in TABLE1:
        d_mm = row[0] * INCH_MM
        assert profile.fold_angle(d_mm, column) == pytest.approx(row[idx], abs=1e-9)
        assert profile.fold_distance(row[idx], column) == pytest.approx(d_mm, abs=1e-9)


@pytest.mark.parametrize("column", ["expected", "real"])
def test_table1_inverse_and_monotone(profile, column):
    lo, hi = profile.fold_distance_range()
    d = np.linspace(lo, hi, 2001)
    a = np.array([profile.fold_angle(x, column) for x in d])
    assert np.all(np.diff(a) < 0), "wider gaps must fold further (smaller angle between bars)"
    amin, amax = profile.fold_range(column)
    for ang in np.linspace(amin, amax, 97):
        g = profile.fold_distance(ang, column)
        assert lo - 1e-12 <= g <= hi + 1e-12
        assert abs(profile.fold_angle(g, column) - ang) < 0.1
        assert abs(profile.fold_angle(g, column) - ang) < 1e-8  # in fact exact


def test_calibration_range_errors_name_the_range(profile):
    with pytest.raises(CalibrationRangeError, match=r"angle_deg=150.*95\.\.120"):
        profile.fold_distance(150)
    with pytest.raises(CalibrationRangeError, match=r"angle_deg=130.*expected column.*101\.\.128"):
        profile.fold_distance(130, column="expected")
    with pytest.raises(CalibrationRangeError, match=r"distance_mm=0\.5.*1\.3462\.\.2\.0828"):
        profile.fold_angle(0.5)
    with pytest.raises(ParameterError, match="column"):
        profile.fold_angle(1.5, column="measured")
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ParameterError, match="distance_mm"):
            profile.fold_angle(bad)
    for bad in (0.0, 180.0, 200.0, -5.0, math.nan):
        with pytest.raises(ParameterError, match="angle_deg"):
            profile.fold_distance(bad, extrapolate=True)


@pytest.mark.parametrize("column", ["expected", "real"])
def test_extrapolation_continuous_monotone_and_geometric(profile, column):
    lo, hi = profile.fold_distance_range()
    # continuity at both ends of the table
    for end in (lo, hi):
        inside = profile.fold_angle(end, column)
        for eps in (1e-7, -1e-7):
            x = end + eps
            if profile.is_calibrated_distance(x) and lo < x < hi:
                continue
            assert profile.fold_angle(x, column, extrapolate=True) == pytest.approx(inside, abs=1e-4)
    d = np.concatenate([np.linspace(0.05, lo, 50), np.linspace(hi, 3.5, 50)])
    a = np.array([profile.fold_angle(x, column, extrapolate=True) for x in d])
    assert np.all(np.diff(a[:50]) < 0) and np.all(np.diff(a[50:]) < 0)
    # outside the table the fold is linear in the gap (arc hinge, fixed correction)
    fold = 180 - a[:50]
    assert np.allclose(fold / d[:50], fold[0] / d[0], rtol=1e-9)
    # the inverse agrees beyond the table too
    for ang in (170.0, 150.0, 130.0, 60.0):
        g = profile.fold_distance(ang, column, extrapolate=True)
        assert profile.fold_angle(g, column, extrapolate=True) == pytest.approx(ang, abs=1e-9)


def test_nominal_geometry_reproduces_expected_column(profile):
    """The arc-hinge model fold = K g / (D/2) with the calibration joint's stoppers gives the paper's
    'expected' angles to within the table's rounding (about half a degree)."""
    k, c = profile.fold.gaps, profile.fold.stopper_diameter / 2
    for d_in, expected, _ in TABLE1:
        model = 180 - math.degrees(k * d_in * INCH_MM / c)
        assert abs(model - expected) < 0.7


def test_table2_kinetics_fit(profile):
    kin = profile.kinetics
    t = np.array([r[0] for r in TABLE2])
    a = np.array([r[1] for r in TABLE2])
    pred = kin.fold_at(t)
    rms = float(np.sqrt(np.mean((pred - a) ** 2)))
    assert rms < 2.0
    assert rms == pytest.approx(kin.rms, abs=1e-9)
    assert kin.tau > 0 and 0 <= kin.t0 < t[0]
    assert profile.fold_fraction(0.0) == 0.0
    f = profile.fold_fraction(np.linspace(0, 60, 200))
    assert np.all(np.diff(f) >= 0) and f[-1] < 1 and f[-1] > 0.99
    assert kin.fraction(kin.time_at(0.5)) == pytest.approx(0.5)
    with pytest.raises(ParameterError, match="fraction"):
        kin.time_at(1.0)


def test_timoshenko_known_values(profile):
    # k h / de = 3/2 at m = n = 1 (DESIGN.md): check with a fake equal-modulus evaluation
    de = profile.free_swelling_strain
    # one swelling model: the volume ratio of the linear stack's bonded layer, J = t_wet / t_dry
    assert de == pytest.approx((1.245 / 0.813) ** (1 / 3) - 1)
    e_rigid = profile.materials["rigid"].youngs_modulus
    n = profile.expanding_modulus() / e_rigid
    # maximum of k h / de over m is 3/2 at m = n^-1/2
    m = n ** -0.5
    t2 = 0.1
    k = profile.timoshenko_curvature(m * t2, t2)
    assert k * (m * t2 + t2) / de == pytest.approx(1.5, rel=1e-9)
    ms = np.geomspace(m / 10, m * 10, 401)
    vals = np.asarray(profile.timoshenko_curvature(ms * t2, t2)) * (ms * t2 + t2) / de
    assert vals.max() <= 1.5 + 1e-12


def test_user_profile_file(tmp_path):
    text = SRC.read_text().replace('name = "connex-hydrogel"', 'name = "my-resin"').replace(
        "max_strain = 0.30", "max_strain = 0.25")
    p = tmp_path / "my-resin.toml"
    p.write_text(text)
    prof = load_profile(p)
    assert prof.name == "my-resin" and prof.linear.max_strain == 0.25
    assert load_profile(str(p)).name == "my-resin"


def _broken(tmp_path, old, new):
    text = SRC.read_text()
    assert old in text, old
    p = tmp_path / "broken.toml"
    p.write_text(text.replace(old, new, 1))
    return p


@pytest.mark.parametrize(
    "old,new,pattern",
    [
        ("max_strain = 0.30", "max_strain = -0.3", r"linear\.max_strain.*out of range"),
        ("max_strain = 0.30", "max_strain = nan", r"linear\.max_strain.*finite"),
        ("max_strain = 0.30", 'max_strain = "thirty"', r"linear\.max_strain.*must be a number"),
        ("layer_thickness_wet_mm = 1.245", "layer_thickness_wet_mm = 0.5", r"layer_thickness_wet_mm.*only swells"),
        ("xy_resolution_mm = 0.0847", "", r"printer\.xy_resolution_mm.*missing"),
        ('color = "#1f1f1f"', 'color = "black"', r"materials\.rigid\.color.*hex"),
        ("[0.069, 113.0, 105.0],", "[0.069, 113.0, 125.0],", r"fold\.table.*real angle must strictly decrease"),
        ("[0.069, 113.0, 105.0],", "[0.069, 113.0],", r"fold\.table\[\d\].*row of 3"),
        ("strip_rigid_mm = 0.17", "strip_rigid_mm = 0.01", r"fold\.strip_rigid_mm.*below the printer resolution"),
        ("gaps = 1 ", "gaps = 0 ", r"fold\.gaps.*1\.\.20"),
        ('rule = "half-circumference"', 'rule = "quarter"', r"ring\.rule"),
        ("[materials.expanding]", "[materials.soft]", r"materials\.expanding.*missing"),
        ("final_fold_deg = 60.0", "final_fold_deg = 30.0", r"kinetics\.table.*final_fold_deg"),
    ],
)
def test_malformed_profile_names_key(tmp_path, old, new, pattern):
    with pytest.raises(ProfileError, match=pattern):
        load_profile(_broken(tmp_path, old, new))


def test_unknown_and_unreadable_profiles(tmp_path):
    with pytest.raises(ProfileError, match=r"unknown profile 'nope'.*connex-hydrogel"):
        load_profile("nope")
    with pytest.raises(ProfileError, match="not found"):
        load_profile(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [unclosed\n")
    with pytest.raises(ProfileError, match="not valid TOML"):
        load_profile(bad)
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ProfileError):
        load_profile(binary)


def test_summary_is_json_ready(profile):
    import json

    s = json.loads(json.dumps(profile.summary()))
    assert s["fold"]["real_angle_range_deg"] == [95.0, 120.0]
    assert len(s["fold"]["table_mm"]) == 7


# ---- issue 12 items 6 and 7: strict keys, units, dpi, paths ------------------------------------------


@pytest.mark.parametrize(
    "old,new,key,valid",
    [
        ("max_strain = 0.30", "max_strian = 0.30", "linear.max_strian", "max_strain"),
        ("dpi = 300 ", "dpi = 300\ndpj = 1 ", "printer.dpj", "xy_resolution_mm"),
        ("format = 1", "format = 1\ncolour = 2", "colour", "description"),
        ("poisson_ratio = 0.4 ", "poisson_ratio = 0.4\npoison_ratio = 0.4 ", "materials.rigid.poison_ratio",
         "poisson_ratio"),
    ],
)
def test_unknown_key_is_refused_naming_it_and_the_valid_keys(tmp_path, old, new, key, valid):
    with pytest.raises(ProfileError, match=rf"{re.escape(key)}: unknown key.*valid keys.*{valid}"):
        load_profile(_broken(tmp_path, old, new))


def test_unknown_key_suggests_the_nearest():
    from evocad.profile import Profile
    import tomllib

    raw = tomllib.loads(SRC.read_text())
    raw["linear"]["max_strian"] = raw["linear"].pop("max_strain")
    with pytest.raises(ProfileError, match=r"did you mean 'max_strain'"):
        Profile.from_dict(raw)


def test_inch_table_holding_millimetres_is_refused(tmp_path):
    text = SRC.read_text()
    rows = "\n".join(f"  [{d * INCH_MM:.4f}, {e}, {r}]," for d, e, r in TABLE1)
    start, end = text.index("table = [\n  [0.082"), text.index("]\n\n[kinetics]")
    p = tmp_path / "mm_as_inch.toml"
    p.write_text(text[:start] + "table = [\n" + rows + "\n" + text[end:])
    with pytest.raises(ProfileError, match=r"fold\.table.*look like millimetres.*table_units = \"mm\""):
        load_profile(p)
    # the same numbers marked as millimetres load, and give the same calibration as the inch table
    p.write_text(p.read_text().replace('table_units = "inch"', 'table_units = "mm"'))
    prof = load_profile(p)
    assert prof.fold_distance_range() == pytest.approx(load_profile().fold_distance_range(), abs=1e-4)


@pytest.mark.parametrize("dpi", ["600", "290"])
def test_dpi_inconsistent_with_resolution_is_refused(tmp_path, dpi):
    with pytest.raises(ProfileError, match=r"printer\.dpi.*xy_resolution_mm"):
        load_profile(_broken(tmp_path, "dpi = 300 ", f"dpi = {dpi} "))


def test_dpi_within_two_percent_is_accepted(tmp_path):
    assert load_profile(_broken(tmp_path, "dpi = 300 ", "dpi = 302 ")).printer.dpi == 302


def test_non_toml_path_refused_without_reading(tmp_path, monkeypatch):
    import pathlib

    reads = []
    real = pathlib.Path.read_text
    monkeypatch.setattr(pathlib.Path, "read_text", lambda self, *a, **k: reads.append(self) or real(self, *a, **k))
    with pytest.raises(ProfileError, match=r"end in '\.toml'") as exc:
        load_profile("/etc/passwd")
    assert reads == []
    assert "root" not in str(exc.value)
    secret = tmp_path / "notes.txt"
    secret.write_text("password = hunter2\n")
    with pytest.raises(ProfileError, match=r"end in '\.toml'"):
        load_profile(secret)
    assert reads == []


def test_errors_never_echo_file_content(tmp_path):
    passwd = tmp_path / "passwd.toml"
    lines = ["root:x:0:0:root:/root:/bin/bash", "daemon:x:1:1:daemon:/usr/sbin:/usr/sbin/nologin",
             "alice:secret-hash:1000:1000::/home/alice:/bin/sh"]
    passwd.write_text("\n".join(lines) + "\n")
    with pytest.raises(ProfileError) as exc:
        load_profile(passwd)
    msg = str(exc.value)
    for line in lines:
        for field in line.split(":"):
            if len(field) > 3:
                assert field not in msg.replace(str(tmp_path), ""), (field, msg)
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe secret-bytes")
    with pytest.raises(ProfileError) as exc:
        load_profile(binary)
    assert "secret" not in str(exc.value).replace(str(tmp_path), "")


def test_design_path_not_toml_refused_without_reading(tmp_path):
    from evocad import DesignError, load_design

    with pytest.raises(DesignError, match=r"end in '\.toml'") as exc:
        load_design("/etc/passwd")
    assert "root" not in str(exc.value)


# ---- public, vectorized calibration methods ---------------------------------------------------------


@pytest.mark.parametrize("column", ["real", "expected"])
def test_calibration_methods_are_vectorized_and_match_scalars(profile, column):
    lo, hi = profile.fold_distance_range()
    g = np.concatenate([np.linspace(lo, hi, 37), [0.3 * lo, 0.9 * lo, 1.1 * hi, 1.5 * hi]])
    off = profile.fold_offset(g, column)
    assert isinstance(off, np.ndarray) and off.shape == g.shape
    assert np.array_equal(off, [profile.fold_offset(float(x), column) for x in g])
    ang = profile.fold_angle(g, column, extrapolate=True)
    assert np.allclose(ang, [profile.fold_angle(float(x), column, extrapolate=True) for x in g], atol=0, rtol=1e-15)
    back = profile.fold_distance(ang, column, extrapolate=True)
    assert np.allclose(back, g, atol=1e-11, rtol=0)  # the inverse round-trips, inside and beyond the table
    assert np.allclose(back, [profile.fold_distance(float(a), column, extrapolate=True) for a in ang], atol=1e-14)
    grid = profile.fold_offset(g.reshape(-1, 1), column)
    assert grid.shape == (len(g), 1)
    off_lo, off_hi = profile.fold_offset_limits(column)
    assert profile.fold_offset(0.5 * lo, column) == off_lo and profile.fold_offset(2 * hi, column) == off_hi
    assert profile.fold_offset(lo, column) == pytest.approx(off_lo, abs=1e-12)
    assert profile.fold_offset(hi, column) == pytest.approx(off_hi, abs=1e-12)


def test_vectorized_calibration_refuses_out_of_range_elements(profile):
    lo, hi = profile.fold_distance_range()
    with pytest.raises(CalibrationRangeError, match="distance_mm"):
        profile.fold_angle(np.array([lo, 2 * hi]))
    with pytest.raises(ParameterError, match="angle_deg"):
        profile.fold_distance(np.array([100.0, 190.0]), extrapolate=True)
    with pytest.raises(ParameterError, match="distance_mm"):
        profile.fold_offset(np.array([lo, np.nan]))
