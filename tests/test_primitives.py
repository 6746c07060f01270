"""Primitives: valid exact solids, correct predictions, printable parameters, clear errors."""

import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

from evocad import (
    Bar,
    CalibrationRangeError,
    CrossNode,
    FoldJoint,
    LinearStretch,
    ParameterError,
    ResolutionError,
    RingCannotOpenError,
    RingStretch,
    StretchLimitError,
)
from evocad.geometry import min_distance
from evocad.primitives import FoldParams, RingParams

from _geomcheck import assert_bodies_ok


# ----------------------------------------------------------------------------------------- bar & node

def test_bar_and_node(profile):
    b = Bar(12.5)
    (body,) = b.bodies()
    assert body.material == "rigid" and body.name == "bar"
    assert body.shape.volume == pytest.approx(math.pi * 1.0**2 * 12.5, rel=1e-9)
    assert Bar(12.5).prototype() is b.prototype(), "identical parameters share one prototype"
    n = CrossNode()
    assert_bodies_ok(n.bodies())
    assert len(n.arms) == 4
    bb = n.bodies()[0].shape.bounding_box()
    assert bb.max.X == pytest.approx(n.arm_length) and bb.min.Y == pytest.approx(-n.arm_length)
    assert bb.max.Z == pytest.approx(profile.bar.diameter / 2)
    elbow = CrossNode(arms=(0, 135))
    assert_bodies_ok(elbow.bodies())
    with pytest.raises(ParameterError, match="arms"):
        CrossNode(arms=(0, 5))
    with pytest.raises(ParameterError, match="arm_length"):
        CrossNode(arm_length=1.0)


@pytest.mark.parametrize("bad", [0, -1.0, math.nan, math.inf, "ten"])
def test_bar_bad_length(bad):
    with pytest.raises(ParameterError, match="length"):
        Bar(bad)


def test_bar_below_resolution():
    with pytest.raises(ResolutionError, match=r"length=0\.05.*>= 0\.0847"):
        Bar(0.05)
    with pytest.raises(ResolutionError, match="diameter"):
        Bar(10, diameter=0.01)


# ---------------------------------------------------------------------------------------------- linear

def test_linear_paper_numbers(profile):
    s = LinearStretch.for_extension(2.6)
    assert s.layers == 6 and s.extension == pytest.approx(6 * 0.432)
    assert s.strain <= 0.30 + 1e-12
    assert s.activated_length - s.printed_length == pytest.approx(s.extension)
    assert s.rigid_thickness / profile.printer.xy_resolution == pytest.approx(round(s.rigid_thickness / profile.printer.xy_resolution))
    bodies = s.bodies()
    assert len(bodies) == 2 * 6 + 1
    assert sum(b.material == "expanding" for b in bodies) == 6
    assert_bodies_ok(bodies)
    # disks share one prototype solid: 13 bodies, 2 distinct solids
    assert len({id(b.solid) for b in bodies}) == 2
    bb = [b.shape.bounding_box() for b in bodies]
    assert max(x.max.X for x in bb) == pytest.approx(s.printed_length)


@given(st.floats(min_value=0.22, max_value=25.0))
def test_linear_sweep(profile, ext):
    s = LinearStretch.for_extension(ext)
    assert abs(s.extension - ext) <= profile.linear.step / 2 + 1e-12
    assert s.strain <= profile.linear.max_strain + 1e-12
    assert s.rigid_thickness >= profile.resolution
    if s.layers <= 4:
        assert_bodies_ok(s.bodies())


def test_linear_limits():
    with pytest.raises(StretchLimitError, match=r"strain=0\.4.*30%.*RingStretch"):
        LinearStretch.for_extension(2.0, strain=0.4)
    with pytest.raises(StretchLimitError, match=r"extension=5.*only 6 mm.*RingStretch"):
        LinearStretch.for_extension(5.0, max_length=6.0)
    with pytest.raises(StretchLimitError, match=r"rigid_thickness.*strain.*30%.*RingStretch"):
        LinearStretch(6, 0.1)
    with pytest.raises(ParameterError, match=r"extension=0\.1.*>= 0\.216"):
        LinearStretch.for_extension(0.1)
    for bad in (0.0, -2.0, math.nan):
        with pytest.raises(ParameterError, match="extension"):
            LinearStretch.for_extension(bad)
    with pytest.raises(ParameterError, match="layers"):
        LinearStretch(0, 0.5)
    with pytest.raises(ResolutionError, match="rigid_thickness"):
        LinearStretch(1, 0.02)


# ------------------------------------------------------------------------------------------------ ring

def test_ring_half_circumference_rule(profile):
    r = RingStretch.for_extension(8.0)
    assert r.extension == pytest.approx((math.pi - 2) * r.radius)
    assert r.activated_length == pytest.approx(math.pi * r.radius + r.thickness)
    assert r.printed_length == pytest.approx(2 * r.radius + r.thickness)
    assert abs(r.extension - 8.0) <= (math.pi - 2) * profile.printer.xy_resolution / 4 + 1e-9
    assert r.opening_ratio >= 1.0
    # the chosen bilayer really opens the ring: Timoshenko curvature (one swelling model) >= 1/R
    from evocad.physics.swelling import swelling

    sw = swelling(profile)
    assert sw.bilayer_curvature(r.t_expanding, r.t_rigid) >= 1 / r.radius
    bodies = r.bodies()
    assert {b.material for b in bodies} == {"rigid", "expanding"}
    assert_bodies_ok(bodies)
    boxes = [b.shape.bounding_box() for b in bodies]
    assert min(bb.min.X for bb in boxes) == pytest.approx(0, abs=1e-5)
    assert max(bb.max.X for bb in boxes) == pytest.approx(r.printed_length, abs=1e-5)
    # pin-like ends: each half ring hangs from both tabs by a slender expanding neck, nothing else
    from evocad.geometry import min_distance

    by = {b.name: b.shape for b in bodies}
    touching = {n: {m for m in by if m != n and min_distance(by[n], by[m]) < 1e-7} for n in by}
    assert touching["tab_a"] == {"neck_a_upper", "neck_a_lower"} and touching["tab_b"] == {"neck_b_upper", "neck_b_lower"}
    for side in ("upper", "lower"):
        assert {f"neck_a_{side}", f"neck_b_{side}", f"ring_expanding_{side}"} <= touching[f"ring_rigid_{side}"]
        assert not touching[f"ring_rigid_{side}"] & {"tab_a", "tab_b"}
    assert all(by[n].volume > 0 for n in by)


@given(st.floats(min_value=3.8, max_value=30.0))
def test_ring_sweep(profile, ext):
    r = RingStretch.for_extension(ext)
    assert abs(r.extension - ext) <= (math.pi - 2) * profile.printer.xy_resolution / 4 + 1e-9
    assert r.opening_ratio >= 1.0
    assert r.t_rigid >= profile.resolution and r.t_expanding >= profile.resolution
    assert_bodies_ok(r.bodies())


def test_ring_refuses_rings_that_cannot_open(profile):
    rmin = RingStretch.min_radius(profile)
    with pytest.raises(RingCannotOpenError, match=r"extension=1.*at least 3\.77"):
        RingStretch.for_extension(1.0)
    with pytest.raises(RingCannotOpenError, match="radius"):
        RingStretch(rmin * 0.9)
    # layers too thin/stiff to bend the ring open
    with pytest.raises(RingCannotOpenError, match=r"bend only to"):
        RingStretch(6.0, t_expanding=0.0847, t_rigid=1.0)
    for bad in (0, -3, math.nan):
        with pytest.raises(ParameterError, match="extension"):
            RingStretch.for_extension(bad)


# ------------------------------------------------------------------------------------------------ fold

def _stoppers(bodies):
    return [b for b in bodies if b.name.startswith("stopper_")]


def test_fold_calibrated_joint(profile):
    j = FoldJoint.for_angle(109, plane_rotation=30, direction=1)
    assert j.calibrated
    assert abs(j.stop_angle - 109) < 0.8
    assert j.gap / profile.printer.xy_resolution == pytest.approx(round(j.gap / profile.printer.xy_resolution))
    assert j.stopper_diameter / profile.printer.xy_resolution == pytest.approx(
        round(j.stopper_diameter / profile.printer.xy_resolution))
    # closed form: fold = K g / (D/2 - delta)
    assert j.stop_fold == pytest.approx(math.degrees(j.gaps * j.gap / (j.stopper_diameter / 2 - j.offset)))
    bodies = j.bodies()
    assert_bodies_ok(bodies)
    mats = {b.name: b.material for b in bodies}
    assert mats["hinge_expanding_1"] == "expanding" and mats["hinge_rigid_1"] == "rigid"


def test_fold_calibrated_joint_reads_table_at_table_points(profile):
    # the calibration joint (D0, K0) at a table distance stops exactly at the table's real angle
    for d_in, _, real in [(0.082, 101, 95), (0.065, 117, 109), (0.053, 128, 120)]:
        j = FoldJoint(d_in * 25.4, profile.fold.stopper_diameter)
        assert j.stop_angle == pytest.approx(real, abs=1e-9)
        je = FoldJoint(d_in * 25.4, profile.fold.stopper_diameter, column="expected")
        assert je.stop_angle == pytest.approx(_, abs=1e-9)


def _posed_stop_angle(j):
    """Bisect the posed geometry for the angle where neighbouring stoppers start to touch."""
    def gap(angle):
        st = _stoppers(j.posed(angle))
        return min(min_distance(a.shape, b.shape) for a, b in zip(st, st[1:]))

    lo, hi = j.stop_angle, 180.0  # touching at lo, apart at hi
    for _ in range(40):
        mid = (lo + hi) / 2
        if gap(mid) <= 1e-7:
            lo = mid
        else:
            hi = mid
    return lo, gap


def test_fold_posed_geometry_stops_at_stop_angle():
    j = FoldJoint.for_angle(109)
    st = _stoppers(j.posed(j.stop_angle))
    assert min_distance(st[0].shape, st[1].shape) <= 0.01
    st1 = _stoppers(j.posed(j.stop_angle + 1.0))
    assert min_distance(st1[0].shape, st1[1].shape) > 0.0
    found, _ = _posed_stop_angle(j)
    assert abs(found - j.stop_angle) < 0.5
    assert abs(found - j.stop_angle) < 1e-4  # closed form is exact for the posed geometry
    assert_bodies_ok(j.posed(j.stop_angle))
    # the bars end at the stop angle: angle between the bars' outward axes
    from evocad.model import location_matrix

    bars = {b.name: b for b in j.posed(j.stop_angle)}
    xa = location_matrix(bars["bar_a"].location)[:3, 0]
    xb = location_matrix(bars["bar_b"].location)[:3, 0]
    between = math.degrees(math.acos(np.clip(np.dot(-xa, xb), -1, 1)))
    assert between == pytest.approx(j.stop_angle, abs=1e-9)


@given(
    angle=st.floats(min_value=25.0, max_value=176.0),
    rot=st.floats(min_value=-180.0, max_value=180.0),
    direction=st.sampled_from([1, -1]),
)
def test_fold_sweep(profile, angle, rot, direction):
    j = FoldJoint.for_angle(angle, plane_rotation=rot, direction=direction, extrapolate=True)
    assert abs(j.stop_angle - angle) < 1.5
    assert j.gap >= profile.resolution
    assert j.calibrated == (profile.is_calibrated_distance(j.gap))
    assert_bodies_ok(j.bodies())
    posed = j.posed(j.stop_angle)
    assert_bodies_ok(posed)
    st_ = _stoppers(posed)
    assert min(min_distance(a.shape, b.shape) for a, b in zip(st_, st_[1:])) <= 0.01
    # the fold goes toward the joint's fold normal
    n = np.array(j.fold_normal)
    far = [b for b in posed if b.name == "bar_b"][0].shape.center()
    assert np.dot(np.array([far.X, far.Y, far.Z]), n) > 0


def test_fold_angle_quantization_is_fine():
    """Gap and stopper diameter on the printer grid still hit the request closely (typical < 0.1 deg)."""
    req = np.linspace(95, 120, 26)
    joints = [FoldJoint.for_angle(a) for a in req]
    err = np.array([j.stop_angle - a for j, a in zip(joints, req)])
    assert np.abs(err).max() < 0.8 and np.median(np.abs(err)) < 0.25
    # calibrated joints stay near the calibrated stoppers (within 0.7 mm of 3.0 mm)
    assert max(abs(j.stopper_diameter - 3.0) for j in joints) < 0.7
    req = np.linspace(40, 177, 80)
    err = np.array([FoldJoint.for_angle(a, extrapolate=True).stop_angle - a for a in req])
    assert np.abs(err).max() < 1.2 and np.median(np.abs(err)) < 0.1


def test_fold_direction_and_plane_rotation_share_prototype():
    a = FoldJoint.for_angle(150, plane_rotation=30, direction=1, extrapolate=True)
    b = FoldJoint.for_angle(150, plane_rotation=-150, direction=-1, extrapolate=True)
    c = FoldJoint.for_angle(150, plane_rotation=0, direction=-1, extrapolate=True)
    assert a.prototype() is b.prototype() is c.prototype()
    assert a == b and a != c
    assert np.allclose(a.fold_normal, b.fold_normal)
    assert np.allclose(c.fold_normal, (0, 0, -1), atol=1e-12)
    assert np.allclose(FoldJoint.for_angle(150, plane_rotation=90, extrapolate=True).fold_normal, (0, 1, 0), atol=1e-12)


def test_fold_vertex_distance_symmetric():
    j = FoldJoint.for_angle(120)
    u = j.stop_fold
    t = j.vertex_distance(u)
    end = j.end_transform(u)
    p_end = end[:3, :3] @ np.array([j.length, 0, 0]) + end[:3, 3]
    vertex = np.array([t, 0, 0])
    assert np.linalg.norm(p_end - vertex) == pytest.approx(t, rel=1e-12)
    assert j.vertex_distance(0.0) == pytest.approx(j.length / 2)
    assert t > j.length / 2


def test_fold_printed_bent():
    j = FoldJoint.for_angle(100, printed_fold=30.0, extrapolate=True)
    assert j.printed_angle == pytest.approx(150)
    assert j.activation_fold == pytest.approx(j.stop_fold - 30)
    assert_bodies_ok(j.bodies())
    with pytest.raises(ParameterError, match="printed_fold"):
        FoldJoint(j.gap, j.stopper_diameter, printed_fold=j.stop_fold + 1)


def test_fold_kinetics(profile):
    j = FoldJoint.for_angle(120)
    assert j.angle_at(0) == 180
    assert j.fold_at(1e6) == pytest.approx(j.stop_fold)
    t = np.linspace(0, 30, 31)
    assert np.all(np.diff([j.fold_at(x) for x in t]) >= 0)


def test_fold_errors(profile):
    with pytest.raises(CalibrationRangeError, match=r"angle=150.*95\.\.120.*extrapolate=True"):
        FoldJoint.for_angle(150)
    with pytest.raises(CalibrationRangeError, match=r"angle=60"):
        FoldJoint.for_angle(60)
    for bad in (0.0, -10.0, 180.0, 200.0, math.nan):
        with pytest.raises(ParameterError, match="angle"):
            FoldJoint.for_angle(bad, extrapolate=True)
    with pytest.raises(ParameterError, match="direction"):
        FoldJoint.for_angle(110, direction=0)
    with pytest.raises(ParameterError, match="plane_rotation"):
        FoldJoint.for_angle(110, plane_rotation=math.nan)
    with pytest.raises(ResolutionError, match=r"gap=0\.02.*>= 0\.0847"):
        FoldJoint(0.02)
    with pytest.raises(ParameterError, match="stopper_diameter"):
        FoldJoint(1.5, stopper_diameter=2.0)
    with pytest.raises(ParameterError, match=r"gap=.*at most 170"):
        FoldJoint(5.0, stopper_diameter=3.0)
    j = FoldJoint.for_angle(110)
    with pytest.raises(ParameterError, match="angle_deg"):
        j.posed(j.stop_angle - 5)
    with pytest.raises(AttributeError, match="immutable"):
        j.gap = 1.0  # type: ignore[misc]


def test_uncalibrated_marked():
    j = FoldJoint.for_angle(165, extrapolate=True)
    assert not j.calibrated
    assert "uncalibrated" in repr(j)
    assert j.describe()["calibrated"] is False


def test_for_angle_refuses_what_no_joint_can_do_instead_of_building_another_angle():
    from evocad import FoldJoint, ParameterError

    with pytest.raises(ParameterError, match="fold of 175 degrees"):
        FoldJoint.for_angle(5, extrapolate=True)  # used to return a joint that stops at 10 deg, silently
    j = FoldJoint.for_angle(12, extrapolate=True)
    assert abs(j.stop_angle - 12) <= 1.5


def test_ring_for_an_absurd_extension_is_refused():
    from evocad import ParameterError, RingStretch

    with pytest.raises(ParameterError, match="printer tray"):
        RingStretch.for_extension(1e9)  # used to give an 876 km ring that failed later


# ---- printable margins: stopper levers and partial rings -------------------------------------------------


@pytest.mark.parametrize("psi", [0.0, 72.0, 250.0])
def test_lever_joint_is_valid_and_stops_where_it_claims(profile, psi):
    from evocad.primitives.lever import lever_in_plane_extent, LeverGeometry

    j = FoldJoint.for_angle(175.0, plane_rotation=psi, profile=profile, extrapolate=True, margins=True)
    plain = FoldJoint.for_angle(175.0, plane_rotation=psi, profile=profile, extrapolate=True)
    res = profile.printer.xy_resolution
    assert j.lever > profile.fold.stopper_diameter / 2 and plain.lever == 0.0
    assert round(j.gap / res) >= 3 * round(plain.gap / res)  # a wider gap for the same fold ...
    assert abs(j.stop_angle - 175.0) <= abs(plain.stop_angle - 175.0) + 0.1  # ... at the same angle
    assert j.contact_radius == pytest.approx(j.lever - j.offset)
    assert j.stop_fold == pytest.approx(math.degrees(j.gap / j.contact_radius))
    assert not j.calibrated
    bodies = j.bodies()
    assert_bodies_ok(bodies)
    vol = {m: sum(b.volume for b in bodies if b.material == m) for m in ("rigid", "expanding")}
    assert vol["rigid"] > 0 and vol["expanding"] > 0
    # the levers stay within the print-plane room the layout leaves for the largest stopper disk
    y, z = lever_in_plane_extent(LeverGeometry(j.lever, j.lever_offset, j.bar_diameter), j.effective_plane_rotation)
    assert y <= profile.fold.max_stopper_diameter / 2 + 1e-9
    # the posed B-rep: the lever tips touch exactly at the claimed stop and are apart before it
    st = _stoppers(j.posed(j.stop_angle))
    assert min_distance(st[0].shape, st[1].shape) <= 1e-6
    st = _stoppers(j.posed(j.stop_angle + 0.2))
    assert min_distance(st[0].shape, st[1].shape) > 1e-3
    assert_bodies_ok(j.posed(j.stop_angle))
    # the layout parameters round-trip
    again = FoldJoint.from_params(FoldParams.from_dict(j.to_params().to_dict()), plane_rotation=psi, profile=profile)
    assert again.lever == j.lever and again.lever_offset == j.lever_offset and again.stop_fold == j.stop_fold


def test_lever_leans_lie_on_the_printer_grid_inside_the_reach(profile):
    """The lean is whole XY voxels (the printer cannot place a rib finer, and nearby planes share one
    prototype), nearest zero, and the leaned rib stays inside the room the layout leaves."""
    from evocad.primitives.lever import LeverGeometry, lever_in_plane_extent, lever_reach, lever_tip_offset, max_lever_height

    res = profile.printer.xy_resolution
    a_lim, z_lim, _ = lever_reach(profile)
    leans = set()
    for psi in np.linspace(-89.0, 89.0, 179):
        h = max_lever_height(float(psi), profile)
        if h <= profile.fold.stopper_diameter / 2:
            continue
        y = lever_tip_offset(h, float(psi), profile)
        assert y is not None
        assert abs(y / res - round(y / res)) < 1e-9, (psi, y)
        leans.add(round(y / res))
        ext_y, ext_z = lever_in_plane_extent(LeverGeometry(h, y, profile.bar.diameter), float(psi))
        assert ext_y <= a_lim + 1e-9 and ext_z <= z_lim + 1e-9, (psi, h, y, ext_y, ext_z)
        # one voxel nearer zero leaves the reach (the lean is the smallest that fits), unless it is zero
        if y != 0.0:
            inner = y - math.copysign(res, y)
            ey, ez = lever_in_plane_extent(LeverGeometry(h, inner, profile.bar.diameter), float(psi))
            assert ey > a_lim + 1e-9 or ez > z_lim + 1e-9, (psi, h, y)
    assert len(leans) > 10  # the planes do need different leans ...
    # ... but joints whose planes differ by less than a voxel's worth share one rib (one prototype)
    h = max_lever_height(30.0, profile)
    near = {lever_tip_offset(h, float(psi), profile) for psi in np.linspace(30.0, 30.5, 51)}
    assert None not in near and len(near) <= 2, near


def test_lever_parameters_are_checked(profile):
    with pytest.raises(ParameterError, match="lever"):
        FoldJoint(0.3388, 3.0, lever=1.55, profile=profile)  # not a voxel above the 1.5 mm rim
    with pytest.raises(ParameterError, match="lever_offset"):
        FoldJoint(0.3388, 3.0, lever=0.0, lever_offset=0.5, profile=profile)
    with pytest.raises(ParameterError, match="lever_offset.*60"):
        FoldJoint(0.3388, 3.0, lever=4.0, lever_offset=7.5, profile=profile)
    with pytest.raises(ParameterError, match="lever"):
        FoldJoint(0.3388, 3.0, lever=float("nan"), profile=profile)


def test_partial_ring_fills_the_stretch_gap(profile):
    full_min = (math.pi - 2) * RingStretch.min_radius(profile)
    # 2.97 mm in a 6.9 mm section: the full ring is 7.1 mm long, a linear stack holds 30 % = 2.07 mm
    with pytest.raises(StretchLimitError):
        LinearStretch.for_extension(2.97, profile, max_length=6.9)
    assert RingStretch.for_extension(full_min, profile).printed_length > 6.9
    r = RingStretch.partial_for_extension(2.97, profile, max_length=6.9)
    assert r.partial and 0.75 <= r.opening_ratio < 1.0
    assert r.printed_length <= 6.9 and abs(r.extension - 2.97) <= profile.linear.step / 2
    assert r.extension < (math.pi - 2) * r.radius  # it does not open fully
    bodies = r.bodies()
    assert_bodies_ok(bodies)
    assert all(sum(b.volume for b in bodies if b.material == m) > 0 for m in ("rigid", "expanding"))
    again = RingStretch.from_params(RingParams.from_dict(r.to_params().to_dict()), profile)
    assert again.partial and again.extension == r.extension
    # the partial flag is explicit: a ring that cannot open fully is still refused without it
    with pytest.raises(RingCannotOpenError):
        RingStretch(r.radius, r.t_expanding, r.t_rigid, profile=profile)
    with pytest.raises(RingCannotOpenError):
        RingStretch.partial_for_extension(1.0, profile, max_length=6.9)
