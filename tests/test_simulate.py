"""The fold simulator: exact where exact answers exist, honest where the structure must compromise."""

import math

import numpy as np
import pytest

from evocad import ParameterError
from evocad.design import load_design
from evocad import solve_layout
from evocad.simulation import simulate_links as simulate  # this file tests the paper's link model
from evocad.simulation.system import Links, RigidSystem, solve_state


# each rung carries three points: its bottom and top ends, and an apex off the ladder's plane
C_APEX = 2.0
LADDER_LINKS = [("b", "b"), ("t", "t"), ("b", "t"), ("t", "b"), ("q", "q"), ("q", "b"), ("q", "t"), ("b", "q"),
                ("t", "q")]


def _ladder(n, a, d):
    """Rigid rungs of length d joined by links only, nine per neighbouring pair: the bottom and top chords
    and both diagonals of their isosceles trapezoid, and the apexes linked to each other and to the
    neighbour's ends (which makes the pair rigid, also out of plane)."""
    R = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    t = np.array([[k * a, 0.0, 0.0] for k in range(n)])
    i = np.arange(n - 1)
    pts = {"b": [0, 0, 0], "t": [0, d, 0], "q": [0, d / 2, C_APEX]}
    pa = np.concatenate([np.tile(pts[u], (n - 1, 1)) for u, _ in LADDER_LINKS]).astype(float)
    pb = np.concatenate([np.tile(pts[v], (n - 1, 1)) for _, v in LADDER_LINKS]).astype(float)
    m = len(LADDER_LINKS) * (n - 1)
    links = Links(np.tile(i, len(LADDER_LINKS)), np.tile(i + 1, len(LADDER_LINKS)), pa, pb, np.zeros(m), np.ones(m))
    return RigidSystem(R, t, links, fixed=np.array([0]))


def _ladder_rest(n, a, d, e):
    """Rest lengths from the isosceles trapezoid with parallel sides a (bottom) and a (1 + e) (top) and
    legs d, drawn symmetric about x = 0 (a fact of the trapezoid, not of the circle the test expects)."""
    top = a * (1 + e)
    h = math.sqrt(d * d - (top - a) ** 2 / 4)
    b_i, t_i = np.array([-a / 2, 0.0, 0.0]), np.array([-top / 2, h, 0.0])
    b_j, t_j = np.array([a / 2, 0.0, 0.0]), np.array([top / 2, h, 0.0])
    q_i = (b_i + t_i) / 2 + [0, 0, C_APEX]
    q_j = (b_j + t_j) / 2 + [0, 0, C_APEX]
    p_i, p_j = {"b": b_i, "t": t_i, "q": q_i}, {"b": b_j, "t": t_j, "q": q_j}
    return np.concatenate([np.full(n - 1, np.linalg.norm(p_i[u] - p_j[v])) for u, v in LADDER_LINKS])


@pytest.mark.parametrize("e", [0.05, 0.2, 0.6])
def test_two_row_ladder_bends_to_radius_d_over_e(e):
    n, a, d = 12, 4.0, 3.0
    s = _ladder(n, a, d)
    for f in np.linspace(0, 1, 11)[1:]:
        s.links.rest = _ladder_rest(n, a, d, e * f)
        info = solve_state(s)
        assert info.converged
    bottom = s.t  # rung origins = bottom row
    # circle through the bottom row: every bottom point at the same distance from the centre where
    # all rung lines meet
    up = s.R[:, :, 1]
    # centre from the first two rung lines (in the plane)
    A = np.stack([up[0, :2], -up[1, :2]], 1)
    lam = np.linalg.solve(A, bottom[1, :2] - bottom[0, :2])
    centre = bottom[0, :2] + lam[0] * up[0, :2]
    radii = np.linalg.norm(bottom[:, :2] - centre, axis=1)
    assert np.allclose(radii, d / e, rtol=1e-9, atol=0), radii / (d / e) - 1
    assert np.abs(bottom[:, 2]).max() < 1e-8  # links only: planar to the solver tolerance


def test_system_jacobian_matches_finite_differences():
    s = _ladder(5, 4.0, 3.0)
    rng = np.random.default_rng(3)
    s.t = s.t + rng.normal(0, 0.3, s.t.shape)
    from evocad.simulation.system import rodrigues

    s.R = rodrigues(rng.normal(0, 0.2, (5, 3))) @ s.R
    s.links.rest = np.full(s.links.size, 3.5)
    J = s.jacobian_free(np.arange(6 * s.n), 6 * s.n).toarray()
    r0 = s.residual()
    h = 1e-7
    Jn = np.zeros_like(J)
    for k in range(J.shape[1]):
        dx = np.zeros(J.shape[1])
        dx[k] = h
        Jn[:, k] = (s.residual(*s.apply(dx)) - r0) / h
    assert np.abs(J - Jn).max() < 1e-5


def _hexagon():
    s = 20.0
    pts = [[0.0, 0.0]]
    ang = 0
    for _ in range(6):
        pts.append([pts[-1][0] + s * math.cos(math.radians(ang)), pts[-1][1] + s * math.sin(math.radians(ang))])
        ang += 60
    pts[-1] = [pts[-1][0] - 1.5 * math.cos(math.radians(300)), pts[-1][1] - 1.5 * math.sin(math.radians(300))]
    init = [[k * s, 0.0] for k in range(7)]
    init[-1][0] -= 1.5
    return load_design({"name": "hex", "target": {"curve": pts, "initial": init},
                        "alignment": {"resample": False, "scale": "match-length"}})


TABLE2 = np.array([(0.6951, 3.9), (1.3896, 10.1), (2.0840, 13.6), (2.7785, 16.9), (3.4729, 21.7),
                   (4.1674, 23.1), (4.8618, 27.6), (5.5563, 29.8), (6.2507, 33.6), (6.9451, 35.6)])


def test_hexagon_follows_table2_and_closes_at_calibrated_angles(profile):
    d = _hexagon()
    L = solve_layout(d, correct=False)  # the calibration coupon as calibrated (the correction moves its stops)
    tr = simulate(L, times=np.concatenate([[0.0], TABLE2[:, 0]]), design=d)
    fold = 180.0 - tr.joint_angles[1:]  # degrees away from flat, every joint
    rms = np.sqrt(np.mean((fold - TABLE2[:, 1:2]) ** 2))
    assert rms < 2.0
    assert tr.metrics["converged"]
    full = simulate(L, design=d)
    stops = np.array([180 - j.fold_realized for j in L.joints if j.kind == "fold"])
    assert np.allclose(full.joint_angles[-1], stops, atol=1e-7)
    assert all(j.calibrated for j in L.joints if j.kind == "fold")
    assert np.allclose(full.joint_angles[-1], 120.0, atol=0.7)
    # closed: the free end comes back to the closing corner as designed (the target leaves 1.5 mm;
    # the printable joints' stop angles, within 0.7 deg of 120, move it by at most a couple of mm)
    p = full.positions[-1]
    gap, designed = np.linalg.norm(p[-1] - p[0]), np.linalg.norm(L.target_points[-1] - L.target_points[0])
    assert abs(gap - designed) < 0.1 * 20.0
    assert full.metrics["model"] == "links"


def test_bars_stay_rigid_every_frame_and_chains_match_kinematics():
    d = load_design({"name": "c", "target": {"curve": [[0, 0], [20, 8], [40, 0], [55, 15], [70, 5]],
                                             "initial": [[0, 0], [80, 0]]}, "alignment": {"bars": 8, "scale": "match-length"}})
    L = solve_layout(d)
    tr = simulate(L, frames=9)
    bars = [i for i, b in enumerate(L.bodies) if b.kind == "bar"]
    R = tr.poses[:, bars, :3, :3]
    eye = np.einsum("fbji,fbjk->fbik", R, R)
    assert np.abs(eye - np.eye(3)).max() < 1e-9
    # an open chain has no conflict: the simulated final state is the layout's own kinematics
    fk = L.points(L.pose(1.0, "realized", root_pose=L.bodies[0].flat))
    assert np.abs(tr.positions[-1] - fk).max() < 1e-7
    assert tr.metrics["final"]["rms_mm"] == pytest.approx(L.predicted["rms_mm"], abs=1e-6)


def test_grid_with_loops_compromises_and_is_deterministic():
    d = load_design({"name": "g", "target": {"surface": "(x*x - y*y)/150"}, "grid": {"size": [60.0, 60.0], "cells": [4, 4]},
                     "alignment": {"method": "conformal"}})
    L = solve_layout(d)
    a = simulate(L, frames=6, design=d)
    b = simulate(L, frames=6, design=d)
    assert np.array_equal(a.positions, b.positions)
    assert a.metrics["final"] == b.metrics["final"]
    m = a.metrics
    assert m["converged"] and m["steps"] >= 6
    for k in ("rms_pct_diag", "max_pct_diag", "surface_distance_max_mm", "joint_angle_error_max_deg"):
        assert np.isfinite(m["final"][k])
    assert "max_bar_strain" not in m["final"]  # zero by construction: not reported
    assert a.positions.shape == (6, 25, 3) and a.poses.shape[:2] == (6, len(L.bodies))
    assert a.times[0] == 0 and np.all(np.diff(a.times) > 0)
    assert a.fractions[0] == 0 and a.fractions[-1] == 1.0
    assert len(a.log) >= m["steps"] - 1 and all("iterations" in e for e in a.log)


@pytest.mark.slow  # a hundred simulations, ~12 s
def test_hundred_random_designs_no_nan_no_divergence():
    rng = np.random.default_rng(7)
    for k in range(100):
        if k % 2 == 0:
            n = int(rng.integers(3, 9))
            ang = np.cumsum(rng.uniform(-0.9, 0.9, n))
            pts = np.vstack([[0, 0, 0], np.cumsum(np.stack([np.cos(ang), np.sin(ang), rng.uniform(-0.3, 0.3, n)], 1) * 10, 0)])
            pts[:, 2] *= k % 4 == 0
            d = load_design({"name": f"r{k}", "target": {"curve": pts.tolist(), "initial": [[0, 0], [10.0 * n, 0]]},
                             "alignment": {"bars": n, "scale": "match-length"}})
        else:
            a, b = rng.uniform(-6, 6, 2)
            c = int(rng.integers(2, 4))
            d = load_design({"name": f"r{k}", "target": {"surface": f"{a}*exp(-(u*u+v*v)*5) + {b}*u*v"},
                             "grid": {"size": [18.0 * c, 18.0 * c], "cells": [c, c]},
                             "alignment": {"method": ["sectional", "conformal", "length"][k % 3]}})
        L = solve_layout(d)
        tr = simulate(L, frames=4)
        assert np.all(np.isfinite(tr.poses)) and np.all(np.isfinite(tr.positions)), k
        f = tr.metrics["final"]
        assert np.isfinite(f["rms_mm"]) and f["max_pct_diag"] < 25, (k, f)
    

def test_bad_times():
    L = solve_layout(_hexagon())
    for bad in ([3.0, 1.0], [-1.0, 2.0], [0.0, float("nan")], []):
        with pytest.raises(ParameterError, match="times"):
            simulate(L, times=bad)
    with pytest.raises(ParameterError, match="frames"):
        simulate(L, frames=1)
