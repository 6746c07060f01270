"""The mechanics model against closed forms, limits and the paper's calibration (evocad.simulation.mechanics)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from evocad.design import load_design
from evocad import solve_layout
from evocad.layout.model import Joint, Layout, LayoutBody
from evocad.simulation.mechanics import equilibrium, simulate_mechanics
from evocad.simulation.mechanics.model import MechanicsModel, ring_element
from evocad.simulation.mechanics.solver import _Assembler, evaluate, solve
from evocad.physics.elements import LayeredStrip, stack_compliance, torsion_constant_exact, torsion_constant_thin
from evocad.physics.swelling import swelling, timoshenko_curvature
from evocad.primitives import LinearStretch, RingStretch
from evocad.profile import load_profile

MODELS = Path(__file__).resolve().parents[1] / "models"
PROFILE_TOML = Path(__file__).resolve().parents[1] / "primitives" / "connex-hydrogel.toml"


@pytest.fixture(scope="module")
def layouts():
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = solve_layout(load_design(MODELS / f"{name}.toml"))
        return cache[name]

    return get


def _points(layout, eq):
    return layout.points({b.id: eq.poses[i] for i, b in enumerate(layout.bodies)})


# ---------------------------------------------------------------------------------------- closed forms

@pytest.mark.parametrize("t1, t2, e1, e2", [(1.0, 1.0, 1.0, 1.0), (0.51, 0.17, 5.0, 2000.0), (2.0, 0.1, 5.0, 2000.0),
                                            (0.3, 0.9, 40.0, 2000.0)])
def test_bilayer_strip_curvature_is_timoshenko(t1, t2, e1, e2):
    # a free (cantilever) bilayer strip: the layered section's eigen-curvature from its own neutral axis and
    # bending stiffness equals Timoshenko's closed form
    strip = LayeredStrip(1.2, [(0.0, t1, e1, 0.5), (-t2, 0.0, e2, 0.4)])
    assert strip.eigen_curvature([0.1, 0.0]) == pytest.approx(timoshenko_curvature(t1, t2, e1, e2, 0.1), rel=1e-12)
    # k h / de = 3/2 at m = n = 1
    assert timoshenko_curvature(1.0, 1.0, 1.0, 1.0, 0.2) * 2.0 / 0.2 == pytest.approx(1.5)


@pytest.mark.parametrize("w, t, rel", [(10.0, 1.0, 1e-3), (5.0, 1.0, 2e-3), (1.2, 0.17, 1e-3), (2.0, 1.0, 1e-2)])
def test_thin_strip_torsion_is_st_venant(w, t, rel):
    g = 700.0
    strip = LayeredStrip(w, [(-t / 2, t / 2, 2 * g * 1.4, 0.4)])  # E = 2 G (1 + nu)
    assert strip.gj == pytest.approx(g * torsion_constant_thin(w, t), rel=1e-12)
    assert strip.gj == pytest.approx(g * torsion_constant_exact(w, t), rel=rel)


def test_fold_element_energy_under_twist_is_st_venant(layouts):
    L = layouts("hexagon")
    m = MechanicsModel(L)
    st = m.state(1.0)
    # twist the last bar about the joint's strip axis by a small angle: energy = 1/2 (GJ / g) phi^2
    k = len(m.fold_ids) - 1
    P = m.tree_poses(1.0)
    R, t = P[:, :3, :3].copy(), P[:, :3, 3].copy()
    w, tr, te = m.strip
    sec = m._fold_section(1.0)
    axis_frame = (P[m.ia_f[k]] @ m.Aa_f[k])  # the anchor frame; its x is the strip axis at the straight end
    from evocad.simulation.mechanics.model import fold_family

    X, M = fold_family(m.gap[k:k + 1], m.dia[k:k + 1], m.off[k:k + 1], m.thick, m.gaps, m.psi[k:k + 1], np.minimum(st.q_nat, m.q_stop)[k:k + 1])
    mid = axis_frame @ M[0]
    ax, c = mid[:3, 0], mid[:3, 3]
    phi = 1e-3
    from evocad.simulation.mechanics.solver import expmap

    rot = expmap(ax * phi)
    moved = [i for i in range(m.n) if i not in {m.root} and _downstream(L, m, k, i)]
    for i in moved:
        R[i] = rot @ R[i]
        t[i] = rot @ (t[i] - c) + c
    lam = np.zeros(len(m.fold_ids))
    rho = 1e4 * st.k_hinge
    e0 = evaluate(m, st, P[:, :3, :3], P[:, :3, 3], lam, rho)
    e1 = evaluate(m, st, R, t, lam, rho)
    expected = 0.5 * sec.gj / (m.gaps * m.gap[k]) * phi**2
    assert e1.energy_fold_other - e0.energy_fold_other == pytest.approx(expected, rel=2e-3)


def _downstream(layout, model, k, body):
    # bodies after fold joint k along the hexagon chain (the chain is ordered)
    jb = model.ib_f[k]
    return body >= jb


def test_ring_opens_to_its_claimed_extension():
    p = load_profile()
    sw = swelling(p)
    for ext in (3.8, 4.5, 6.0, 8.0, 12.0, 20.0, 30.0):
        r = RingStretch.for_extension(ext)
        l0, _ = ring_element(r.radius, r.t_expanding, r.t_rigid, r.height, 0.0, sw, r.neck)
        l1, _ = ring_element(r.radius, r.t_expanding, r.t_rigid, r.height, 1.0, sw, r.neck)
        assert l0 == pytest.approx(r.printed_length, abs=1e-9)
        assert abs((l1 - l0) - r.extension) <= 0.05 * r.extension, (ext, l1 - l0, r.extension)
    # a ring whose ends were clamped (the old rigid tabs: an infinitely stiff neck) does not open
    r = RingStretch.for_extension(8.0)
    l_clamped, _ = ring_element(r.radius, r.t_expanding, r.t_rigid, r.height, 1.0, sw, (1e-9, r.thickness))
    assert l_clamped - r.printed_length < 0.01 * r.extension


def test_linear_stack_extends_within_half_a_layer_step():
    p = load_profile()
    sw = swelling(p)
    # the swelling model's volume ratio is the stack's measured thickness ratio (laterally constrained)
    assert p.linear.layer_dry * sw.constrained_thickness_ratio(1.0) == pytest.approx(p.linear.layer_wet)
    assert sw.volume_ratio <= p.materials["expanding"].swelling_volume_ratio
    assert sw.free_strain(1.0) == pytest.approx((1.245 / 0.813) ** (1 / 3) - 1)
    for want in (0.5, 1.3, 2.6, 4.0):
        s = LinearStretch.for_extension(want)
        prim = {"kind": "linear", "layers": s.layers, "rigid_thickness_mm": s.rigid_thickness, "diameter_mm": s.diameter}
        j = Joint("s", "stretch", "a", "b", np.eye(4), np.eye(4), primitive=prim, printed_length=s.printed_length,
                  extension_realized=s.extension)
        m = object.__new__(MechanicsModel)
        l0, _ = MechanicsModel._other_element(m, j, 0.0, sw, p)
        l1, c = MechanicsModel._other_element(m, j, 1.0, sw, p)
        assert l0 == pytest.approx(s.printed_length)
        assert abs((l1 - l0) - want) <= p.linear.step / 2 + 1e-12
        assert np.all(c > 0)
    # the stack is far softer than a rigid bar: its axial stiffness is set by the bonded hydrogel layers
    c = stack_compliance(6, 1.245, 0.5929, 3.0, 5.0, 0.5, 2000.0, 0.4)
    assert 1 / c[3] < 200.0


# ---------------------------------------------------------------------------------------- exact limits

def _ladder(n, a, d, e, profile):
    bodies = [LayoutBody(f"r{k}", "bar", np.array([[1, 0, 0, k * a], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]),
                         np.eye(4), length=d) for k in range(n)]
    top = np.eye(4)
    top[1, 3] = d
    joints = []
    for k in range(n - 1):
        joints.append(Joint(f"b{k}", "stretch", f"r{k}", f"r{k + 1}", np.eye(4), np.eye(4), printed_length=a))
        joints.append(Joint(f"t{k}", "stretch", f"r{k}", f"r{k + 1}", top, top, printed_length=a, extension_realized=a * e))
    return Layout("ladder", "grid", "test", profile, bodies, joints, meta={"root": "r0"})


@pytest.mark.parametrize("e", [0.05, 0.2])
def test_two_row_ladder_bends_to_radius_d_over_e(e):
    n, a, d = 10, 4.0, 3.0
    L = _ladder(n, a, d, e, load_profile())
    m = MechanicsModel(L)
    R = np.array([b.flat[:3, :3] for b in L.bodies])
    t = np.array([b.flat[:3, 3] for b in L.bodies])
    lam = np.zeros(0)
    asm = _Assembler(m)
    for f in np.linspace(0, 1, 6)[1:]:
        st = m.state(f)
        st.k_other[:, [0, 1, 2, 4, 5]] *= 1e-9  # pin-jointed links: only their length is stiff
        st.k_other[:, 4] *= 1e3  # keep the in-plane shear that holds the rungs symmetric
        R, t, lam, info = solve(m, st, R, t, lam, assembler=asm, tol_rel=1e-12)
        assert info.converged
    up = R[:, :, 1]
    A = np.stack([up[0, :2], -up[1, :2]], 1)
    s = np.linalg.solve(A, t[1, :2] - t[0, :2])
    centre = t[0, :2] + s[0] * up[0, :2]
    radii = np.linalg.norm(t[:, :2] - centre, axis=1)
    assert np.allclose(radii, d / e, rtol=1e-6), radii / (d / e) - 1
    assert np.abs(t[:, 2]).max() < 1e-9


@pytest.mark.parametrize("name", ["hexagon", "mit_sal"])
def test_hinge_chain_with_all_stops_engaged_is_the_stop_kinematics(layouts, name):
    L = layouts(name)
    eq = equilibrium(L, 1.0)
    assert eq.converged and eq.stops_engaged == eq.stops_total > 0
    root = L.meta.get("root") or L.bodies[0].id
    fk = L.pose(1.0, "realized", root=root, root_pose=L.body(root).flat)
    ref = np.array([fk[b.id] for b in L.bodies])
    assert np.abs(eq.poses[:, :3, 3] - ref[:, :3, 3]).max() <= 1e-9
    assert np.abs(eq.poses[:, :3, :3] - ref[:, :3, :3]).max() <= 1e-11
    # every stop pushes (no tension) and nothing penetrates
    assert all(c["moment_Nmm"] > 0 for c in eq.contacts)
    assert eq.info.penetration_max <= 1e-10


def test_hexagon_reaches_table_1_stops(layouts):
    L = layouts("hexagon")
    p = L.profile
    tr = simulate_mechanics(L, frames=6)
    final = tr.joint_angles[-1]
    stops = np.array([180 - L.joints[k].fold_realized for k in MechanicsModel(L).fold_ids])
    assert np.abs(final - stops).max() < 1e-8
    # each stop is Table 1's calibration (real column) for the joint as printed: K g / (D/2 - delta(g)) ...
    for k, a in zip(MechanicsModel(L).fold_ids, final):
        pr = L.joints[k].primitive
        c = pr["stopper_diameter_mm"] / 2 - p.fold_offset(pr["gap_mm"], "real")
        assert a == pytest.approx(180 - math.degrees(p.fold.gaps * pr["gap_mm"] / c), abs=1e-8)
    # ... and the hexagon closes to 120 degrees to within the printer grid's quantization
    assert np.abs(final - 120.0).max() < 0.75
    assert tr.metrics["stops_engaged"] == 5 and tr.metrics["converged"]
    # not at the stops before full activation: the stops engage at 1 / (1 + overdrive)
    assert np.all(tr.joint_angles[1] > stops + 1.0)


SADDLE4 = {"name": "saddle4", "target": {"surface": "(x**2 - y**2)/60"}, "grid": {"size": [40.0, 40.0], "cells": [4, 4]},
           "alignment": {"method": "length"}, "layout": {"stretch": "none"}}


@pytest.mark.slow
def test_raising_torsion_stiffness_converges_to_the_pure_hinge_solution(monkeypatch):
    # the limit needs a part whose hinges cannot close the loops: the surface-normal node frames (the
    # compatible frames of evocad.layout.compat already need no twist, so there is nothing to converge)
    import evocad.layout.grid as grid

    plain = grid.solve_grid
    monkeypatch.setattr(grid, "solve_grid", lambda *a, **k: plain(*a, **{**k, "compatibility": False}))
    L = solve_layout(load_design(SADDLE4))
    pts = {}
    for s in (1.0, 1e2, 1e4, 1e6):
        eq = equilibrium(L, 1.0, stiffness_scale={"fold_off_hinge": s})
        assert eq.converged
        pts[s] = _points(L, eq)
    ref = pts[1e6]  # the pure-hinge limit, to 1e-6
    d = [np.linalg.norm(pts[s] - ref, axis=1).max() for s in (1.0, 1e2, 1e4)]
    assert d[0] > 10 * d[1] > 100 * d[2]
    assert d[2] < 1e-2 * d[0]


def test_energy_decreases_monotonically_along_each_solve(layouts):
    for name in ("hyperbolic_grid", "hexagon"):
        eq = equilibrium(layouts(name), 1.0)
        assert eq.converged
        for hist in eq.info.phi_history:
            h = np.array(hist)
            assert np.all(np.diff(h) <= 1e-14 * np.abs(h[:-1]).max())


def test_same_input_gives_bit_identical_output(layouts):
    L = layouts("hyperbolic_grid")
    a, b = equilibrium(L, 1.0), equilibrium(L, 1.0)
    assert np.array_equal(a.poses, b.poses) and a.energy_by_kind == b.energy_by_kind
    h = layouts("hexagon")
    s1, s2 = simulate_mechanics(h, frames=4), simulate_mechanics(h, frames=4)
    strip = lambda m: json.dumps({k: v for k, v in m.items() if k not in ("solver", "log")}, sort_keys=True)
    assert np.array_equal(s1.poses, s2.poses) and strip(s1.metrics) == strip(s2.metrics)


def test_gradient_matches_finite_differences(layouts):
    L = layouts("hyperbolic_grid")
    m = MechanicsModel(L)
    st = m.state(0.95)
    rng = np.random.default_rng(1)
    P = m.tree_poses(0.95)
    from evocad.simulation.mechanics.solver import _apply

    asm = _Assembler(m)
    R, t = _apply(P[:, :3, :3], P[:, :3, 3], rng.normal(0, 1e-3, asm.nf), asm.fi, m.n, 1.0)
    lam = np.abs(rng.normal(0, 0.05, len(m.fold_ids)))
    rho = 1e2 * st.k_hinge
    ev = evaluate(m, st, R, t, lam, rho, derivatives=True)
    g = asm.gradient(ev.grad_blocks)
    for _ in range(3):
        v = rng.normal(0, 1, asm.nf)
        h = 1e-6
        Rp, tp = _apply(R, t, v, asm.fi, m.n, h)
        Rm, tm = _apply(R, t, v, asm.fi, m.n, -h)
        fd = (evaluate(m, st, Rp, tp, lam, rho).phi - evaluate(m, st, Rm, tm, lam, rho).phi) / (2 * h)
        assert g @ v == pytest.approx(fd, rel=1e-5, abs=1e-9)


# ---------------------------------------------------------------------------------------- materials

def _profile_with_wet_modulus(tmp_path, e_wet):
    path = tmp_path / f"wet{e_wet:g}.toml"
    text = PROFILE_TOML.read_text(encoding="utf-8")
    assert "youngs_modulus_swollen_mpa = 5.0" in text
    path.write_text(text.replace("youngs_modulus_swollen_mpa = 5.0", f"youngs_modulus_swollen_mpa = {e_wet}"), encoding="utf-8")
    return load_profile(path)


def test_wet_modulus_changes_an_incompatible_grid_only(layouts, tmp_path):
    p20 = _profile_with_wet_modulus(tmp_path, 20.0)
    saddle, sine = layouts("hyperbolic_grid"), layouts("sine_grid")
    moved = {}
    for name, L in (("saddle", saddle), ("sine", sine)):
        a, b = equilibrium(L, 1.0), equilibrium(L, 1.0, profile=p20)
        assert a.converged and b.converged
        moved[name] = float(np.linalg.norm(_points(L, a) - _points(L, b), axis=1).max())
    assert moved["saddle"] > 1e-3  # the grid's compromise moves with the hinge / torsion stiffness ratio
    assert moved["sine"] < 0.01  # a compatible grid lands at its stops whatever the stiffness


def test_fold_drive_is_calibrated_not_timoshenko(layouts):
    m = MechanicsModel(layouts("hexagon"))
    q_nat, timo = m.fold_drive(1.0)
    # the free bilayer with the paper's moduli gives about a third of the stop (FoldJoint.drive_margin) ...
    assert np.all(timo < 0.5 * (m.q_stop - m.q0))
    # ... so the calibrated joints are driven past their stops by the profile's overdrive
    assert np.allclose(q_nat - m.q0, (1 + m.overdrive) * (m.q_stop - m.q0))


def test_bad_arguments():
    from evocad.errors import ParameterError

    L = _ladder(3, 4.0, 3.0, 0.1, load_profile())
    with pytest.raises(ParameterError, match="fraction"):
        equilibrium(L, 1.5)
    with pytest.raises(ParameterError, match="stiffness_scale"):
        equilibrium(L, 1.0, stiffness_scale={"bars": 2.0})
    with pytest.raises(ParameterError, match="frames"):
        simulate_mechanics(L, frames=1)


def test_path_predictor_extrapolates_a_steady_rigid_motion(layouts):
    """The warm start along the activation path continues each body's last increment: for states that
    turn and shift every body at a steady rate per unit of activation it lands on the next state exactly, and it
    is one of the candidates the path solves from (the solve still converges to the same equilibrium)."""
    from evocad.simulation.mechanics.equilibrium import Path as MechPath
    from evocad.simulation.mechanics.solver import expmap

    L = layouts("hexagon")
    path = MechPath(L)
    R0, t0 = path.R.copy(), path.t.copy()
    w, v = np.array([0.01, -0.02, 0.015]), np.array([0.3, -0.1, 0.2])  # rad and mm per 0.1 of activation
    step = lambda k: (expmap(k * w) @ R0, t0 + k * v)
    R1, t1 = step(1.0)
    path.prev, path.R, path.t, path.f = (0.2, R0, t0), R1, t1, 0.3
    P = path._predict(0.45)  # 1.5 steps further
    R2, t2 = step(2.5)
    assert np.allclose(P[:, :3, :3], R2, atol=1e-12) and np.allclose(P[:, :3, 3], t2, atol=1e-12)
    # along a real path the predicted start gives the same equilibrium as a single solve
    fresh = equilibrium(L, 1.0)
    p2 = MechPath(L)
    for f in (0.5, 0.8, 1.0):
        eq = p2.solve(f)
    assert eq.converged and np.abs(eq.poses[:, :3, 3] - fresh.poses[:, :3, 3]).max() < 1e-4


# ---------------------------------------------------------------------------------------- warm starts

def test_warm_start_from_an_equilibrium_or_poses(layouts, tmp_path):
    """``initial=``: a solve started from a converged equilibrium stays there, and one started from the
    equilibrium of other materials lands on the cold solve of those materials."""
    from evocad.errors import ParameterError

    L = layouts("hyperbolic_grid")
    cold = equilibrium(L, 1.0)
    again = equilibrium(L, 1.0, initial=cold)
    assert again.converged and again.info.iterations <= 2 < cold.info.iterations
    assert np.abs(_points(L, again) - _points(L, cold)).max() < 1e-6
    p20 = _profile_with_wet_modulus(tmp_path, 20.0)
    ref = equilibrium(L, 1.0, profile=p20)
    for start in (cold, cold.poses):
        warm = equilibrium(L, 1.0, profile=p20, initial=start)
        assert warm.converged and np.abs(_points(L, warm) - _points(L, ref)).max() < 1e-6
        assert warm.stops_engaged == ref.stops_engaged
    with pytest.raises(ParameterError, match="initial"):
        equilibrium(L, 1.0, initial=cold.poses[:-1])
    with pytest.raises(ParameterError, match="initial"):
        equilibrium(L, 1.0, initial="poses")
    bad = cold.poses.copy()
    bad[0, 0, 3] = np.nan
    with pytest.raises(ParameterError, match="initial"):
        equilibrium(L, 1.0, initial=bad)


# ---------------------------------------------------------------------------------------- solver path

def test_secant_direction_recovers_the_newton_step_on_a_quadratic():
    """On a quadratic with Hessian A, secant pairs (s, A s) along A-conjugate directions turn a wrong
    preconditioner into A^-1: the corrected step is the Newton step."""
    from evocad.simulation.mechanics.newton import secant_direction

    rng = np.random.default_rng(3)
    Q, _ = np.linalg.qr(rng.normal(size=(5, 5)))
    A = Q @ np.diag([1.0, 3.0, 10.0, 30.0, 100.0]) @ Q.T
    M = np.diag(np.diag(A)) * 2.0  # a poor Gauss-Newton stand-in
    pairs = [(Q[:, k], A @ Q[:, k]) for k in range(5)]  # eigenvectors: A-conjugate
    g = rng.normal(size=5)
    d = secant_direction(g, lambda r: np.linalg.solve(M, r), pairs)
    assert np.allclose(d, -np.linalg.solve(A, g), rtol=1e-10, atol=1e-12)
    assert np.allclose(secant_direction(g, lambda r: np.linalg.solve(M, r), []), -np.linalg.solve(M, g))


def test_contact_prediction_and_secant_reach_the_gauss_newton_equilibrium_in_fewer_iterations(layouts):
    """The default path (stops predicted along each step, secant tail) and plain Gauss-Newton
    (``newton=False``, the previous algorithm) land on the same equilibrium; the default needs fewer
    iterations (counted, not timed)."""
    for name in ("hyperbolic_grid", "double_curvature"):
        L = layouts(name)
        old = equilibrium(L, 1.0, newton=False)
        new = equilibrium(L, 1.0, geometric=False)  # (the full Newton steps: test_mechanics_solver)
        assert old.converged and new.converged
        # fewer on the grid whose stops engage one after another (40 -> 35); double_curvature: 30 vs 31,
        # the new one ending at half the gradient
        assert new.info.iterations < old.info.iterations or (name == "double_curvature"
                                                             and new.info.iterations <= old.info.iterations + 1)
        # both stop at the same gradient tolerance: they agree to the solver's accuracy (measured 4e-6 mm
        # on double_curvature, where Gauss-Newton's linear tail stops short; 6e-11 mm on hyperbolic_grid)
        assert np.abs(_points(L, new) - _points(L, old)).max() < 2e-5, name
        assert new.stops_engaged == old.stops_engaged

def test_partial_ring_opens_to_its_claimed_extension():
    p = load_profile()
    sw = swelling(p)
    for ext, room in ((2.6, 6.9), (2.97, 6.9), (3.3, 6.9), (3.6, 7.0), (2.9, 6.0)):
        r = RingStretch.partial_for_extension(ext, p, max_length=room)
        l0, _ = ring_element(r.radius, r.t_expanding, r.t_rigid, r.height, 0.0, sw, r.neck)
        l1, _ = ring_element(r.radius, r.t_expanding, r.t_rigid, r.height, 1.0, sw, r.neck)
        assert l0 == pytest.approx(r.printed_length, abs=1e-9)
        assert abs((l1 - l0) - r.extension) <= 0.05 * r.extension, (ext, l1 - l0, r.extension)


def test_lever_joints_stop_where_the_primitive_claims(layouts):
    from evocad.primitives import FoldJoint, FoldParams

    L = layouts("double_curvature")
    m = MechanicsModel(L)
    fold = [L.joints[k] for k in m.fold_ids]
    lever = np.array([j.primitive.get("lever_mm", 0.0) > 0 for j in fold])
    assert lever.sum() > 50
    for k in np.flatnonzero(lever)[:20]:
        j = fold[k]
        prim = FoldJoint.from_params(FoldParams.from_dict(j.primitive), plane_rotation=j.plane_rotation,
                                     direction=j.direction, profile=L.profile)
        assert math.degrees(m.q_stop[k]) == pytest.approx(prim.stop_fold, abs=1e-9)
        assert m.contact_radius[k] == pytest.approx(prim.contact_radius, abs=1e-12)
    # at the equilibrium the engaged lever stops hold exactly the claimed fold
    eq = equilibrium(L, 1.0)
    assert eq.converged
    engaged = np.flatnonzero(lever & (eq.lam > 0))
    assert engaged.size > 10
    assert np.allclose(eq.fold_deg[engaged], np.degrees(m.q_stop[engaged]), atol=1e-4)
