"""Sensitivities of the registered equilibrium shape to the printable moves (implicit function theorem).

At an equilibrium ``g(x, theta) = 0`` (``g`` the gradient of the merit over the free body poses ``x``,
with the stops' augmented-Lagrangian terms at the converged multipliers, so an engaged stop acts as the
stiff unilateral spring it is) a small change ``d theta`` moves the poses by
``dx = -H^-1 (dg/dtheta) d theta``, ``H`` the Gauss-Newton Hessian.  ``dg/dtheta`` of a move is the change
of its own elements' gradient blocks at the same poses (a secant over the move's real step: a stopper gap
changes by a whole voxel, so the element response is taken exactly and only the structure is
linearized).  Moves that touch no common element are evaluated together in one model.

The measured residual is the registered point error ``r``; the rigid registration is free, so ``r`` and
every column are projected onto the complement of the six rigid motions.  With many points the residual
space is sketched: the exact direction of ``r`` plus random directions scaled so that squared norms stay
unbiased; ``J`` costs one factorization of ``H`` and one solve per sketch direction (not per move).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import scipy.sparse as sp

from ..._memory import release_memory
from ...metrics import rigid_register
from ..mechanics.model import MechanicsModel
from ..mechanics.solver import _Assembler, _damped, _factorize, evaluate
from .moves import Move, apply_moves, joints_by_body, shifted_poses

__all__ = ["Linearization", "linearize", "registered_residual", "carried_multipliers"]

#: residual spaces up to this many numbers are used exactly; larger ones are sketched to this size
SKETCH = 480


@dataclass
class Linearization:
    """``r`` (k,) the projected registered residual in the (possibly sketched) residual space, ``J`` (k, m)
    its change per move (secant over the move's step), ``moves`` the m moves with a valid column (the
    plane rotations first, then the discrete moves, each kind in the order given),
    ``solves`` the right-hand sides solved with the factorized Hessian."""

    r: np.ndarray
    J: np.ndarray
    moves: list[Move]
    solves: int
    exact: bool
    fold_ids: np.ndarray  # joints of the fold elements of the linearized model (order of the multipliers)


def registered_residual(layout: Any, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points (N, 3) registered onto the target, rotation, translation of the registration)."""
    pts = layout.points({b.id: poses[i] for i, b in enumerate(layout.bodies)})
    R, t = rigid_register(pts, layout.target_points)
    return pts @ R.T + t, R, t


def _rigid_basis(q: np.ndarray) -> np.ndarray:
    """Orthonormal basis (3N, 6) of the registered points' rigid motions."""
    c = q - q.mean(axis=0)
    G = np.zeros((q.size, 6))
    for a in range(3):
        e = np.zeros(3)
        e[a] = 1.0
        G[:, a] = np.cross(e, c).ravel()
        G[a::3, 3 + a] = 1.0
    Q, _ = np.linalg.qr(G)
    return Q


def _points_adjoint(layout: Any, poses: np.ndarray, Rg: np.ndarray,
                    asm: _Assembler) -> Callable[[np.ndarray], np.ndarray]:
    """``V -> D^T V`` ((3N, k) -> (n_free, k)): D the registered points' derivative by the free pose
    increments (set up once, applied to any number of blocks)."""
    n = len(layout.bodies)
    fmap = np.full(6 * n, -1, np.int64)
    fmap[asm.fi] = np.arange(asm.nf)
    if layout.kind == "grid":
        idx = np.array([layout.body_index(b) for b in layout.point_bodies])
        rows = [fmap[6 * idx + c] for c in range(3)]
        keeps = [r >= 0 for r in rows]

        def grid(V: np.ndarray) -> np.ndarray:
            out = np.zeros((asm.nf, V.shape[1]))
            Vp = np.einsum("ji,njk->nik", Rg, V.reshape(len(idx), 3, -1))  # Rg^T v per point
            for c in range(3):
                np.add.at(out, rows[c][keeps[c]], Vp[keeps[c], c, :])
            return out

        return grid
    # curves: the vertices depend on the bar frames; difference quotients (small chains)
    from ..mechanics.solver import expmap

    base = layout.points({b.id: poses[i] for i, b in enumerate(layout.bodies)}) @ Rg.T
    h = 1e-6
    D = np.zeros((base.size, asm.nf))
    for col, dof in enumerate(asm.fi):
        i, c = divmod(int(dof), 6)
        P = poses.copy()
        if c < 3:
            P[i, c, 3] += h
        else:
            w = np.zeros(3)
            w[c - 3] = h
            P[i, :3, :3] = expmap(w[None])[0] @ P[i, :3, :3]
        pts = layout.points({b.id: P[k] for k, b in enumerate(layout.bodies)}) @ Rg.T
        D[:, col] = (pts - base).ravel() / h
    return lambda V: D.T @ V


def _batches(layout: Any, moves: list[Move]) -> list[list[int]]:
    """Groups of move indices whose moves share no element (one model evaluation per group)."""
    by_body: dict[str, list[int]] = {}
    for k, j in enumerate(layout.joints):
        by_body.setdefault(j.a, []).append(k)
        by_body.setdefault(j.b, []).append(k)
    groups: list[tuple[str, float, set[int], list[int]]] = []
    for mi, m in enumerate(moves):
        j = layout.joints[m.joint]
        foot = {m.joint}
        if m.kind != "plane":
            for bid in (j.a, j.b):
                if layout.body(bid).kind == "bar":
                    foot |= set(by_body[bid])
        for kind, step, used, members in groups:
            if kind == m.kind and step == m.step and not (used & foot):
                used |= foot
                members.append(mi)
                break
        else:
            groups.append((m.kind, m.step, set(foot), [mi]))
    return [g[3] for g in groups]


def linearize(layout: Any, eq: Any, moves: list[Move], *, seed: int = 0) -> Linearization:
    """The linearized registered residual of ``layout`` at its equilibrium ``eq`` (full activation) and
    its secant change for each of ``moves`` (see the module docs)."""
    model = MechanicsModel(layout)
    st = model.state(1.0)
    asm = _Assembler(model)
    R, t = eq.poses[:, :3, :3], eq.poses[:, :3, 3]
    rho = 1e4 * st.k_hinge
    ev = evaluate(model, st, R, t, eq.lam, rho, derivatives=True)
    # the solver's sparse Cholesky (PARDISO where installed) of the barely damped Hessian
    fac = _factorize(asm, _damped(asm, asm.hessian(ev.hess_blocks), 1e-12))
    ev.hess_blocks = None  # (only the gradient blocks are read after this)
    q, Rg, _ = registered_residual(layout, eq.poses)
    r = (q - layout.target_points).ravel()
    Q = _rigid_basis(q)
    r = r - Q @ (Q.T @ r)
    nr = r.size
    exact = nr <= SKETCH
    if exact:
        S = np.eye(nr)
    else:
        rng = np.random.default_rng(seed)
        Z = rng.standard_normal((nr, SKETCH - 1))
        rhat = r / max(np.linalg.norm(r), 1e-300)
        Z -= np.outer(rhat, rhat @ Z)
        Z, _ = np.linalg.qr(Z)
        S = np.hstack([rhat[:, None], Z * np.sqrt((nr - 1) / (SKETCH - 1))])
        del Z
    # the sketch's residual and directions off the rigid motions; the sketch itself is not needed after
    r_s, V, k = S.T @ r, S - Q @ (Q.T @ S), int(S.shape[1])
    del S
    release_memory()  # (the sketch's QR temporaries came from the heap: back before J is made)
    B, valid = _move_columns(layout, eq, moves, model, asm, ev.grad_blocks)
    # the plane moves first, then the discrete ones (each in the given order): a round's discrete columns
    # are then one block of J that the greedy choice reads in place (30x30: a 47 MiB copy less)
    plane = np.array([m.kind == "plane" for m in moves], bool)
    keep = np.concatenate([np.flatnonzero(valid & plane), np.flatnonzero(valid & ~plane)])
    J = _sensitivities(lambda W: fac.solve(W), _points_adjoint(layout, eq.poses, Rg, asm), V, B[:, keep].tocsc())
    return Linearization(r_s, J, [moves[i] for i in keep], k, exact, model.fold_ids.copy())


#: sketch directions solved at once: the (n_free, CHUNK) blocks are what the linearization holds at a time
#: (48 -> 16: 30x30 build grid, 9.4 -> 3.1 MB a block; J the same to the last bit there and at 10x10, where 8
#: directions per PARDISO solve already round differently)
CHUNK = 16


def _sensitivities(solve: Any, adjoint: Any, V: np.ndarray, B: sp.csc_matrix) -> np.ndarray:
    """``J = -(B^T H^-1 D^T V)^T`` (k, m) over blocks of :data:`CHUNK` columns of ``V`` (3N, k): ``solve``
    applies ``H^-1`` to an (n_free, c) block, ``adjoint`` gives ``D^T`` of a (3N, c) block, ``B`` (n_free, m)
    the moves' gradient changes.  Only one block of the dense (n_free, k) solves exists at a time."""
    k = V.shape[1]
    J = np.empty((k, B.shape[1]))
    BT = B.T.tocsr()
    for c0 in range(0, k, CHUNK):
        Y = solve(adjoint(V[:, c0:c0 + CHUNK]))
        J[c0:c0 + Y.shape[1]] = -(BT @ Y).T
    return J


def carried_multipliers(old_ids: np.ndarray, lam: np.ndarray, new_ids: np.ndarray) -> np.ndarray:
    """Stop multipliers (N mm) of the fold elements ``new_ids`` (joint indices) from those of ``old_ids``;
    a fold element that is new starts at 0."""
    by_joint = dict(zip(np.asarray(old_ids).tolist(), np.asarray(lam).tolist()))
    return np.array([by_joint.get(int(k), 0.0) for k in new_ids], float)


class _Elements:
    """A layout's bodies with only some of its joints: what :class:`MechanicsModel` reads of a layout
    (bodies, joints, profile, the root), so the model of a few changed elements costs what they cost."""

    def __init__(self, layout: Any, bodies: list, joints: list):
        self.bodies, self.joints, self.profile = bodies, joints, layout.profile
        self.meta = {"root": layout.meta.get("root") or layout.bodies[0].id}


def _rows(model: MechanicsModel) -> dict[int, int]:
    """Joint index -> row of its element in the model's gradient blocks (fold elements first)."""
    out = {int(k): i for i, k in enumerate(model.fold_ids)}
    out.update({int(k): len(model.fold_ids) + i for i, k in enumerate(model.other_ids)})
    return out


def _move_columns(layout: Any, eq: Any, moves: list[Move], model: MechanicsModel, asm: _Assembler,
                  base_blocks: np.ndarray) -> tuple[sp.csc_matrix, np.ndarray]:
    """``dg`` of every move (n_free, m) sparse, and which moves are printable."""
    row_of = _rows(model)
    rows, cols, vals = [], [], []
    valid = np.zeros(len(moves), bool)
    by_body = joints_by_body(layout)
    gcols = asm.gcols.reshape(-1, 12)  # per element: the free columns of its two bodies' 12 coordinates
    for group in _batches(layout, moves):
        ms = apply_moves(layout, [moves[i] for i in group], skip_invalid=True, materialize=False, by_body=by_body)
        sub = sorted(set().union(*[t for t in ms.touched if t is not None]))
        if not sub:
            continue
        # a model of the touched elements only (every body kept, same order): the others are unchanged
        m2 = MechanicsModel(_Elements(layout, ms.bodies, [ms.joints[k] for k in sub]))
        orig = np.array(sub, int)
        row2 = {int(orig[k]): r for k, r in _rows(m2).items()}  # an enabled rigid connection becomes a fold element
        st2 = m2.state(1.0)
        P = shifted_poses(eq.poses, ms.shifts)
        lam2 = carried_multipliers(model.fold_ids, eq.lam, orig[m2.fold_ids])
        ev2 = evaluate(m2, st2, P[:, :3, :3], P[:, :3, 3], lam2, 1e4 * st2.k_hinge, derivatives=True)
        es, e2s, mis = [], [], []  # per changed element: its row in both models, the move's column
        for mi, touched in zip(group, ms.touched):
            if touched is None:
                continue
            valid[mi] = True
            for jk in touched:
                es.append(row_of[jk])
                e2s.append(row2[jk])
                mis.append(mi)
        if es:
            c = gcols[es]  # the same two bodies in both models
            ok = c >= 0
            rows.append(c[ok])
            cols.append(np.broadcast_to(np.array(mis)[:, None], c.shape)[ok])
            vals.append((ev2.grad_blocks[e2s] - base_blocks[es])[ok])
    if rows:
        B = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(asm.nf, len(moves)))
    else:
        B = sp.csc_matrix((asm.nf, len(moves)))
    return B, valid
