"""The mechanics solver's fast paths give the results of the plain ones: the fold frames in closed form,
the analytic strain rate along the fold family, the cached states and kinematics, the LDL^T
factorization with reuse, and the default activation path against the plain-Newton reference path."""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from evocad import solve_layout
from evocad.design import load_design
from evocad.simulation.mechanics import equilibrium, simulate_mechanics
from evocad.simulation.mechanics import solver as S
from evocad.simulation.mechanics.model import FoldFrames, MechanicsModel, fold_family

MODELS = Path(__file__).resolve().parents[1] / "models"


@pytest.fixture(scope="module")
def saddle():
    return solve_layout(load_design(MODELS / "hyperbolic_grid.toml"))


def _family_frames(m, q):
    X, M = fold_family(m.gap, m.dia, m.off, m.thick, m.gaps, m.psi, q)
    return m.Aa_f @ M, m.Ab_f @ S.rigid_inverse(X) @ M


@pytest.mark.parametrize("gaps", [1, 2, 3])
def test_fold_frames_in_closed_form_are_the_family_and_its_derivative(gaps):
    rng = np.random.default_rng(gaps)
    n = 7
    rand_pose = lambda: np.stack([_pose(rng) for _ in range(n)])
    m = SimpleNamespace(gap=rng.uniform(0.5, 2.0, n), dia=rng.uniform(3, 6, n), off=rng.uniform(-0.3, 0.3, n),
                        thick=0.8, gaps=gaps, psi=rng.uniform(0, 360, n), Aa_f=rand_pose(), Ab_f=rand_pose())
    ff = FoldFrames(m)
    for q in (rng.normal(0, 1.0, n), np.zeros(n), np.full(n, 3e-4), np.full(n, -2.5)):
        Ca, Cb, (wa, va, wb, vb) = ff.at(q)
        Ca0, Cb0 = _family_frames(m, q)
        assert np.abs(Ca - Ca0).max() < 1e-12 and np.abs(Cb - Cb0).max() < 1e-12
        h = 1e-6
        for C, w, v, k in ((Ca, wa, va, 0), (Cb, wb, vb, 1)):
            dC = (ff.at(q + h)[k] - ff.at(q - h)[k]) / (2 * h)
            body = np.linalg.inv(C) @ dC  # the body twist C^-1 dC/dq
            assert np.abs(body[:, :3, 3] - v).max() < 1e-7
            assert np.abs(body[:, 0, 2] - w[:, 1]).max() < 1e-7  # rotation about y only (a planar hinge)
            assert np.abs(body[:, 1, :3]).max() < 1e-7 and np.abs(w[:, [0, 2]]).max() == 0.0


def _pose(rng):
    w = rng.normal(0, 1, 3)
    P = np.eye(4)
    P[:3, :3] = S.expmap(w)
    P[:3, 3] = rng.normal(0, 5, 3)
    return P


def test_strain_rate_along_the_family_matches_finite_differences(saddle):
    m = MechanicsModel(saddle)
    P = m.tree_poses(0.7)
    el = S._element_poses(m, P[:, :3, :3], P[:, :3, 3])[:4]
    q = m.q_stop * 0.6
    Ca, Cb, tw = m.fold_frames.at(q)
    e, parts = S._strain(*el, Ca, Cb)
    rate = S._strain_rate(parts, e, tw)
    h = 1e-6
    ep = S._strain(*el, *m.fold_frames.at(q + h)[:2])[0]
    em = S._strain(*el, *m.fold_frames.at(q - h)[:2])[0]
    assert np.abs(rate - (ep - em) / (2 * h)).max() < 1e-7 * max(1.0, np.abs(rate).max())


def test_cached_states_and_kinematics_are_the_computed_ones_and_independent(saddle):
    m = MechanicsModel(saddle)
    for f in (0.3, 0.8, 0.3, 1.0, 0.3):
        a, b = m.state(f), m._state(f)
        for x, y in zip((a.q_nat, a.k_hinge, a.k_fold, a.Ca, a.Cb, a.k_other, a.X_other),
                        (b.q_nat, b.k_hinge, b.k_fold, b.Ca, b.Cb, b.k_other, b.X_other)):
            assert np.array_equal(x, y)
        root = saddle.bodies[m.root].flat
        assert np.array_equal(m.tree_poses(f), m._tree_poses(f, root))
    # callers get copies: changing one does not change the cache
    st = m.state(0.8)
    st.k_other *= 0.0
    assert m.state(0.8).k_other.max() > 0
    P = m.tree_poses(0.8)
    P[:] = 0.0
    assert np.isfinite(m.tree_poses(0.8)).all() and np.abs(m.tree_poses(0.8)).max() > 0


@pytest.mark.parametrize("backend", S.FACTORIZATIONS)
def test_every_factorization_backend_reaches_the_same_equilibrium(saddle, monkeypatch, backend):
    """PARDISO's Cholesky, QDLDL's LDL^T and SuperLU (EVOCAD_FACTORIZATION) against the default."""
    from evocad.simulation.mechanics import pardiso

    if backend == "pardiso" and not pardiso.available():
        pytest.skip("oneMKL (pip install mkl) is not installed")
    monkeypatch.delenv("EVOCAD_FACTORIZATION", raising=False)
    ref = equilibrium(saddle, 1.0)
    monkeypatch.setenv("EVOCAD_FACTORIZATION", backend)
    assert S._Assembler(MechanicsModel(saddle)).backend == backend
    out = equilibrium(saddle, 1.0)
    assert ref.converged and out.converged
    assert np.abs(ref.poses[:, :3, 3] - out.poses[:, :3, 3]).max() < 1e-6


def test_qdldl_missing_falls_back_to_superlu(saddle, monkeypatch):
    monkeypatch.setattr(S, "_qdldl", None)
    monkeypatch.setattr(S._pardiso, "available", lambda: False)
    monkeypatch.delenv("EVOCAD_FACTORIZATION", raising=False)
    assert S._Assembler(MechanicsModel(saddle)).backend == "superlu"
    assert equilibrium(saddle, 1.0).converged


def test_factorization_reuse_counts_and_matches_one_factorization_per_iteration(saddle):
    # (Gauss-Newton steps: a full Newton step that fails costs its own factorization, counted below)
    plain = equilibrium(saddle, 1.0, refactor_every=1, secant_keep=0, geometric=False)
    fast = equilibrium(saddle, 1.0, refactor_every=3, geometric=False)  # the reuse option (off by default)
    assert plain.converged and fast.converged
    assert plain.info.factorizations == plain.info.iterations
    assert fast.info.factorizations <= fast.info.iterations
    assert np.abs(plain.poses[:, :3, 3] - fast.poses[:, :3, 3]).max() < 1e-6
    for hist in fast.info.phi_history:  # still a descent method
        h = np.array(hist)
        assert np.all(np.diff(h) <= 1e-14 * np.abs(h).max())


def test_default_path_final_state_matches_the_plain_reference_path(saddle):
    """The 25-frame path with the fast solver options lands within 1e-6 mm of the path solved with one
    factorization per iteration and secant restarts at every contact change (the previous algorithm)."""
    ref = simulate_mechanics(saddle, frames=25, refactor_every=1, secant_keep=0)
    new = simulate_mechanics(saddle, frames=25)
    assert ref.metrics["converged"] and new.metrics["converged"]
    assert np.abs(ref.positions[-1] - new.positions[-1]).max() < 1e-6
    assert new.metrics["final"]["stops_engaged"] == ref.metrics["final"]["stops_engaged"]
    again = simulate_mechanics(saddle, frames=25)
    assert np.array_equal(again.poses, new.poses)  # bit-identical repeat


def test_step_rule_predicts_the_remaining_displacement_from_two_full_steps():
    assert not S._step_small(0.01, None, 0.1)  # one step shows no rate
    assert S._step_small(0.01, 0.1, 0.1)  # rate 0.1: ~0.001 mm still to come
    assert not S._step_small(0.09, 0.1, 0.1)  # rate 0.9: ~0.81 mm still to come
    assert not S._step_small(0.2, 0.1, 0.1)  # growing steps
    assert not S._step_small(0.2, 2.0, 0.1)  # the step itself is over the tolerance


def test_preview_frames_stop_at_the_voxel_rule_and_the_last_frame_at_the_full_one(saddle):
    """Frames before the last end when the displacement still to come is within half the printer's XY
    voxel (or on their relative gradient); the last frame is solved to the solver's defaults: it lands
    within 1e-6 mm of the path with the voxel rule off, and its log says the gradient ended it."""
    voxel = saddle.profile.printer.xy_resolution
    new = simulate_mechanics(saddle, frames=12)
    off = simulate_mechanics(saddle, frames=12, frame_tol_voxels=0.0)
    assert new.metrics["converged"] and off.metrics["converged"]
    log = new.metrics["log"]
    by_step = [e for e in log[:-1] if e["criterion"] == "step"]
    assert by_step, "no preview frame ended on the voxel rule"
    assert all(e["step_mm"] <= 0.5 * voxel for e in by_step)
    assert log[-1]["criterion"] == "gradient" and log[-1]["converged"]
    assert all(e["criterion"] == "gradient" for e in off.metrics["log"])
    assert sum(e["iterations"] for e in log) < sum(e["iterations"] for e in off.metrics["log"])
    assert np.abs(new.positions[-1] - off.positions[-1]).max() < 1e-6
    assert new.metrics["energy_by_kind"]["total"] <= off.metrics["energy_by_kind"]["total"] * (1 + 1e-12)


def test_preview_frames_cap_the_contact_update_and_the_last_frame_does_not(saddle, monkeypatch):
    """Preview frames pass the preview contact rank to the solver, the last frame the solver's default;
    the final state matches the path that uses the default everywhere to 1e-6 mm."""
    E = sys.modules["evocad.simulation.mechanics.equilibrium"]
    seen = []
    real = E.solve

    def spy(*a, **k):
        seen.append(k.get("contact_rank"))
        return real(*a, **k)

    monkeypatch.setattr(E, "solve", spy)
    new = simulate_mechanics(saddle, frames=6)
    assert seen[:-1] == [E.PREVIEW_CONTACT_RANK] * 5 and seen[-1] is None
    monkeypatch.setattr(E, "solve", real)
    ref = simulate_mechanics(saddle, frames=6, contact_rank=64)
    assert new.metrics["converged"] and ref.metrics["converged"]
    assert np.abs(new.positions[-1] - ref.positions[-1]).max() < 1e-6


def test_hessian_assembly_is_the_plain_sum_of_the_element_blocks(saddle):
    """The assembler's sparse scatter equals summing every element's 12x12 block into the free columns
    (root body removed) one after another, to the last bit (the same additions in the same order)."""
    m = MechanicsModel(saddle)
    asm = S._Assembler(m)
    rng = np.random.default_rng(7)
    blocks = rng.normal(size=(len(asm.cols), 12, 12))
    H = asm.hessian(blocks).toarray()
    ref = np.zeros((asm.nf, asm.nf))
    for e, cols in enumerate(asm.cols):
        for i, ci in enumerate(cols):
            for j, cj in enumerate(cols):
                if ci >= 0 and cj >= 0:
                    ref[ci, cj] += blocks[e, i, j]
    assert np.array_equal(H, ref)
    g = rng.normal(size=(len(asm.cols), 12))
    gref = np.zeros(asm.nf)
    for e, cols in enumerate(asm.cols):
        for i, ci in enumerate(cols):
            if ci >= 0:
                gref[ci] += g[e, i]
    assert np.array_equal(asm.gradient(g), gref)


def test_assemblers_share_one_pattern_only_inside_shared_patterns(saddle):
    """Inside ``shared_patterns`` models of the same connectivity share one read-only pattern (and each
    assembler keeps its own factorization); outside, and for another connectivity, a pattern is built
    afresh, equal array for array; the block leaves nothing cached behind."""
    from evocad.simulation.correction.moves import apply_moves, candidate_moves

    m1, m2 = MechanicsModel(saddle), MechanicsModel(saddle)
    plain = S._Assembler(m1)
    with S.shared_patterns():
        a, b = S._Assembler(m1), S._Assembler(m2)
        assert a.pattern is b.pattern and a.pattern is not plain.pattern
        with S.shared_patterns():  # nested: the outer block's
            assert S._Assembler(m1).pattern is a.pattern
        import threading

        other_thread = []
        t = threading.Thread(target=lambda: other_thread.append(S._Assembler(m1).pattern))
        t.start()
        t.join()
        assert other_thread[0] is not a.pattern  # the block shares within its own thread only
        assert a.ldl is None and b.ldl is None
        S._factorize(a, S._damped(a, a.hessian(np.eye(12)[None].repeat(len(a.cols), 0)), 1e-8))
        assert a.ldl is not None and b.ldl is None
        with pytest.raises(ValueError):
            a.scatter.data[0] = 2.0  # shared: read only
        enable = candidate_moves(saddle, ("enable",))
        assert enable  # an enabled fold reorders the elements: another pattern
        other = apply_moves(saddle, enable[:1]).layout
        assert S._Assembler(MechanicsModel(other)).pattern is not a.pattern
    assert S._SHARED.patterns is None
    assert S._Assembler(m1).pattern is not a.pattern
    for k in ("fi", "cols", "gkeep", "indices", "indptr", "diag_pos", "tri", "tri_indices", "tri_indptr"):
        assert np.array_equal(getattr(plain, k), getattr(a, k)) and getattr(plain, k).dtype == getattr(a, k).dtype
    for k in ("data", "indices", "indptr"):
        assert np.array_equal(getattr(plain.scatter, k), getattr(a.scatter, k))


def test_a_solve_inside_shared_patterns_is_the_same_solve(saddle):
    """Sharing the pattern changes no number: the equilibrium is the same to the last bit."""
    ref = equilibrium(saddle, 1.0)
    with S.shared_patterns():
        equilibrium(saddle, 1.0)  # (the pattern is now cached and shared)
        got = equilibrium(saddle, 1.0)
    assert np.array_equal(got.poses, ref.poses) and got.info.iterations == ref.info.iterations


def _near_equilibrium(saddle, shift_mm: float):
    """The saddle's model, its equilibrium with every body moved by ``shift_mm``, and the merit there."""
    m = MechanicsModel(saddle)
    asm = S._Assembler(m)
    eq = equilibrium(saddle, 1.0)
    st = m.state(1.0)
    rho = 1e4 * st.k_hinge
    P = eq.poses.copy()
    P[:, :3, 3] += shift_mm * np.random.default_rng(7).standard_normal((len(P), 3))
    P[m.root] = eq.poses[m.root]
    R, t = P[:, :3, :3].copy(), P[:, :3, 3].copy()
    ev = S.evaluate(m, st, R, t, eq.lam, rho, derivatives=True)
    return m, asm, st, rho, eq.lam, R, t, ev, asm.gradient(ev.grad_blocks)


def _merit_in_round_off(monkeypatch, ev, raise_gradient: bool) -> list:
    """Make every trial merit come out a round-off (1e-14 relative) above ``ev``'s; with
    ``raise_gradient`` the derivatives of a trial report twice ``ev``'s gradient.  Returns the list the
    trial evaluations are appended to."""
    real, trials = S.evaluate, []

    def stub(model, st_, R_, t_, lam_, rho_, derivatives=False, **kw):
        out = real(model, st_, R_, t_, lam_, rho_, derivatives=derivatives, **kw)
        if not derivatives:
            out.phi = ev.phi + 1e-14 * abs(ev.phi)
            trials.append(out)
        elif raise_gradient and kw.get("base") is not None:
            out.grad_blocks = 2.0 * ev.grad_blocks
        return out

    monkeypatch.setattr(S, "evaluate", stub)
    return trials


def test_line_search_in_the_merits_round_off_takes_the_full_step_that_lowers_the_gradient(saddle, monkeypatch):
    """Where the merit cannot show a step's decrease (every trial comes out a round-off above the current
    merit, as measured on the 40x40 benchmark grid's last state), the full step is taken when it lowers the
    gradient, instead of backtracking to ever tinier accepted steps."""
    m, asm, st, rho, lam, R, t, ev, g = _near_equilibrium(saddle, 1e-5)
    trials = _merit_in_round_off(monkeypatch, ev, raise_gradient=False)
    accepted, Rn, tn, step, *_, trial = S._step(m, st, R, t, lam, rho, ev, g, asm, 1e-10, [], True)
    assert accepted and step == 1.0 and len(trials) == 1
    assert trial.grad_blocks is not None  # the derivatives of the accepted point, computed once
    assert np.linalg.norm(asm.gradient(trial.grad_blocks)) < np.linalg.norm(g)


def test_line_search_in_the_merits_round_off_stops_as_a_stall_when_the_gradient_does_not_fall(saddle, monkeypatch):
    m, asm, st, rho, lam, R, t, ev, g = _near_equilibrium(saddle, 1e-5)
    trials = _merit_in_round_off(monkeypatch, ev, raise_gradient=True)
    accepted, *_ = S._step(m, st, R, t, lam, rho, ev, g, asm, 1e-10, [], True)
    assert not accepted
    # it stops once the decrease still possible is below the merit's round-off (12 dampings x 40 halvings before)
    assert len(trials) < 40, f"{len(trials)} trial evaluations: the line search crept on"


def test_a_secant_step_that_fails_at_full_length_falls_back_to_the_plain_step(saddle, monkeypatch):
    """A secant-corrected direction is tried at full length only: when it fails the Armijo test the step
    is the one the solver takes without secant pairs (measured on the 40x40 benchmark grid: secant steps
    that backtracked to 1e-3..1e-5 of their length were 9 of one frame's 45 iterations), not a backtrack
    along the secant direction."""
    m, asm, st, rho, lam, R, t, ev, g = _near_equilibrium(saddle, 1e-5)
    plain = S._step(m, st, R, t, lam, rho, ev, g, asm, 1e-10, [], True)
    assert plain[0] and plain[3] == 1.0
    real, trials = S.evaluate, []

    def counted(*a, **k):
        if not k.get("derivatives"):
            trials.append(1)
        return real(*a, **k)

    monkeypatch.setattr(S, "evaluate", counted)
    # a descent direction six times too long: its full step raises the merit (backtracking along it would
    # accept a quarter of it, 1.5 times the plain step)
    monkeypatch.setattr(S, "secant_direction", lambda g_, solve_, pairs_: -6.0 * solve_(g_))
    pairs = [(np.ones_like(g), np.ones_like(g))]
    accepted, Rn, tn, step, _mu, dx, *_ = S._step(m, st, R, t, lam, rho, ev, g, asm, 1e-10, pairs, True)
    assert accepted and step == 1.0
    assert len(trials) == 2  # the secant step, then the plain one
    np.testing.assert_allclose(dx, plain[5], rtol=0, atol=1e-12 * np.abs(plain[5]).max())
    np.testing.assert_array_equal(tn, plain[2])


def test_contact_tolerance_stops_at_what_the_gradient_resolves(saddle):
    """A contact tolerance finer than the inner solve can resolve (1e-14 rad here; through the penalty a
    gap g shows in the gradient as rho g) no longer keeps the multiplier loop shifting multipliers the
    poses never answer: the solve converges in a few outer updates, with every penetration within
    2 tol_g / rho of its stop, and lands where the default tolerance does (to the gradient's accuracy)."""
    m = MechanicsModel(saddle)
    st = m.state(1.0)
    rho = 1e4 * st.k_hinge
    ref = equilibrium(saddle, 1.0)
    tight = equilibrium(saddle, 1.0, tol_contact=1e-14)
    assert tight.converged and tight.info.outer <= 10, tight.info.to_dict()
    ev = S.evaluate(m, st, tight.poses[:, :3, :3], tight.poses[:, :3, 3], tight.lam, rho, derivatives=True)
    floor = S._contact_tolerance(ev, 1e-12, 1e-6, 1e-14, rho)
    assert np.all(floor >= 1e-14) and np.all(floor == np.maximum(1e-14, 2 * S._tolerance(ev, 1e-12, 1e-6) / rho))
    assert float(np.maximum(0.0, -ev.gap).max()) <= 2 * float(floor.max())
    pts = lambda eq: saddle.points({b.id: eq.poses[i] for i, b in enumerate(saddle.bodies)})  # noqa: E731
    assert np.abs(pts(tight) - pts(ref)).max() < 1e-3


# ------------------------------------------------------------------------------ full Newton steps


def _loaded_state(layout, f=1.0, seed=0):
    """The model, its state at ``f`` and poses off equilibrium (the kinematic guess, jittered): every
    element carries a load, so the geometric stiffness is not small."""
    m = MechanicsModel(layout)
    st = m.state(f)
    P = m.tree_poses(f)
    rng = np.random.default_rng(seed)
    R = np.array([S.expmap(0.02 * rng.standard_normal(3)) @ p[:3, :3] for p in P])
    t = P[:, :3, 3] + 0.05 * rng.standard_normal((m.n, 3))
    return m, st, R, t


def _moved(el, k, h):
    """Element poses (Ra, ta, Rb, tb) with local coordinate ``k`` (t_a, w_a, t_b, w_b) moved by ``h``."""
    Ra, ta, Rb, tb = (x.copy() for x in el)
    e = np.zeros(3)
    e[k % 3] = h
    if k < 3:
        ta = ta + e
    elif k < 6:
        Ra = S.expmap(e) @ Ra
    elif k < 9:
        tb = tb + e
    else:
        Rb = S.expmap(e) @ Rb
    return Ra, ta, Rb, tb


def _frozen_load_hessian(jacobian_of, el, f, h=1e-6):
    """Central differences of ``J(x)^T f`` with the loads ``f`` held, symmetrized (the difference of the
    rotation increments' non-commutativity is antisymmetric: -[g_w]x / 2)."""
    cols = [(np.einsum("mij,mi->mj", jacobian_of(_moved(el, k, h)), f)
             - np.einsum("mij,mi->mj", jacobian_of(_moved(el, k, -h)), f)) / (2 * h) for k in range(12)]
    G = np.stack(cols, 2)
    return 0.5 * (G + np.swapaxes(G, 1, 2))


def test_geometric_stiffness_is_the_second_derivative_of_the_element_loads(saddle):
    """``_geometric`` against finite differences of ``J(x)^T f`` (loads held): the rigid and stretch
    elements to the differences' accuracy, the fold elements (frames held at their hinge coordinate)
    within the log map's own curvature it drops (~ moment x |phi|, the strain rotation); and it is not
    small beside the Gauss-Newton blocks (what Gauss-Newton leaves out)."""
    m, st, R, t = _loaded_state(saddle)
    rho = 1e4 * st.k_hinge
    lam = np.zeros(len(m.fold_ids))
    ev = S.evaluate(m, st, R, t, lam, rho, derivatives=True, hessian="geometric")
    gn = S.evaluate(m, st, R, t, lam, rho, derivatives=True)
    assert np.array_equal(ev.hess_blocks, gn.hess_blocks) and np.array_equal(ev.grad_blocks, gn.grad_blocks)
    assert gn.geo_blocks is None
    el = S._element_poses(m, R, t)
    nf = len(m.fold_ids)
    other = S._other_terms(st, el[4:])
    fd = _frozen_load_hessian(lambda e: S._jacobian(S._other_terms(st, e)["_x"]), el[4:], st.k_other * other["e"])
    G = ev.geo_blocks[nf:]
    assert np.abs(G - fd).max() <= 1e-3 * np.abs(fd).max()
    assert np.abs(G - np.swapaxes(G, 1, 2)).max() == 0.0
    fold = S._fold_terms(m, st, el[:4], lam, rho)
    Ca, Cb, _ = m.fold_frames.at(fold["_x"][3])
    load = fold["kf"] * fold["e"]
    load[:, 1] = -(st.k_hinge * (fold["q_eff"] - st.q_nat) + fold["mu"])
    fd = _frozen_load_hessian(lambda e: S._jacobian(S._strain(*e, Ca, Cb)[1]), el[:4], load)
    G = ev.geo_blocks[:nf]
    phi = np.linalg.norm(fold["_x"][5][5], axis=1)
    err = np.abs(G - fd).max(axis=(1, 2))
    # the dropped curvature of log is ~ |f_phi| |phi| (measured up to 0.17 of it here, 1.8 % of |G|)
    assert np.all(err <= 0.25 * phi * np.linalg.norm(load[:, :3], axis=1) + 1e-6 * np.abs(fd).max())
    assert np.abs(ev.geo_blocks).max() > 1e-2 * np.abs(ev.hess_blocks).max()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_full_newton_steps_reach_the_same_equilibrium_in_fewer_iterations(seed):
    """From an equilibrium moved 0.05 mm at random, Gauss-Newton plus the geometric stiffness gets back
    in fewer iterations than Gauss-Newton alone (measured 7-8 against 10-12 on double_curvature; 16-17
    against 22-26 on the 10x10 benchmark grid), to the same poses."""
    L = solve_layout(load_design(MODELS / "double_curvature.toml"))
    eq = equilibrium(L, 1.0)
    m = MechanicsModel(L)
    asm = S._Assembler(m)
    st = m.state(1.0)
    R0, t0 = eq.poses[:, :3, :3], eq.poses[:, :3, 3]
    v = np.random.default_rng(seed).standard_normal(len(asm.fi))
    R, t = S._apply(R0, t0, v, asm.fi, m.n, 0.05 / S._displacement(asm, m, v))
    out = {geo: S.solve(m, st, R.copy(), t.copy(), eq.lam, geometric=geo) for geo in (False, True)}
    gn, full = out[False][3], out[True][3]
    assert gn.converged and full.converged
    assert full.iterations < gn.iterations
    assert full.factorizations >= full.iterations  # a failed Newton step counts its factorization
    for geo in (False, True):
        assert np.abs(out[geo][1] - t0).max() < 1e-5


def test_preview_frames_keep_gauss_newton_and_the_last_frame_takes_newton_steps(saddle):
    """The activation path's preview frames are the Gauss-Newton path (bit for bit: a snap-through between
    frames may take another branch with other steps), the last frame (solved fully) converges in no more
    iterations with the full Newton steps, to the same equilibrium."""
    new = simulate_mechanics(saddle, frames=9)
    old = simulate_mechanics(saddle, frames=9, geometric=False)
    assert new.metrics["converged"] and old.metrics["converged"]
    assert np.array_equal(new.positions[:-1], old.positions[:-1])
    assert np.abs(new.positions[-1] - old.positions[-1]).max() < 1e-5
    assert new.log[-1]["iterations"] <= old.log[-1]["iterations"]
    assert [e["iterations"] for e in new.log[:-1]] == [e["iterations"] for e in old.log[:-1]]


def test_superlu_takes_gauss_newton_steps_only(saddle, monkeypatch):
    """SuperLU cannot tell whether the full Hessian is positive definite: its solves stay Gauss-Newton."""
    monkeypatch.setenv("EVOCAD_FACTORIZATION", "superlu")
    a = equilibrium(saddle, 1.0)
    b = equilibrium(saddle, 1.0, geometric=False)
    assert np.array_equal(a.poses, b.poses) and a.info.iterations == b.info.iterations


def test_an_indefinite_full_hessian_is_refused_and_the_gauss_newton_step_taken(saddle, monkeypatch):
    """Where Gauss-Newton plus the geometric stiffness is not positive definite the Newton step is None
    (one factorization spent) and the solve goes on with Gauss-Newton steps."""
    m, st, R, t = _loaded_state(saddle)
    rho = 1e4 * st.k_hinge
    lam = np.zeros(len(m.fold_ids))
    asm = S._Assembler(m)
    ev = S.evaluate(m, st, R, t, lam, rho, derivatives=True, hessian="geometric")
    g = asm.gradient(ev.grad_blocks)
    ev.geo_blocks = ev.geo_blocks - 10.0 * ev.hess_blocks  # make it indefinite
    assert S._newton_step(m, st, R, t, lam, rho, ev, g, asm, 1e-10, True, 64) is None
    calls = []
    real = S._newton_step
    monkeypatch.setattr(S, "_newton_step", lambda *a: calls.append(1))
    res = S.solve(m, st, R, t, lam)
    monkeypatch.setattr(S, "_newton_step", real)
    ref = S.solve(m, st, R, t, lam, geometric=False)
    assert calls and res[3].converged
    assert np.array_equal(res[1], ref[1])  # every step Gauss-Newton: the Gauss-Newton solve
    assert res[3].factorizations == ref[3].factorizations + len(calls)
