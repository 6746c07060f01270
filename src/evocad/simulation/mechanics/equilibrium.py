"""Equilibrium states and the activation path (see :mod:`evocad.simulation.mechanics`)."""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from ...errors import ParameterError
from ...metrics import rigid_register, shape_error
from ..schedule import activation_schedule
from .model import MechanicsModel
from .solver import SolveResult, _Assembler, evaluate, expmap, factorization_backend, rotvec, solve

__all__ = ["Equilibrium", "equilibrium", "simulate_mechanics", "Path", "one_blas_thread"]

KINDS = ("fold", "linear", "ring", "rigid")
PREVIEW_CONTACT_RANK = 16  # the solver's contact_rank in preview frames (see solver.solve)
PREVIEW_GEOMETRIC = False  # the solver's geometric (full Newton) steps in preview frames (see simulate_mechanics)


@dataclass
class Equilibrium:
    """One solved activation state.

    ``poses`` (n, 4, 4) world pose of every layout body (order of ``layout.bodies``, mm; the root body keeps
    its printed pose); ``energy_by_kind`` elastic energy (N mm) per element kind (``fold`` split into
    ``fold_hinge`` and ``fold_other``); ``contacts`` per engaged stop: joint id, contact moment (N mm), rim
    force (N, moment / contact radius); ``fold_deg`` every fold joint's hinge angle (deg from straight).
    """

    fraction: float
    poses: np.ndarray
    energy_by_kind: dict[str, float]
    stops_engaged: int
    stops_total: int
    contacts: list[dict[str, Any]]
    fold_deg: np.ndarray
    info: SolveResult
    lam: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))

    @property
    def converged(self) -> bool:
        return self.info.converged

    def summary(self) -> dict[str, Any]:
        forces = [c["force_N"] for c in self.contacts]
        return {"fraction": float(self.fraction), "energy_by_kind": dict(self.energy_by_kind),
                "stops_engaged": int(self.stops_engaged), "stops_total": int(self.stops_total),
                "contact_force_max_N": float(max(forces)) if forces else 0.0,
                "contact_force_sum_N": float(sum(forces)), **self.info.to_dict()}


class Path:
    """Warm-started solves along the activation path of one model."""

    def __init__(self, layout: Any, profile: Any = None, stiffness_scale: dict[str, float] | None = None,
                 **solver_options: Any):
        self.model = MechanicsModel(layout, profile, stiffness_scale)
        self.asm = _Assembler(self.model)
        self.options = solver_options
        m = self.model
        self.lam = np.zeros(len(m.fold_ids))
        self.R = np.array([b.flat[:3, :3] for b in layout.bodies])
        self.t = np.array([b.flat[:3, 3] for b in layout.bodies])
        self.f = 0.0
        self.prev: tuple[float, np.ndarray, np.ndarray] | None = None  # the state before the current one

    def _poses(self, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        P = np.broadcast_to(np.eye(4), (len(t), 4, 4)).copy()
        P[:, :3, :3] = R
        P[:, :3, 3] = t
        return P

    def start_from(self, poses: np.ndarray, lam: np.ndarray | None = None) -> None:
        """Make ``poses`` (n, 4, 4) and the multipliers ``lam`` (default: none engaged) the current state."""
        self.R = np.array(poses[:, :3, :3], float)
        self.t = np.array(poses[:, :3, 3], float)
        self.lam = np.zeros(len(self.model.fold_ids)) if lam is None else np.array(lam, float)
        self.prev = None

    def solve(self, f: float, warm: bool = False, **overrides: Any) -> Equilibrium:
        """Solve the state at activation ``f`` from the current one (best of: current poses, current poses
        moved by the kinematic increment, the kinematic guess; with ``warm`` the current poses only)."""
        m = self.model
        st = m.state(f)
        cur = self._poses(self.R, self.t)
        rho = self.options.get("rho_factor", 1e4) * st.k_hinge
        if warm:
            best = cur
        else:
            root = cur[m.root]
            k0, k1 = m.tree_poses(self.f, root), m.tree_poses(f, root)
            cands = [cur, cur @ np.linalg.inv(k0) @ k1, k1]
            if self.prev is not None and self.f > self.prev[0]:
                cands.append(self._predict(f))
            best = min(cands, key=lambda P: _finite(evaluate(m, st, P[:, :3, :3], P[:, :3, 3], self.lam, rho).phi))
        R, t, lam, info = solve(m, st, best[:, :3, :3].copy(), best[:, :3, 3].copy(), self.lam, assembler=self.asm,
                                **{**self.options, **overrides})
        self.prev = (self.f, self.R, self.t)
        self.R, self.t, self.lam, self.f = R, t, lam, f
        return self._result(f, st, info)

    def _predict(self, f: float) -> np.ndarray:
        """Poses at ``f`` extrapolated from the last two solved states (each body's world-frame increment
        from the previous state to the current one, scaled linearly in the activation fraction)."""
        f0, R0, t0 = self.prev
        s = (f - self.f) / (self.f - f0)
        w = rotvec(self.R @ np.swapaxes(R0, 1, 2))
        return self._poses(expmap(s * w) @ self.R, self.t + s * (self.t - t0))

    def _result(self, f: float, st: Any, info: SolveResult) -> Equilibrium:
        m = self.model
        rho = self.options.get("rho_factor", 1e4) * st.k_hinge
        ev = evaluate(m, st, self.R, self.t, self.lam, rho)
        kinds = m.kind[m.other_ids]
        energy = {"fold_hinge": ev.energy_fold_hinge, "fold_other": ev.energy_fold_other,
                  "fold": ev.energy_fold_hinge + ev.energy_fold_other}
        for k in ("linear", "ring", "rigid"):
            energy[k] = float(ev.energy_other[kinds == k].sum()) if len(kinds) else 0.0
        energy["total"] = ev.energy
        contacts = []
        ids = [self.model.layout.joints[k].id for k in m.fold_ids]
        for i in np.flatnonzero(self.lam > 0):
            contacts.append({"joint": ids[i], "moment_Nmm": float(self.lam[i]),
                             "force_N": float(self.lam[i] / m.contact_radius[i]),
                             "gap_deg": float(math.degrees(ev.gap[i]))})
        return Equilibrium(f, self._poses(self.R, self.t), energy, len(contacts), len(m.fold_ids), contacts,
                           np.degrees(ev.q_eff), info, self.lam.copy())


def one_blas_thread() -> Any:
    """Single-threaded BLAS for the solve (threadpoolctl, when installed): the sparse factorizations'
    dense kernels are small, and more threads burned 1.36x the CPU for no wall time (issue 13)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional: without it BLAS keeps its own thread count
        return contextlib.nullcontext()
    return threadpool_limits(1, user_api="blas")


def _finite(x: float) -> float:
    return x if np.isfinite(x) else np.inf


def equilibrium(layout: Any, fraction: float = 1.0, *, profile: Any = None, steps: int = 1,
                stiffness_scale: dict[str, float] | None = None, initial: Any = None,
                **solver_options: Any) -> Equilibrium:
    """The layout's equilibrium at activation ``fraction`` (one static solve from the kinematic guess, or
    ``steps`` warm-started solves along the path).  ``profile`` overrides the layout's materials
    (e.g. another wet modulus); ``solver_options``: ``tol_grad`` (N, N mm), ``tol_contact`` (rad),
    ``rho_factor``; ``stiffness_scale`` see :class:`~evocad.simulation.mechanics.model.MechanicsModel`.

    ``initial`` (warm start, e.g. the equilibrium of a slightly changed layout): an :class:`Equilibrium`
    (its poses and contact multipliers) or world poses (n, 4, 4) mm of the layout's bodies; the solve of
    ``fraction`` then starts there (``steps`` ignored), falling back to the cold path if it does not
    converge."""
    if isinstance(fraction, bool) or not isinstance(fraction, (int, float)) or not 0.0 <= fraction <= 1.0:
        raise ParameterError("fraction", fraction, "must be an activation fraction in 0..1")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ParameterError("steps", steps, "must be an integer >= 1")
    with one_blas_thread():
        return _equilibrium(layout, fraction, profile, steps, stiffness_scale, initial, solver_options)


def _equilibrium(layout, fraction, profile, steps, stiffness_scale, initial, solver_options) -> Equilibrium:
    path = Path(layout, profile, stiffness_scale, **solver_options)
    if initial is not None:
        path.start_from(*_initial_state(initial, path.model))
        out = path.solve(float(fraction), warm=True)
        if out.converged:
            return out
        path = Path(layout, profile, stiffness_scale, **solver_options)
    out = None
    for k in range(1, steps + 1):
        out = path.solve(fraction * k / steps)
    if not out.converged and steps == 1:
        return _equilibrium(layout, fraction, profile, 4, stiffness_scale, None, solver_options)
    return out


def _initial_state(initial: Any, model: MechanicsModel) -> tuple[np.ndarray, np.ndarray | None]:
    """Poses (n, 4, 4) and multipliers (or None) of a warm start, checked against ``model``."""
    lam = None
    if isinstance(initial, Equilibrium):
        poses, lam = initial.poses, np.asarray(initial.lam, float)
        if lam.shape != (len(model.fold_ids),):
            raise ParameterError("initial", f"Equilibrium with {lam.size} contact multipliers",
                                 f"must come from a layout with the same {len(model.fold_ids)} fold joints")
    else:
        poses = initial
    try:
        P = np.asarray(poses, float)
    except (TypeError, ValueError):
        raise ParameterError("initial", type(poses).__name__, "must be an Equilibrium or poses (n, 4, 4)") from None
    if P.shape != (model.n, 4, 4) or not np.all(np.isfinite(P)):
        raise ParameterError("initial", f"array of shape {P.shape}",
                             f"must be finite world poses of shape ({model.n}, 4, 4), one per layout body (mm)")
    return P, lam


def _joint_angles(layout: Any, model: MechanicsModel, poses: np.ndarray) -> np.ndarray:
    """Angle between the bars (deg) at the fold joints: between the two anchor X axes."""
    J = [layout.joints[k] for k in model.fold_ids]
    if not J:
        return np.zeros(0)
    xa = np.einsum("nij,nj->ni", poses[model.ia_f, :3, :3], np.array([j.anchor_a[:3, 0] for j in J]))
    xb = np.einsum("nij,nj->ni", poses[model.ib_f, :3, :3], np.array([j.anchor_b[:3, 0] for j in J]))
    fold = np.degrees(np.arctan2(np.linalg.norm(np.cross(xa, xb), axis=1), np.einsum("ni,ni->n", xa, xb)))
    return 180.0 - fold


def simulate_mechanics(layout: Any, times: Sequence[float] | None = None, frames: int = 25, *,
                       final_fraction: float = 0.999, design: Any = None, profile: Any = None,
                       progress: Callable[[int, int], None] | None = None, frame_tol_rel: float = 1e-4,
                       frame_tol_voxels: float = 0.5, **solver_options: Any):
    """Follow the activation of ``layout`` over ``times`` (minutes; default ``frames`` times up to
    ``final_fraction`` activation, the last frame fully activated): one equilibrium per frame, warm-started
    from the previous one.  Returns a :class:`~evocad.simulate.trajectory.Trajectory` whose metrics have
    the simulator's JSON shape plus ``energy_by_kind``, ``stops_engaged`` and the contact forces.  Frames
    before the last are solved to ``frame_tol_rel`` (gradient relative to the largest element load; a
    preview; contacts to ``100 frame_tol_rel^1.5`` rad) or until the displacement still to come is within
    ``frame_tol_voxels`` of the printer's XY voxel (the solver's ``tol_step``; 0: off), the last one to the
    solver's defaults, so its final state is the equilibrium's; each frame's log says which rule ended it
    (``criterion``).  Preview frames cap the contact prediction's low-rank update at
    ``PREVIEW_CONTACT_RANK`` stops (the solver's ``contact_rank``, measured there); the last frame keeps
    the default."""
    from ..trajectory import Trajectory

    p = profile if profile is not None else layout.profile
    ts, fr = activation_schedule(p, times, frames, final_fraction)
    t_start = time.perf_counter()
    path = Path(layout, profile, **solver_options)
    tol_step = frame_tol_voxels * float(p.printer.xy_resolution)
    ids = [b.id for b in layout.bodies]
    P_all, pos, ang, log, states = [], [], [], [], []
    with one_blas_thread():
        for k, (tk, fk) in enumerate(zip(ts, fr)):
            last = k == len(ts) - 1
            preview = {"tol_rel": max(frame_tol_rel, solver_options.get("tol_rel", 0.0)),
                       "tol_contact": max(100 * frame_tol_rel ** 1.5, solver_options.get("tol_contact", 0.0)),
                       "tol_step": max(tol_step, solver_options.get("tol_step", 0.0)),
                       "contact_rank": solver_options.get("contact_rank", PREVIEW_CONTACT_RANK),
                       "geometric": solver_options.get("geometric", PREVIEW_GEOMETRIC)}
            eq = path.solve(float(fk)) if last else path.solve(float(fk), **preview)
            states.append(eq)
            log.append({"fraction": float(fk), "time_min": float(tk), **eq.summary()})
            P_all.append(eq.poses)
            pos.append(layout.points({bid: eq.poses[i] for i, bid in enumerate(ids)}))
            ang.append(_joint_angles(layout, path.model, eq.poses))
            if progress:
                progress(k + 1, len(ts))
    positions = np.array(pos)
    target = layout.target_points
    R, t = rigid_register(positions[-1], target)
    reg = np.eye(4)
    reg[:3, :3], reg[:3, 3] = R, t
    fold_ids = [layout.joints[k].id for k in path.model.fold_ids]
    traj = Trajectory(layout, ts, fr, np.array(P_all), positions, np.array(ang).reshape(len(ts), -1), fold_ids, target,
                      reg, log=log)
    traj.metrics = _metrics(traj, path.model, states, design, time.perf_counter() - t_start)
    return traj


def _metrics(traj: Any, model: MechanicsModel, states: list[Equilibrium], design: Any, seconds: float) -> dict[str, Any]:
    layout = traj.layout
    last = states[-1]
    fin: dict[str, Any] = dict(shape_error(traj.positions[-1], traj.target, register=True))
    J = [layout.joints[k] for k in model.fold_ids]
    if J:
        err = traj.joint_angles[-1] - np.array([180.0 - j.fold_required for j in J])
        fin.update(joint_angle_error_max_deg=float(np.abs(err).max()), joint_angle_error_rms_deg=float(np.sqrt(np.mean(err**2))))
    else:
        fin.update(joint_angle_error_max_deg=0.0, joint_angle_error_rms_deg=0.0)
    if design is not None and getattr(design, "kind", None) == "surface":
        _, dist = design.target.closest(traj.registered_positions(-1))
        fin["surface_distance_max_mm"] = float(dist.max())
        fin["surface_distance_rms_mm"] = float(np.sqrt(np.mean(dist**2)))
    fin["energy_by_kind"] = dict(last.energy_by_kind)
    fin["stops_engaged"] = last.stops_engaged
    fin["stops_total"] = last.stops_total
    forces = [c["force_N"] for c in last.contacts]
    fin["contact_force_max_N"] = float(max(forces)) if forces else 0.0
    return {
        "format": "evocad-simulation", "version": 1, "name": layout.name, "kind": layout.kind,
        "profile": model.profile.name, "frames": traj.frames, "steps": len(states),
        "converged": bool(all(s.converged for s in states)),
        "time_to_full_activation_min": float(traj.times[-1]), "final": fin, "model": "mechanics",
        "energy_by_kind": dict(last.energy_by_kind), "stops_engaged": last.stops_engaged,
        "contacts": last.contacts,
        "predicted": {k: v for k, v in layout.predicted.items() if k != "points_mm"},
        "solver": {"method": "elastic equilibrium: Gauss-Newton on SE(3), stops by augmented Lagrangian",
                   "factorization": factorization_backend(),
                   "iterations": int(sum(s.info.iterations for s in states)), "seconds": seconds,
                   "bodies": len(layout.bodies), "elements": len(layout.joints),
                   "final_gradient_max": float(last.info.gradient_max),
                   "final_penetration_max_deg": math.degrees(last.info.penetration_max)},
        "joint_ids": traj.joint_ids, "log": traj.log,
    }
