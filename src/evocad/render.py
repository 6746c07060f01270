"""Pictures of a simulated activation (:class:`~evocad.simulate.trajectory.Trajectory`).

* :func:`render_final` - a PNG of the final simulated state over the target, coloured by the distance of
  every measured point to its target point;
* :func:`render_gif` - an animated GIF of the activation, from the printed (flat) part to the final state;
* :func:`animate_in_viewer` - the same fold played in the VS Code OCP CAD Viewer (ocp-vscode's Animation
  API), with the keyframes from the pure function :func:`viewer_tracks`.

The structure is drawn as a skeleton from the trajectory's body poses: bars as tubes of the profile's bar
diameter along their rigid length, nodes and elbows as spheres of the node diameter with arms out to their
joint anchors, every joint as a tube between its two anchor points, and fold joints as dark grey disks
(like their stoppers; stretch primitives purple) in the middle of that span.  The final picture shows the
structure mapped onto the target by ``traj.registration`` (the film fits every frame, see
:func:`frame_registrations`).  The colour of every piece is the distance (mm) of the nearby measured
points (grid nodes, curve vertices) to their target points, interpolated along the skeleton.

The PNG and the GIF are rendered off-screen with pyvista (the ``render`` extra:
``pip install 'evocad[render]'``) and written atomically (:func:`evocad.outputs.atomic_write`); any
failure is an :class:`~evocad.errors.ExportError` and leaves no file behind.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from .errors import EvocadError, ExportError

__all__ = [
    "render_final",
    "render_gif",
    "animate_in_viewer",
    "viewer_tracks",
    "assembly_placements",
    "add_tracks",
    "ViewerTracks",
    "final_metrics",
    "sample_frames",
    "frame_registrations",
]

DISTANCE_TITLE = "distance to target (mm)"
_CMAP = "viridis"
_TARGET_COLOR = "#7fa6d6"
_TARGET_LINE_COLOR = "#7a7a7a"
_JOINT_COLOR = "#3a3a3a"
_STRETCH_COLOR = "#8a2be2"
_GIF_MAX_FRAMES = 40
_GIF_FRAMES = 30
_METRIC_KEYS = ("rms_mm", "max_mm", "rms_pct_diag", "max_pct_diag")


# --------------------------------------------------------------------------------------------------
# Metrics and frame selection (pure)
# --------------------------------------------------------------------------------------------------


def final_metrics(traj: Any) -> dict[str, float]:
    """RMS / max distance of the final state to the target, in mm and % of the target's bbox diagonal.

    Taken from ``traj.metrics`` when present, as the nested block ``traj.metrics["final"]`` with keys
    ``rms_mm``, ``max_mm``, ``rms_pct_diag`` and ``max_pct_diag`` (flat keys ``"final.rms_mm"`` etc. are
    read too); any missing value is computed with :func:`evocad.metrics.shape_error` from the final
    measured points mapped by ``traj.registration`` (no further registration), i.e. from exactly the
    distances the pictures are coloured by.
    """
    m = getattr(traj, "metrics", None) or {}
    block = m.get("final") if isinstance(m.get("final"), Mapping) else {}
    out: dict[str, float] = {}
    for k in _METRIC_KEYS:
        v = block.get(k, m.get(f"final.{k}"))
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(float(v)):
            out[k] = float(v)
    if len(out) < len(_METRIC_KEYS):
        from .metrics import shape_error

        se = shape_error(_registered(traj, np.asarray(traj.positions)[-1]), np.asarray(traj.target), register=False)
        for k in _METRIC_KEYS:
            out.setdefault(k, float(se[k]))
    return out


def sample_frames(traj: Any, frames: "int | Sequence[int] | None" = None, limit: int = _GIF_MAX_FRAMES) -> list[int]:
    """Trajectory frame indices to show: ``frames`` as given (a sequence; negative indices allowed), or
    ``frames`` (int, default ``limit``) frames spread evenly in activation fraction (topped up evenly by
    index where the trajectory is sparse), always from the first frame (printed) to the last (final)."""
    F = int(len(traj.times))
    if F == 0:
        raise ExportError("the trajectory has no frames")
    if frames is not None and not isinstance(frames, (int, np.integer)):
        idx = [int(i) for i in frames]
        if not idx:
            raise ExportError("frames: give at least one frame index")
        bad = [i for i in idx if not -F <= i < F]
        if bad:
            raise ExportError(f"frames: index {bad[0]} is out of range for a trajectory of {F} frames")
        return [i % F for i in idx]
    n = limit if frames is None else int(frames)
    if n < 1:
        raise ExportError(f"frames={n} is invalid: need at least 1 frame")
    if n == 1:
        return [F - 1]
    if F <= n:
        return list(range(F))
    fr = np.asarray(traj.fractions, float).reshape(-1)
    chosen: set[int] = {0, F - 1}
    if len(fr) == F and np.all(np.isfinite(fr)) and np.ptp(fr) > 1e-12:
        for t in np.linspace(fr[0], fr[-1], n):
            chosen.add(int(np.argmin(np.abs(fr - t))))
    k = 2
    while len(chosen) < n and k <= 4 * F:
        for i in np.linspace(0, F - 1, k).round().astype(int):
            if len(chosen) >= n:
                break
            chosen.add(int(i))
        k *= 2
    out = sorted(chosen)
    if len(out) > n:
        out = [out[i] for i in np.linspace(0, len(out) - 1, n).round().astype(int)]
    return out


def _registered(traj: Any, pts: np.ndarray) -> np.ndarray:
    r = np.asarray(traj.registration, float)
    return np.asarray(pts, float) @ r[:3, :3].T + r[:3, 3]


def _transform(m: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return pts @ m[:3, :3].T + m[:3, 3]


# --------------------------------------------------------------------------------------------------
# The skeleton of a layout (pure geometry)
# --------------------------------------------------------------------------------------------------


class _Skeleton:
    """Segments and markers of a layout, each end given as (body index, point in that body's frame)."""

    def __init__(self, layout: Any):
        bodies = list(layout.bodies)
        index = {b.id: i for i, b in enumerate(bodies)}
        sb: list[tuple[int, int]] = []  # body index of each end
        sp: list[tuple[np.ndarray, np.ndarray]] = []  # local point of each end
        zero = np.zeros(3)

        def seg(i: int, p: np.ndarray, k: int, q: np.ndarray) -> None:
            sb.append((i, k))
            sp.append((np.asarray(p, float), np.asarray(q, float)))

        for i, b in enumerate(bodies):
            if b.kind == "bar" and b.length > 1e-9:
                seg(i, zero, i, np.array([b.length, 0.0, 0.0]))
        mb: list[tuple[int, int]] = []
        mp: list[tuple[np.ndarray, np.ndarray]] = []
        mk: list[str] = []
        ab: list[int] = []
        ap: list[np.ndarray] = []
        for j in layout.joints:
            ia, ib = index[j.a], index[j.b]
            pa = np.asarray(j.anchor_a, float)[:3, 3]
            pb = np.asarray(j.anchor_b, float)[:3, 3]
            for i, p in ((ia, pa), (ib, pb)):  # arms: body centre (or bar axis) out to the anchor
                b = bodies[i]
                if b.kind == "bar":
                    x = min(max(float(p[0]), 0.0), b.length)
                    base = np.array([x, 0.0, 0.0])
                else:
                    base = zero
                if np.linalg.norm(p - base) > 1e-9:
                    seg(i, base, i, p)
            seg(ia, pa, ib, pb)
            ab.extend([ia, ib])
            ap.extend([pa, pb])
            if j.primitive is not None and j.kind in ("fold", "stretch"):
                mb.append((ia, ib))
                mp.append((pa, pb))
                mk.append(j.kind)
        self.seg_body = np.array(sb, int).reshape(-1, 2)
        self.seg_local = np.array(sp, float).reshape(-1, 2, 3)
        self.node_index = np.array([i for i, b in enumerate(bodies) if b.kind in ("node", "elbow")], int)
        self.mark_body = np.array(mb, int).reshape(-1, 2)
        self.mark_local = np.array(mp, float).reshape(-1, 2, 3)
        self.mark_kind = np.array(mk, dtype=object)
        self.anchor_body = np.array(ab, int)
        self.anchor_local = np.array(ap, float).reshape(-1, 3)

    @staticmethod
    def _place(poses: np.ndarray, body: np.ndarray, local: np.ndarray) -> np.ndarray:
        m = poses[body]  # (..., 4, 4)
        return np.einsum("...ij,...j->...i", m[..., :3, :3], local) + m[..., :3, 3]

    def segments(self, poses: np.ndarray) -> np.ndarray:
        """(S, 2, 3) world end points for one frame's poses (B, 4, 4)."""
        return self._place(poses, self.seg_body, self.seg_local)

    def nodes(self, poses: np.ndarray) -> np.ndarray:
        return poses[self.node_index, :3, 3] if len(self.node_index) else np.zeros((0, 3))

    def anchors(self, poses: np.ndarray) -> np.ndarray:
        """(A, 3) joint anchor points (both ends of every joint)."""
        if not len(self.anchor_body):
            return np.zeros((0, 3))
        return self._place(poses, self.anchor_body, self.anchor_local)

    def markers(self, poses: np.ndarray) -> np.ndarray:
        """(M, 2, 3) the two anchor points of every fold / stretch joint."""
        if not len(self.mark_body):
            return np.zeros((0, 2, 3))
        return self._place(poses, self.mark_body, self.mark_local)


class _Interpolator:
    """Inverse-distance weights from the measured points to query points (fixed over the frames)."""

    def __init__(self, points: np.ndarray, queries: np.ndarray, k: int = 3):
        from scipy.spatial import cKDTree

        p = np.asarray(points, float).reshape(-1, 3)
        q = np.asarray(queries, float).reshape(-1, 3)
        if len(p) == 0 or len(q) == 0:
            self.idx = np.zeros((len(q), 1), int)
            self.w = np.zeros((len(q), 1))
            return
        k = max(1, min(k, len(p)))
        d, idx = cKDTree(p).query(q, k=k)
        d = np.asarray(d, float).reshape(len(q), k)
        idx = np.asarray(idx, int).reshape(len(q), k)
        w = 1.0 / (d * d + 1e-9)
        self.idx = idx
        self.w = w / w.sum(axis=1, keepdims=True)

    def __call__(self, values: np.ndarray) -> np.ndarray:
        v = np.asarray(values, float)
        if v.size == 0:
            return np.zeros(len(self.idx))
        return (v[self.idx] * self.w).sum(axis=1)


# --------------------------------------------------------------------------------------------------
# The scene
# --------------------------------------------------------------------------------------------------


def _pyvista():
    try:
        import imageio.v3 as iio
        import pyvista as pv
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ExportError(f"rendering needs pyvista and imageio ({exc}); install them with "
                          "pip install 'evocad[render]'") from None
    return pv, iio


def _resolve_design(traj: Any, design: Any) -> Any:
    if design is not None:
        return design
    raw = getattr(traj.layout, "design", None)
    if not isinstance(raw, Mapping) or not raw:
        return None
    try:
        from .design import load_design

        return load_design(raw)
    except Exception:  # noqa: BLE001 - a picture without the exact target surface is still useful
        return None


@dataclass
class _Look:
    direction: np.ndarray  # from the focal point toward the camera (unit)
    up: np.ndarray
    parallel: bool


def frame_registrations(traj: Any, frames: Sequence[int]) -> dict[int, np.ndarray]:
    """A registration (4x4, simulated frame -> target frame) for each of ``frames``, for the film.

    Each frame is best-fitted (Kabsch) onto the target, then corrected by the fixed rigid motion that
    makes the last frame's registration exactly ``traj.registration``: the film follows the shape rather
    than the arbitrary rigid drift of the simulated part, and ends exactly where :func:`render_final`
    shows it.  A frame whose points are (nearly) collinear - a straight printed curve, whose rotation about
    its own line is undetermined - takes the registration of the nearest well-defined frame.
    """
    from .metrics import rigid_register

    pos = np.asarray(traj.positions, float)
    tgt = np.asarray(traj.target, float).reshape(-1, 3)
    final = np.asarray(traj.registration, float)
    F = len(pos)
    wanted = sorted({int(f) % F for f in frames} | {F - 1})
    if len(tgt) < 3:
        return {f: final for f in wanted}
    k: dict[int, np.ndarray] = {}
    for f in wanted:
        p = pos[f]
        sv = np.linalg.svd(p - p.mean(0), compute_uv=False)
        if len(sv) < 2 or sv[1] <= 1e-6 * max(sv[0], 1e-12):
            continue
        r, t = rigid_register(p, tgt)
        m = np.eye(4)
        m[:3, :3] = r
        m[:3, 3] = t
        k[f] = m
    if F - 1 not in k:
        return {f: final for f in wanted}
    good = sorted(k)
    for f in wanted:
        if f not in k:
            k[f] = k[min(good, key=lambda g: (abs(g - f), -g))]
    corr = final @ np.linalg.inv(k[F - 1])
    return {f: corr @ k[f] for f in wanted}


class _Scene:
    """Everything about a trajectory that does not change from frame to frame."""

    def __init__(self, traj: Any, design: Any = None):
        if traj is None or getattr(traj, "layout", None) is None:
            raise ExportError("cannot render: the trajectory has no layout")
        self.traj = traj
        self.layout = traj.layout
        self.poses = np.asarray(traj.poses, float)
        self.positions = np.asarray(traj.positions, float)
        self.target = np.asarray(traj.target, float).reshape(-1, 3)
        self.reg = np.asarray(traj.registration, float)
        F = len(traj.times)
        if F == 0 or self.poses.ndim != 4 or self.poses.shape[0] != F or self.poses.shape[1] != len(self.layout.bodies):
            raise ExportError(f"cannot render: trajectory poses have shape {self.poses.shape}, expected "
                              f"({F}, {len(self.layout.bodies)}, 4, 4)")
        if self.positions.shape[:1] != (F,) or self.positions.shape[1:] != self.target.shape:
            raise ExportError(f"cannot render: trajectory positions {self.positions.shape} do not match "
                              f"{F} frames of the {self.target.shape[0]} target points")
        if self.reg.shape != (4, 4) or not np.all(np.isfinite(self.reg)):
            raise ExportError("cannot render: the trajectory's registration is not a finite 4x4 matrix")
        if not (np.all(np.isfinite(self.poses)) and np.all(np.isfinite(self.positions))):
            raise ExportError("cannot render: the trajectory holds non-finite poses or positions")
        self.design = _resolve_design(traj, design)
        self.name = str(getattr(self.design, "name", None) or getattr(self.layout, "name", "design"))
        prof = self.layout.profile
        self.bar_radius = float(prof.bar.diameter) / 2.0
        self.node_radius = float(prof.bar.node_diameter) / 2.0
        # fold joints are drawn as a dark disk (like their stoppers) in the middle of their span
        self.marker_radius = max(0.85 * float(prof.fold.stopper_diameter) / 2.0, 1.25 * self.bar_radius)
        self.marker_thickness = max(0.35 * self.bar_radius * 2.0, 0.3)
        self.skel = _Skeleton(self.layout)
        self.curve = self.layout.kind == "curve"
        self.regs: dict[int, np.ndarray] = {F - 1: self.reg}
        flat = self.poses[0]
        seg0 = self.skel.segments(flat)
        segl = self.skel.segments(self.poses[-1])
        self.keep = ((np.linalg.norm(seg0[:, 1] - seg0[:, 0], axis=1) > 1e-6)
                     | (np.linalg.norm(segl[:, 1] - segl[:, 0], axis=1) > 1e-6))
        # colour interpolation weights, from the flat (printed) geometry where the grid is regular
        k = 2 if self.curve else 3
        pts0 = self.positions[0]
        self.seg_interp = _Interpolator(pts0, seg0[self.keep].reshape(-1, 3), k)
        self.node_interp = _Interpolator(pts0, self.skel.nodes(flat), k)
        self.anchor_interp = _Interpolator(pts0, self.skel.anchors(flat), k)
        self.look = self._look()

    def follow(self, frames: Sequence[int]) -> None:
        """Register every one of ``frames`` on its own (see :func:`frame_registrations`)."""
        self.regs.update(frame_registrations(self.traj, frames))

    # ---- per-frame geometry (in the target frame) ---------------------------------------------------

    def registration(self, frame: int) -> np.ndarray:
        return self.regs.get(frame % len(self.poses), self.reg)

    def errors(self, frame: int) -> np.ndarray:
        return np.linalg.norm(_transform(self.registration(frame), self.positions[frame]) - self.target, axis=1)

    def geometry(self, frame: int) -> dict[str, np.ndarray]:
        poses = self.poses[frame]
        reg = self.registration(frame)
        e = self.errors(frame)
        seg = self.skel.segments(poses)[self.keep]
        return {
            "segments": _transform(reg, seg.reshape(-1, 3)).reshape(-1, 2, 3),
            "segment_values": self.seg_interp(e),
            "nodes": _transform(reg, self.skel.nodes(poses)),
            "node_values": self.node_interp(e),
            "anchors": _transform(reg, self.skel.anchors(poses)),
            "anchor_values": self.anchor_interp(e),
            "markers": _transform(reg, self.skel.markers(poses).reshape(-1, 3)).reshape(-1, 2, 3),
            "fold": self.skel.mark_kind == "fold",
            "errors": e,
        }

    def structure_points(self, frames: Iterable[int]) -> np.ndarray:
        pts = []
        for f in frames:
            g = self.geometry(f)
            pts += [g["segments"].reshape(-1, 3), g["nodes"]]
        pts = [p for p in pts if len(p)]
        return np.concatenate(pts) if pts else self.target

    # ---- view -------------------------------------------------------------------------------------

    def _look(self) -> _Look:
        if self.curve:
            n = self.reg[:3, :3] @ np.array([0.0, 0.0, 1.0])  # print normal, in the target frame
            tn = self.layout.meta.get("target_normal") if isinstance(self.layout.meta, Mapping) else None
            if _planar(self.target) and tn is not None and np.linalg.norm(tn) > 0:
                n = np.asarray(tn, float)
            n = n / np.linalg.norm(n)
            if n[2] < 0 or (abs(n[2]) < 1e-9 and n[1] < 0):
                n = -n
            up = np.array([0.0, 1.0, 0.0]) - n * n[1]
            if np.linalg.norm(up) < 1e-6:
                up = np.array([1.0, 0.0, 0.0]) - n * n[0]
            return _Look(n, up / np.linalg.norm(up), True)
        az, el = math.radians(30.0), math.radians(32.0)
        d = np.array([math.sin(az) * math.cos(el), -math.cos(az) * math.cos(el), math.sin(el)])
        return _Look(d, np.array([0.0, 0.0, 1.0]), False)

    # ---- target -----------------------------------------------------------------------------------

    def target_surface(self, pv: Any, n: int = 60):
        """The target surface patch (pyvista mesh) over the target points' extent, or None."""
        t = self.target
        if len(t) < 3:
            return None
        lo, hi = t[:, :2].min(0), t[:, :2].max(0)
        span = float(max(hi - lo))
        margin = max(0.06 * span, 2.0 * self.node_radius)
        ext = [lo[0] - margin, hi[0] + margin, lo[1] - margin, hi[1] + margin]
        tgt = getattr(self.design, "target", None)
        if tgt is not None and hasattr(tgt, "triangulate"):
            dom = getattr(tgt, "domain", None)
            if dom is not None:
                ext = [max(ext[0], dom[0]), min(ext[1], dom[1]), max(ext[2], dom[2]), min(ext[3], dom[3])]
            try:
                m = tgt.triangulate(tuple(ext), n)
                if len(m.faces):
                    return pv.PolyData.from_regular_faces(np.asarray(m.vertices, float), np.asarray(m.faces, int))
            except Exception:  # noqa: BLE001 - fall back to the target points
                pass
        try:
            surf = pv.PolyData(t).delaunay_2d()
            return surf if surf.n_cells else None
        except Exception:  # noqa: BLE001
            return None

    def target_polyline(self) -> np.ndarray:
        """The target curve (n, 3): the design's polyline (scaled as the alignment did) when it passes
        through the target points, else the target points themselves."""
        tgt = getattr(self.design, "target", None)
        pl = getattr(tgt, "target", None)
        if pl is not None:
            p = np.asarray(pl, float).reshape(-1, 3)
            al = self.layout.alignment if isinstance(self.layout.alignment, Mapping) else {}
            k = al.get("target_scale")
            if isinstance(k, (int, float, np.floating)) and math.isfinite(float(k)) and float(k) > 0:
                c = p.mean(axis=0)
                p = c + (p - c) * float(k)
            tol = 0.02 * max(_diag(self.target), 1e-9) + 1e-6
            if len(p) >= 2 and np.max(_polyline_distance(self.target, p)) <= tol:
                return p
        return self.target


def _diag(p: np.ndarray) -> float:
    p = np.asarray(p, float).reshape(-1, 3)
    return float(np.linalg.norm(p.max(0) - p.min(0))) if len(p) else 0.0


def _planar(p: np.ndarray) -> bool:
    p = np.asarray(p, float).reshape(-1, 3)
    return len(p) >= 2 and float(np.ptp(p[:, 2])) <= 1e-6 * max(_diag(p), 1.0)


def _polyline_distance(q: np.ndarray, poly: np.ndarray) -> np.ndarray:
    a, b = poly[:-1], poly[1:]
    d = b - a
    L2 = np.maximum((d * d).sum(1), 1e-18)
    t = np.clip(((q[:, None, :] - a[None]) * d[None]).sum(-1) / L2[None], 0.0, 1.0)
    c = a[None] + t[..., None] * d[None]
    return np.linalg.norm(q[:, None, :] - c, axis=-1).min(axis=1)


def _sphere_template(pv: Any, radius: float, res: int = 10) -> tuple[np.ndarray, np.ndarray]:
    s = pv.Sphere(radius=radius, theta_resolution=res, phi_resolution=max(4, res - 2))
    return np.asarray(s.points, float), np.asarray(s.regular_faces, int)


def _spheres(pv: Any, template: tuple[np.ndarray, np.ndarray], centres: np.ndarray, values: np.ndarray | None = None):
    v0, f0 = template
    c = np.asarray(centres, float).reshape(-1, 3)
    n = len(c)
    pts = (v0[None] + c[:, None]).reshape(-1, 3)
    faces = (f0[None] + (np.arange(n) * len(v0))[:, None, None]).reshape(-1, f0.shape[1])
    mesh = pv.PolyData.from_regular_faces(pts, faces) if n else pv.PolyData()
    if values is not None and n:
        mesh.point_data["distance"] = np.repeat(np.asarray(values, float), len(v0))
    return mesh


def _disk_template(pv: Any, radius: float, thickness: float, res: int) -> tuple[np.ndarray, np.ndarray]:
    c = pv.Cylinder(center=(0, 0, 0), direction=(1, 0, 0), radius=radius, height=thickness, resolution=res,
                    capping=True).triangulate()
    return np.asarray(c.points, float), np.asarray(c.regular_faces, int)


def _disks(pv: Any, template: tuple[np.ndarray, np.ndarray], spans: np.ndarray):
    """A disk (axis along the span) in the middle of each (2, 3) span."""
    v0, f0 = template
    s = np.asarray(spans, float).reshape(-1, 2, 3)
    n = len(s)
    if not n:
        return pv.PolyData()
    d = s[:, 1] - s[:, 0]
    ln = np.linalg.norm(d, axis=1)
    x = np.where(ln[:, None] > 1e-9, d / np.maximum(ln, 1e-12)[:, None], np.array([1.0, 0.0, 0.0]))
    ref = np.where(np.abs(x[:, 2:3]) < 0.9, np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]))
    y = np.cross(ref, x)
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    z = np.cross(x, y)
    rot = np.stack([x, y, z], axis=2)  # columns: local axes
    pts = np.einsum("nij,vj->nvi", rot, v0) + s.mean(axis=1)[:, None]
    faces = (f0[None] + (np.arange(n) * len(v0))[:, None, None]).reshape(-1, f0.shape[1])
    return pv.PolyData.from_regular_faces(pts.reshape(-1, 3), faces)


def _label_format(clim) -> str:
    """Colour-bar label format with enough decimals that five evenly spaced labels stay distinct."""
    step = (float(clim[1]) - float(clim[0])) / 4 if clim is not None else 1.0
    if step <= 0:
        return "%.2f"
    digits = max(0, min(6, int(np.ceil(-np.log10(step))) + 1))
    return f"%.{digits}f"


def _tubes(pv: Any, segments: np.ndarray, values: np.ndarray | None, radius: float, sides: int = 10):
    s = np.asarray(segments, float).reshape(-1, 2, 3)
    n = len(s)
    lines = np.hstack([np.full((n, 1), 2), np.arange(2 * n).reshape(-1, 2)]).ravel()
    poly = pv.PolyData(s.reshape(-1, 3), lines=lines)
    if values is not None:
        poly.point_data["distance"] = np.asarray(values, float)
    return poly.tube(radius=radius, n_sides=sides, capping=True)


class _Drawing:
    """A pyvista plotter holding the scene; :meth:`update` redraws the structure for another frame."""

    def __init__(self, scene: _Scene, size: tuple[int, int], clim: tuple[float, float], anti_alias: bool,
                 title_lines: int = 1, title_chars: int = 60):
        pv, _ = _pyvista()
        self.pv = pv
        self.scene = scene
        w, h = (int(size[0]), int(size[1])) if len(size) == 2 else (0, 0)
        if not (64 <= w <= 8192 and 64 <= h <= 8192):
            raise ExportError(f"size={tuple(size)!r} is invalid: width and height must be 64..8192 pixels")
        self.size = (w, h)
        theme = pv.themes.DocumentTheme()
        theme.background = "white"
        theme.font.color = "black"
        theme.font.family = "arial"
        theme.multi_samples = 4 if anti_alias else 0
        theme.anti_aliasing = "msaa" if anti_alias else None
        with pv.vtk_verbosity("off"):
            self.pl = pv.Plotter(off_screen=True, window_size=(w, h), theme=theme)
        pl = self.pl
        self.sides = 12 if anti_alias else 8
        self.sphere_node = _sphere_template(pv, scene.node_radius, 10 if anti_alias else 8)
        self.sphere_anchor = _sphere_template(pv, scene.bar_radius, 8 if anti_alias else 6)
        self.disk = _disk_template(pv, scene.marker_radius, scene.marker_thickness, 16 if anti_alias else 10)
        lo, hi = float(clim[0]), float(clim[1])
        self.clim = (lo, hi if hi > lo else lo + 1e-3)
        # text sizes in pixels: the title as large as its longest line allows (Arial: ~0.52 em a character)
        font = int(max(10, min(round(h / (30 if anti_alias else 26)), 0.94 * w / (0.52 * max(title_chars, 10)))))
        self.font = font
        self.fit_points = [scene.target]
        # the target
        if scene.curve:
            poly = scene.target_polyline()
            lift = scene.look.direction * (scene.node_radius + 0.05)  # over the structure in the top view
            pl.add_mesh(pv.lines_from_points(poly + lift), color=_TARGET_LINE_COLOR,
                        line_width=max(2, round(h / 450)), lighting=False)
            pl.add_mesh(pv.PolyData(scene.target + lift), color=_TARGET_LINE_COLOR, point_size=max(5, round(h / 130)),
                        render_points_as_spheres=True, lighting=False)
            self.fit_points.append(poly)
        else:
            surf = scene.target_surface(pv, 60 if anti_alias else 30)
            if surf is not None:
                pl.add_mesh(surf, color=_TARGET_COLOR, opacity=0.38, smooth_shading=True, specular=0.1)
                self.fit_points.append(np.asarray(surf.points, float)[:: max(1, surf.n_points // 2000)])
        # the structure (filled by update)
        g = scene.geometry(len(scene.poses) - 1)
        self.tubes = _tubes(pv, g["segments"], g["segment_values"], scene.bar_radius, self.sides)
        self.nodes = _spheres(pv, self.sphere_node, g["nodes"], g["node_values"])
        self.anchors = _spheres(pv, self.sphere_anchor, g["anchors"], g["anchor_values"])
        self.marks = _disks(pv, self.disk, g["markers"][g["fold"]])
        self.stretch = _disks(pv, self.disk, g["markers"][~g["fold"]])
        look = dict(cmap=_CMAP, clim=self.clim, smooth_shading=True, ambient=0.25, diffuse=0.8, specular=0.15)
        bar = dict(title=DISTANCE_TITLE, vertical=False, position_x=0.25, position_y=0.012, width=0.5,
                   height=0.08, title_font_size=font, label_font_size=font, fmt=_label_format(self.clim),
                   color="black", n_labels=5, font_family="arial")
        pl.add_mesh(self.tubes, scalars="distance", scalar_bar_args=bar, show_scalar_bar=True, **look)
        for mesh in (self.nodes, self.anchors):
            if mesh.n_points:
                pl.add_mesh(mesh, scalars="distance", show_scalar_bar=False, **look)
        if self.marks.n_points:
            pl.add_mesh(self.marks, color=_JOINT_COLOR, smooth_shading=True, specular=0.2)
        if self.stretch.n_points:
            pl.add_mesh(self.stretch, color=_STRETCH_COLOR, smooth_shading=True, specular=0.2)
        # the colour bar: labels below it, its title as a text of its own above it (VTK's scalar bar
        # squeezes title and labels into its box and lets them overlap)
        sb = pl.scalar_bars[DISTANCE_TITLE]
        sb.SetTextPositionToSucceedScalarBar()
        sb.SetTitle("")
        sb.SetBarRatio(0.5)
        sb.UnconstrainedFontSizeOn()  # labels at their font size, not shrunk to the box
        sb.GetLabelTextProperty().SetFontSize(max(9, round(0.62 * font)))
        label = pl.add_text(DISTANCE_TITLE, position=(0.5 * w, (0.012 + 0.08 + 0.006) * h), color="black")
        tp = label.GetTextProperty()
        tp.SetFontSize(max(9, round(0.78 * font)))
        tp.SetJustificationToCentered()
        tp.SetVerticalJustificationToBottom()
        pad = max(4, round(0.012 * h))
        self.title = pl.add_text(" ", position=(0.5 * w, h - pad), color="black")
        tp = self.title.GetTextProperty()
        tp.SetFontSize(font)
        tp.SetJustificationToCentered()
        tp.SetVerticalJustificationToTop()
        if scene.look.parallel:
            pl.enable_parallel_projection()
        # the free area for the picture (normalized device coordinates): below the title, above the bar
        top = (pad + title_lines * 1.2 * font + 0.02 * h) / h  # the title's share of the height
        self.region = (-0.93, 0.93, -1.0 + 2 * 0.17, 1.0 - 2 * top)

    def frame_camera(self, points: np.ndarray) -> None:
        """Point the camera along the scene's view direction so ``points`` (and the target) fill the free
        area of the window."""
        look = self.scene.look
        p = np.concatenate([np.asarray(q, float).reshape(-1, 3) for q in [points, *self.fit_points] if len(q)])
        lo, hi = p.min(0), p.max(0)
        c = (lo + hi) / 2
        r = max(float(np.linalg.norm(hi - lo)) / 2, 1e-3)
        cam = self.pl.camera
        cam.focal_point = tuple(c)
        cam.position = tuple(c + look.direction * 4 * r)
        cam.up = tuple(look.up)
        self.pl.reset_camera(render=False, bounds=[lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]])
        w, h = self.size
        aspect = w / h
        x0, x1, y0, y1 = self.region
        ph = np.hstack([p, np.ones((len(p), 1))])
        for _ in range(4):
            m = cam.GetCompositeProjectionTransformMatrix(aspect, -1, 1)
            mm = np.array([[m.GetElement(i, j) for j in range(4)] for i in range(4)])
            q = ph @ mm.T
            ndc = q[:, :2] / q[:, 3:4]
            a, b = ndc.min(0), ndc.max(0)
            ext = np.maximum(b - a, 1e-9)
            s = min((x1 - x0) / ext[0], (y1 - y0) / ext[1])
            cam.Zoom(s)
            a, b = a * s, b * s
            centre = (a + b) / 2
            goal = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
            pos, foc = np.array(cam.GetPosition()), np.array(cam.GetFocalPoint())
            dop = foc - pos
            dist = float(np.linalg.norm(dop))
            dop /= dist
            cam.OrthogonalizeViewUp()
            up = np.array(cam.GetViewUp())
            right = np.cross(dop, up)
            if cam.GetParallelProjection():
                half_h = cam.GetParallelScale()
            else:
                half_h = dist * math.tan(math.radians(cam.GetViewAngle()) / 2)
            shift = (centre[0] - goal[0]) * half_h * aspect * right + (centre[1] - goal[1]) * half_h * up
            cam.SetPosition(*(pos + shift))
            cam.SetFocalPoint(*(foc + shift))
            if abs(s - 1) < 1e-3 and np.all(np.abs(centre - goal) < 1e-3):
                break
        self.pl.reset_camera_clipping_range()

    def update(self, frame: int, title: str) -> None:
        g = self.scene.geometry(frame)
        self.tubes.copy_from(_tubes(self.pv, g["segments"], g["segment_values"], self.scene.bar_radius, self.sides))
        for mesh, tpl, key in ((self.nodes, self.sphere_node, "nodes"), (self.anchors, self.sphere_anchor, "anchors")):
            if mesh.n_points:
                mesh.copy_from(_spheres(self.pv, tpl, g[key], g[key[:-1] + "_values"]))
        if self.marks.n_points:
            self.marks.copy_from(_disks(self.pv, self.disk, g["markers"][g["fold"]]))
        if self.stretch.n_points:
            self.stretch.copy_from(_disks(self.pv, self.disk, g["markers"][~g["fold"]]))
        self.title.SetInput(title)

    def image(self) -> np.ndarray:
        self.pl.render()
        img = self.pl.screenshot(return_img=True)
        return np.ascontiguousarray(np.asarray(img)[..., :3], dtype=np.uint8)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.pl.close()


# --------------------------------------------------------------------------------------------------
# render_final / render_gif
# --------------------------------------------------------------------------------------------------


def render_final(traj: Any, path: "str | os.PathLike[str]", *, design: Any = None,
                 size: tuple[int, int] = (1200, 900)) -> Path:
    """Write a PNG of the final simulated state over the target, coloured by distance to the target.

    The structure (skeleton of bars, nodes and fold-joint disks from the last frame's poses) is mapped
    onto the target by ``traj.registration`` and coloured by each measured point's distance to its target
    point (colour bar "distance to target (mm)").  The target is a translucent surface for surface designs
    (``design.target.triangulate`` over the target points' extent plus a margin; without ``design``, the
    design stored in the layout, else a triangulation of the target points) and a thin grey polyline
    through the target points for curves.  The title names the design and gives the RMS / max error in
    mm and in % of the target's bounding-box diagonal (see :func:`final_metrics` for where they come
    from).  Grids are seen from an iso-like viewpoint, curves from above along the print normal.

    Returns the path written; raises :class:`~evocad.errors.ExportError` on failure (nothing written).
    """
    from .outputs import atomic_write

    scene = _Scene(traj, design)
    m = final_metrics(traj)
    last = len(traj.times) - 1
    e = scene.errors(last)
    hi = max(float(e.max()) if len(e) else 0.0, 1e-3)
    t_min = float(np.asarray(traj.times, float)[last])
    frac = float(np.asarray(traj.fractions, float)[last])
    title = (f"{scene.name}: final state after {t_min:.1f} min in water ({100 * frac:.0f} % activated)\n"
             f"RMS {m['rms_mm']:.2f} mm ({m['rms_pct_diag']:.2f} % of bbox diagonal),  "
             f"max {m['max_mm']:.2f} mm ({m['max_pct_diag']:.2f} %)")
    drawing = None
    try:
        drawing = _Drawing(scene, size, (0.0, hi), anti_alias=True, title_lines=title.count("\n") + 1,
                           title_chars=max(len(x) for x in title.splitlines()))
        drawing.update(last, title)
        drawing.frame_camera(scene.structure_points([last]))
        img = drawing.image()
    except EvocadError:
        raise
    except Exception as exc:
        raise ExportError(f"cannot render {path}: {type(exc).__name__}: {exc}") from exc
    finally:
        if drawing is not None:
            drawing.close()
    _, iio = _pyvista()
    return atomic_write(path, lambda tmp: iio.imwrite(tmp, img, extension=".png"))


def render_gif(traj: Any, path: "str | os.PathLike[str]", *, frames: "int | Sequence[int] | None" = None,
               size: tuple[int, int] = (800, 600), fps: float = 8, design: Any = None,
               hold: float = 1.5) -> Path:
    """Write an animated GIF of the activation, from the printed (flat) part to the final state.

    ``frames``: how many frames (default 30, spread evenly in activation, see :func:`sample_frames`) or
    the trajectory frame indices to show.  Every frame is rendered off-screen with one fixed camera that
    frames the whole motion and the target (drawn as in :func:`render_final`); the structure is fitted
    onto the target frame by frame (see :func:`frame_registrations`; the last frame uses
    ``traj.registration``), coloured by its distance to the target on one colour scale for the whole film,
    and titled with the time in water (min) and the activation (%).  The last frame (the final state) is
    held ``hold`` seconds; the GIF loops.  Returns the path written; raises
    :class:`~evocad.errors.ExportError` on failure (nothing written).
    """
    from .outputs import atomic_write

    if isinstance(fps, bool) or not (isinstance(fps, (int, float)) and math.isfinite(fps) and 0 < fps <= 100):
        raise ExportError(f"fps={fps!r} is invalid: must be > 0 and <= 100")
    scene = _Scene(traj, design)
    idx = sample_frames(traj, _GIF_FRAMES if frames is None else frames)
    scene.follow(idx)
    hi = max(max(float(scene.errors(f).max()) if len(scene.target) else 0.0 for f in idx), 1e-3)
    times = np.asarray(traj.times, float)
    fracs = np.asarray(traj.fractions, float)
    images: list[np.ndarray] = []
    drawing = None
    try:
        titles = [f"{scene.name}   t = {times[f]:.1f} min   activation {100 * fracs[f]:.0f} %" for f in idx]
        drawing = _Drawing(scene, size, (0.0, hi), anti_alias=False, title_lines=1,
                           title_chars=max(len(x) for x in titles))
        drawing.frame_camera(scene.structure_points(idx))
        for f, title in zip(idx, titles):
            drawing.update(f, title)
            images.append(drawing.image())
    except EvocadError:
        raise
    except Exception as exc:
        raise ExportError(f"cannot render {path}: {type(exc).__name__}: {exc}") from exc
    finally:
        if drawing is not None:
            drawing.close()
    _, iio = _pyvista()
    step = int(round(1000.0 / fps))
    durations = [step] * len(images)
    durations[-1] = max(step, int(round(1000.0 * max(float(hold), 0.0))))
    indexed, palette = _palettize(images)
    return atomic_write(path, lambda tmp: iio.imwrite(tmp, indexed, extension=".gif", mode="P", palette=palette,
                                                      duration=durations, loop=0))


def _palettize(images: Sequence[np.ndarray]) -> tuple[np.ndarray, bytes]:
    """One 256-colour palette for the whole film (from a few of its frames) and every frame mapped onto
    it: consistent colours from frame to frame, and much faster than quantizing each frame."""
    from PIL import Image

    pick = sorted({int(i) for i in np.linspace(0, len(images) - 1, min(5, len(images))).round()})
    sample = Image.fromarray(np.concatenate([images[i] for i in pick], axis=0))
    pal = sample.quantize(256, method=Image.Quantize.FASTOCTREE)
    out = np.stack([np.asarray(Image.fromarray(im).quantize(palette=pal, dither=Image.Dither.NONE)) for im in images])
    colours = (pal.getpalette() or [])[: 3 * 256]
    colours += [0] * (3 * 256 - len(colours))
    return out.astype(np.uint8), bytes(colours)


# --------------------------------------------------------------------------------------------------
# OCP CAD Viewer animation
# --------------------------------------------------------------------------------------------------


@dataclass
class ViewerTracks:
    """Keyframes for ocp-vscode's ``Animation.add_track``, one ``"t"`` and one ``"q"`` track per object.

    ``times`` (s of animation, first 0); ``frames`` the trajectory frames they come from; for every object
    key (``"<group>/<instance>"``, the object's path below the shown root), ``translations[key]`` the
    ``"t"`` values (offset of the object's position from its shown position, parent frame, mm) and
    ``rotations[key]`` the ``"q"`` values (quaternion ``(x, y, z, w)`` applied on the right of its shown
    rotation), so that at keyframe ``k`` the object sits at ``D_k @ M0`` with ``M0`` its shown location and
    ``D_k = W_k @ inv(W_0)`` the motion of the body carrying it since the first (printed) frame.
    """

    times: list[float]
    frames: list[int]
    translations: dict[str, list[list[float]]] = field(default_factory=dict)
    rotations: dict[str, list[list[float]]] = field(default_factory=dict)

    @property
    def keys(self) -> list[str]:
        return list(self.translations)


def _quat_xyzw(r: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    u, _, vt = np.linalg.svd(r)  # re-orthonormalise against round-off
    q = Rotation.from_matrix(u @ vt).as_quat()  # (x, y, z, w)
    return q / np.linalg.norm(q)


def _default_placements(layout: Any) -> dict[str, tuple[str, np.ndarray]]:
    out = {}
    for b in layout.bodies:
        group = "bars" if b.kind == "bar" else "nodes"
        out[f"{group}/{b.id}"] = (b.id, np.asarray(b.flat, float))
    return out


def assembly_placements(layout: Any, assembly: Any) -> dict[str, tuple[str, np.ndarray]]:
    """Objects of :func:`evocad.assembly.build_assembly`'s assembly to animate: ``"<group>/<instance>"``
    -> (id of the layout body that carries it, its 4x4 location in the shown tree).  Nodes and bars move
    with their own body; joint and stretch primitives with their joint's body ``a``."""
    from .model import Assembly, location_matrix

    bodies = {b.id for b in layout.bodies}
    carrier = {j.id: j.a for j in layout.joints}
    out: dict[str, tuple[str, np.ndarray]] = {}
    for g in assembly.instances:
        if not isinstance(g.item, Assembly):
            continue
        gl = location_matrix(g.location)
        for inst in g.item.instances:
            body = inst.name if inst.name in bodies else carrier.get(inst.name)
            if body is None:
                continue
            out[f"{g.name}/{inst.name}"] = (body, gl @ location_matrix(inst.location))
    return out


def viewer_tracks(traj: Any, placements: "Mapping[str, tuple[str, np.ndarray]] | None" = None, *,
                  keyframes: int = 40, duration: float = 4.0) -> ViewerTracks:
    """The keyframes of the fold for ocp-vscode's Animation API (pure; see :class:`ViewerTracks`).

    ``placements`` maps object keys to (carrying body id, 4x4 location as shown); default: every layout
    body at its flat pose under ``"nodes/<id>"`` / ``"bars/<id>"`` (see :func:`assembly_placements` for
    the whole printable assembly).  Up to ``keyframes`` trajectory frames (spread in activation, first
    and last always) are used; animation time is proportional to the simulated time and the whole fold
    takes ``duration`` seconds (at speed 1).  At the first frame every transform is the identity.
    """
    layout = traj.layout
    if placements is None:
        placements = _default_placements(layout)
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise ExportError(f"duration={duration!r} is invalid: must be > 0 seconds")
    idx = sample_frames(traj, max(2, int(keyframes)))
    if len(idx) == 1:
        idx = [0, 0]
    t = np.asarray(traj.times, float)[idx]
    span = t[-1] - t[0]
    if np.all(np.isfinite(t)) and span > 0 and np.all(np.diff(t) >= 0):
        times = (t - t[0]) / span * duration
    else:
        times = np.linspace(0.0, duration, len(idx))
    poses = np.asarray(traj.poses, float)
    index = {b.id: i for i, b in enumerate(layout.bodies)}
    out = ViewerTracks([float(x) for x in times], [int(i) for i in idx])
    inv0 = {}
    for key, (body, m0) in placements.items():
        bi = index[body]
        if bi not in inv0:
            inv0[bi] = np.linalg.inv(poses[0, bi])
        m0 = np.asarray(m0, float)
        r0t = m0[:3, :3].T
        tv, qv = [], []
        prev = None
        for f in idx:
            mf = poses[f, bi] @ inv0[bi] @ m0
            q = _quat_xyzw(r0t @ mf[:3, :3])
            if prev is not None and float(np.dot(q, prev)) < 0:  # keep the keyframes on one hemisphere
                q = -q
            prev = q
            tv.append([float(x) for x in (mf[:3, 3] - m0[:3, 3])])
            qv.append([float(x) for x in q])
        out.translations[key] = tv
        out.rotations[key] = qv
    return out


def add_tracks(animation: Any, tracks: ViewerTracks) -> int:
    """Add a ``"t"`` and a ``"q"`` track for every object of ``tracks`` found among ``animation.paths``
    (an ocp-vscode ``Animation`` created right after showing the assembly; an object ``"<group>/<name>"``
    is the path ``/<root>/<group>/<name>`` whatever the root is called).  Returns how many objects got
    tracks."""
    by_key: dict[str, str] = {}
    for path in animation.paths:
        parts = str(path).split("/")
        if len(parts) == 4 and not parts[0]:
            by_key.setdefault(f"{parts[2]}/{parts[3]}", path)
    added = 0
    for key in tracks.keys:
        path = by_key.get(key)
        if path is None:
            continue
        animation.add_track(path, "t", tracks.times, tracks.translations[key])
        animation.add_track(path, "q", tracks.times, tracks.rotations[key])
        added += 1
    return added


def animate_in_viewer(traj: Any, port: int | None = None, timeout: float = 15.0, *, duration: float = 4.0,
                      speed: float = 1.0, keyframes: int = 40, quiet: bool = False) -> bool:
    """Show the layout's printable assembly in the OCP CAD Viewer and play the fold on it.

    Every node and bar moves with its body's simulated pose relative to the first (printed) frame; fold
    joints and stretch primitives move with their joint's first body (see :func:`viewer_tracks`).  Like
    :func:`evocad.show` this never hangs and never raises for a missing viewer: it returns True when the
    viewer took the model and the animation, False (after one line on stderr) when no viewer listens on
    the port (argument, ``$OCP_PORT``, else 3939), it did not answer within ``timeout`` seconds, or it
    refused the model.
    """
    from .viewer import _run_bounded, viewer_ready

    p, say = viewer_ready(port, "animated", quiet)
    if p is None:
        return False
    try:
        from .assembly import build_assembly

        assembly = build_assembly(traj.layout)
        tracks = viewer_tracks(traj, assembly_placements(traj.layout, assembly), keyframes=keyframes,
                               duration=duration)
        tree = assembly.to_build123d()
    except Exception as exc:  # noqa: BLE001 - one line, never a traceback
        say(f"cannot prepare the animation: {type(exc).__name__}: {exc}")
        return False

    def send() -> None:
        import ocp_vscode

        ocp_vscode.show(tree, port=p, progress="")
        # Animation() lists every path on stdout; it only reads the last show's paths (no I/O that could
        # block, so the redirection cannot outlive this call)
        with contextlib.redirect_stdout(io.StringIO()):
            anim = ocp_vscode.Animation()
        added = add_tracks(anim, tracks)
        if not added:
            raise RuntimeError(f"none of the {len(tracks.keys)} objects was found in the shown tree")
        session = getattr(getattr(getattr(anim, "_viewer", None), "config", None), "session", None)
        if session is not None and hasattr(session, "begin") and hasattr(session, "clear"):
            session.begin({"port": p})  # address the animation to the same viewer as the show
            try:
                anim.animate(speed)
            finally:
                session.clear()
        else:  # pragma: no cover - older ocp-vscode
            ocp_vscode.set_port(p)
            anim.animate(speed)

    finished, exc = _run_bounded(send, timeout)
    if not finished:
        say(f"the program on port {p} did not answer within {timeout:g} s; is it an OCP CAD Viewer?")
        return False
    if exc is not None:
        first = str(exc).splitlines()[0] if str(exc) else ""
        say(f"the viewer on port {p} refused the animation: {type(exc).__name__}: {first}")
        return False
    return True
