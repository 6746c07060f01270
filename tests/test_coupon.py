"""Calibration coupons: the hexagon closes at its calibrated angles; the strip covers Table 1."""

import math

import numpy as np
import pytest

from evocad import ParameterError
from evocad.coupon import fold_strip_coupon, hexagon_coupon

from _geomcheck import assert_bodies_ok


def _interior_angles(v):
    out = []
    for a, b, c in zip(v, v[1:], v[2:]):
        u, w = a - b, c - b
        out.append(math.degrees(math.acos(np.dot(u, w) / np.linalg.norm(u) / np.linalg.norm(w))))
    return np.array(out)


def test_hexagon_closes(profile):
    c = hexagon_coupon()
    joints = c.joints
    assert len(joints) == 5 and all(j is joints[0] for j in joints)
    assert joints[0].calibrated
    assert abs(joints[0].stop_angle - 120) < 0.7
    # the coupon prints the calibration joint: the profile's stoppers, the table's distance on the grid
    assert joints[0].stopper_diameter == profile.fold.stopper_diameter
    row = c.measurement_sheet()[0]
    assert row["predicted_angle_deg"] == pytest.approx(row["table_real_deg"], abs=1e-9)
    v = c.vertices(1.0)
    sides = np.linalg.norm(np.diff(v, axis=0), axis=1)
    assert np.allclose(sides[:-1], 20.0, atol=1e-9), "corner-to-corner sides are the design side"
    assert sides[-1] == pytest.approx(15.0, abs=1e-9)
    assert np.allclose(_interior_angles(v), joints[0].stop_angle, atol=1e-9)
    assert np.allclose(v[:, 2], 0, atol=1e-9), "the hexagon folds in the print plane"
    # the free end comes back near the first corner without touching it
    gap = c.closing_gap(1.0)
    assert 2.0 < gap < 8.0
    assert c.closing_gap(0.0) > 50  # printed straight
    # printed flat and straight along +X
    flat = c.vertices(0.0)
    assert np.allclose(flat[:, 1:], 0, atol=1e-12)


def test_hexagon_geometry_valid():
    c = hexagon_coupon()
    a = c.assembly()
    cnt = a.count()
    assert cnt["instances"] == 11
    assert cnt["parts"] == 4, "one joint prototype and three bar prototypes (first, inner, last)"
    bodies = a.bodies()
    assert_bodies_ok(bodies)
    # the activated (folded) coupon does not self-intersect either
    assert_bodies_ok(c.chain.bodies(1.0))


def test_strip_coupon(profile):
    c = fold_strip_coupon()
    sheet = c.measurement_sheet()
    gaps = [r["gap_mm"] for r in sheet]
    assert len(set(gaps)) == len(gaps) >= 5, "Table 1 rows closer than a voxel print as one joint"
    assert all(r["calibrated"] for r in sheet)
    lo, hi = profile.fold_distance_range()
    res = profile.printer.xy_resolution
    for r in sheet:
        assert lo <= r["gap_mm"] <= hi
        assert r["gap_mm"] / res == pytest.approx(round(r["gap_mm"] / res))
        assert r["predicted_angle_deg"] == pytest.approx(r["table_real_deg"], abs=1e-9)
    dirs = [r["direction"] for r in sheet]
    assert dirs == [(-1) ** k for k in range(len(sheet))]
    assert_bodies_ok(c.chain.bodies(1.0))
    custom = fold_strip_coupon([1.5, 1.8, 1.51])
    res = profile.printer.xy_resolution
    assert [r["gap_mm"] for r in custom.measurement_sheet()] == pytest.approx([18 * res, 21 * res])
    with pytest.raises(ParameterError, match="distances_mm"):
        fold_strip_coupon([])
    with pytest.raises(ParameterError, match=r"distances_mm\[1\]"):
        fold_strip_coupon([1.5, -1])
    with pytest.raises(ParameterError, match="side"):
        hexagon_coupon(side=3.0)
