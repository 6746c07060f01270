"""The build pipeline's shortcuts (issue 13) give what the full computation gives: the sensitivity columns
from a model of the touched elements only equal those of the whole edited layout; moves applied without
building a new Layout edit the same bodies and joints; the branch check's preview-tolerance solve reports
the single state of a part as such, and refines a distinct one to the solver's full tolerance."""

from __future__ import annotations

import numpy as np
import pytest

from evocad import solve_layout
from evocad.app import pipeline
from evocad.simulation.correction import Move, apply_moves
from evocad.simulation.correction.moves import candidate_moves
from evocad.simulation.correction.sensitivity import _move_columns, _rows
from evocad.simulation.mechanics import equilibrium
from evocad.simulation.mechanics.model import MechanicsModel
from evocad.simulation.mechanics.solver import _Assembler, evaluate

SINE4 = {"name": "sine4", "target": {"surface": "4*sin(2*pi*x/40)"}, "grid": {"size": [40.0, 40.0], "cells": [4, 4]},
         "alignment": {"method": "length"}, "layout": {"stretch": "none"}}


@pytest.fixture(scope="module")
def sine4():
    return solve_layout(SINE4, correct=False)


@pytest.fixture(scope="module")
def sine4_eq(sine4):
    return equilibrium(sine4, 1.0)


def _full_column(layout, eq, move, model, asm, base_blocks):
    """``dg`` of one move from a model of the whole edited layout (what the columns were before)."""
    ms = apply_moves(layout, [move], skip_invalid=True)
    if ms.touched[0] is None:
        return None
    m2 = MechanicsModel(ms.layout)
    st2 = m2.state(1.0)
    from evocad.simulation.correction.moves import shifted_poses
    from evocad.simulation.correction.sensitivity import carried_multipliers

    P = shifted_poses(eq.poses, ms.shifts)
    lam2 = carried_multipliers(model.fold_ids, eq.lam, m2.fold_ids)
    ev2 = evaluate(m2, st2, P[:, :3, :3], P[:, :3, 3], lam2, 1e4 * st2.k_hinge, derivatives=True)
    row_of, row2 = _rows(model), _rows(m2)
    col = np.zeros(asm.nf)
    for jk in ms.touched[0]:
        e = row_of[jk]
        c = asm.gcols[12 * e: 12 * e + 12]
        ok = c >= 0
        np.add.at(col, c[ok], (ev2.grad_blocks[row2[jk]] - base_blocks[e])[ok])
    return col


def test_sensitivity_columns_of_the_touched_elements_equal_the_whole_models(sine4, sine4_eq):
    moves = candidate_moves(sine4, ("gap", "diameter", "plane", "enable"))
    assert {m.kind for m in moves} >= {"gap", "plane"}
    model = MechanicsModel(sine4)
    asm = _Assembler(model)
    st = model.state(1.0)
    ev = evaluate(model, st, sine4_eq.poses[:, :3, :3], sine4_eq.poses[:, :3, 3], sine4_eq.lam,
                  1e4 * st.k_hinge, derivatives=True)
    B, valid = _move_columns(sine4, sine4_eq, moves, model, asm, ev.grad_blocks)
    B = B.toarray()
    checked = nonzero = 0
    for i, m in enumerate(moves):
        col = _full_column(sine4, sine4_eq, m, model, asm, ev.grad_blocks)
        assert (col is not None) == bool(valid[i]), m
        if col is None:
            continue
        nonzero += bool(np.abs(col).max() > 0.0)  # (a stop that is not engaged: a diameter changes nothing)
        np.testing.assert_allclose(B[:, i], col, rtol=0, atol=1e-12 * max(1.0, np.abs(col).max()))
        checked += 1
    assert checked >= 10 and nonzero >= checked // 2  # columns that are all zero would make this vacuous


def test_moves_without_a_new_layout_edit_the_same_bodies_and_joints(sine4):
    folds = [i for i, j in enumerate(sine4.joints) if j.kind == "fold" and j.primitive is not None]
    moves = [Move(folds[3], "gap", 1.0), Move(folds[5], "plane", 2.0), Move(folds[7], "diameter", -1.0)]
    full = apply_moves(sine4, moves)
    light = apply_moves(sine4, moves, materialize=False)
    assert light.layout is None and full.layout is not None
    assert light.shifts == full.shifts and light.touched == full.touched
    assert [j.to_dict() for j in light.joints] == [j.to_dict() for j in full.layout.joints]
    for b0, b1 in zip(light.bodies, full.layout.bodies):
        assert b0.id == b1.id and np.array_equal(b0.flat, b1.flat) and b0.length == b1.length


def test_branch_check_preview_reports_a_single_state(sine4, sine4_eq):
    pts = sine4.points({b.id: sine4_eq.poses[i] for i, b in enumerate(sine4.bodies)})
    br = pipeline.branch_check(sine4, sine4_eq, pts)
    voxel = sine4.profile.printer.xy_resolution
    assert br["tolerance"] == "preview" and br["converged"]
    assert not br["multistable"] and br["lower_energy"] == "same state"
    assert br["max_apart_mm"] < pipeline.BRANCH_REFINE * voxel


def test_branch_check_refines_a_distinct_state_to_full_tolerance(sine4, sine4_eq, monkeypatch):
    """With the refinement threshold at zero every second state is refined: it must then be the state a
    full-tolerance solve from the design configuration reaches (what the check solved before)."""
    pts = sine4.points({b.id: sine4_eq.poses[i] for i, b in enumerate(sine4.bodies)})
    monkeypatch.setattr(pipeline, "BRANCH_REFINE", 0.0)
    br = pipeline.branch_check(sine4, sine4_eq, pts)
    assert br["tolerance"] == "full" and br["lower_energy"] in ("prediction", "other")
    P = np.array([b.target for b in sine4.bodies], float)
    root = next(i for i, b in enumerate(sine4.bodies) if b.id == (sine4.meta.get("root") or sine4.bodies[0].id))
    P = (sine4.bodies[root].flat @ np.linalg.inv(P[root])) @ P
    full = equilibrium(sine4, 1.0, initial=P)
    assert br["max_apart_mm"] == pytest.approx(pipeline._apart(sine4, full, pts), abs=1e-6)
    assert br["energy_Nmm"] == pytest.approx(float(full.energy_by_kind["total"]), rel=1e-6)


def test_release_memory_hands_freed_heap_back():
    """After freeing many small allocations (what OCCT's STEP model is), trimming returns memory: the
    resident size does not grow, and on glibc it shrinks."""
    import sys

    from evocad._memory import release_memory

    def rss_mb() -> float:
        with open("/proc/self/status") as f:
            return next(int(ln.split()[1]) / 1024 for ln in f if ln.startswith("VmRSS"))

    if not sys.platform.startswith("linux"):
        assert release_memory() in (True, False)
        return
    junk = [bytes(200) for _ in range(1_000_000)]  # ~250 MB of small heap blocks
    before = rss_mb()
    del junk
    trimmed = release_memory()
    after = rss_mb()
    assert isinstance(trimmed, bool)
    assert after <= before
    if trimmed:
        assert after < before - 50


def test_sensitivities_in_blocks_equal_the_dense_product(monkeypatch):
    """``J = -(B^T H^-1 D^T V)^T`` solved a few sketch directions at a time is the product formed whole."""
    from scipy.sparse.linalg import splu
    import scipy.sparse as sp

    from evocad.simulation.correction import sensitivity

    rng = np.random.default_rng(3)
    nf, n3, k, m = 40, 30, 11, 17
    A = rng.standard_normal((nf, nf))
    H = sp.csc_matrix(A @ A.T + nf * np.eye(nf))
    D = rng.standard_normal((n3, nf))
    V = rng.standard_normal((n3, k))
    B = sp.random(nf, m, density=0.2, random_state=4, format="csc")
    lu = splu(H)
    dense = -(B.T @ np.linalg.solve(H.toarray(), D.T @ V)).T
    for chunk in (1, 4, k, 100):
        monkeypatch.setattr(sensitivity, "CHUNK", chunk)
        J = sensitivity._sensitivities(lu.solve, lambda W: D.T @ W, V, B)
        assert J.shape == (k, m)
        np.testing.assert_allclose(J, dense, rtol=1e-10, atol=1e-12 * np.abs(dense).max())


def test_linearization_does_not_depend_on_the_block_size(sine4, sine4_eq, monkeypatch):
    from evocad.simulation.correction import sensitivity

    moves = candidate_moves(sine4, ("gap", "diameter", "plane", "enable"))
    whole = sensitivity.linearize(sine4, sine4_eq, moves, seed=1)
    monkeypatch.setattr(sensitivity, "CHUNK", 7)
    blocks = sensitivity.linearize(sine4, sine4_eq, moves, seed=1)
    assert whole.J.shape[0] > 7 and whole.J.shape[1] >= 10 and np.abs(whole.J).max() > 0
    assert blocks.moves == whole.moves and blocks.solves == whole.solves
    np.testing.assert_array_equal(blocks.r, whole.r)
    np.testing.assert_allclose(blocks.J, whole.J, rtol=0, atol=1e-12 * np.abs(whole.J).max())


def test_linearization_puts_the_plane_columns_first(sine4, sine4_eq):
    """The plane rotations' columns come first and the discrete moves' after them, each kind in the order
    given (the greedy choice reads the discrete block in place); the columns are those of the moves linearized one kind at a time."""
    from evocad.simulation.correction import sensitivity

    moves = candidate_moves(sine4, ("gap", "diameter", "plane", "enable"))
    lin = sensitivity.linearize(sine4, sine4_eq, moves, seed=1)
    kinds = [m.kind for m in lin.moves]
    n_plane = kinds.count("plane")
    assert 0 < n_plane < len(kinds) and set(kinds[:n_plane]) == {"plane"} and "plane" not in kinds[n_plane:]
    order = {m: i for i, m in enumerate(moves)}
    assert [order[m] for m in lin.moves[:n_plane]] == sorted(order[m] for m in lin.moves[:n_plane])
    assert [order[m] for m in lin.moves[n_plane:]] == sorted(order[m] for m in lin.moves[n_plane:])
    planes = sensitivity.linearize(sine4, sine4_eq, [m for m in moves if m.kind == "plane"], seed=1)
    assert planes.moves == lin.moves[:n_plane]
    np.testing.assert_allclose(planes.J, lin.J[:, :n_plane], rtol=0, atol=1e-12 * np.abs(lin.J).max())


def test_the_fallback_proposal_from_the_kept_columns_is_the_same(sine4, sine4_eq):
    """The correction keeps only the fallback proposal's columns (gap and plane) through a round's solves:
    proposing from them gives the batch and prediction that proposing from all columns gives."""
    from evocad.simulation.correction import _propose, _restrict, sensitivity

    moves = candidate_moves(sine4, ("gap", "diameter", "plane", "enable"))
    lin = sensitivity.linearize(sine4, sine4_eq, moves, seed=1)
    kept = _restrict(lin, {"gap", "plane"})
    assert _restrict(lin, {"gap", "diameter", "plane", "enable"}) is lin and _restrict(kept, {"gap", "plane"}) is kept
    assert {m.kind for m in kept.moves} == {"gap", "plane"} and kept.J.shape[1] < lin.J.shape[1]
    full, pred = _propose(lin, 50, {"gap", "plane"})
    again, pred2 = _propose(kept, 50, {"gap", "plane"})
    assert full and again == full and pred2 == pred


def test_remembered_fold_shapes_are_the_computed_ones_per_profile(sine4):
    """The fold primitives the moves remember per voxel pair are the ones computed afresh, and two profiles
    (here a coarser printer) never share an entry."""
    from dataclasses import replace

    from evocad.simulation.correction import moves as mv

    p = sine4.profile
    coarse = replace(p, printer=replace(p.printer, xy_resolution=2 * p.printer.xy_resolution))
    res = p.printer.xy_resolution
    args = [(g * res, d * res, printed) for g in (1, 2, 3, 5, 8) for d in (20, 24, 28, 33) for printed in (0.0, 9.0)]
    got = {}
    for prof in (p, coarse, p):
        for gap, dia, printed in args:
            a = mv.fold_primitive(prof, gap, dia, column="real", printed=printed, calibrated_only=False)
            mv._SHAPES.clear()
            b = mv.fold_primitive(prof, gap, dia, column="real", printed=printed, calibrated_only=False)
            assert a == b
            got[(id(prof), gap, dia, printed)] = a
    assert sum(v is not None for v in got.values()) >= 10
    assert any(got[(id(p), g, d, q)] != got[(id(coarse), g, d, q)] for g, d, q in args)


def test_edited_joints_get_their_own_meta_only_when_materialized(sine4):
    k = [i for i, j in enumerate(sine4.joints) if j.kind == "fold" and j.primitive is not None][2]
    before = sine4.joints[k].to_dict()
    full = apply_moves(sine4, [Move(k, "gap", 1.0)])
    light = apply_moves(sine4, [Move(k, "gap", 1.0)], materialize=False)
    assert full.layout.joints[k] is not sine4.joints[k] and full.layout.joints[k].meta is not sine4.joints[k].meta
    full.layout.joints[k].meta["probe"] = 1
    assert "probe" not in sine4.joints[k].meta
    assert light.joints[k] is not sine4.joints[k] and light.joints[k].ideal is not sine4.joints[k].ideal
    assert light.joints[k].primitive["gap_mm"] != sine4.joints[k].primitive["gap_mm"]
    assert sine4.joints[k].to_dict() == before  # the input layout is not changed
