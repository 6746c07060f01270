"""Quantization-aware correction: change a quantized layout's printable choices until the simulated
shape (the mechanics equilibrium at full activation) stops getting closer to the target.

Each round (see :func:`correct_layout`):

1. linearize the registered equilibrium shape in every neighbouring printable move
   (:mod:`.sensitivity`: implicit-function derivative, one Hessian factorization per round);
2. solve the continuous relaxation (fold-plane rotations in degrees, stopper gaps and diameters as if
   continuous) as damped least squares inside a trust region;
3. keep the relaxed plane rotations and choose the discrete moves (gap or diameter +-1 voxel, at most one
   per joint) greedily on the linear model, then re-fit the plane rotations to them;
4. verify the batch by a real equilibrium solve warm-started from the current one; accept it only if
   the simulated RMS error went down, else halve it (planes halved, the better-ranked half of the
   discrete moves kept) and solve again, at most ``backtracks`` times; if nothing passes, propose again
   without the largest moves (rigid connections made joints, stopper diameters).

The corrected layout is finally solved cold, as :func:`~evocad.simulation.mechanics.equilibrium` does
for the prediction, and that is what is reported; if that is not better than the input (a grid can have
more than one equilibrium branch), the input layout is returned unchanged.

It stops when a round gains less than ``tol_rel`` of the error, finds nothing to gain, or after
``rounds`` rounds.  The error can only go down: every accepted layout is simulated and better.
Warm starts go through :class:`~evocad.simulation.mechanics.equilibrium.Path` (its current poses and
contact multipliers set to the previous equilibrium's).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..._memory import release_memory
from ...metrics import shape_error
from ..mechanics.equilibrium import Equilibrium, Path, one_blas_thread, equilibrium
from ..mechanics import pardiso
from ..mechanics.solver import shared_patterns
from .moves import Move, apply_moves, candidate_moves, shifted_poses
from .sensitivity import Linearization, carried_multipliers, linearize

__all__ = ["correct_layout", "Correction", "Move", "apply_moves"]

METHOD = ("implicit-function sensitivities of the mechanics equilibrium; damped least squares over the "
          "relaxed choices, greedy voxel moves on the linear model, each batch verified by a warm-started "
          "equilibrium solve")

PLANE_LIMIT_DEG = 8.0  # trust region of one round's plane rotation change
RELAXED_LIMIT = 1.5  # voxels, trust region of the relaxed gap / diameter change


@dataclass
class Correction:
    """The corrected layout, its equilibrium, and the record (``record`` goes into the layout's
    ``meta["optimizer"]["correction"]``)."""

    layout: Any
    equilibrium: Equilibrium
    record: dict[str, Any] = field(default_factory=dict)


def _release() -> None:
    """Freed memory back to the system (heap and MKL's buffers) between the search's solves: the
    linearization's large arrays are mapped fresh, so heap space freed by a solve would otherwise add
    to their peak (30x30 build grid: the rounds' peaks 643-705 -> 616-678 MiB resident)."""
    release_memory()
    pardiso.free_buffers()


def _error(layout: Any, eq: Equilibrium) -> dict[str, float]:
    pts = layout.points({b.id: eq.poses[i] for i, b in enumerate(layout.bodies)})
    e = shape_error(pts, layout.target_points, register=True)
    return {k: float(e[k]) for k in ("rms_mm", "max_mm", "rms_pct_diag", "max_pct_diag")}


def warm_equilibrium(layout: Any, previous: Equilibrium, shifts: dict[int, float], fold_ids: np.ndarray) -> Equilibrium:
    """The full-activation equilibrium of ``layout`` from ``previous`` (a nearby layout's, same bodies and
    joints; ``shifts`` the bodies whose frames moved along their axes, mm; ``fold_ids`` the joints of
    its fold elements); a cold solve if that fails."""
    path = Path(layout)
    P = shifted_poses(previous.poses, shifts)
    lam = carried_multipliers(fold_ids, previous.lam, path.model.fold_ids)
    path.start_from(P, lam)
    path.f = 1.0
    eq = path.solve(1.0)
    return eq if eq.converged else equilibrium(layout, 1.0)


def _damped(J: np.ndarray, r: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """``argmin |r + J d|^2 + mu |d|^2`` with the smallest damping ``mu`` (a factor 4 ladder) that keeps
    ``|d_i| <= limit_i``; solved in the residual space (``k x k``)."""
    if J.shape[1] == 0:
        return np.zeros(0)
    JJ = J @ J.T
    mu = 1e-8 * max(float(np.trace(JJ)) / max(len(r), 1), 1e-300)
    for _ in range(40):
        d = -J.T @ np.linalg.solve(JJ + mu * np.eye(len(r)), r)
        if np.all(np.abs(d) <= limit):
            return d
        mu *= 4.0
    return d * float(np.min(limit / np.maximum(np.abs(d), 1e-300)))


def _greedy(C: np.ndarray, r: np.ndarray, joints: np.ndarray, cap: int) -> list[int]:
    """Columns of ``C`` picked one at a time, each the one that lowers ``|r|^2`` most on the linear model
    (interactions included), at most one per joint, until none lowers it."""
    if C.shape[1] == 0:
        return []
    gain = 2 * (C.T @ r) + np.einsum("ij,ij->j", C, C)
    r2 = float(r @ r)
    picked: list[int] = []
    while len(picked) < cap:
        m = int(np.argmin(gain))
        if not gain[m] < -1e-6 * r2:
            break
        picked.append(m)
        r2 += float(gain[m])
        gain = gain + 2 * (C.T @ C[:, m])
        gain[joints == joints[m]] = np.inf
    return picked


def _half_differences(J: np.ndarray, a: list[int], b: list[int], out: np.ndarray, block: int = 1024) -> None:
    """``out[:, i] = (J[:, a[i]] - J[:, b[i]]) / 2``, a block of columns at a time (no full-size temporaries)."""
    ia, ib = np.asarray(a, np.int64), np.asarray(b, np.int64)
    for s in range(0, len(ia), block):
        o = out[:, s:s + block]
        np.subtract(J[:, ia[s:s + block]], J[:, ib[s:s + block]], out=o)
        o /= 2


def _restrict(lin: Linearization, allowed: set[str]) -> Linearization:
    """``lin`` with only the moves of the ``allowed`` kinds (their columns copied); ``lin`` itself when all
    are allowed."""
    use = [i for i, m in enumerate(lin.moves) if m.kind in allowed]
    if len(use) == len(lin.moves):
        return lin
    return Linearization(lin.r, lin.J[:, use], [lin.moves[i] for i in use], lin.solves, lin.exact, lin.fold_ids)


def _propose(lin: Linearization, cap: int, allowed: set[str]) -> tuple[list[Move], float]:
    """One round's batch of moves of the ``allowed`` kinds (ranked: planes first, then the discrete ones in
    greedy order) and the linear model's predicted residual norm."""
    lin = _restrict(lin, allowed)
    kinds = np.array([m.kind for m in lin.moves])
    steps = np.array([m.step for m in lin.moves])
    joints = np.array([m.joint for m in lin.moves])
    plane = np.flatnonzero(kinds == "plane")
    Jp = lin.J[:, plane]  # (a copy: an index array) scaled in place, no second temporary
    Jp /= steps[plane]
    # relaxed problem: planes plus the discrete choices' central-difference columns
    disc = np.flatnonzero(kinds != "plane")
    up = {(joints[i], kinds[i]): i for i in disc if steps[i] > 0}
    down = {(joints[i], kinds[i]): i for i in disc if steps[i] < 0}
    pairs = [(up[key], down[key]) for key in up if key in down]
    A = np.empty((len(lin.r), len(plane) + len(pairs)))  # [Jp, central differences], built in place
    A[:, :len(plane)] = Jp
    _half_differences(lin.J, [p[0] for p in pairs], [p[1] for p in pairs], A[:, len(plane):])
    d = _damped(A, lin.r, np.concatenate([np.full(len(plane), PLANE_LIMIT_DEG), np.full(len(pairs), RELAXED_LIMIT)]))
    del A  # (the largest temporaries of a round: one at a time)
    dp = d[:len(plane)]
    # (linearize puts the discrete columns last: one block, read in place instead of copied)
    C = lin.J[:, disc[0]:disc[-1] + 1] if len(disc) and disc[-1] - disc[0] + 1 == len(disc) else lin.J[:, disc]
    picked = [int(disc[i]) for i in _greedy(C, lin.r + Jp @ dp, joints[disc], cap)]
    del C
    rd = lin.r + lin.J[:, picked].sum(axis=1) if picked else lin.r.copy()
    dp = _damped(Jp, rd, np.full(len(plane), PLANE_LIMIT_DEG))
    pred = rd + Jp @ dp
    moves = [Move(int(joints[i]), "plane", float(x)) for i, x in zip(plane, dp) if abs(x) > 1e-3]
    moves += [lin.moves[i] for i in picked]
    return moves, float(np.linalg.norm(pred))


def _verify(cur: Any, eq: Equilibrium, err: dict[str, float], batch: list[Move], lin: Linearization,
            backtracks: int) -> tuple[tuple | None, int]:
    """Apply ``batch`` and solve; halve it until the simulated RMS goes down (at most ``backtracks``
    times).  Returns ((layout, equilibrium, error, batch) or None, equilibrium solves)."""
    solves = 0
    for _ in range(backtracks + 1):
        if not batch:
            break
        ms = apply_moves(cur, batch)
        if ms is None:  # moves that are fine alone but not together: keep the better-ranked half
            batch = _halve(batch)
            continue
        eq2 = warm_equilibrium(ms.layout, eq, ms.shifts, lin.fold_ids)
        _release()
        solves += 1
        e2 = _error(ms.layout, eq2)
        if eq2.converged and e2["rms_mm"] < err["rms_mm"] * (1 - 1e-6):
            return (ms.layout, eq2, e2, batch), solves
        batch = _halve(batch)
    return None, solves


def _halve(moves: list[Move]) -> list[Move]:
    planes = [Move(m.joint, m.kind, m.step / 2) for m in moves if m.kind == "plane"]
    disc = [m for m in moves if m.kind != "plane"]
    return planes + disc[: len(disc) // 2]


def correct_layout(layout: Any, *, rounds: int = 8, tol_rel: float = 2e-3, backtracks: int = 3,
                   floor_mm: float | None = None, max_solves: int = 16,
                   kinds: tuple[str, ...] = ("gap", "diameter", "plane", "enable"), initial: Equilibrium | None = None,
                   progress: Callable[[str], None] | None = None) -> Correction:
    """Correct ``layout``'s printable choices against its simulated equilibrium (see the module docs).

    ``floor_mm``: stop once the RMS error is below this (default half an XY voxel: finer than the
    printer places anything); ``max_solves``: no new round once this many equilibrium solves are spent
    (the budget that matters on big grids); ``tol_rel``: stop when a round gains less than this fraction of the
    input's RMS.  ``kinds``: which moves to use (``gap``, ``diameter``: +-1 XY voxel of a fold joint's stoppers;
    ``plane``: its fold-plane rotation, continuous).  ``initial``: the layout's equilibrium if already
    solved.  Returns a :class:`Correction`; ``layout`` itself is not changed.  Its dense linear algebra
    (sketch, least squares, greedy) runs on one BLAS thread, as the mechanics solves do: more threads
    burned CPU spinning on a shared machine and bought no wall time (issue 13)."""
    with one_blas_thread(), shared_patterns():  # its layouts share their element connectivity
        return _correct(layout, rounds, tol_rel, backtracks, floor_mm, max_solves, kinds, initial,
                        progress or (lambda _m: None))


def _correct(layout: Any, rounds: int, tol_rel: float, backtracks: int, floor_mm: float | None, max_solves: int,
             kinds: tuple[str, ...], initial: Equilibrium | None, say: Callable[[str], None]) -> Correction:
    """:func:`correct_layout`'s search (see there)."""
    t0, c0 = time.perf_counter(), time.process_time()
    eq = eq0 = initial if initial is not None else equilibrium(layout, 1.0)
    cur, err = layout, _error(layout, eq)
    before = dict(err)
    history = [{"round": 0, **err}]
    solves, sens_solves, n_rounds = 1 if initial is None else 0, 0, 0
    cap = min(300, max(8, sum(1 for j in layout.joints if j.kind == "fold") // 3))  # discrete moves per round
    stop = "rounds"
    floor = layout.profile.printer.xy_resolution / 2 if floor_mm is None else float(floor_mm)
    for rnd in range(1, rounds + 1):
        if err["rms_mm"] < floor:
            stop = f"RMS below {floor:.4g} mm"
            break
        if solves >= max_solves:
            stop = f"solve budget ({max_solves}) spent"
            break
        moves = candidate_moves(cur, kinds)
        if not moves:
            stop = "no moves"
            break
        say(f"correction round {rnd}: RMS {err['rms_mm']:.4f} mm")
        lin = None  # the previous round's columns go before this round's are made
        _release()
        lin = linearize(cur, eq, moves, seed=rnd)
        _release()
        sens_solves += lin.solves
        n_rounds = rnd
        accepted, predicted, tried, proposed = None, 0.0, 0, 0
        # the full proposal, then one without the largest moves (new joints, diameters): each halved on failure
        fallback = set(kinds) & {"gap", "plane"}
        for allowed in (set(kinds), fallback):
            batch, predicted = _propose(lin, cap, allowed)
            proposed += len(batch)
            # only the fallback's columns are kept through the solves (30x30: J 56 -> 37 MiB while they run)
            lin = _restrict(lin, fallback)
            _release()
            accepted, n = _verify(cur, eq, err, batch, lin, backtracks)
            solves += n
            tried += n
            if accepted is not None or allowed == fallback:
                break
        if accepted is None:
            # no batch at all: the linearized model found no move that gains (nothing was solved)
            stop = "no improving batch" if proposed else "linearized model: no move gains"
            break
        gain = err["rms_mm"] - accepted[2]["rms_mm"]
        cur, eq, err = accepted[0], accepted[1], accepted[2]
        history.append({"round": rnd, **err, "moves": _count(accepted[3]), "predicted_rms_mm": _rms(predicted, lin, cur)})
        if gain < tol_rel * before["rms_mm"]:
            stop = "converged"
            break
    lin = None  # (the last round's columns: not needed by the cold solve)
    _release()
    if cur is not layout:
        # the search warm-starts along its own path; the prediction is the cold solve: report that one,
        # and never a layout worse than the input (a cold solve may land on another branch)
        cold = equilibrium(cur, 1.0)
        solves += 1
        e_cold = _error(cur, cold)
        if e_cold["rms_mm"] < before["rms_mm"]:
            eq, err = cold, e_cold
        else:
            cur, eq, err, stop = layout, eq0, before, "cold solve of the corrected layout not better: input kept"
    changes = _changes(layout, cur)
    record = {
        "method": METHOD, "model": "mechanics: elastic equilibrium at full activation",
        "warm_start": "Path (simulation.mechanics.equilibrium) from the previous equilibrium",
        "before": before, "after": err, "rounds": n_rounds, "equilibrium_solves": solves,
        "sensitivity_solves": sens_solves, "stopped": stop, "history": history,
        "changed": changes, "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
    }
    return Correction(cur, eq, record)


def _rms(norm: float, lin: Linearization, layout: Any) -> float:
    """The linear model's predicted RMS (mm) from its residual norm (sketched spaces keep norms unbiased)."""
    return float(norm / np.sqrt(max(len(layout.target_points), 1)))


def _count(moves: list[Move]) -> dict[str, int]:
    out = {"gap": 0, "diameter": 0, "plane": 0, "enable": 0}
    for m in moves:
        out[m.kind] += 1
    return out


def _changes(before: Any, after: Any) -> dict[str, Any]:
    """Per joint what the correction changed (also written into each changed joint's ``meta``); a rigid
    connection made a fold joint outside the calibrated range gets its ``uncalibrated`` issue."""
    from ...layout.model import Issue

    res = before.profile.printer.xy_resolution
    n = {"gap": 0, "diameter": 0, "plane": 0, "enable": 0}
    plane_max = 0.0
    for j0, j1 in zip(before.joints, after.joints):
        if j1.kind != "fold" or j1.primitive is None or j1 is j0:
            continue
        c: dict[str, Any] = {}
        if j0.primitive is None:
            c["enabled"] = True
            n["enable"] += 1
            if not j1.calibrated:
                after.issues.append(Issue("uncalibrated", j1.id, "extrapolated",
                                          f"{180 - j1.fold_realized:.2f} deg between bars lies outside the calibrated "
                                          "range (the correction made this rigid connection a fold joint); built "
                                          "from the geometric model", j1.fold_realized))
        else:
            dg = round((j1.primitive["gap_mm"] - j0.primitive["gap_mm"]) / res)
            dd = round((j1.primitive["stopper_diameter_mm"] - j0.primitive["stopper_diameter_mm"]) / res)
            if dg:
                c["gap_voxels"] = int(dg)
                n["gap"] += 1
            if dd:
                c["diameter_voxels"] = int(dd)
                n["diameter"] += 1
        dp = float((j1.plane_rotation - j0.plane_rotation + 180.0) % 360.0 - 180.0)
        if abs(dp) > 1e-9:
            c["plane_rotation_deg"] = dp
            n["plane"] += 1
            plane_max = max(plane_max, abs(dp))
        if c:
            j1.meta["correction"] = c
    return {"joints_gap": n["gap"], "joints_diameter": n["diameter"], "joints_plane": n["plane"],
            "joints_enabled": n["enable"], "plane_rotation_max_deg": plane_max}
