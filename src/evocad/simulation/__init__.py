"""The bundled fold simulator: the activation of a layout *as designed and quantized*, over time.

Model (after the paper's Simulations section): every rigid piece of the layout (node, elbow, bar) is a rigid
body; every joint becomes twelve links between a tetrahedron of points fixed to the body before it and a triangle
fixed to the body after it (radius 5 mm or the joint's length, set back as far from the joint's faces), whose rest lengths are the exact distances of the joint's realized
kinematics at the current activation - so a fold joint's links drive it from its printed fold to its stop
angle and no further, and a stretch primitive's links lengthen it by its predicted extension.  The
activation fraction follows the profile's kinetics (fitted to Table 2) over time.  Where the printable
(quantized) structure cannot reach every joint's state at once (loops of a grid), the links settle in the
least-squares compromise: that compromise against the target is the honest error.

Solver: quasi-static path following (:func:`simulate`): the activation is stepped; each state is solved by
sparse Gauss-Newton with Levenberg-Marquardt damping and a line search from the previous state, stopping on
the gradient and step size; a step that does not converge is split.  Units: mm, degrees, minutes.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Sequence

import numpy as np

from ..errors import ParameterError
from ..metrics import rigid_register, shape_error
from ..physics import joint_steps, rodrigues, walk
from ..physics.frames import rotation_vector
from .schedule import activation_schedule, default_times
from .system import Links, RigidSystem, solve_state
from .trajectory import Trajectory

__all__ = ["simulate", "simulate_links", "MODELS", "CompiledLayout", "Trajectory", "default_times"]

LINK_RADIUS_MM = 5.0


def _link_points(r: float, h: float, tetra: bool = False) -> np.ndarray:
    """Link points in an anchor frame, ``h`` mm along +X (into the body for ``h < 0`` on the start side):
    offsetting the two sets keeps every link well away from zero length, where a distance is not
    differentiable.  The start side gets a fourth point off its plane (a tetrahedron), which removes the
    mirror solution that distances to three coplanar points always have."""
    pts = [[h, 0.0, 0.0], [h, r, 0.0], [h, 0.0, r]]
    if tetra:
        pts.append([2.0 * h, 0.0, 0.0])
    return np.array(pts)


class CompiledLayout:
    """The layout as a rigid-body system plus the per-joint data to set link rest lengths."""

    def __init__(self, layout: Any):
        self.layout = layout
        p = layout.profile
        self.profile = p
        ids = [b.id for b in layout.bodies]
        self.index = {k: i for i, k in enumerate(ids)}
        R0 = np.array([b.flat[:3, :3] for b in layout.bodies])
        t0 = np.array([b.flat[:3, 3] for b in layout.bodies])
        r0 = p.bar.diameter / 2
        a_idx, b_idx, pa, pb, ua_all, ub_all = [], [], [], [], [], []
        self.joints = layout.joints
        for j in layout.joints:
            ia, ib = self.index[j.a], self.index[j.b]
            # the triangles grow with the joint so long joints (stretch stacks) stay stiff in bending
            r = max(r0, j.printed_length, LINK_RADIUS_MM)
            Ua = _link_points(r, -r, tetra=True)
            Ub = _link_points(r, r)
            ua_all.append(Ua)
            ub_all.append(Ub)
            for u in Ua:
                for v in Ub:
                    a_idx.append(ia)
                    b_idx.append(ib)
                    pa.append((j.anchor_a @ np.append(u, 1.0))[:3])
                    pb.append((j.anchor_b @ np.append(v, 1.0))[:3])
        self.Ua = np.array(ua_all).reshape(-1, 4, 3)
        self.Ub = np.array(ub_all).reshape(-1, 3, 3)
        n = len(a_idx)
        links = Links(np.array(a_idx, dtype=int), np.array(b_idx, dtype=int), np.array(pa).reshape(-1, 3),
                      np.array(pb).reshape(-1, 3), np.zeros(n), np.ones(n),
                      group=np.repeat(np.arange(len(layout.joints)), 12))
        root = layout.meta.get("root") or ids[0]
        self.root = root
        self._fk_cache: dict[float, np.ndarray] = {}
        self._history: list[tuple[float, np.ndarray]] = []
        self.system = RigidSystem(R0, t0, links, fixed=np.array([self.index[root]], dtype=int))
        # the joints' kinematics (X(f) and the tree walk live in evocad.physics)
        self.joint_set = layout.joint_set("realized")
        self.plan = layout.tree_plan(root)
        self._anc_a = np.array([j.anchor_a for j in layout.joints]).reshape(-1, 4, 4)
        self._anc_b = np.array([j.anchor_b for j in layout.joints]).reshape(-1, 4, 4)

    def transforms(self, fraction: float) -> np.ndarray:
        """X(f) of every joint (nj, 4, 4)."""
        return self.joint_set.transforms(fraction)

    def set_rest(self, fraction: float) -> None:
        X = self.transforms(fraction)
        # rest[k, i, j] = | u_i - X_k v_j |
        Xv = np.einsum("kab,kjb->kja", X[:, :3, :3], self.Ub) + X[:, None, :3, 3]  # (nj, 3(v), 3)
        d = self.Ua[:, :, None, :] - Xv[:, None, :, :]  # (nj, 4(u), 3(v), 3)
        self.system.links.rest = np.linalg.norm(d, axis=-1).reshape(-1)

    def fk(self, fraction: float) -> np.ndarray:
        """Poses (n, 4, 4) of the quantized layout's forward kinematics at ``fraction`` from the fixed
        root's printed pose (vectorized joint transforms, one tree walk; cached)."""
        key = round(float(fraction), 15)
        hit = self._fk_cache.get(key)
        if hit is None:
            steps = joint_steps(self._anc_a, self._anc_b, self.transforms(fraction))
            hit = walk(self.plan, steps, self.layout.body(self.root).flat)
            if len(self._fk_cache) > 8:
                self._fk_cache.clear()
            self._fk_cache[key] = hit
        return hit

    def predict(self, f0: float, f1: float) -> None:
        """Predictor for the next state.  With two solved states behind, extrapolate their body-frame
        increment (it carries how the grid's compromise evolves); otherwise move every body by its
        forward-kinematics increment (exact for chains)."""
        cur = self.poses()
        hist = self._history
        if len(hist) >= 2 and hist[-1][0] == f0 and hist[-1][0] > hist[-2][0]:
            (fa, pa), (fb, pb) = hist[-2], hist[-1]
            ratio = (f1 - fb) / (fb - fa)
            inc = np.linalg.inv(pa) @ pb
            # scale the rotation (axis-angle) and translation of each increment by the ratio
            w = rotation_vector(inc[:, :3, :3])
            step = np.broadcast_to(np.eye(4), inc.shape).copy()
            step[:, :3, :3] = rodrigues(w * ratio)
            step[:, :3, 3] = inc[:, :3, 3] * ratio
            new = cur @ step
            candidates = [new, cur]
        else:
            candidates = [cur]
        # the forward-kinematics increment: exact for chains, and a safe fallback when extrapolating
        # overshoots into another basin
        a, b = self.fk(f0), self.fk(f1)
        candidates.append(cur @ (np.linalg.inv(a) @ b))
        # keep the candidate the links like best at the new activation
        self.set_rest(f1)
        best, best_cost = None, np.inf
        for cand in candidates:
            r = self.system.residual(cand[:, :3, :3], cand[:, :3, 3])
            c = float(r @ r)
            if np.isfinite(c) and c < best_cost:
                best, best_cost = cand, c
        self.system.R = best[:, :3, :3]
        self.system.t = best[:, :3, 3]

    def remember(self, fraction: float) -> None:
        """Record a solved state for the predictor."""
        self._history.append((float(fraction), self.poses()))
        if len(self._history) > 2:
            self._history.pop(0)

    def poses(self) -> np.ndarray:
        s = self.system
        out = np.broadcast_to(np.eye(4), (s.n, 4, 4)).copy()
        out[:, :3, :3] = s.R
        out[:, :3, 3] = s.t
        return out


def _joint_angles(c: CompiledLayout, poses: np.ndarray, ids: list[int]) -> np.ndarray:
    """Angle between the bars (deg) at the given joints: between the joint's two anchor X axes."""
    if not ids:
        return np.zeros(0)
    if getattr(c, "_angle_data", None) is None or c._angle_data[0] != tuple(ids):
        ja = np.array([c.index[c.joints[k].a] for k in ids])
        jb = np.array([c.index[c.joints[k].b] for k in ids])
        ax_a = np.array([c.joints[k].anchor_a[:3, 0] for k in ids])
        ax_b = np.array([c.joints[k].anchor_b[:3, 0] for k in ids])
        c._angle_data = (tuple(ids), ja, jb, ax_a, ax_b)
    _, ja, jb, ax_a, ax_b = c._angle_data
    xa = np.einsum("nij,nj->ni", poses[ja, :3, :3], ax_a)
    xb = np.einsum("nij,nj->ni", poses[jb, :3, :3], ax_b)
    fold = np.degrees(np.arctan2(np.linalg.norm(np.cross(xa, xb), axis=1), np.einsum("ni,ni->n", xa, xb)))
    return 180.0 - fold


MODELS = ("mechanics", "links")


def simulate(layout: Any, *, times: Sequence[float] | None = None, frames: int = 25, final_fraction: float = 0.999,
             design: Any = None, progress: Callable[[int, int], None] | None = None,
             model: str = "mechanics", **options: Any) -> Trajectory:
    """Simulate the activation of ``layout`` (as quantized) over ``times`` (minutes; default: ``frames``
    times up to ``final_fraction`` (99.9 %) activation, the last frame fully activated).  Returns a
    :class:`Trajectory`.

    ``model="mechanics"`` (default): elastic equilibrium of the rigid bodies held by the primitives'
    elastic elements, stiffnesses from their printed geometry and the profile's moduli, stops as contact
    (:mod:`evocad.simulation.mechanics`, docs/physics.md "Mechanics").  ``model="links"``: the paper's
    geometric link model (twelve links per joint whose rest lengths follow the joint kinematics; a
    least-squares compromise where loops disagree, with no material stiffness): kept for comparison.
    """
    if model == "mechanics":
        from .mechanics import simulate_mechanics

        return simulate_mechanics(layout, times=times, frames=frames, final_fraction=final_fraction, design=design,
                                  progress=progress, **options)
    if model == "links":
        return simulate_links(layout, times=times, frames=frames, final_fraction=final_fraction, design=design,
                              progress=progress, **options)
    raise ParameterError("model", model, f"must be one of {', '.join(MODELS)}")


def _follow_activation(c: CompiledLayout, start: float, fraction: float, time_min: float, log: list[dict[str, Any]],
                       tol_grad: float, max_split: int) -> tuple[int, bool]:
    """Path-follow ``c`` from activation ``start`` to ``fraction``, splitting a step that fails (up to
    ``max_split`` times); the first activation step is entered through two small ones so the predictor
    has a history to extrapolate from.  Appends one record per solved step to ``log``; returns the number
    of steps solved and whether every accepted step converged."""
    stack = [fraction]
    if start == 0.0:
        stack += [fraction / 4, fraction / 16]
    depth = 0
    cur = start
    steps = 0
    converged = True
    while stack:
        target = stack[-1]
        state = c.system.copy_state()
        c.predict(cur, target)
        c.set_rest(target)
        info = solve_state(c.system, tol_grad=tol_grad)
        steps += 1
        log.append({"fraction": float(target), "time_min": float(time_min), **info.to_dict()})
        bad = (not info.converged) or not np.isfinite(info.cost)
        if bad and depth < max_split:
            c.system.set_state(state)
            stack.append(0.5 * (cur + target))
            depth += 1
            continue
        converged &= info.converged
        cur = target
        c.remember(cur)
        stack.pop()
    return steps, converged


def simulate_links(layout: Any, *, times: Sequence[float] | None = None, frames: int = 25, final_fraction: float = 0.999,
                   design: Any = None,
                   progress: Callable[[int, int], None] | None = None, tol_grad: float = 1e-11,
                   max_split: int = 6) -> Trajectory:
    """The paper's geometric link model (see :func:`simulate` with ``model="links"``)."""
    ts, fr = activation_schedule(layout.profile, times, frames, final_fraction)
    c = CompiledLayout(layout)
    fold_ids = [k for k, j in enumerate(layout.joints) if j.kind == "fold" and j.primitive is not None]
    ids = [b.id for b in layout.bodies]
    P_all, pos_all, ang_all = [], [], []
    t_start = time.perf_counter()
    c.set_rest(0.0)
    info0 = solve_state(c.system, tol_grad=tol_grad)
    c.remember(0.0)
    steps = 1
    log = [{"fraction": 0.0, "time_min": 0.0, **info0.to_dict()}]
    all_conv = True
    all_conv &= info0.converged
    prev_f = 0.0
    for k, (tk, fk) in enumerate(zip(ts, fr)):
        if fk > prev_f + 1e-15:
            n, ok = _follow_activation(c, prev_f, fk, tk, log, tol_grad, max_split)
            steps += n
            all_conv &= ok
            prev_f = fk
        poses = c.poses()
        P_all.append(poses)
        pos_all.append(layout.points({bid: poses[i] for i, bid in enumerate(ids)}))
        ang_all.append(_joint_angles(c, poses, fold_ids))
        if progress:
            progress(k + 1, len(ts))
    poses = np.array(P_all)
    positions = np.array(pos_all)
    angles = np.array(ang_all) if fold_ids else np.zeros((len(ts), 0))
    target = layout.target_points
    R, t = rigid_register(positions[-1], target)
    reg = np.eye(4)
    reg[:3, :3] = R
    reg[:3, 3] = t
    traj = Trajectory(layout, ts, fr, poses, positions, angles, [layout.joints[k].id for k in fold_ids], target, reg,
                      log=log)
    traj.metrics = _metrics(traj, c, design, steps, all_conv, time.perf_counter() - t_start)
    return traj


def _metrics(traj: Trajectory, c: CompiledLayout, design: Any, steps: int, converged: bool, seconds: float) -> dict[str, Any]:
    layout = traj.layout
    final = shape_error(traj.positions[-1], traj.target, register=True)
    fold_j = [j for j in layout.joints if j.kind == "fold" and j.primitive is not None]
    if fold_j:
        req = np.array([180.0 - j.fold_required for j in fold_j])
        err = traj.joint_angles[-1] - req
        ang = {"joint_angle_error_max_deg": float(np.abs(err).max()), "joint_angle_error_rms_deg": float(np.sqrt(np.mean(err**2)))}
    else:
        ang = {"joint_angle_error_max_deg": 0.0, "joint_angle_error_rms_deg": 0.0}
    # bars are rigid bodies by construction: no "bar strain" is reported (it would be zero by construction)
    fin: dict[str, Any] = {**final, **ang}
    if design is not None and getattr(design, "kind", None) == "surface":
        reg = traj.registered_positions(-1)
        _, dist = design.target.closest(reg)
        fin["surface_distance_max_mm"] = float(dist.max())
        fin["surface_distance_rms_mm"] = float(np.sqrt(np.mean(dist**2)))
    iters = sum(int(e["iterations"]) for e in traj.log)
    return {
        "format": "evocad-simulation",
        "version": 1,
        "name": layout.name,
        "kind": layout.kind,
        "profile": layout.profile.name,
        "frames": traj.frames,
        "steps": steps,
        "converged": bool(converged),
        "time_to_full_activation_min": float(traj.times[-1]),
        "final": fin,
        "model": "links",
        "predicted": {k: v for k, v in layout.predicted.items() if k != "points_mm"},
        "solver": {"method": "sparse Gauss-Newton / Levenberg-Marquardt, quasi-static", "iterations": iters,
                   "seconds": seconds, "bodies": len(layout.bodies), "links": int(c.system.links.size),
                   "final_cost": float(traj.log[-1]["cost"]), "final_residual_max_mm": float(traj.log[-1]["residual_max"])},
        "joint_ids": traj.joint_ids,
        "log": traj.log,
    }
